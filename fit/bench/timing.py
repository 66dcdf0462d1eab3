"""Timing for the benches: medians of repeated calls (`architecture.md`, Performance)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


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
