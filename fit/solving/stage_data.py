"""A target cropped and resized for one stage (architecture.md, "Data flow", fit/solve).

The solve's `FitData`.

`make_data` brings the target to a stage's resolution (the whole frame, or a square window
around the lock for large frames), grows it by the line art and the stage's soft edge
(`fit.solving.settings.LineArt`, `stage_edge_px`), and fills the prior terms' fields
(root, tips, previous frame, inner lines). Distances are in stage pixels.
"""

from __future__ import annotations

import functools
import math

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from scipy import ndimage as ndi
from skimage.morphology import skeletonize

from fit.extraction.lock import INNER_MARGIN_PX
from fit.extraction.target import Target
from fit.io.keyframes import Camera
from fit.solving.depth import INNER_LINE_PX, INNER_LINES_MIN_PX, _parts_covered
from fit.solving.init import order_tips, pixels_to_world
from fit.solving.loss import (
    FitData,
    FitParams,
    LossWeights,
    child_rings,
    outline_points,
)
from fit.solving.settings import LineArt
from model import (
    Topology,
    guide_frames,
)

WINDOW_ABOVE = 1.5
"""Frames whose longer side is above this × the largest stage size are fitted in a
`lock_window` (each stage `size × size`); others whole."""


# ------------------------------------------------------------------------------- data


def stage_size(image_size: tuple[int, int], size: int) -> tuple[int, int]:
    """`(h, w)` of a stage whose longer side is `size` (never above the frame's size)."""
    h, w = image_size
    f = min(1.0, size / max(h, w))
    return max(8, round(h * f)), max(8, round(w * f))


@jax.jit
def _guide_end(control_points, beta):
    c = control_points.shape[0]
    sub = jnp.tile(jnp.asarray([0.0, 0.0, 1.0], control_points.dtype), (c, 1))
    centre, e_x, _, e_z = guide_frames(control_points, sub, jnp.ones((1,), control_points.dtype))
    return centre[0], jnp.cos(beta) * e_x[0] + jnp.sin(beta) * e_z[0]


def guide_end(params: FitParams):
    """World end point and split direction at `t = 1` of the parameters' guide."""
    end, split_dir = _guide_end(params.control_points, params.beta)
    return np.asarray(end), np.asarray(split_dir)


def lock_window(target: Target, margin: float = 0.15) -> tuple[int, int, int]:
    """`(x0, y0, side)`: the square of the frame (pixels) the stages fit, around the lock.

    The lock's bounding box grown by `margin` of its longer side (and 4 px) each way; it
    may reach past the frame's edge (padded). Fitting this square rather than the whole
    frame gives a lock the same pixels whatever the frame's size or the lock's place in
    it, and every stage the same array shape (one compile for any frame).
    """
    ys, xs = np.nonzero(target.mask)
    if len(xs) == 0:
        h, w = target.image_size
        return 0, 0, max(h, w)
    x_lo, x_hi, y_lo, y_hi = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    side = max(x_hi - x_lo, y_hi - y_lo)
    side = int(math.ceil(side * (1 + 2 * margin) + 8))
    x0 = int(round((x_lo + x_hi - side) / 2))
    y0 = int(round((y_lo + y_hi - side) / 2))
    return x0, y0, side


def _crop(image: np.ndarray, x0: int, y0: int, side: int, mode: str) -> np.ndarray:
    h, w = image.shape
    pad = max(0, -x0, -y0, x0 + side - w, y0 + side - h)
    if pad:
        image = np.pad(image, pad, mode=mode)
        x0, y0 = x0 + pad, y0 + pad
    return image[y0 : y0 + side, x0 : x0 + side]


