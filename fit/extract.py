"""Drawn frame -> target: one hair lock taken out of a drawn key frame (`architecture.md`,
"Data flow", `fit/extract`).

Conventions
-----------
- Images are NumPy arrays, row-major ``(H, W, 3)`` RGB ``uint8``; masks are ``(H, W)`` bool.
- Points are ``(x, y)`` in continuous pixel coordinates: the pixel in row ``i``, column ``j``
  covers ``[j, j+1) x [i, i+1)``, so its centre is ``(j + 0.5, i + 0.5)`` (the keyframe
  file's camera convention).
- The lock owns half of its outline stroke: its mask boundary runs along the centre of the
  line art, so two locks that share a line tile the plane without a gap or an overlap.

How a lock is found (`extract_lock`)
------------------------------------
1. *Ink*: line art is what is darker than its surroundings at the scale of a stroke: a
   morphological black-hat of Lab lightness, relative to the local lightness (so light
   pencil lines on white count, a shadow band on blonde hair does not).
2. *Cores*: gaps in the line art are bridged where two stroke ends face each other a gap
   apart (so a tip too thin for a core is not flooded through a gap beside it); the
   ink-free space is eroded by a disc wider than the largest line gap (3 px): gaps no
   longer connect regions, and each connected core is a marker.
3. *Watershed* of the blurred ink from those markers: every pixel, ink included, goes to
   the core it reaches through the least ink, so the region boundaries settle on the
   centre of each stroke and thin tips (erased by the erosion) come back to their lock.
   Ink-free pockets that the erosion erased whole (a sliver of background or of a
   neighbour shut in between two outlines) get markers of their own, so they are not given
   to whichever lock floods them over the lower line.
4. *Merge*: a lock cut into several cores by a narrow neck (not by a line) is joined again:
   neighbouring regions whose shared border is mostly ink-free are the same region. A
   pocket that touches the lock only through a pinch (a thin tip whose outline strokes
   meet) joins it too; a sliver that shares a whole side with the lock does not, unless
   it is a child shut in by its outline and an inner contour (painted in one of the
   lock's tones, with nothing painted around it but the lock; a child wide enough for
   cores of its own is judged whole, with the regions it reaches across necks, and never
   where it runs off the frame or outgrows the lock).
5. *Settle*: within 1.5 px of the boundary, a second watershed of the ink coverage (grey
   value relative to each side's plateau) moves the boundary onto the stroke's centre
   line, which the darkness alone misplaces towards dark hair.
6. `target_from_mask` turns the lock's mask into the fitter's target: contour, signed
   distance, pruned skeleton, tips, branch points, root and child count.

Steps 1-5 run on the frame upsampled twice (for frames up to 1024 px), so the boundary is
placed to half a pixel before the mask is averaged back to the frame's size.
"""

from __future__ import annotations

import functools
import os
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError
from scipy import ndimage as ndi
from skimage.measure import find_contours
from skimage.morphology import skeletonize
from skimage.segmentation import watershed

from fit._io import HairfitError

MAX_SIDE = 8192
"""Frames with more than ``MAX_SIDE ** 2`` pixels are refused before they are decoded."""
MIN_SIDE = 8
"""Frames narrower or shorter than this are refused (nothing to take a lock from)."""
MAX_GAP_PX = 3.0
"""The widest gap in the line art that still separates two regions, in frame pixels."""
MAX_LINE_PX = 5.0
"""The widest line-art stroke recognised as ink, in frame pixels."""
BOUNDARY_BIAS_PX = 0.1
"""How far outside the centre of its outline stroke the extraction puts a lock's boundary,
on average (frame pixels): the boundary is placed on a grid twice as fine and averaged
back with half-covered pixels counted in. Measured on `fit.recovery`'s 20 toon drawings:
their keyframes' closed silhouettes (`fit.solve.LineArt`) against the extraction reach
IoU median 0.9774 at 256² and 0.9902 at 512² with no bias modelled; 0.9803 and 0.9919 with
0.05 px, 0.9826 and 0.9921 with 0.1, 0.9807 and 0.9905 with 0.15 (`LineArt.bias`: modelled
by `fit.solve.thorough_settings`, left out by the shipped settings; see there why). Since a
tip drawn in line only is kept beside a sliver (`_claim_tip_strokes`), 0.9829 at 256² with
0.1 (min 0.9641); the rest as they were (a side's plateau read from 1 px deep gave 0.9840
and 0.9918, but fits farther off: `_PLATEAU_PX`). Measured directly
(`fit.recovery.boundary_offset`, medians over the 20): 0.091 px out at 256², 0.088 at
512² (0.274 and 0.257 px off on average). It comes from the averaging back: on the finer
grid the boundary lies 0.07-0.08 px inside the line's middle, and a pixel half covered
there is counted in (an edge along the grid's axes through a pixel's middle gains half a
pixel). Fitting that finer boundary instead (its coverage, 0.139 and 0.125 px off on
average), moved out by the difference (0.15 px) so that the fits' IoU against the mask
held, brought the ratios closer but `u` farther: fitted from their true keyframes at 512²
(`fit.solve.thorough_settings`), the 15 split bundles' ratios came within 0.023 (0.038 on
this mask) but `u` within only 0.032 (0.018), and from their first guesses (one draw,
stopped after 16) `u` missed its bar on two, bundles 7 and 10 (0.040 and 0.032; 0.003 and
0.029 on this mask). Where a gap opens, its apex lies a pixel or so off the keyframe's on
both grids alike (bundle 10: one gap's too early, the other's too late)."""

