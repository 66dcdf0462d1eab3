"""A lock's mask → the fitter's target (architecture.md, "Data flow", fit/extract; "Targets").

Step 6 of how a lock is found (steps 1-5 are in `fit.extraction.lock`): `target_from_mask`
turns the lock's mask into what the fitter matches: contour, signed distance, pruned
skeleton, tips, branch points, root and child count. Targets carry the frame's size, so a
fit never mixes resolutions. Points are ``(x, y)`` pixel coordinates, pixel centres at
``(j + 0.5, i + 0.5)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage as ndi
from skimage.measure import find_contours
from skimage.morphology import skeletonize

from fit.errors import HairfitError
from fit.extraction.pixels import (
    farthest_path,
    largest_component,
    neighbour_count,
    path_length,
    trace,
)


@dataclass(frozen=True, eq=False)
class Target:
    """What the fitter matches: one lock of one drawn frame, at the frame's size.

    Attributes:
        mask: ``(H, W)`` bool, the lock (its boundary on the centre of its outline stroke).
        contour: ``(N, 2)`` float64, the outer contour in pixel coordinates ``(x, y)``,
            sub-pixel (on the 0.5 level of the mask), closed (first point repeated last).
        distance: ``(H, W)`` float32, signed distance in pixels from each pixel centre to the
            mask boundary: negative inside, positive outside (chamfer terms use ``abs``).
        skeleton: ``(H, W)`` bool, the pruned skeleton (scikit-image), one pixel wide.
        tips: ``(K, 2)`` float64, the lock's tips ``(x, y)``, on the mask boundary.
        branch_points: ``(B, 2)`` float64, the skeleton's branch points ``(x, y)``.
        root: ``(2,)`` float64, where the lock meets the head or the rest of the hair.
        children: estimated number of children: the tips beyond the first branch point
            (1 for an unsplit lock).
        image_size: ``(H, W)`` of the frame.
        inner_lines: ``(H, W)`` bool, the ink drawn inside the lock more than
            `fit.extraction.lock.INNER_MARGIN_PX` from its outline: where one part passes
            in front of another, the nearer one's outline (`fit.solving.depth.orient_in_depth`
            reads which is nearer from it); None where no drawing was seen (a mask given as
            it is).
        outlined_distance: ``(H, W)`` float32, signed distance in pixels (as `distance`) to
            where the drawing's background begins around the lock: the lock with the
            outer half of its outline strokes, to a fraction of a pixel (`mask`'s edge is
            whole pixels), and with every gap its strokes fill shut; what
            `fit.solving.settings.SolveSettings.outlined` fits. None where no drawing was
            seen.
        hidden: ``(H, W)`` bool, where nearer hair hides the lock (a hairstyle's nearer
            locks): the fit counts coverage there neither against it nor for it, so a bundle
            may run on under them. None: nothing hidden.
    """

    mask: np.ndarray
    contour: np.ndarray
    distance: np.ndarray
    skeleton: np.ndarray
    tips: np.ndarray
    branch_points: np.ndarray
    root: np.ndarray
    children: int
    image_size: tuple[int, int]
    inner_lines: np.ndarray | None = None
    outlined_distance: np.ndarray | None = None
    hidden: np.ndarray | None = None

    @property
    def area(self) -> int:
        """Number of pixels in the mask."""
        return int(self.mask.sum())

    def as_json(self) -> dict:
        """The summary `hairfit extract --json` prints: area, root, tips, children."""
        return {
            "image_size": list(self.image_size),
            "area": self.area,
            "root": [round(float(v), 2) for v in self.root],
            "tips": [[round(float(v), 2) for v in t] for t in self.tips],
            "children": int(self.children),
        }


# --------------------------------------------------------------------------------------------
# Mask -> target


def _prune(skel: np.ndarray, dist_in: np.ndarray) -> np.ndarray:
    """Remove spurs: end branches that stick out of their junction's inscribed disc by less
    than ``max(3 px, 0.6 x its radius)`` (boundary noise, corners of a blunt end)."""
    skel = skel.copy()
    for _ in range(50):
        nb = neighbour_count(skel) * skel
        ends = list(zip(*np.nonzero(skel & (nb == 1)), strict=True))
        spurs = []
        for e in ends:
            path = trace(skel, nb, (int(e[0]), int(e[1])))
            j = path[-1]
            if nb[j] < 3:
                continue  # a bare path: nothing to prune
            length = path_length(path)
            protrusion = length + dist_in[e] - dist_in[j]
            if protrusion < max(3.0, 0.6 * dist_in[j]):
                spurs.append((protrusion, path[:-1]))
        if not spurs:
            break
        # Prune the smallest spur at each junction first; the rest are judged again next round.
        spurs.sort(key=lambda s: s[0])
        removed_near: set[tuple[int, int]] = set()
        for _, path in spurs:
            if any(p in removed_near for p in path):
                continue
            for p in path:
                skel[p] = False
            removed_near.update(path)
        skel = skeletonize(skel)
    return skel


def _extend_to_boundary(mask: np.ndarray, path: list[tuple[int, int]], back: float) -> np.ndarray:
    """March from an end point of the skeleton out along its direction to the mask boundary;
    returns (x, y) in pixel coordinates."""
    end = np.asarray(path[0], float)
    length = 0.0
    ref = end
    for a, b in zip(path[:-1], path[1:], strict=False):
        length += float(np.hypot(a[0] - b[0], a[1] - b[1]))
        ref = np.asarray(b, float)
        if length >= back:
            break
    d = end - ref
    n = float(np.linalg.norm(d))
    h, w = mask.shape
    if n < 1e-6:
        return np.array([end[1] + 0.5, end[0] + 0.5])
    return _march(mask, end, d / n)


def _radius_near_end(path: list[tuple[int, int]], dist_in: np.ndarray, reach: float) -> float:
    """The largest inscribed radius along `path` within `reach` px of its end."""
    best = float(dist_in[path[0]])
    length = 0.0
    for a, b in zip(path[:-1], path[1:], strict=False):
        length += float(np.hypot(a[0] - b[0], a[1] - b[1]))
        if length > reach:
            break
        best = max(best, float(dist_in[b]))
    return best


def _root_from_branch(mask: np.ndarray, path: list[tuple[int, int]], dist_in: np.ndarray):
    """The root on the boundary of the lock's blunt end: from well inside the trunk (past
    the skeleton's corner branches) along the midpoints of the trunk's cross-sections, then
    straight on along the trunk's axis out through the end (a strip's chord across a slanted
    end has its midpoint on the centreline too, but the skeleton bends into a corner)."""
    p = np.asarray(path, float)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    radius = max(2.0, float(max(dist_in[q] for q in path[: max(2, len(path) // 3)])))
    a = min(2.5 * radius, 0.5 * arc[-1])
    b = min(a + 2.0 * radius, arc[-1])
    ia, ib = int(np.searchsorted(arc, a)), int(np.searchsorted(arc, b))
    ia, ib = min(ia, len(p) - 1), min(ib, len(p) - 1)
    if ib - ia < 2:
        return _extend_to_boundary(mask, path, 3.0)
    seg = p[ia : ib + 1]
    # Axis by least squares over the segment, oriented towards the end.
    centre = seg.mean(axis=0)
    _, _, vt = np.linalg.svd(seg - centre)
    d = vt[0]
    if d @ (p[0] - p[ib]) < 0:
        d = -d
    return _follow_chords(mask, p[ib], d, span=b - a)


def _inside(mask: np.ndarray, pos: np.ndarray) -> bool:
    r, c = int(np.floor(pos[0] + 0.5)), int(np.floor(pos[1] + 0.5))
    return 0 <= r < mask.shape[0] and 0 <= c < mask.shape[1] and bool(mask[r, c])


def _reach(mask: np.ndarray, pos: np.ndarray, d: np.ndarray, limit: float) -> float:
    """How far from `pos` (row, col) along unit `d` the mask goes on (0.25 px steps)."""
    t = 0.0
    while t < limit and _inside(mask, pos + (t + 0.25) * d):
        t += 0.25
    return t


def _follow_chords(mask: np.ndarray, start: np.ndarray, d: np.ndarray, span: float) -> np.ndarray:
    """From `start` (row, col) on the trunk towards its end along unit `d`, kept on the
    midpoint of the lock's cross-section (the chord across the trunk) until the lock ends;
    returns (x, y). The midline of the cross-sections is the lock's centreline where the
    skeleton bends into a corner of a blunt end; the trunk's direction is refitted to the
    midpoints of the last `span` px as it bends. Near the end a chord that the end cuts
    short (the end closer than 0.6 of the width ahead, or a chord narrower than the lock
    just before) ends the following: the line goes on straight to the boundary."""
    limit = float(sum(mask.shape))
    pos = start.astype(float).copy()
    d = d / np.linalg.norm(d)
    centres: list[np.ndarray] = []
    widths: list[float] = []
    for _ in range(int(4 * limit)):
        nxt = pos + 0.5 * d
        if not _inside(mask, nxt):
            break
        pos = nxt
        n = np.array([-d[1], d[0]])
        plus, minus = _reach(mask, pos, n, limit), _reach(mask, pos, -n, limit)
        width = plus + minus
        if _reach(mask, pos, d, limit) < 0.6 * width or (
            widths and width < 0.85 * float(np.median(widths[-20:]))
        ):
            break  # the end is near enough to cut the chords short: go on straight
        widths.append(width)
        pos = pos + 0.5 * (plus - minus) * n
        centres.append(pos.copy())
        recent = np.asarray(centres[-max(4, int(2 * span)) :])
        if len(recent) >= 4:
            _, _, vt = np.linalg.svd(recent - recent.mean(axis=0))
            axis = vt[0] if vt[0] @ d >= 0 else -vt[0]
            d = axis / np.linalg.norm(axis)
    return _march(mask, pos, d)


def _march(mask: np.ndarray, start: np.ndarray, d: np.ndarray) -> np.ndarray:
    """From `start` (row, col) along unit `d` until the mask ends; returns (x, y)."""
    h, w = mask.shape
    pos = start.astype(float).copy()
    for _ in range(int(4 * (h + w))):
        q = pos + 0.25 * d
        r, c = int(np.floor(q[0] + 0.5)), int(np.floor(q[1] + 0.5))
        if not (0 <= r < h and 0 <= c < w) or not mask[r, c]:
            break
        pos = q
    pos = pos + 0.5 * d
    return np.array([pos[1] + 0.5, pos[0] + 0.5])


def signed_distance(mask: np.ndarray) -> np.ndarray:
    """``(H, W)`` float32 pixels from each pixel centre to the mask's boundary: negative
    inside, positive outside (`Target.distance`)."""
    dist_in = ndi.distance_transform_edt(mask)
    dist_out = ndi.distance_transform_edt(~mask)
    return np.where(mask, -(dist_in - 0.5), dist_out - 0.5).astype(np.float32)


def target_from_mask(
    mask: np.ndarray, root: tuple[float, float] | None = None, name: str = "mask"
) -> Target:
    """Build the fitter's target from a lock's mask (extracted, or painted by the user).

    The mask's largest 8-connected component is kept and its holes filled. The root, when
    not given, is the skeleton end with the widest lock around it (a lock hangs from a
    blunt end and tapers to its tips), carried out to the boundary along the skeleton.

    Args:
        mask: ``(H, W)`` bool (or 0/1, 0/255) array.
        root: ``(x, y)`` pixel coordinates of the root, or None to estimate it.
        name: the file or frame named in error messages.

    Raises:
        HairfitError: an empty mask.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"mask must be a 2-D array, got shape {mask.shape}")
    mask = mask.astype(bool)
    if not mask.any():
        raise HairfitError(f"{name}: no lock found (the mask is empty)")
    mask = ndi.binary_fill_holes(largest_component(mask))
    h, w = mask.shape

    contours = find_contours(np.pad(mask, 1).astype(np.float32), 0.5)
    outer = max(contours, key=len)
    contour = np.stack([outer[:, 1] - 1 + 0.5, outer[:, 0] - 1 + 0.5], axis=1)

    dist_in = ndi.distance_transform_edt(mask)
    distance = signed_distance(mask)

    # Skeleton of a lightly smoothed mask (fewer spurs from pixel steps), with the thin
    # parts that smoothing would erase (tips a pixel or two wide) put back.
    smooth = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 1.0) >= 0.5
    thin = mask & ~cv2.morphologyEx(
        mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)
    ).astype(bool)
    smooth = (smooth & mask) | thin
    skel = skeletonize(smooth)
    n_s, slab = cv2.connectedComponents(skel.astype(np.uint8), connectivity=8)
    if n_s > 2:
        sizes = np.bincount(slab.ravel())
        sizes[0] = 0
        skel = slab == int(np.argmax(sizes))
    skel = _prune(skel, dist_in)

    nb = neighbour_count(skel) * skel
    ends = [(int(r), int(c)) for r, c in zip(*np.nonzero(skel & (nb == 1)), strict=True)]
    junction = skel & (nb >= 3)
    n_j, jlab = cv2.connectedComponents(junction.astype(np.uint8), connectivity=8)
    branch_points = np.array(
        [
            [np.mean(np.nonzero(jlab == i)[1]) + 0.5, np.mean(np.nonzero(jlab == i)[0]) + 0.5]
            for i in range(1, n_j)
        ],
        float,
    ).reshape(-1, 2)

    if not ends:  # a round blob: its skeleton is a point or a loop
        rr, cc = np.nonzero(skel if skel.any() else mask)
        centre = np.array([cc.mean() + 0.5, rr.mean() + 0.5])
        root_xy = np.asarray(root, float) if root is not None else centre
        return Target(
            mask=mask,
            contour=contour,
            distance=distance,
            skeleton=skel,
            tips=np.zeros((0, 2)),
            branch_points=branch_points,
            root=root_xy,
            children=0,
            image_size=(h, w),
        )

    paths = [trace(skel, nb, e) for e in ends]
    # How wide the lock is near each end: the largest inscribed radius within a reach of
    # it (long enough to get past the corner branches of a blunt end).
    reach = max(15.0, 0.1 * float(skel.sum()))
    widths_near = [_radius_near_end(path, dist_in, reach) for path in paths]
    points = [_extend_to_boundary(mask, p, max(3.0, 2.0 * dist_in[p[0]])) for p in paths]
    if root is not None:
        root_xy = np.asarray(root, float)
        root_end = int(np.argmin([np.linalg.norm(p - root_xy) for p in points]))
    else:
        root_end = int(np.argmax(widths_near))
        path = paths[root_end]
        if path_length(path) < 2.0 * widths_near[root_end]:
            # A corner branch of the blunt end (shorter than twice the lock's radius there)
            # meets the trunk before `_root_from_branch` has read the trunk's axis: on along
            # the trunk. Else a few pixels of the mask decide between the branch's axis and
            # the trunk's.
            path = farthest_path(skel, ends[root_end])
        root_xy = _root_from_branch(mask, path, dist_in)
    tips = np.array([p for i, p in enumerate(points) if i != root_end], float).reshape(-1, 2)
    children = max(1, len(tips)) if len(ends) >= 2 else 1
    return Target(
        mask=mask,
        contour=contour,
        distance=distance,
        skeleton=skel,
        tips=tips,
        branch_points=branch_points,
        root=root_xy,
        children=int(children),
        image_size=(h, w),
    )