def make_data(
    target: Target,
    camera: Camera,
    size: int,
    params: FitParams,
    weights: LossWeights,
    *,
    previous: FitParams | None = None,
    shape0: tuple[float, float] | None = None,
    shape_free: bool = True,
    b_over_a: float = 0.5,
    window: bool = False,
    line: LineArt = LineArt(),
    edge: float = 0.0,
    topology: Topology | None = None,
    inner: bool = False,
    outlined: bool = False,
) -> FitData:
    """The `FitData` of `target` at a stage of side `size`.

    `window`: the `lock_window` square resized to `size × size` (the stages); else the
    whole frame with its longer side `size` (the reported IoU, at the frame's size).
    `line`: the target grown by `line.shut` and the mesh to be grown by `line.grow`.
    `edge`: stage pixels by which the target is grown more (`SolveSettings.soft_edge`).
    `previous`: the previous frame's fit (the smoothness prior; else none); `shape0`:
    `(log a, log v)` held where `shape_free` is False (default: `params`' own).
    `topology`: the mesh's, to size the inner-line fields (without one the inner-line term
    is left out); `inner`: fill them from the drawing's inner lines and where `params`
    would draw its children's outlines inside the lock (`inner_line_weight`), where
    `weights.inner` is set and the drawing shows `INNER_LINES_MIN_PX` inner-line pixels.
    `outlined`: match the drawing's outlined region (`Target.outlined_distance`) instead of
    the mask, where a line is modelled and the target has one (`SolveSettings.outlined`).
    """
    h, w = target.image_size
    if window:
        x0, y0, side = lock_window(target)
        hr, wr = size, size
    else:
        hr, wr = stage_size((h, w), size)
    # `edge` in the frame's pixels: per stage pixel, the window's side or the frame's width
    # over the stage's (a frame smaller than `size` is fitted at its own size).
    grow = line.shut + edge * (side if window else w) / wr
    mask, dist = target.mask, target.distance.astype(np.float32)
    if outlined and line.width > 0 and target.outlined_distance is not None:
        # The region is the mesh grown by `line.grow` less the bias. Taken for the mask's
        # edge, which the closing grows by `line.shut` below, it is moved in by as much,
        # and out by the bias, which the mesh is grown by (as the mask's edge lies out).
        dist = target.outlined_distance.astype(np.float32) + np.float32(line.shut - line._bias)
    if grow != 0:
        dist = dist - np.float32(grow)  # the signed distance to the grown boundary
        mask = np.clip(0.5 - dist, 0.0, 1.0)  # coverage: the grown edge to a fraction of a pixel
    mask = mask.astype(np.float32)
    matrix = np.asarray(camera.matrix, np.float64).copy()
    if window:
        mask = _crop(mask, x0, y0, side, "constant")
        dist = _crop(dist, x0, y0, side, "edge")
        matrix[0, 3] -= x0  # orthographic: pixel = M[:2] · (X, 1), so a shift of origin
        matrix[1, 3] -= y0
        h = w = side
    mask = cv2.resize(mask, (wr, hr), interpolation=cv2.INTER_AREA)
    dist = cv2.resize(dist, (wr, hr), interpolation=cv2.INTER_AREA) * (wr / w)
    r0 = 0.05 * min(hr, wr)
    area = max(float(mask.sum()), 1.0)
    weight = np.sqrt(1.0 + weights.boundary * np.abs(dist) / r0) / np.sqrt(area)
    if target.hidden is not None:  # under nearer hair: neither for nor against
        hidden = target.hidden.astype(np.float32)
        if window:
            hidden = _crop(hidden, x0, y0, side, "constant")
        hidden = cv2.resize(hidden, (wr, hr), interpolation=cv2.INTER_AREA)
        weight = weight * (1.0 - hidden * (1.0 - mask))
    matrix[0] *= wr / w
    matrix[1] *= hr / h
    q = params.ratio_logits.shape[0]
    root = pixels_to_world(camera, np.asarray(target.root)[None])[0, :2]
    tips_px = np.asarray(target.tips).reshape(-1, 2)
    if len(tips_px) >= 1 and (q == 1 or len(tips_px) >= 2):
        end, split_dir = guide_end(params)
        tips = order_tips(target, camera, end, split_dir, q)[:, :2]
        tip_weight = 1.0 if len(tips_px) == q else 0.3
    else:
        tips, tip_weight = np.zeros((q, 2)), 0.0
    if shape0 is None:
        shape0 = (float(params.log_a), float(params.log_exponent))
    f32 = functools.partial(jnp.asarray, dtype=jnp.float32)
    lines = target.inner_lines
    inner = inner and weights.inner > 0 and topology is not None and lines is not None
    inner = inner and np.count_nonzero(lines) >= INNER_LINES_MIN_PX

    def at_stage(distance):  # a distance map of the frame (px) at this stage (stage px)
        framed = _crop(distance, x0, y0, side, "edge") if window else distance
        return cv2.resize(framed, (wr, hr), interpolation=cv2.INTER_AREA) * (wr / w)

    far = at_stage(_distance_to_lines(lines)) if inner else np.zeros((hr, wr), np.float32)
    if topology is None:
        inner_weight = np.zeros((0,))
    else:
        inner_weight = np.zeros((q, child_rings(topology).shape[1], 2))
    offset = (0.5 * (line.width if line.width > 0 else INNER_LINE_PX) + INNER_LINE_OUT_PX) * wr / w
    data = FitData(
        mask=f32(mask),
        weight=f32(weight),
        matrix=f32(matrix),
        root=f32(root),
        tips=f32(tips),
        tip_weight=f32(tip_weight),
        previous=previous if previous is not None else params,
        temporal_weight=f32(1.0 if previous is not None else 0.0),
        shape0=f32(shape0),
        shape_free=f32(1.0 if shape_free else 0.0),
        b_over_a=f32(b_over_a),
        inner_distance=f32(far),
        inner_weight=f32(inner_weight),
        inner_offset=f32(offset),
        grow=float(line.grow * wr / w),
    )
    if inner:
        margin = (INNER_MARGIN_PX + 1.0) * wr / w
        depth_px = at_stage(target.distance.astype(np.float32))
        weight = inner_line_weight(topology, params, data, depth_px, margin, area)
        data = eqx.tree_at(lambda d: d.inner_weight, data, f32(weight))
    return data


