"""Which child is in front, from inner lines (architecture.md, "Data flow", fit/solve).

A view along `z` draws a bundle and its mirror image in depth with the same outline, so the
outline fit cannot tell which child crosses in front; the drawing's inner lines (the nearer
child's outline, `fit.extraction.target.Target.inner_lines`) can. `orient_in_depth` keeps
the solved bundle or its mirror, whichever draws them closer (`fit.solving.solve`; the
mirror turns the split angle `β` of model.md §4 to `−β`).
"""

from __future__ import annotations

import cv2
import equinox as eqx
import jax.numpy as jnp
import numpy as np
from scipy import ndimage as ndi

from fit.extraction.lock import INNER_MARGIN_PX
from fit.extraction.target import Target
from fit.solving.loss import (
    FitData,
    FitParams,
    project_xy,
)
from fit.solving.optimise import _vertices_fn
from fit.solving.settings import LineArt
from model import (
    Topology,
    mesh_faces,
    mesh_parts,
)

# ----------------------------------------------------------------------- depth order

INNER_LINES_MIN_PX = 10
"""Fewer inner-line pixels than this in the drawing leave the depth order as solved."""
INNER_LINE_PX = 2.0
"""The width of a child's outline where the drawing's line is not modelled (`LineArt`)."""
MIRROR_GAIN = 0.8
"""The mirror image is kept where its inner lines miss the drawing's on at most this share
of the pixels that the solved bundle's miss: clearly better, since a fit whose ratios are
off matches the drawing's inner lines in neither order (the shares measured on the recovery
bench are in experiments.md)."""


def depth_mirror(params: FitParams) -> FitParams:
    """The bundle mirrored in depth (`z → −z`, `β → −β`): in a view along `z`, the same
    outline (vertex for vertex), the other child in front where two cross."""
    flip = jnp.asarray([1.0, 1.0, -1.0], params.control_points.dtype)
    return eqx.tree_at(
        lambda p: (p.control_points, p.offsets, p.beta),
        params,
        (params.control_points * flip, params.offsets * flip, -params.beta),
    )


INNER_LINES_SUPERSAMPLE = 4
"""How many times finer than the frame `inner_lines_drawn` fills the mesh's parts, so that
their coverage matches the rasteriser's near-hard silhouette on the boundary (OpenCV fills
every pixel an edge touches)."""


