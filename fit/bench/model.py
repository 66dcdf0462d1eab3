"""`hairfit bench model`: the jitted mesh function's speed (architecture.md, "Performance").

One bundle and a batch of 1024.

Bundle: sides 8, rings 16, child_rings 16, children 3, control_points 4 (thesis fig 3.1
c-1). Parameter sets vary `u`, `β` and the ratios so nothing is constant-folded.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from fit.bench.timing import median_seconds
from model import Pose, Shape, Topology, build_mesh, mesh_faces, mesh_function

BATCH = 1024


def _bundle():
    topology = Topology.for_taper(
        0.0, 0.6, sides=8, rings=16, child_rings=16, children=3, control_points=4
    )
    shape = Shape(0.12, 0.06, 0.0, 0.6)
    guide = np.array([[0.0, 0.0, 0.0], [0.06, -0.33, 0.0], [0.12, -0.66, 0.04], [0.04, -1.0, 0.08]])
    pose = Pose(guide, np.tile([0.0, 0.0, 1.0], (4, 1)), 0.5, [0.4, 0.3, 0.3], 0.0)
    return topology, shape, pose


def _batch(pose: Pose, count: int) -> Pose:
    rng = np.random.default_rng(0)
    ratios = rng.dirichlet(np.ones(3), size=count)
    return Pose(
        jnp.broadcast_to(pose.control_points, (count, 4, 3)),
        jnp.broadcast_to(pose.sub_axes, (count, 4, 3)),
        rng.uniform(0.2, 1.0, count),
        ratios,
        rng.uniform(0, 2 * np.pi, count),
        jnp.zeros((count, 3, 4, 3)),
    )


def bench_model() -> dict:
    """The figures of `hairfit bench model`, as a flat dict (times in the keys' units)."""
    topology, shape, pose = _bundle()
    single = mesh_function(topology)
    start = time.perf_counter()
    single(shape, pose).block_until_ready()
    compile_s = time.perf_counter() - start
    single_s = median_seconds(lambda: single(shape, pose).block_until_ready(), repeats=2000)

    batched = jax.jit(jax.vmap(functools.partial(build_mesh, topology), in_axes=(None, 0)))
    poses = _batch(pose, BATCH)
    batched(shape, poses).block_until_ready()
    batch_s = median_seconds(lambda: batched(shape, poses).block_until_ready(), repeats=30)
    return {
        "mesh_single_us": single_s * 1e6,
        "mesh_batched_per_s": BATCH / batch_s,
        "vertices": int(single(shape, pose).shape[0]),
        "faces": int(mesh_faces(topology).shape[0]),
        "compile_s": compile_s,
        # The `hairfit` command dispatches inline (`fit.compile_cache.dispatch_inline`); with
        # JAX_CPU_ENABLE_ASYNC_DISPATCH=1 the figures are JAX's default's.
        "async_dispatch": bool(jax.config.read("jax_cpu_enable_async_dispatch")),
    }