INNER_MARGIN_PX = 3
"""How far inside a lock's outline ink counts as an inner line (`Target.inner_lines`): past
the inner half of an outline stroke up to `MAX_LINE_PX` wide."""

# PIL's own decompression-bomb guard, at the same cap (it raises above twice the value).
Image.MAX_IMAGE_PIXELS = MAX_SIDE * MAX_SIDE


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
            `INNER_MARGIN_PX` from its outline: where one part passes in front of another,
            the nearer one's outline (`fit.solve.orient_in_depth` reads which is nearer from
            it); None where no drawing was seen (a mask given as it is).
        outlined_distance: ``(H, W)`` float32, signed distance in pixels (as `distance`) to
            where the drawing's background begins around the lock: the lock with the
            outer half of its outline strokes, to a fraction of a pixel (`mask`'s edge is
            whole pixels), and with every gap its strokes fill shut; what
            `fit.solve.SolveSettings.outlined` fits. None where no drawing was seen.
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


@dataclass(frozen=True, eq=False)
class Frame:
    """A decoded drawn frame.

    Attributes:
        rgb: ``(H, W, 3)`` uint8, transparent pixels composited onto white.
        background: ``(H, W)`` bool, pixels the file marks transparent (alpha < 50%), or
            all False for a file without alpha.
        path: where it was read from (for messages), or None.
    """

    rgb: np.ndarray
    background: np.ndarray
    path: str | None = None


# --------------------------------------------------------------------------------------------
# Loading


def load_frame(path: str | os.PathLike) -> Frame:
    """Read a drawn frame (PNG, JPEG, WebP, ...; RGB, RGBA, grey or palette).

    The size is read from the header and checked before any pixel is decoded, so a
    decompression bomb is refused cheaply. EXIF orientation is applied.

    Raises:
        HairfitError: missing or unreadable file, not an image, an image smaller than
            ``MIN_SIDE`` or with more than ``MAX_SIDE ** 2`` pixels; the message names the file.
    """
    p = Path(path)
    if not p.exists():
        raise HairfitError(f"{p}: no such file")
    if p.is_dir():
        raise HairfitError(f"{p}: is a folder, not an image")
    if p.stat().st_size == 0:
        raise HairfitError(f"{p}: empty file, not an image")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(p) as im:
                w, h = im.size
                if w * h > MAX_SIDE * MAX_SIDE:
                    raise HairfitError(
                        f"{p}: {w}x{h} pixels is over the {MAX_SIDE}x{MAX_SIDE} limit; "
                        "downscale the frame first"
                    )
                if w < MIN_SIDE or h < MIN_SIDE:
                    raise HairfitError(
                        f"{p}: {w}x{h} pixels is too small to hold a lock "
                        f"(at least {MIN_SIDE}x{MIN_SIDE})"
                    )
                im = ImageOps.exif_transpose(im)
                im.load()
                rgb, alpha = _to_rgb_alpha(im)
    except HairfitError:
        raise
    except (UnidentifiedImageError, Image.DecompressionBombError) as error:
        raise HairfitError(f"{p}: not an image this tool can read ({error})") from None
    except (OSError, SyntaxError, ValueError) as error:
        raise HairfitError(f"{p}: unreadable image ({error})") from None
    if alpha is None:
        return Frame(rgb=rgb, background=np.zeros(rgb.shape[:2], bool), path=str(p))
    a = alpha.astype(np.float32)[..., None] / 255.0
    rgb = np.round(rgb.astype(np.float32) * a + 255.0 * (1.0 - a)).astype(np.uint8)
    return Frame(rgb=rgb, background=alpha < 128, path=str(p))


def _to_rgb_alpha(im: Image.Image) -> tuple[np.ndarray, np.ndarray | None]:
    if im.mode in ("I;16", "I;16B", "I;16L", "I"):
        grey = np.asarray(im, dtype=np.float64)
        top = 65535.0 if grey.max() > 255 else 255.0
        grey = np.clip(np.round(grey / top * 255.0), 0, 255).astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=2), None
    has_alpha = im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info)
    if has_alpha:
        rgba = np.asarray(im.convert("RGBA"))
        return np.ascontiguousarray(rgba[..., :3]), np.ascontiguousarray(rgba[..., 3])
    return np.ascontiguousarray(np.asarray(im.convert("RGB"))), None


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
    # pale hair (darker by ~15%) is not.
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
        nb = _neighbour_count(skel) * skel
        for r0, c0 in np.argwhere(skel & (nb == 1)):
            path = _trace(skel, nb, (int(r0), int(c0)))
            if nb[path[-1]] >= 3 and _path_length(path) < 2.0 * s:
                for q in path[:-1]:
                    skel[q] = False
        skel = skeletonize(skel)
    nb = _neighbour_count(skel) * skel
    ends = np.argwhere(skel & (nb == 1))
    if len(ends) < 2:
        return out
    reach = (MAX_GAP_PX + 4.0) * s
    back = 3.0 * s
    pts, dirs = [], []
    for r0, c0 in ends:
        path = _trace(skel, nb, (int(r0), int(c0)))
        if _path_length(path) < back:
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
# off the lock through a pinch (a tip); slivers measured 0.29-0.9, pinched tips 0.10-0.18.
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


