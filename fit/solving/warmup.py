"""`hairfit warmup`: compile the shipped topologies' solves into the on-disk cache ahead of use.

A fit compiles one solve per topology (`q`), stage size, capacity and solver; the first fit
of a topology pays for it. Warming up fits one shipped synthetic lock per `q` with the
shipped settings while JAX's persistent compilation cache is on (`hairfit` keeps one, see
`fit.compile_cache.keep_compiles`), so later runs — a batch's workers, the studio, the shell — read
the compiled solves back instead. Capacities follow the lock's size (rounded up to a power
of two), so a much larger or smaller lock may still compile its own.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from fit.errors import HairfitError

SAMPLES = Path(__file__).resolve().parents[2] / "data" / "synthetic"


def warmup(
    children: Sequence[int] = (1, 2, 3, 4),
    solver: str = "bfgs",
    on_topology: Callable[[int, float], None] | None = None,
) -> dict[int, float]:
    """Fit one shipped lock of each `q` in `children`; returns `{q: seconds}`."""
    from fit.extraction.target import target_from_mask
    from fit.io.masks import read_mask
    from fit.solving.init import first_guess, frame_camera
    from fit.solving.settings import DEFAULT_STAGES, SolveSettings
    from fit.solving.solve import fit_guess

    frames = json.loads((SAMPLES / "manifest.json").read_text())["frames"]
    settings = SolveSettings(stages=DEFAULT_STAGES, solver=solver)
    seconds = {}
    for q in children:
        entry = next((f for f in frames if f["k"] == q), None)
        if entry is None:
            raise HairfitError(f"warmup: no shipped lock with {q} children (1 to 4 are shipped)")
        target = target_from_mask(read_mask(SAMPLES / entry["mask"]))
        camera = frame_camera(target.image_size, target.root)
        start = time.perf_counter()
        fit_guess(target, camera, first_guess(target, camera, children=q), settings)
        seconds[q] = time.perf_counter() - start
        if on_topology is not None:
            on_topology(q, seconds[q])
    return seconds
