"""A fit's hard silhouettes, as the reported IoU sees them (architecture.md, fit/solve).

The reported IoU (`hairfit fit --json`, "The command line") is measured on a near-hard
render (`IOU_SIGMA`, nearest-layer union), the same pixels as OpenGL's silhouette; with line
art modelled, on the silhouette closed by half a line (`closed_silhouette`), as the
drawing's outline would show it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import cv2
import jax
import jax.numpy as jnp
import numpy as np
from scipy import ndimage as ndi

from fit.solving.loss import (
    FitData,
    FitParams,
    decode,
)
from fit.solving.optimise import _pairs, _projected, _round_up
from model import (
    SilhouetteSettings,
    Topology,
    mesh_faces,
    soft_silhouette,
)

IOU_SIGMA = 0.02
"""`σ` (px²) of the near-hard silhouette that the reported IoU is measured on (threshold ½).
Rendered with `union="nearest"`, whose ½-level is the mesh's outline at any `σ`: the same
pixels as OpenGL's silhouette of the keyframe (`hairfit score`, the preview). SoftRas'
product puts it ~0.18 px outside, which costs thin children IoU
(`model.SilhouetteSettings.union`)."""


CLOSING_SUPERSAMPLE = 3
"""How many times finer each way the grid is on which `closed_silhouette` shrinks the grown
mesh back (the line art's closing), at most: the finer grid stays within
`CLOSING_MAX_SAMPLES` (a 1080p frame 3× finer would be 19 M samples to render). Odd: a
pixel's share of an odd grid is never exactly ½; on an even one an edge through the
pixel's centre ties."""
CLOSING_MAX_SAMPLES = 1 << 22
"""The most samples `closed_silhouette`'s finer grid may hold (`closing_supersample`)."""


# -------------------------------------------------------------------------- one frame


def hard_silhouette(
    topology: Topology, params: FitParams, data: FitData, shut: float = 0.0
) -> np.ndarray:
    """`(H, W)` bool: the near-hard silhouette (`IOU_SIGMA`) at `data`'s size, > ½.

    Grown by `data.grow` and shrunk back by `shut` pixels: with `LineArt.shut`, the mesh
    as the drawing's line art would show it (gaps narrower than the line shut;
    `closed_silhouette`). The closing is done on a finer grid: shrinking the frame's own
    pixels leaves a diagonal edge's staircase up to half a pixel out.
    """
    render = _sampler(topology, params, data)
    if shut <= 0:
        return render(1, data.grow)
    return closed_silhouette(render, data.mask.shape, data.grow, shut)


def closed_coverage(
    topology: Topology, params: FitParams, data: FitData, shut: float, samples: int = 5
) -> np.ndarray:
    """`(H, W)` float: each pixel's share of `samples`² points inside `hard_silhouette`'s
    shape (grown by `data.grow`, shrunk back by `shut` pixels), its edge to a fraction of
    a pixel where `hard_silhouette` rounds it to whole pixels
    (`fit.bench.recovery.boundary_offset`)."""
    render = _sampler(topology, params, data)
    k = samples
    closed = render(k, data.grow)
    if shut > 0:
        inside = ndi.distance_transform_edt(np.pad(closed, 1))[1:-1, 1:-1]
        closed = (inside - 0.5 > shut * k) | render(k, data.grow - shut)
    h, w = data.mask.shape
    return cv2.resize(closed.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)


def _sampler(topology: Topology, params: FitParams, data: FitData):
    """`render(k, grow)`: the near-hard silhouette grown by `grow` pixels of `data`'s size,
    sampled at the pixel centres of a grid `k` times finer, bool."""
    xy = _projected(topology, params, data)
    h, w = data.mask.shape
    faces = jnp.asarray(mesh_faces(topology))

    def render(k: int, grow: float) -> np.ndarray:
        fine, size, fine_grow = xy * k, (w * k, h * k), grow * k
        capacity = _round_up(int(_pairs(fine, faces, size, jnp.float32(IOU_SIGMA), fine_grow)))
        return np.asarray(_hard_fn(capacity, size, fine_grow)(fine, faces)) > 0.5

    return render


def closed_silhouette(
    render: Callable[[int, float], np.ndarray], shape: tuple[int, int], grow: float, shut: float
) -> np.ndarray:
    """The shape grown by `grow` and shrunk back by `shut` frame pixels, at the frame's size.

    `render(k, g)`: the shape grown by `g` frame pixels, sampled at the pixel centres of a
    grid `k` × finer. The closing holds the shape grown by `grow − shut`, which is
    rendered exactly; the shrunk finer grid adds to it only where the growth shut a gap
    (the finer grid alone leaves the closing thin).
    """
    k = closing_supersample(shape)
    inside = ndi.distance_transform_edt(np.pad(render(k, grow), 1))[1:-1, 1:-1]
    shrunk = (inside - 0.5 > shut * k).astype(np.float32)  # the nearest sample out is farther
    covered = cv2.resize(shrunk, (shape[1], shape[0]), interpolation=cv2.INTER_AREA) > 0.5
    return render(1, grow - shut) | covered


def closing_supersample(shape: tuple[int, int]) -> int:
    """How many times finer `closed_silhouette` shrinks a frame of `shape`: odd, at most
    `CLOSING_SUPERSAMPLE`."""
    h, w = shape
    k = max(1, min(CLOSING_SUPERSAMPLE, math.isqrt(CLOSING_MAX_SAMPLES // (h * w))))
    return k if k % 2 else k - 1


@functools.cache
def _hard_fn(capacity: int, size: tuple[int, int], grow: float = 0.0):
    def fn(xy, faces):
        settings = SilhouetteSettings(IOU_SIGMA, capacity=capacity, grow=grow, union="nearest")
        return soft_silhouette(xy, faces, size, settings).image

    return jax.jit(fn)


_decode = jax.jit(decode)