def _claim_pockets_and_children(
    lock: np.ndarray, regions: _Regions, colours: _RegionColours
) -> np.ndarray:
    """Give the lock the pockets and the children that hang off it.

    A thin tip that its two outline strokes pinch shut is a pocket whose border with the
    lock is only the pinch, while a sliver shut in between the lock and something else
    shares a whole side with it. A child drawn over or behind its lock is shut in by its
    own outline and the inner contour along the lock, so it shares a whole side too; it is
    told from a sliver by what lies around it: only the lock and the background (a sliver
    of a neighbour touches the neighbour), and by its colour: painted, unlike the
    background (a sliver of the background between two children), and one of the lock's
    own tones, such as its shadow band (a sliver of the face between two children is
    not). A thin child is a pocket (the erosion erased it whole); a wider one has cores
    of its own, which necks may cut into several regions, so it is judged whole: the
    regions it reaches across ink-free borders (`_grow_through_necks`). A child's parts
    can hang off one another, so the lock grows until nothing is left to claim.
    """
    labels = regions.labels
    h, w = labels.shape
    lab, median_colour, painted = colours.lab, colours.median, colours.painted
    paint = ~regions.ink
    background = regions.background_label
    n = int(labels.max()) + 1

    border = np.zeros(n, bool)
    border[np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])] = True

    @functools.cache
    def part(p: int) -> np.ndarray | None:
        """The labels claimed with `p`: itself if a pocket, else all it reaches by necks;
        None where that is no child: it runs off the frame (the head, a neighbour drawn
        cut off) or outgrows the lock."""
        if p in regions.pockets:
            return np.array([p])
        reach = _grow_through_necks(regions, p)
        members = np.unique(labels[reach])
        if border[members].any() or reach.sum() > lock.sum():
            return None
        return members

    out = lock.copy()
    unclaimed = set(np.unique(labels[~lock]).tolist()) - {background}
    while unclaimed:
        ring = cv2.dilate(out.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~out
        touching = set(np.unique(labels[ring]).tolist()) & unclaimed
        claimed: set[int] = set()
        for p in sorted(touching):
            if p in claimed:
                continue
            members = part(p)
            if members is None:
                continue
            rr, cc = np.nonzero(np.isin(labels, members))
            r0, r1 = max(rr.min() - 2, 0), min(rr.max() + 3, h)
            c0, c1 = max(cc.min() - 2, 0), min(cc.max() + 3, w)
            sub = labels[r0:r1, c0:c1]
            mine = np.isin(sub, members) & ~out[r0:r1, c0:c1]
            edge = cv2.dilate(mine.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            edge &= ~mine
            total = int(edge.sum())
            shared = int((edge & out[r0:r1, c0:c1]).sum())
            if not total:
                continue
            pinched = p in regions.pockets and shared < _TIP_POCKET_SHARE * total
            around = np.unique(sub[edge & ~out[r0:r1, c0:c1]])
            no_painted_neighbour = not any(painted[a] and a not in regions.pockets for a in around)
            inside = paint[r0:r1, c0:c1] & mine
            colour = (
                np.median(lab[r0:r1, c0:c1][inside], axis=0) if inside.any() else np.full(3, np.nan)
            )
            is_painted = np.linalg.norm(colour - median_colour[background]) >= _PAINTED_DELTA_E
            if pinched or (
                is_painted and no_painted_neighbour and _is_lock_tone(colour, out, lab, paint)
            ):
                out[r0:r1, c0:c1] |= mine
                claimed.update(int(m) for m in members)
        if not claimed:
            break
        unclaimed -= claimed
    return out


# How far (frame px) beyond the lock the fork of a merged tip's strokes may lie, and how
# closely (degrees) the tail beyond it must follow the direction the tip tapers in.
_FORK_PX = 3.0
_TAPER_DEG = 30.0
_TAPER_RADIUS = 2.5


def _continues_taper(lock: np.ndarray, path, foot: tuple[int, int], s: int) -> bool:
    """Whether the tail `path` (free end first, fork last) goes on from `foot` (the lock's
    pixel nearest the fork) in the direction the lock tapers there: the lock near the foot
    is a thin tip (no wider than a stroke), and its axis there points along the tail."""
    reach = 8.0 * s
    h, w = lock.shape
    r0, r1 = max(foot[0] - int(reach) - 1, 0), min(foot[0] + int(reach) + 2, h)
    c0, c1 = max(foot[1] - int(reach) - 1, 0), min(foot[1] + int(reach) + 2, w)
    sub = lock[r0:r1, c0:c1]
    rr, cc = np.nonzero(sub)
    rr, cc = rr + r0, cc + c0
    close = np.hypot(rr - foot[0], cc - foot[1]) <= reach
    if close.sum() < 3:
        return False
    inscribed = cv2.distanceTransform(np.pad(sub, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    at_foot = np.hypot(rr - foot[0], cc - foot[1]) <= 3.0 * s
    if float(inscribed[rr[at_foot] - r0, cc[at_foot] - c0].max()) > _TAPER_RADIUS * s:
        return False  # not a thin tip: a side of the lock
    centre = np.array([rr[close].mean(), cc[close].mean()])
    u = np.asarray(foot, float) - centre
    p = np.asarray(path, float)
    v = p[0] - p[-1]
    nu, nv = float(np.linalg.norm(u)), float(np.linalg.norm(v))
    if nu < 1e-6 or nv < 1e-6:
        return False
    return float(u @ v) / (nu * nv) >= np.cos(np.radians(_TAPER_DEG))


def _claim_tip_strokes(
    lock: np.ndarray, regions: _Regions, label: int, colours: _RegionColours
) -> np.ndarray:
    """Give the lock the thin tips that its outline strokes swallowed.

    Where a tip is narrower than its outline stroke the two strokes merge into one dark
    line, and the watershed splits that line down its middle between the surroundings.
    Such a line shows as an ink-skeleton branch that starts on the lock's boundary and ends
    free, with a single other region around it: the lock gets the branch (its medial line).
    A region of the background's colour (unpainted: the sliver between two children that
    their outlines shut in at the fork) counts as the background there: a child's tip runs
    beside one.
    Where the strokes fork just beyond the lock's end (up to ``_FORK_PX``) the branch is
    its only if it is longer than a stroke is wide (the ink of a sharp corner is not a tip)
    and goes on along the tip's taper (`_continues_taper`); a bridge from the fork to the
    lock joins it.
    """
    s = regions.scale
    seen_through = colours.seen_through
    ink_skel = skeletonize(regions.ink)
    nb = _neighbour_count(ink_skel) * ink_skel
    ends = np.argwhere(ink_skel & (nb == 1))
    if len(ends) == 0:
        return lock
    outside, nearest = ndi.distance_transform_edt(~lock, return_indices=True)
    near = outside <= 2.0 * s
    out = lock.copy()
    max_len = 60.0 * s
    h, w = lock.shape
    for r0, c0 in ends:
        if near[r0, c0]:
            continue
        path = _trace(ink_skel, nb, (int(r0), int(c0)))
        d = np.array([outside[p] for p in path])
        inside = np.nonzero(d <= 0.5)[0]
        bridge = None
        if len(inside) == 0:
            # The fork where the tip's two outline strokes meet may sit just beyond the
            # lock: the tail is the lock's own only if it goes on along the tip's taper.
            fork = path[-1]
            if nb[fork] < 3 or d[-1] > _FORK_PX * s:
                continue  # a line that never reaches the lock
            if _path_length(path) < MAX_LINE_PX * s:
                continue  # the ink of a sharp corner of the outline, not a tail
            bridge = (fork, (int(nearest[0][fork]), int(nearest[1][fork])))
            if not _continues_taper(lock, path, bridge[1], s):
                continue
            inside = [len(path)]
        path = path[: inside[0]]  # the tail beyond the lock, from its free end
        if len(path) < 2 or d[: inside[0]].max() < 3.0 * s or _path_length(path) > max_len:
            continue
        rr = np.array([p[0] for p in path])
        cc = np.array([p[1] for p in path])
        r_lo, r_hi = max(rr.min() - 3 * s, 0), min(rr.max() + 3 * s + 1, h)
        c_lo, c_hi = max(cc.min() - 3 * s, 0), min(cc.max() + 3 * s + 1, w)
        branch = np.zeros((r_hi - r_lo, c_hi - c_lo), bool)
        branch[rr - r_lo, cc - c_lo] = True
        if bridge is not None:
            (fr_, fc_), (lr_, lc_) = bridge
            cv2.line(
                branch.view(np.uint8), (fc_ - c_lo, fr_ - r_lo), (lc_ - c_lo, lr_ - r_lo), 1, 1
            )
        ring = cv2.dilate(branch.astype(np.uint8), np.ones((6 * s + 1, 6 * s + 1), np.uint8)) > 0
        around = regions.labels[r_lo:r_hi, c_lo:c_hi][ring & ~lock[r_lo:r_hi, c_lo:c_hi]]
        around = np.where(np.isin(around, seen_through), regions.background_label, around)
        if len(np.unique(around[around != label])) != 1:
            continue
        grown = cv2.dilate(branch.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        out[r_lo:r_hi, c_lo:c_hi] |= grown
    return out


# How far (frame px) the boundary may move to settle on its stroke's centre.
_SETTLE_PX = 1.5
# How deep (frame px) a side's plateau is read. At 1 px, on `fit.recovery`'s 20 toon
# drawings, the keyframes' closed silhouettes scored closer to the extraction at 256² (with
# `BOUNDARY_BIAS_PX`: IoU median 0.9840, min 0.9752, against 0.9829 and 0.9641: a child
# 3-4 px wide in the shadow tone has few pixels deeper than 1.5 px and read the lighter tone
# beside it), but the fits at 512² (`fit.solve.thorough_settings`) came farther from their
# keyframes: bundle 7's split 0.029 off against 0.003 (its `u` bar is 0.03; one draw),
# bundle 3's ratios 0.058, 0.067, 0.066 over three draws (0.065 fitted from its true
# keyframe, against 0.036). A narrow gap read at 1 px takes in pixels its strokes partly
# cover, so its boundaries settled ~0.4 px inside the children. The lock's side at 1 px
# and the gaps' at 1.5: bundle 7 0.030, bundle 3 0.047, 0.058, 0.058 (0.043 from the
# truth); the lock's at half its local thickness (1-1.5 px): 0.030 and 0.060 (one draw).
_PLATEAU_PX = _SETTLE_PX


def _settle_on_line_centre(lock: np.ndarray, regions: _Regions, rgb: np.ndarray) -> np.ndarray:
    """Move the lock's boundary (within ``_SETTLE_PX``) onto the centre of its outline stroke.

    The watershed of the ink strength puts the boundary on the stroke's darkest pixel, and
    a stroke between white and dark hair is darkest on the hair side (the pixel it shares
    with the hair is darker than the one it shares with the white). Ink coverage is
    side-independent: a pixel's grey value is a linear blend of the ink and the plateau of
    its side (anti-aliasing averages code values), so ``(plateau - grey) / (plateau - ink)``
    peaks on the stroke's centre line, and a second watershed in a thin band about the
    boundary settles on that ridge. The skeleton stays a marker so thin tips are kept.
    """
    s = regions.scale
    r = _SETTLE_PX * s
    d_in, d_out, cover = _ink_cover(lock, s, regions.links, rgb)
    inner = lock & (d_in > r)
    outer = ~lock & (d_out > r)
    markers = np.zeros(lock.shape, np.int32)
    markers[inner] = 1
    markers[outer] = 2
    markers[skeletonize(lock)] = 1
    return watershed(cover, markers, connectivity=1) == 1


def _ink_cover(lock: np.ndarray, s: int, links: np.ndarray | None, rgb: np.ndarray):
    """`(d_in, d_out, cover)` at the working scale `s`: the distances (working px) into and
    out of `lock`, and how much of each pixel the ink covers, `(plateau − grey) / (plateau
    − ink)` with the plateau of the pixel's own side of `lock`'s boundary (read
    `_PLATEAU_PX` deep) and the ink the darkest grey within a stroke's width; 1 on the
    segments drawn across line gaps (`links`)."""
    grey = rgb.astype(np.float32).mean(axis=2)
    if s > 1:
        grey = cv2.resize(grey, None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR)
    d_in = cv2.distanceTransform(lock.astype(np.uint8), cv2.DIST_L2, 5)
    d_out = cv2.distanceTransform((~lock).astype(np.uint8), cv2.DIST_L2, 5)
    deep = _PLATEAU_PX * s
    sig = 2.0 * s

    def plateau(where):
        num = cv2.GaussianBlur(np.where(where, grey, 0).astype(np.float32), (0, 0), sig)
        den = cv2.GaussianBlur(where.astype(np.float32), (0, 0), sig)
        return num / np.maximum(den, 1e-3)

    side = np.where(lock, plateau(lock & (d_in > deep)), plateau(~lock & (d_out > deep)))
    size = int(2 * round(MAX_LINE_PX * s / 2) + 1)
    low = cv2.erode(grey, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
    # Below 12 grey levels of contrast there is no stroke to centre on (a gap).
    cover = np.clip((side - grey) / np.maximum(side - low, 12.0), 0.0, 1.0)
    if links is not None:
        cover = np.where(links, 1.0, cover)
    return d_in, d_out, cover


OUTLINED_SUPERSAMPLE = 2
"""How many times finer than the working scale `_outlined_distance` places the edge of the
drawing's background (bilinear, so that a stroke's anti-aliased edge is read to a fraction
of a pixel)."""
_OUTLINED_MARGIN_PX = 16
"""How far out of the lock's box (frame px) `_outlined_distance` reads the drawing: past
a stroke (`MAX_LINE_PX`) and the plateaus' blur (`_ink_cover`, 3σ = 6 px)."""
OUTLINED_OFFSET_PX = 0.08
"""How far inside the toon outline's outer edge (the keyframe's mesh grown by the line's
width) the ½ level of the background's share lies, in frame pixels: the distance is moved
out by as much. Measured on `fit.recovery`'s 20 toon drawings (`boundary_offset(...,
outlined=True)`, medians): with it the region's edge lies 0.009 px out at 512² and 0.002
px in at 256², 0.110 and 0.117 px off on average (the mask's edge 0.257 and 0.274 px from
the keyframe's closed silhouette: whole pixels); without it 0.07-0.08 px in."""


def _outlined_distance(lock: np.ndarray, regions: _Regions, frame: Frame) -> np.ndarray:
    """`Target.outlined_distance`: the signed distance (frame px) to where the drawing's
    background begins around `lock` (working scale, on its strokes' middles), to a
    fraction of a pixel.

    Outside the lock a pixel is a blend of its stroke's ink and the background (the
    stroke's inner half lies inside the lock), so one minus its ink cover is its share of
    background; inside, none. That share, resampled finer and cut at ½, is the background;
    farther than a stroke from the lock, everything is (another lock's strokes are not this
    one's). A gap the strokes fill has no background: it is shut, as the line art shows it.
    Transparent pixels are white by now (`load_frame`): background too. Worked out in a box
    around the lock (the plateaus read up to `_OUTLINED_MARGIN_PX` out); beyond it, from
    the box's region at whole pixels.
    """
    s = regions.scale
    h, w = frame.rgb.shape[:2]
    rows, cols = np.nonzero(lock)
    m = _OUTLINED_MARGIN_PX
    y0, y1 = max(rows.min() // s - m, 0), min(rows.max() // s + m + 1, h)
    x0, x1 = max(cols.min() // s - m, 0), min(cols.max() // s + m + 1, w)
    box = (slice(y0 * s, y1 * s), slice(x0 * s, x1 * s))
    links = None if regions.links is None else regions.links[box]
    _, d_out, cover = _ink_cover(lock[box], s, links, frame.rgb[y0:y1, x0:x1])
    share = np.where(lock[box], 0.0, 1.0 - cover)
    share[d_out > MAX_LINE_PX * s] = 1.0
    k = OUTLINED_SUPERSAMPLE
    fine = cv2.resize(share.astype(np.float32), None, fx=k, fy=k, interpolation=cv2.INTER_LINEAR)
    background = ~ndi.binary_fill_holes(fine <= 0.5)  # holes filled, as the mask's are
    # From sample centres to the edge between samples: half a sample each way.
    out = ndi.distance_transform_edt(background) - 0.5
    into = ndi.distance_transform_edt(~background) - 0.5
    signed = np.where(background, out, -into) / (k * s)
    signed = cv2.resize(signed.astype(np.float32), (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    inside = np.zeros((h, w), bool)
    inside[y0:y1, x0:x1] = signed < 0
    distance = (ndi.distance_transform_edt(~inside) - 0.5).astype(np.float32)
    distance[y0:y1, x0:x1] = signed
    return distance - np.float32(OUTLINED_OFFSET_PX)


def _downscale_mask(mask: np.ndarray, scale: int, shape: tuple[int, int]) -> np.ndarray:
    if scale == 1:
        return mask
    cover = cv2.resize(mask.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    return cover >= 0.5


def _largest_component(mask: np.ndarray, near: tuple[int, int] | None = None) -> np.ndarray:
    n, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask.astype(bool)
    if near is not None and comp[near[1], near[0]] > 0:
        return comp == comp[near[1], near[0]]
    sizes = np.bincount(comp.ravel())
    sizes[0] = 0
    return comp == int(np.argmax(sizes))


def extract_lock(
    image: Frame | np.ndarray | str | os.PathLike,
    seed: tuple[float, float] | None = None,
    color: tuple[int, int, int] | str | None = None,
    mask: np.ndarray | None = None,
    root: tuple[float, float] | None = None,
) -> Target:
    """Take one lock out of a drawn frame, as a person would see it.

    Args:
        image: a `Frame` from `load_frame`, a path, or an ``(H, W, 3)`` uint8 RGB array
            (``(H, W)`` grey and ``(H, W, 4)`` RGBA arrays are accepted too).
        seed: ``(x, y)`` pixel inside the lock.
        color: the lock's fill colour ``(r, g, b)`` or ``"#rrggbb"``: the lock is the region
            around the largest patch of (near) that colour.
        mask: ``(H, W)`` bool, a mask the user painted: used as the lock's mask as it is.
        root: ``(x, y)`` where the lock meets the head, if known; else it is estimated.

    Exactly one of `seed`, `color`, `mask` is given.

    Raises:
        HairfitError: a seed outside the frame or on the background, no lock found.
    """
    frame = _as_frame(image)
    name = frame.path or "frame"
    h, w = frame.rgb.shape[:2]
    given = [v is not None for v in (seed, color, mask)]
    if sum(given) != 1:
        raise ValueError("extract_lock takes exactly one of seed=, color=, mask=")
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != (h, w):
            raise HairfitError(
                f"{name}: the mask is {mask.shape[1]}x{mask.shape[0]} pixels, the frame {w}x{h}"
            )
        return target_from_mask(mask.astype(bool), root=root, name=name)

    regions = _regions(frame)
    if color is not None:
        seed = _seed_from_color(frame, regions, color, name)
    sx, sy = seed
    if not (0 <= sx < w and 0 <= sy < h):
        raise HairfitError(f"{name}: seed ({sx:g}, {sy:g}) is outside the {w}x{h} frame")
    col, row = int(sx), int(sy)
    if frame.background[row, col]:
        raise HairfitError(f"{name}: seed ({sx:g}, {sy:g}) is on the transparent background")
    s = regions.scale
    label = int(regions.labels[row * s + s // 2, col * s + s // 2])
    if label == regions.background_label:
        raise HairfitError(
            f"{name}: seed ({sx:g}, {sy:g}) is on the background (the region around the "
            "frame's border), not on a lock"
        )
    big = _grow_through_necks(regions, label)
    colours = _region_colours(regions, frame.rgb)
    big = _claim_pockets_and_children(big, regions, colours)
    big = _claim_tip_strokes(big, regions, label, colours)
    big = _settle_on_line_centre(big, regions, frame.rgb)
    lock = _downscale_mask(big, s, (h, w))
    lock &= ~frame.background
    if not lock.any():
        raise HairfitError(f"{name}: no lock found at seed ({sx:g}, {sy:g})")
    lock = _largest_component(lock, near=(col, row))
    lock = ndi.binary_fill_holes(lock)
    if lock.sum() < 16:
        raise HairfitError(
            f"{name}: no lock found at seed ({sx:g}, {sy:g}): the region there has only "
            f"{int(lock.sum())} pixels"
        )
    target = target_from_mask(lock, root=root, name=name)
    ink = _downscale_mask(regions.ink, s, (h, w))
    return replace(
        target,
        inner_lines=ink & (target.distance < -INNER_MARGIN_PX),
        outlined_distance=_outlined_distance(big, regions, frame),
    )


def _as_frame(image) -> Frame:
    if isinstance(image, Frame):
        return image
    if isinstance(image, str | os.PathLike):
        return load_frame(image)
    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        raise ValueError(f"image must be a uint8 array, got dtype {arr.dtype}")
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise ValueError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got {arr.shape}")
    if min(arr.shape[:2]) < MIN_SIDE:
        raise HairfitError(f"frame: {arr.shape[1]}x{arr.shape[0]} pixels is too small")
    if arr.shape[2] == 4:
        a = arr[..., 3:].astype(np.float32) / 255.0
        rgb = np.round(arr[..., :3] * a + 255.0 * (1 - a)).astype(np.uint8)
        return Frame(rgb=rgb, background=arr[..., 3] < 128)
    return Frame(rgb=np.ascontiguousarray(arr), background=np.zeros(arr.shape[:2], bool))


def parse_color(color: tuple[int, int, int] | str) -> tuple[int, int, int]:
    """``"#rrggbb"``, ``"r,g,b"`` or a 3-tuple -> ``(r, g, b)`` ints in 0..255."""
    if isinstance(color, str):
        text = color.strip()
        try:
            if text.startswith("#") and len(text) == 7:
                return tuple(int(text[i : i + 2], 16) for i in (1, 3, 5))  # type: ignore[return-value]
            parts = [int(v) for v in text.split(",")]
        except ValueError:
            parts = []
        if len(parts) != 3 or not all(0 <= v <= 255 for v in parts):
            raise HairfitError(f"--color takes #rrggbb or R,G,B (0-255), got {color!r}")
        return tuple(parts)  # type: ignore[return-value]
    rgb = tuple(int(v) for v in color)
    if len(rgb) != 3 or not all(0 <= v <= 255 for v in rgb):
        raise ValueError(f"color must be three values in 0..255, got {color!r}")
    return rgb  # type: ignore[return-value]


def _seed_from_color(frame: Frame, regions: _Regions, color, name: str) -> tuple[float, float]:
    rgb = parse_color(color)
    lab = cv2.cvtColor(frame.rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)
    ref = cv2.cvtColor(np.array([[rgb]], np.float32) / 255.0, cv2.COLOR_RGB2Lab)[0, 0]
    near = np.linalg.norm(lab - ref, axis=2) < 12.0
    s = regions.scale
    ink = regions.ink[s // 2 :: s, s // 2 :: s][: near.shape[0], : near.shape[1]]
    near &= ~ink & ~frame.background
    bg = regions.labels[s // 2 :: s, s // 2 :: s][: near.shape[0], : near.shape[1]]
    near &= bg != regions.background_label
    if near.sum() < 16:
        hexa = "#{:02x}{:02x}{:02x}".format(*rgb)
        raise HairfitError(f"{name}: no lock of colour {hexa} found")
    patch = _largest_component(near)
    dist = cv2.distanceTransform(patch.astype(np.uint8), cv2.DIST_L2, 5)
    row, col = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return float(col) + 0.5, float(row) + 0.5


# --------------------------------------------------------------------------------------------
# Mask -> target

_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def _neighbour_count(skel: np.ndarray) -> np.ndarray:
    k = np.ones((3, 3), np.float32)
    k[1, 1] = 0
    return cv2.filter2D(skel.astype(np.float32), -1, k, borderType=cv2.BORDER_CONSTANT).astype(int)


def _trace(skel: np.ndarray, nb: np.ndarray, start: tuple[int, int]) -> list[tuple[int, int]]:
    """Pixels from an end point up to (and including) the first junction or other end."""
    path = [start]
    seen = {start}
    cur = start
    h, w = skel.shape
    while True:
        nxt = None
        for dr, dc in _NEIGHBOURS:
            r, c = cur[0] + dr, cur[1] + dc
            if 0 <= r < h and 0 <= c < w and skel[r, c] and (r, c) not in seen:
                # Prefer 4-neighbours so a diagonal step does not skip a junction pixel.
                if nxt is None or (dr == 0 or dc == 0):
                    nxt = (r, c)
                    if dr == 0 or dc == 0:
                        break
        if nxt is None:
            return path
        path.append(nxt)
        seen.add(nxt)
        if nb[nxt] >= 3:
            return path
        cur = nxt


def _farthest_path(skel: np.ndarray, start: tuple[int, int]) -> list[tuple[int, int]]:
    """Pixels from `start` to the skeleton pixel farthest from it along the skeleton (a
    breadth-first walk of its 8-connected pixels)."""
    h, w = skel.shape
    parent = {start: start}
    frontier = [start]
    last = start
    while frontier:
        nxt = []
        for cur in frontier:
            for dr, dc in _NEIGHBOURS:
                r, c = cur[0] + dr, cur[1] + dc
                if 0 <= r < h and 0 <= c < w and skel[r, c] and (r, c) not in parent:
                    parent[(r, c)] = cur
                    nxt.append((r, c))
        if nxt:
            last = nxt[0]
        frontier = nxt
    path = [last]
    while path[-1] != start:
        path.append(parent[path[-1]])
    return path[::-1]


def _path_length(path: list[tuple[int, int]]) -> float:
    if len(path) < 2:
        return 0.0
    p = np.asarray(path, float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def _prune(skel: np.ndarray, dist_in: np.ndarray) -> np.ndarray:
    """Remove spurs: end branches that stick out of their junction's inscribed disc by less
    than ``max(3 px, 0.6 x its radius)`` (boundary noise, corners of a blunt end)."""
    skel = skel.copy()
    for _ in range(50):
        nb = _neighbour_count(skel) * skel
        ends = list(zip(*np.nonzero(skel & (nb == 1)), strict=True))
        spurs = []
        for e in ends:
            path = _trace(skel, nb, (int(e[0]), int(e[1])))
            j = path[-1]
            if nb[j] < 3:
                continue  # a bare path: nothing to prune
            length = _path_length(path)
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
    mask = ndi.binary_fill_holes(_largest_component(mask))
    h, w = mask.shape

    contours = find_contours(np.pad(mask, 1).astype(np.float32), 0.5)
    outer = max(contours, key=len)
    contour = np.stack([outer[:, 1] - 1 + 0.5, outer[:, 0] - 1 + 0.5], axis=1)

    dist_in = ndi.distance_transform_edt(mask)
    dist_out = ndi.distance_transform_edt(~mask)
    distance = np.where(mask, -(dist_in - 0.5), dist_out - 0.5).astype(np.float32)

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

    nb = _neighbour_count(skel) * skel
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

    paths = [_trace(skel, nb, e) for e in ends]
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
        if _path_length(path) < 2.0 * widths_near[root_end]:
            # A corner branch of the blunt end (shorter than twice the lock's radius there)
            # meets the trunk before `_root_from_branch` has read the trunk's axis: on along
            # the trunk. Else a few pixels of the mask decide between the branch's axis and
            # the trunk's (lock_020.jpg's root moved 23 px on a 10-pixel change).
            path = _farthest_path(skel, ends[root_end])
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


def save_mask(path: str | os.PathLike, mask: np.ndarray) -> Path:
    """Write a ``(H, W)`` bool mask as an 8-bit PNG (0 / 255), atomically."""
    import io

    from fit._io import atomic_write_bytes

    buf = io.BytesIO()
    Image.fromarray(np.asarray(mask, bool).astype(np.uint8) * 255).save(buf, format="PNG")
    return atomic_write_bytes(path, buf.getvalue())


def read_mask(path: str | os.PathLike) -> np.ndarray:
    """A painted mask image (any format `load_frame` reads; lock light, >= 128) as bool."""
    frame = load_frame(path)
    grey = frame.rgb.astype(np.uint16).sum(axis=-1) >= 3 * 128
    return grey & ~frame.background


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two ``(H, W)`` bool masks (1.0 when both are empty)."""
    a = np.asarray(a, bool)
    b = np.asarray(b, bool)
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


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
