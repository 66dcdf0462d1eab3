"""`hairfit bench`: the performance figures, as a table and JSON (`architecture.md`).

Each section is a function returning a flat dict of figures; times are medians over
repeated calls after compilation. Figures are meant to be read as ratios against the
baselines measured in the same run, since these machines are shared and noisy.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

from fit.errors import HairfitError
from fit.io.atomic import atomic_write_json


def median_seconds(fn: Callable[[], object], repeats: int = 50, min_seconds: float = 0.5) -> float:
    """Median wall time of `fn()` (which must block until its result is ready)."""
    times = []
    start = time.perf_counter()
    while len(times) < repeats or (
        time.perf_counter() - start < min_seconds and len(times) < 10000
    ):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _sections() -> dict[str, Callable[[], dict]]:
    # Imported lazily so `hairfit bench model` does not pay for the GL or solver imports.
    def model():
        from fit.bench.model import bench_model

        return bench_model()

    def preview():
        from fit.bench.preview import bench_preview

        return bench_preview()

    def fit():
        from fit.bench.fitting import bench_fit

        return bench_fit()

    def raster():
        from fit.bench.raster import bench_raster

        return bench_raster()

    def recovery():
        from fit.bench.recovery_bench import bench_recovery

        return bench_recovery()

    return {"model": model, "preview": preview, "raster": raster, "fit": fit, "recovery": recovery}


def run_bench(section: str, json_file: str | None) -> dict:
    sections = _sections()
    names = list(sections) if section == "all" else [section]
    unknown = [n for n in names if n not in sections]
    if unknown:
        raise HairfitError(
            f"bench: unknown section {unknown[0]!r}; choose from {', '.join(sections)} or all"
        )
    results = {}
    for name in names:
        results[name] = sections[name]()
        _print_table(name, results[name])
    if json_file:
        atomic_write_json(json_file, results)
        print(f"wrote {json_file}")
    return results


def _print_table(name: str, figures: dict) -> None:
    print(f"[{name}]")
    width = max(len(k) for k in figures)
    for key, value in figures.items():
        shown = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"  {key:<{width}}  {shown}")
