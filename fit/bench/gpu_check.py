"""A short check of the accelerator path: device, compile and fit times, batch throughput.

Run where a GPU is present (`pip install -e ".[cuda]"`, then `python -m
fit.bench.gpu_check`); it runs on the CPU too, small, so it is tested there. It prints one
JSON object: the JAX backend and devices; the first fit of a shipped 256² lock (compile
included) and a second fit of it (compiled), with the multi-start solved as the backend
chooses (`SolveSettings.batch="auto"`: one `vmap` on an accelerator, a loop on the CPU) and
the other way; and the soft rasteriser's throughput, bundles a second, for a batch of
bundles through one `vmap`ped forward+backward pass.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from fit.bench.raster import c1_mesh
from fit.bench.timing import median_seconds


def _fit_seconds(size: int, batch: str, stages) -> tuple[float, float]:
    from fit.bench.fitting import DATA
    from fit.extraction.target import target_from_mask
    from fit.io.masks import read_mask
    from fit.solving.init import first_guess, frame_camera
    from fit.solving.settings import SolveSettings
    from fit.solving.solve import fit_guess

    entry = json.loads((DATA / "synthetic" / "manifest.json").read_text())["frames"][1]
    target = target_from_mask(read_mask(DATA / "synthetic" / entry["mask"]))
    camera = frame_camera(target.image_size, target.root)
    guess = first_guess(target, camera, children=entry["k"])
    settings = SolveSettings(stages=stages, batch=batch)
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        fit_guess(target, camera, guess, settings)
        times.append(time.perf_counter() - t0)
    return times[0], times[1]


def raster_throughput(bundles: int, size: int, sigma: float = 1.0) -> float:
    """Bundles a second through one `vmap`ped soft-silhouette forward+backward pass."""
    from model import SilhouetteSettings, pairs_needed, soft_silhouette
    from model._raster import _round_capacity

    xy, faces = c1_mesh(size)
    xy = jnp.asarray(xy, jnp.float32)
    faces = jnp.asarray(faces)
    needed = int(pairs_needed(xy, faces, (size, size), SilhouetteSettings(sigma)))
    settings = SilhouetteSettings(sigma, capacity=_round_capacity(needed))
    shifts = jnp.asarray(np.random.default_rng(0).normal(scale=2.0, size=(bundles, 1, 2)))
    batch = xy[None] + shifts.astype(jnp.float32)

    def loss(v):
        return jnp.mean(soft_silhouette(v, faces, (size, size), settings).image)

    step = jax.jit(jax.vmap(jax.value_and_grad(loss)))
    jax.block_until_ready(step(batch))
    return bundles / median_seconds(lambda: jax.block_until_ready(step(batch)), repeats=5)


def gpu_check(small: bool = False, fits: bool = True) -> dict:
    """The figures (see the module docstring); `small` for a quick run on the CPU, `fits`
    False to leave out the fits (their compile is most of a small run)."""
    from fit.solving.settings import DEFAULT_STAGES, Stage

    stages = (Stage(64, 0.3, 3),) if small else DEFAULT_STAGES
    figures: dict = {
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
    }
    other = "vmap" if jax.default_backend() == "cpu" else "loop"
    for batch in () if not fits else ("auto",) if small else ("auto", other):
        first, second = _fit_seconds(256, batch, stages)
        figures[f"fit_{batch}_first_seconds"] = round(first, 3)
        figures[f"fit_{batch}_seconds"] = round(second, 3)
        figures[f"compile_{batch}_seconds"] = round(first - second, 3)
    bundles, size = (4, 64) if small else (64, 256)
    figures["raster_batch"] = bundles
    figures["raster_size"] = size
    figures["raster_bundles_per_second"] = round(raster_throughput(bundles, size), 2)
    return figures


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="a quick run (CPU, CI)")
    args = parser.parse_args(argv)
    print(json.dumps(gpu_check(small=args.small), indent=2))


if __name__ == "__main__":
    main()
