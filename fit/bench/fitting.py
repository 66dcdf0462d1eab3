"""`hairfit bench fit`: fitting speed and accuracy on the shipped drawn frames.

Targets are the shipped synthetic frames' ground-truth masks (so the figures measure the
fitter, not the extraction). Figures:

- `compile_seconds`: the first fit of a topology minus a second fit of the same frame;
- `frame_seconds`: median wall time of one 256² frame from its first guess, compiled;
- `iou_median`, `iou_min`: over all 24 shipped synthetic frames (accuracy item 2);
- `sequence_seconds_24`: 24 frames (`swing_a` three times over) as one warm-started sequence;
- `solvers`: for BFGS and Levenberg–Marquardt on the same frames, median seconds and IoU
  (LM with fewer steps per stage: each of its steps costs a finite-difference Jacobian);
- `multistart`: the same for the multi-start's starts batched with `vmap` and solved one
  after another (`SolveSettings.batch`), and the ratio of their seconds;
- `recovery`: 20 bundles drawn by OpenGL from known keyframes (`fit.recovery`), extracted
  and fitted at 256²: IoU, and the errors of `u`, the ratios and `β` (where observable);
  `iou_of_truth_*`: the drawn keyframes themselves scored as the fits are (a fit's IoU
  above its keyframe's means the fit bent to the extraction's errors); `silhouette`: the
  same errors fitting OpenGL's silhouette of each keyframe instead of its drawing (no
  extraction, no line): what the outline alone pins down; `inside_difference_median`: each
  split fit's toon render against the drawing inside the bundle (mean |ΔRGB|,
  `fit.recovery.inside_difference`: the inner lines and tones, which the fit does not use).
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import tempfile
import time
from pathlib import Path

from fit.extraction.target import target_from_mask
from fit.io.masks import read_mask
from fit.solving.init import first_guess, frame_camera
from fit.solving.sequence import fit_sequence
from fit.solving.settings import DEFAULT_STAGES, SolveSettings
from fit.solving.solve import fit_guess

DATA = Path(__file__).resolve().parents[2] / "data"
FRAMES = (1, 2, 4, 5, 7, 8)
"""Synthetic frames timed (q = 2 and 3); the IoU figures are over all 24."""
RECOVERY_CONFIGURATIONS = 20


def _targets(folder: Path, indices=None):
    frames = json.loads((folder / "manifest.json").read_text())["frames"]
    chosen = frames if indices is None else [frames[i] for i in indices]
    return [(e, target_from_mask(read_mask(folder / e["mask"]))) for e in chosen]


def _fit(entry, target, settings):
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam, children=entry["k"])
    t0 = time.perf_counter()
    result = fit_guess(target, cam, guess, settings)
    return time.perf_counter() - t0, result


def bench_fit() -> dict:
    settings = SolveSettings()
    every = _targets(DATA / "synthetic")
    frames = [every[i] for i in FRAMES]
    compiled: dict[int, float] = {}
    seconds = []
    compile_seconds = 0.0
    for entry, target in frames:
        q = entry["k"]
        if q not in compiled:
            first, _ = _fit(entry, target, settings)
            again, _ = _fit(entry, target, settings)
            compiled[q] = first - again
            compile_seconds = max(compile_seconds, first - again)
        s, result = _fit(entry, target, settings)
        seconds.append(s)
    ious = [_fit(entry, target, settings)[1].iou for entry, target in every]

    lm_stages = tuple(dataclasses.replace(s, steps=max(4, s.steps // 6)) for s in DEFAULT_STAGES)
    solvers = {
        name: {
            **_timed_fits(frames[:2], solver_settings),
            "steps_per_stage": [s.steps for s in solver_settings.stages],
        }
        for name, solver_settings in (
            ("bfgs", settings),
            ("lm", SolveSettings(stages=lm_stages, solver="lm")),
        )
    }
    multistart = {
        batch: _timed_fits(frames[:2], dataclasses.replace(settings, batch=batch))
        for batch in ("vmap", "loop")
    }
    multistart["loop_over_vmap"] = multistart["loop"]["seconds"] / multistart["vmap"]["seconds"]

    sequence = _targets(DATA / "sequences" / "swing_a") * 3
    targets = [t for _, t in sequence]
    names = [e["file"] for e, _ in sequence]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "seq.json"
        fit_sequence(targets[:2], names[:2], out, children=3, settings=settings)  # compile
        out.unlink()
        t0 = time.perf_counter()
        _, reports = fit_sequence(targets, names, out, children=3, settings=settings)
        sequence_seconds = time.perf_counter() - t0
    return {
        "frame_seconds": statistics.median(seconds),
        "frame_seconds_all": sorted(round(x, 2) for x in seconds),
        "compile_seconds": compile_seconds,
        "sequence_seconds_24": sequence_seconds,
        "iou_median": statistics.median(ious),
        "iou_min": min(ious),
        "sequence_iou_min": min(r.iou for r in reports),
        "sequence_iou_median": statistics.median(r.iou for r in reports),
        "solvers": solvers,
        "multistart": multistart,
        "recovery": _recovery(settings),
    }


def _timed_fits(frames, settings) -> dict:
    """Median seconds and IoU of fits of `frames`, each timed after a compiling fit."""
    times, scores = [], []
    for entry, target in frames:
        _fit(entry, target, settings)  # compile
        s, result = _fit(entry, target, settings)
        times.append(s)
        scores.append(result.iou)
    return {"seconds": statistics.median(times), "iou": statistics.median(scores)}


def _recovery(settings: SolveSettings) -> dict:
    from fit.bench.recovery import bench_configurations, recover
    from fit.rendering.toon import ToonRenderer

    renderer = ToonRenderer()
    try:
        configs = bench_configurations(256, RECOVERY_CONFIGURATIONS)  # as the tests' (first 8)
        runs = [recover(c, renderer, settings) for c in configs]
        ideal = [recover(c, renderer, settings, drawn=False) for c in configs]
    finally:
        renderer.release()
    return {
        "configurations": len(runs),
        **_errors(runs),
        "iou_truth_min": min(r.iou_truth for r in runs),
        "iou_truth_median": statistics.median(r.iou_truth for r in runs),
        "iou_of_truth_min": min(r.iou_of_truth for r in runs),
        "iou_of_truth_median": statistics.median(r.iou_of_truth for r in runs),
        "silhouette": _errors(ideal),
    }


def _errors(runs) -> dict:
    """IoU and parameter errors of recovered configurations (`fit.recovery.Recovery`)."""
    split = [r for r in runs if r.children > 1]
    observable = [r for r in runs if r.beta_observable]
    return {
        "iou_min": min(r.iou for r in runs),
        "iou_median": statistics.median(r.iou for r in runs),
        "u_error_median": statistics.median(r.u_error for r in split),
        "u_error_max": max(r.u_error for r in split),
        "ratio_error_max": max(r.ratio_error for r in split),
        "beta_observable": len(observable),
        "beta_error_deg_median": statistics.median(r.beta_error_deg for r in observable)
        if observable
        else None,
        "beta_error_deg_max": max((r.beta_error_deg for r in observable), default=None),
        "inside_difference_median": statistics.median(r.inside_difference for r in split),
        "inside_difference_max": max(r.inside_difference for r in split),
    }
