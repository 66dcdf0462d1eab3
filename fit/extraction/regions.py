"""A drawn frame cut into regions by its line art (architecture.md, "Data flow", fit/extract).

Steps 1-3 of how a lock is found (the whole list is in `fit.extraction.lock`): *ink*
(`_ink_strength`), gap links and *cores* (`_gap_links`, the erosion in `_regions`), the
*watershed* from the cores and from the pockets the erosion erased (`_pocket_markers`); and
the helpers of step 4, *merge* (`_grow_through_necks`, `_region_colours`). Everything here
runs at the working scale: the frame upsampled twice for frames up to 1024 px.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage as ndi
from skimage.morphology import skeletonize
from skimage.segmentation import watershed

from fit.extraction.frame import Frame
from fit.extraction.pixels import neighbour_count, path_length, trace

MAX_GAP_PX = 3.0
"""The widest gap in the line art that still separates two regions, in frame pixels."""
MAX_LINE_PX = 5.0
"""The widest line-art stroke recognised as ink, in frame pixels."""


# --------------------------------------------------------------------------------------------
# Segmentation


@dataclass(frozen=True, eq=False)
class _Regions:
    labels: np.ndarray  # (h, w) int32 at the working scale, every pixel labelled (>= 1)
    ink: np.ndarray  # (h, w) bool at the working scale
    scale: int
    background_label: int
    pockets: frozenset[int] = frozenset()
    links: np.ndarray | None = None  # (h, w) bool: the segments drawn across line gaps


def _ink_strength(rgb: np.ndarray, scale: int) -> tuple[np.ndarray, np.ndarray]:
    """Ink mask and a continuous ink strength (>= 1 on ink) at the working scale."""
    lab = cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)
    light = lab[..., 0]
    if scale > 1:
        light = cv2.resize(light, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    # A light blur takes the edge off JPEG noise without erasing 1 px pencil lines.
    light = cv2.GaussianBlur(light, (0, 0), 0.35 * scale)
    # Closing fills dark valleys narrower than the disc: strokes, but not whole locks.
    size = int(2 * round(MAX_LINE_PX * scale / 2) + 1)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    closed = cv2.morphologyEx(light, cv2.MORPH_CLOSE, disc)
    blackhat = closed - light
    # Relative to the local lightness: a pencil line on white is ink, a shadow band on
    # pale hair is not.
    threshold = np.maximum(8.0, 0.25 * closed)
    strength = blackhat / threshold
    ink = strength > 1.0
    # Doubled and sketchy strokes a pixel apart are one line.
    k = 2 * scale + 1
    ink = cv2.morphologyEx(
        ink.astype(np.uint8),
        cv2.MORPH_CLOSE,
        cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)),
    ).astype(bool)
    return ink, strength


# A pocket is at least this deep (px to the nearest ink) and this large (px²) to count.
_POCKET_DEPTH_PX = 1.0
_POCKET_AREA_PX2 = 6.0


def _pocket_markers(
    free: np.ndarray, markers: np.ndarray, n: int, scale: int
) -> tuple[np.ndarray, frozenset[int]]:
    """Markers for the ink-free pockets that the erosion erased whole: a sliver of background
    or of a neighbour shut in between two outlines is a region of its own, not whichever
    lock floods it over the lower line."""
    m, comp = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
    if m <= 1:
        return markers, frozenset()
    marked = np.zeros(m, bool)
    marked[np.unique(comp[markers > 0])] = True
    marked[0] = True
    if marked.all():
        return markers, frozenset()
    dist = cv2.distanceTransform(free.astype(np.uint8), cv2.DIST_L2, 3)
    depth = ndi.maximum(dist, comp, np.arange(m))
    area = np.bincount(comp.ravel(), minlength=m)
    keep = (
        (~marked) & (depth >= _POCKET_DEPTH_PX * scale) & (area >= _POCKET_AREA_PX2 * scale * scale)
    )
    if not keep.any():
        return markers, frozenset()
    out = markers.copy()
    ids = np.nonzero(keep)[0]
    new = np.zeros(m, np.int32)
    new[ids] = n + np.arange(len(ids))
    sel = keep[comp]
    out[sel] = new[comp[sel]]
    return out, frozenset(int(v) for v in new[ids])


# Two stroke ends face each other across a gap when each lies within this angle of the
# other's direction (the stroke's own direction over its last few pixels).
_GAP_FACING_DEG = 45.0


def _gap_links(ink: np.ndarray, scale: int) -> np.ndarray:
    """Segments that close the gaps in the line art: between two free ends of the ink's
    skeleton at most a gap plus a stroke's round caps apart, each pointing at the other
    (a broken stroke's two ends), mutually nearest. The lock's outline is then whole where
    a region too thin for a core (a tip) would otherwise be flooded through the gap."""
    s = scale
    out = np.zeros(ink.shape, bool)
    skel = skeletonize(ink)
    # Twigs a pixel or two long (a stroke's end forked by thinning) are cut off first.
    for _ in range(2):
        nb = neighbour_count(skel) * skel
        for r0, c0 in np.argwhere(skel & (nb == 1)):
            path = trace(skel, nb, (int(r0), int(c0)))
            if nb[path[-1]] >= 3 and path_length(path) < 2.0 * s:
                for q in path[:-1]:
                    skel[q] = False
        skel = skeletonize(skel)
    nb = neighbour_count(skel) * skel
    ends = np.argwhere(skel & (nb == 1))
    if len(ends) < 2:
        return out
    reach = (MAX_GAP_PX + 4.0) * s
    back = 3.0 * s
    pts, dirs = [], []
    for r0, c0 in ends:
        path = trace(skel, nb, (int(r0), int(c0)))
        if path_length(path) < back:
            continue  # a spur of a blotchy stroke, not a stroke's end
        p = np.asarray(path, float)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        # The direction past the end's last pixels (thinning curls a round cap's end).
        near_end = p[min(int(np.searchsorted(arc, 0.5 * back)), len(p) - 1)]
        q = p[min(int(np.searchsorted(arc, 2.0 * back)), len(p) - 1)]
        u = near_end - q
        pts.append(p[0])
        dirs.append(u / max(float(np.linalg.norm(u)), 1e-9))
    if len(pts) < 2:
        return out
    pts_a, dirs_a = np.asarray(pts), np.asarray(dirs)
    diff = pts_a[None, :, :] - pts_a[:, None, :]  # [i, j] = j - i
    dist = np.linalg.norm(diff, axis=2)
    cos_max = np.cos(np.radians(_GAP_FACING_DEG))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = diff / dist[..., None]
    facing = (np.einsum("ik,ijk->ij", dirs_a, unit) > cos_max) & (
        np.einsum("jk,ijk->ij", dirs_a, -unit) > cos_max
    )
    ok = facing & (dist <= reach) & (dist > 0)
    cost = np.where(ok, dist, np.inf)
    best = np.argmin(cost, axis=1)
    canvas = np.zeros(ink.shape, np.uint8)
    for i, j in enumerate(best):
        if not np.isfinite(cost[i, j]) or best[j] != i or j < i:
            continue
        a, b = pts_a[i], pts_a[j]
        cv2.line(canvas, (int(a[1]), int(a[0])), (int(b[1]), int(b[0])), 1, max(1, s))
    return canvas.astype(bool)


def _regions(frame: Frame) -> _Regions:
    rgb = frame.rgb
    h, w = rgb.shape[:2]
    scale = 2 if max(h, w) <= 1024 else 1
    ink, strength = _ink_strength(rgb, scale)
    if frame.background.any():
        bg = frame.background
        if scale > 1:
            bg = cv2.resize(
                bg.astype(np.uint8), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST
            ).astype(bool)
        ink = ink & ~bg
    links = _gap_links(ink, scale)
    ink = ink | links
    strength = np.where(links, np.maximum(strength, 2.0), strength)
    free = ~ink
    # Erode by a disc wider than the widest gap: gaps stop connecting cores.
    r = int(np.ceil((MAX_GAP_PX / 2 + 1.0) * scale))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    cores = cv2.erode(free.astype(np.uint8), disc, borderType=cv2.BORDER_REPLICATE)
    n, markers = cv2.connectedComponents(cores, connectivity=4)
    if n <= 1:
        markers = np.ones(ink.shape, np.int32)
        n = 2
    markers, pockets = _pocket_markers(free, markers, n, scale)
    # Unclipped: where a dark thin tip is itself taken for ink, its darker outline still
    # stands above it as a ridge and the tip floods from its lock.
    elevation = cv2.GaussianBlur(
        np.clip(strength, 0.0, 8.0).astype(np.float32), (0, 0), 0.5 * scale
    )
    labels = watershed(elevation, markers, connectivity=1).astype(np.int32)
    border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    counts = np.bincount(border, minlength=labels.max() + 1)
    background_label = int(np.argmax(counts))
    return _Regions(
        labels=labels,
        ink=ink,
        scale=scale,
        background_label=background_label,
        pockets=pockets - {background_label},
        links=links,
    )


def _region_adjacency(labels: np.ndarray, ink: np.ndarray, label: int):
    """For each label touching `label`: (number of touching pixel pairs, how many of them ink)."""
    total: dict[int, int] = {}
    inky: dict[int, int] = {}
    for a, b, ia, ib in (
        (labels[:, :-1], labels[:, 1:], ink[:, :-1], ink[:, 1:]),
        (labels[:-1], labels[1:], ink[:-1], ink[1:]),
    ):
        for mine, other, im, io in ((a, b, ia, ib), (b, a, ib, ia)):
            sel = (mine == label) & (other != label)
            if not sel.any():
                continue
            others = other[sel]
            is_ink = (im | io)[sel]
            for lab, cnt in zip(*np.unique(others, return_counts=True), strict=True):
                total[int(lab)] = total.get(int(lab), 0) + int(cnt)
            for lab, cnt in zip(*np.unique(others[is_ink], return_counts=True), strict=True):
                inky[int(lab)] = inky.get(int(lab), 0) + int(cnt)
    return {lab: (t, inky.get(lab, 0)) for lab, t in total.items()}


def _grow_through_necks(regions: _Regions, label: int) -> np.ndarray:
    """Join to `label` the regions it meets across a narrow ink-free border (a neck that the
    erosion cut, not a line)."""
    labels = regions.labels.copy()
    for _ in range(64):
        adjacency = _region_adjacency(labels, regions.ink, label)
        # A neck cut by the erosion: an ink-free crossing with at most a stroke's width
        # of ink at each end. A line between two regions is long and mostly ink, even
        # where it has a gap.
        ends = 4.0 * MAX_LINE_PX * regions.scale
        joined = [
            other
            for other, (total, inky) in adjacency.items()
            if other != regions.background_label
            and total - inky >= 2 * regions.scale
            and inky <= (total - inky) + ends
        ]
        if not joined:
            break
        labels[np.isin(labels, joined)] = label
    return labels == label


# A pocket whose border with the lock is under this fraction of its whole border hangs
# off the lock through a pinch (a tip); a sliver shares a whole side with it.
_TIP_POCKET_SHARE = 0.2
# A pocket is painted (not the background showing through) when its median colour is at
# least this far (Lab) from the background's.
_PAINTED_DELTA_E = 10.0
# A colour is one of the lock's tones when at least this share of the lock's ink-free pixels
# is within this distance (Lab) of it.
_LOCK_TONE_DELTA_E = 5.0
_LOCK_TONE_SHARE = 0.03


def _is_lock_tone(colour: np.ndarray, lock: np.ndarray, lab: np.ndarray, paint: np.ndarray) -> bool:
    """Whether `colour` (Lab) is one of the lock's own tones: it covers a share of the lock's
    ink-free pixels (a sliver of the face between two children is another colour)."""
    mine = lock & paint
    if not mine.any() or not np.isfinite(colour).all():
        return False
    near = np.linalg.norm(lab[mine] - colour, axis=1) < _LOCK_TONE_DELTA_E
    return float(near.mean()) >= _LOCK_TONE_SHARE


@dataclass(frozen=True)
class _RegionColours:
    lab: np.ndarray  # (h, w, 3) Lab at the working scale
    median: np.ndarray  # (labels, 3) each region's median over its ink-free pixels (NaN: none)
    painted: np.ndarray  # (labels,) bool: `_PAINTED_DELTA_E` or more from the background's

    @property
    def seen_through(self) -> np.ndarray:
        """The labels of regions in the background's colour (ink-free pixels, unpainted)."""
        return np.flatnonzero(np.isfinite(self.median).all(axis=1) & ~self.painted)


def _region_colours(regions: _Regions, rgb: np.ndarray) -> _RegionColours:
    """Each region's colour, and whether it is painted (not the background showing through)."""
    labels = regions.labels
    h, w = labels.shape
    lab = cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)
    if regions.scale > 1:
        lab = cv2.resize(lab, (w, h), interpolation=cv2.INTER_NEAREST)
    paint = ~regions.ink
    median = np.full((int(labels.max()) + 1, 3), np.nan)
    for r in np.unique(labels[paint]):
        median[r] = np.median(lab[paint & (labels == r)], axis=0)
    painted = np.linalg.norm(median - median[regions.background_label], axis=1) >= _PAINTED_DELTA_E
    return _RegionColours(lab, median, painted)
