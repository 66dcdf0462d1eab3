"""`hairfit bench batch`: whether a long batch's memory grows with the number of cuts.

`CUTS` one-frame cuts, each a shipped synthetic lock (cycling over the 24, its seed and
child count in `cut.json`), fitted by `hairfit batch`'s local pool of `WORKERS` processes
with the shipped settings. Every row of the report carries the peak resident memory of
the worker that fitted it so far (`fit.batch.CutResult.peak_rss_mb`), which only rises:
a leak of a cut's memory shows as the last cuts' figure above the first ones'. Figures:

- `cuts`, `workers`, `seconds` (the whole batch, compiles included), `seconds_per_cut`;
- `worker_rss_first_mib`, `worker_rss_warm_mib`, `worker_rss_last_mib`: the median of
  that figure over the first `WINDOW` cuts, over the `WINDOW` after the first pass over the
  shipped locks (each worker has compiled most of its solves by then) and over the last
  `WINDOW` (in name order: the pool hands them out in that order);
- `worker_rss_growth`: last over warm (1.0: no growth with the number of cuts);
  `worker_rss_max_mib`;
- `parent_rss_mib`: this process's peak (it holds only the rows).
"""

from __future__ import annotations

import json
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from fit.batch import run_batch

SAMPLES = Path(__file__).resolve().parents[2] / "data" / "synthetic"
CUTS = 100
WORKERS = 2
WINDOW = 10


def make_cuts(folder: Path, cuts: int) -> None:
    """`cuts` one-frame cuts of the shipped synthetic locks under `folder`."""
    frames = json.loads((SAMPLES / "manifest.json").read_text())["frames"]
    for i in range(cuts):
        entry = frames[i % len(frames)]
        cut = folder / f"cut_{i:03d}"
        cut.mkdir(parents=True)
        shutil.copyfile(SAMPLES / entry["file"], cut / entry["file"])
        spec = {"seed": entry["seed_xy"], "children": entry["k"]}
        (cut / "cut.json").write_text(json.dumps(spec))


def bench_batch(cuts: int = CUTS, workers: int = WORKERS) -> dict:
    """The figures of the module docstring."""
    with tempfile.TemporaryDirectory(prefix="hairfit-bench-batch-") as tmp:
        root = Path(tmp)
        make_cuts(root / "cuts", cuts)
        t0 = time.perf_counter()
        report = run_batch(root / "cuts", root / "out", workers=workers)
        seconds = time.perf_counter() - t0
    return {"cuts": cuts, "workers": workers, "seconds": round(seconds, 1),
            "seconds_per_cut": round(seconds / cuts, 2), **memory_figures(report["cuts"])}  # fmt: skip


def memory_figures(rows: list[dict]) -> dict:
    """`failed` and the `worker_rss_*` figures of a batch report's rows (in name order)."""
    rss = [r["peak_rss_mb"] for r in rows if r["peak_rss_mb"] is not None]
    window = min(WINDOW, len(rss) // 3) or 1
    shipped = len(json.loads((SAMPLES / "manifest.json").read_text())["frames"])
    warm_at = min(shipped, len(rss) - 2 * window)
    first, last = statistics.median(rss[:window]), statistics.median(rss[-window:])
    warm = statistics.median(rss[warm_at : warm_at + window])
    return {
        "failed": sum(r["status"] != "ok" for r in rows),
        "worker_rss_first_mib": round(first, 1),
        "worker_rss_warm_mib": round(warm, 1),
        "worker_rss_last_mib": round(last, 1),
        "worker_rss_growth": round(last / warm, 3),
        "worker_rss_max_mib": round(max(rss), 1),
        "parent_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
    }