INNER_LINE_OUT_PX = 0.4
"""How much farther out than half the line's width the middle of a drawn inner line lies
from the edge of the part it outlines (`FitData.inner_offset`), in frame pixels: measured
on the extraction's inner lines of a drawing with known keyframes (experiments.md)."""


def _distance_to_lines(lines: np.ndarray) -> np.ndarray:
    """`(H, W)` float32: pixels from each pixel to the middle (skeleton) of `lines`."""
    middle = skeletonize(lines)
    return ndi.distance_transform_edt(~middle).astype(np.float32)


def inner_line_weight(
    topology: Topology, params: FitParams, data: FitData, depth_px, margin: float, area: float
) -> np.ndarray:
    """`(q, R, 2)`: each child outline point's weight in the inner-line term
    (`fit.solving.loss.inner_line_residuals`), for `params` at `data`'s resolution.

    A point counts where its line's middle (`data.inner_offset` out) lies more than
    `margin` px inside the lock (`depth_px`: the target's signed distance at this
    resolution; the extraction keeps ink that deep, `Target.inner_lines`) and is covered
    by neither the trunk, its own child nor a nearer one (`inner_lines_drawn`'s order);
    weighted by `√(its share of the child's length) / √area`, so that a line 1 px off
    along a length `L` costs what the outline 1 px off along `L` does."""
    xy, trunk, covered, depth = _parts_covered(topology, params, data)
    points, normals = (np.asarray(a, np.float64) for a in outline_points(topology, xy))
    middle = points + normals * float(data.inner_offset)
    h, w = data.mask.shape
    col = np.clip(np.floor(middle[..., 0]).astype(int), 0, w - 1)
    row = np.clip(np.floor(middle[..., 1]).astype(int), 0, h - 1)
    shown = (depth_px[row, col] < -margin) & ~trunk[row, col]
    children = range(topology.children)
    for j in children:
        for i in children:
            if i == j or depth[i] < depth[j]:  # its own child, or a nearer one
                shown[j] &= ~covered[i][0][row[j], col[j]]
    step = np.linalg.norm(np.diff(points, axis=1), axis=-1)  # (q, R − 1, 2)
    pad = np.zeros_like(step[:, :1])
    share = 0.5 * (np.concatenate([pad, step], 1) + np.concatenate([step, pad], 1))
    return shown * np.sqrt(share / max(area, 1.0))