def draw_target(rgb: np.ndarray, target: Target, truth: dict | None = None) -> np.ndarray:
    """The frame with the target drawn on (contact sheets): mask tinted, contour in green,
    skeleton in blue, tips as red dots, root as a yellow ring, branch points as cyan dots;
    with ground truth, its tips and root as white crosses. Returns ``(H, W, 3)`` uint8."""
    out = rgb.astype(np.float32).copy()
    tint = np.array([255, 0, 255], np.float32)
    out[target.mask] = 0.65 * out[target.mask] + 0.35 * tint
    out = out.astype(np.uint8)
    out = np.ascontiguousarray(out)
    cnt = np.round(target.contour * 4).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(out, [cnt], True, (0, 200, 0), 1, cv2.LINE_AA, shift=2)
    out[target.skeleton] = (0, 90, 255)
    for bx, by in target.branch_points:
        cv2.circle(out, (int(bx), int(by)), 2, (0, 230, 230), -1)
    for tx, ty in target.tips:
        cv2.circle(out, (int(tx), int(ty)), 3, (255, 0, 0), -1)
    rx, ry = target.root
    cv2.circle(out, (int(rx), int(ry)), 5, (255, 220, 0), 2)
    if truth is not None:
        for x, y in [*truth.get("tips", []), truth["root"]] if "root" in truth else truth["tips"]:
            x, y = int(round(x)), int(round(y))
            cv2.drawMarker(out, (x, y), (255, 255, 255), cv2.MARKER_TILTED_CROSS, 7, 1)
    return out
