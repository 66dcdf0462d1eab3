"""Keyframe tracks and their linear interpolation (`model.md` §6, thesis 2.3).

A track stacks the poses of one bundle's keyframes along a leading axis. Every stored
value is interpolated linearly in time; `β` on its unwrapped value (so 350° → 10° turns
by 20°, not −340°). A linear blend of two ratio vectors stays on the simplex.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from model._bundle import Pose


def stack_poses(poses: list[Pose]) -> Pose:
    """Stack poses of one topology along a new leading axis (a batched `Pose`)."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *poses)


def interpolate_pose(times: Float[Array, " k"], poses: Pose, time) -> Pose:
    """The pose at `time` from keyframes at sorted `times` (held constant outside them).

    `poses` is a stacked `Pose` (leading axis `k`, see `stack_poses`). `time` may be traced.
    """
    times = jnp.asarray(times, dtype=poses.u.dtype)
    time = jnp.asarray(time, dtype=times.dtype)
    k = times.shape[0]
    unwrapped = poses.beta if k == 1 else jnp.unwrap(poses.beta)
    poses = eqx.tree_at(lambda p: p.beta, poses, unwrapped)
    if k == 1:
        return jax.tree.map(lambda x: x[0], poses)
    right = jnp.clip(jnp.searchsorted(times, time, side="right"), 1, k - 1)
    left = right - 1
    span = times[right] - times[left]
    alpha = jnp.clip((time - times[left]) / jnp.where(span > 0, span, 1.0), 0.0, 1.0)
    return jax.tree.map(lambda x: x[left] + alpha * (x[right] - x[left]), poses)
