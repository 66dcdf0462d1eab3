"""`hairfit bench recovery`: accuracy item 1 at the bench's full size, over three draws.

The 20 bundles of `fit.recovery` drawn at 512² by the toon renderer, extracted and fitted
with `fit.solve.thorough_settings` (what `hairfit fit --thorough` does), once for each of
`fit.recovery.DRAW_SHIFTS` (the starts' `β` moved by 0 and ±1e-4 rad: the fits are chaotic
in the float round-off, so one draw's counts are partly luck). Figures, each a list with
one entry a draw:

- `iou_at_bar`, `u_at_bar`, `ratios_at_bar`, `beta_at_bar`: how many bundles meet each of
  the item's bars (`fit.recovery.summary`: the IoU over all, `u` and the ratios over the
  `split` ones, `β` over the `beta_observable` ones);
- `iou_min`, `u_error_max`, `ratio_error_max`, `beta_error_deg_max`: the worst of each;
- `seconds_median`: a split bundle's fit, compiles included.

About 11 minutes a draw on the 2-core CPU. CI fits one of the bundles the same way
(`tests/fit/test_accuracy_at_512.py`), and at 256² eight with the shipped settings and
one with the thorough ones (`tests/fit/test_recovery.py`); `hairfit bench fit` reports
the 256² recovery with the shipped settings, one draw.
"""

from __future__ import annotations

import statistics
import sys

from fit.bench.recovery import (
    DRAW_SHIFTS,
    Recovery,
    bench_configurations,
    recover,
    summary,
    with_starts_shifted,
)
from fit.solving.settings import thorough_settings

SIZE = 512
BUNDLES = 20


def bench_recovery(
    size: int = SIZE, bundles: int = BUNDLES, shifts: tuple[float, ...] = DRAW_SHIFTS
) -> dict:
    from tqdm import tqdm

    from fit.rendering.toon import ToonRenderer

    settings = thorough_settings((size, size))
    configs = bench_configurations(size, bundles)
    renderer = ToonRenderer()
    bar = tqdm(total=len(shifts) * len(configs), desc="recovery", unit="fit", file=sys.stderr)
    draws = []
    try:
        for k, shift in enumerate(shifts):
            shifted = with_starts_shifted(settings, shift)
            runs = []
            for config in configs:
                runs.append(recover(config, renderer, shifted))
                bar.set_postfix(draw=f"{k + 1}/{len(shifts)}", iou=f"{runs[-1].iou:.3f}")
                bar.update()
            draws.append(runs)
    finally:
        bar.close()
        renderer.release()
    return draw_figures(draws, size)


def draw_figures(draws: list[list[Recovery]], size: int) -> dict:
    """The section's figures from each draw's recoveries (the same bundles in each)."""
    counts = [summary(runs) for runs in draws]
    first = counts[0]

    def each(key):
        return [c[key] for c in counts]

    def worst(value, runs):
        return round(max(map(value, runs), default=0.0), 4)

    split = [[r for r in runs if r.children > 1] for runs in draws]
    observable = [[r for r in runs if r.beta_observable] for runs in split]
    return {
        "size": size,
        "bundles": first["bundles"],
        "draws": len(draws),
        "split": first["split"],
        "beta_observable": first["beta_observable"],
        "iou_at_bar": each("iou_at_bar"),
        "u_at_bar": each("u_at_bar"),
        "ratios_at_bar": each("ratios_at_bar"),
        "beta_at_bar": each("beta_at_bar"),
        "iou_min": each("iou_min"),
        "u_error_max": [worst(lambda r: r.u_error, runs) for runs in split],
        "ratio_error_max": [worst(lambda r: r.ratio_error, runs) for runs in split],
        "beta_error_deg_max": [worst(lambda r: r.beta_error_deg, runs) for runs in observable],
        "seconds_median": [
            round(statistics.median(r.seconds for r in runs), 1) if runs else None for runs in split
        ],
    }
