"""`hairfit bench`: the performance figures, as a table and JSON (`architecture.md`).

Each bench is a module of this package with one function returning a flat dict of
figures; `BENCHES` names them, imported only when run (so `hairfit bench model` does not
pay for the GL or solver imports). Times are medians over repeated calls after
compilation, to be read as ratios against baselines measured in the same run: these
machines are shared and noisy.
"""

from __future__ import annotations

import importlib

from fit.errors import HairfitError
from fit.io.atomic import atomic_write_json

BENCHES = {
    "model": "fit.bench.model:bench_model",
    "raster": "fit.bench.raster:bench_raster",
    "preview": "fit.bench.preview:bench_preview",
    "fit": "fit.bench.fitting:bench_fit",
    "recovery": "fit.bench.accuracy:bench_recovery",
    "segment": "fit.bench.segment:bench_segment",
    "hairstyle": "fit.bench.hairstyle:bench_hairstyle",
    "studio": "fit.bench.studio:bench_studio",
    "batch": "fit.bench.batch:bench_batch",
}
"""Bench name → `module:function`; `all` runs every one (`recovery` takes ~35 min, `batch` ~30)."""


def bench_function(name: str):
    """The function of bench `name` (imported now)."""
    module, function = BENCHES[name].split(":")
    return getattr(importlib.import_module(module), function)


def run_bench(section: str, json_file: str | None) -> dict:
    """Run bench `section` (or `all`), print each table, and write them all as JSON."""
    names = list(BENCHES) if section == "all" else [section]
    unknown = [n for n in names if n not in BENCHES]
    if unknown:
        raise HairfitError(
            f"bench: unknown section {unknown[0]!r}; choose from {', '.join(BENCHES)} or all"
        )
    results = {}
    for name in names:
        results[name] = bench_function(name)()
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
