"""A keyframe file's interpolated meshes at any frame (model.md §6; architecture.md, fit/preview).

Used by the preview and the export.

One jitted function per topology builds a bundle's mesh straight from its stacked
keyframes and a (fractional) frame number, so previews and exports of many frames
compile once.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from fit.io.keyframes import Bundle, KeyframeFile
from model import Topology, build_mesh, interpolate_pose, mesh_faces, stack_poses


@dataclass(frozen=True)
class BundleMesh:
    """One bundle's triangle mesh at one frame: `vertices (V, 3)` float32, `faces (F, 3)` int32."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray


@functools.cache
def _track_mesh(topology: Topology):
    def mesh_at(times, poses, shape, frame):
        return build_mesh(topology, shape, interpolate_pose(times, poses, frame))

    return jax.jit(mesh_at)


@functools.cache
def _stacked(bundle: Bundle):
    times = jnp.asarray([k.frame for k in bundle.keyframes], jnp.float32)
    return times, stack_poses([k.pose() for k in bundle.keyframes]), bundle.shape()


def bundle_vertices(bundle: Bundle, frame: float) -> jax.Array:
    """The bundle's interpolated vertices at `frame` (JAX array, `(V, 3)`)."""
    times, poses, shape = _stacked(bundle)
    return _track_mesh(bundle.topology)(times, poses, shape, jnp.float32(frame))


def meshes_at(keyframes: KeyframeFile, frame: float) -> list[BundleMesh]:
    """Every bundle's mesh at `frame` (NumPy, world coordinates)."""
    return [
        BundleMesh(b.name, np.asarray(bundle_vertices(b, frame)), mesh_faces(b.topology))
        for b in keyframes.bundles
    ]


def frame_range(keyframes: KeyframeFile, fps: float | None = None) -> np.ndarray:
    """Frame numbers from the first to the last keyframe sampled at `fps` (default: the file's).

    The file's frame numbers count at the file's fps; sampling at another fps keeps the
    duration and changes the number of frames.
    """
    frames = keyframes.frames
    step = keyframes.fps / (fps or keyframes.fps)
    count = int(np.floor((frames[-1] - frames[0]) / step + 1e-9)) + 1
    return frames[0] + step * np.arange(count)