def _covered(
    triangles: np.ndarray, shape: tuple[int, int], grows: tuple[float, ...] = (0.0,)
) -> list[np.ndarray]:
    """`(H, W)` bool for each of `grows`: the pixels more than half covered by the
    `(n, 3, 2)` pixel-space triangles grown by that many pixels, sampled
    `INNER_LINES_SUPERSAMPLE` times finer (one fill for all of them).

    OpenCV's fill, not the rasteriser: the depth order is read once per frame from a few
    renders of parts of the mesh, and the rasteriser would compile once per part's face
    count and capacity for a few milliseconds' work."""
    k = INNER_LINES_SUPERSAMPLE
    h, w = shape
    covered = [np.zeros(shape, bool) for _ in grows]
    if len(triangles) == 0:
        return covered
    # Only the box around the part (and its growth) is filled at the fine grid.
    margin = max(grows) + 1
    lo = np.floor(triangles.reshape(-1, 2).min(axis=0) - margin).astype(int)
    hi = np.ceil(triangles.reshape(-1, 2).max(axis=0) + margin).astype(int)
    (x0, y0), (x1, y1) = np.maximum(lo, 0), np.minimum(hi, (w, h))
    if x1 <= x0 or y1 <= y0:
        return covered
    fine = np.zeros(((y1 - y0) * k, (x1 - x0) * k), np.uint8)
    # OpenCV puts pixel centres at integers (the rasteriser at +0.5); 4 bits of sub-pixel.
    fixed = np.round(((triangles - (x0, y0)) * k - 0.5) * 16).astype(np.int32)
    for triangle in fixed:
        cv2.fillConvexPoly(fine, triangle, 1, lineType=cv2.LINE_8, shift=4)
    outside = ndi.distance_transform_edt(fine == 0) if max(grows) > 0 else None
    for image, grow in zip(covered, grows, strict=True):
        grown = fine if grow <= 0 else (outside <= grow * k).astype(np.uint8)
        box = cv2.resize(grown.astype(np.float32), (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
        image[y0:y1, x0:x1] = box > 0.5
    return covered


def _parts_covered(
    topology: Topology, params: FitParams, data: FitData, grows: tuple[float, ...] = (0.0,)
):
    """The mesh's parts at `data`'s size: its vertices' pixel `(x, y)`, the trunk's coverage,
    each child's coverage grown by each of `grows` (`_covered`), and each child's mean
    depth (the camera's `matrix[2] · X`: smaller is nearer, `architecture.md`)."""
    vertices = np.asarray(_vertices_fn(topology)(params, data))
    xy = np.asarray(project_xy(data.matrix, vertices), np.float64)
    depth_of = vertices @ np.asarray(data.matrix)[2, :3]
    vertex_part, face_part = mesh_parts(topology)
    triangles = xy[np.asarray(mesh_faces(topology))]
    shape = data.mask.shape
    (trunk,) = _covered(triangles[face_part == -1], shape)
    children = range(topology.children)
    covered = [_covered(triangles[face_part == j], shape, grows) for j in children]
    depth = [float(depth_of[vertex_part == j].mean()) for j in children]
    return xy, trunk, covered, depth


def inner_lines_drawn(
    topology: Topology, params: FitParams, data: FitData, width: float
) -> tuple[np.ndarray, np.ndarray]:
    """`(H, W)` bool each, at `data`'s size: where a drawing of the bundle shows each
    child's outline (`width` px outside it) not hidden by the trunk or a nearer child —
    as solved, and mirrored in depth (`depth_mirror`: the same pixels, the order reversed)."""
    _, trunk, covered, depth = _parts_covered(topology, params, data, (0.0, width))
    children = range(topology.children)
    bare = [inside for inside, _ in covered]
    outline = [grown & ~inside & ~trunk for inside, grown in covered]

    def drawn(order: float) -> np.ndarray:  # +1: as solved; −1: the order reversed
        lines = np.zeros(data.mask.shape, bool)
        for j in children:
            nearer = [bare[i] for i in children if order * (depth[j] - depth[i]) > 0]
            lines |= outline[j] & ~np.logical_or.reduce(nearer, initial=False)
        return lines

    return drawn(1.0), drawn(-1.0)


def orient_in_depth(
    topology: Topology, params: FitParams, target: Target, data: FitData, line: LineArt
) -> tuple[FitParams, bool]:
    """`params` or its mirror image in depth (`depth_mirror`), whichever's inner lines match
    the drawing's (`Target.inner_lines`) — and whether it was the mirror.

    A view along `z` draws a bundle and its mirror image with the same outline, so the
    solve, which fits the outline, ends in either (its starts turn `β` one way): where two
    children cross, only the drawing's inner line, the nearer child's outline, tells which
    is in front. `data`: the target's at the frame's size. The solved bundle is kept where
    the view is not along `z`, there is one child, the drawing shows fewer than
    `INNER_LINES_MIN_PX` inner-line pixels, or the mirror's do not match them clearly
    better (`MIRROR_GAIN`).
    """
    drawn = target.inner_lines
    matrix = np.asarray(data.matrix)
    along_z = np.allclose(matrix[:2, 2], 0.0)  # z moves no pixel: it is depth alone
    if topology.children < 2 or not along_z or drawn is None:
        return params, False
    if np.count_nonzero(drawn) < INNER_LINES_MIN_PX or drawn.shape != data.mask.shape:
        return params, False
    inside = target.distance < -INNER_MARGIN_PX
    width = line.width if line.width > 0 else INNER_LINE_PX
    solved, mirrored = inner_lines_drawn(topology, params, data, width)
    misses = [np.count_nonzero((lines & inside) ^ drawn) for lines in (solved, mirrored)]
    if misses[1] < MIRROR_GAIN * misses[0]:
        return depth_mirror(params), True
    return params, False
