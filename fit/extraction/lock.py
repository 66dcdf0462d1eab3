"""One lock taken out of a drawn frame (architecture.md, "Data flow", fit/extract).

The lock is found from a seed pixel or its fill colour, or given as a painted mask.

Conventions
-----------
- Points are ``(x, y)`` in continuous pixel coordinates: the pixel in row ``i``, column ``j``
  covers ``[j, j+1) x [i, i+1)``, so its centre is ``(j + 0.5, i + 0.5)`` (the keyframe
  file's camera convention).
- The lock owns half of its outline stroke: its mask boundary runs along the centre of the
  line art, so two locks that share a line tile the plane without a gap or an overlap.

How a lock is found (`extract_lock`)
------------------------------------
1. *Ink* (`fit.extraction.regions`): line art is what is darker than its surroundings at
   the scale of a stroke: a morphological black-hat of Lab lightness, relative to the local
   lightness (light pencil lines on white count, a shadow band on blonde hair does not).
2. *Cores* (`fit.extraction.regions`): gaps in the line art are bridged where two stroke
   ends face each other a gap apart (so a tip too thin for a core is not flooded through a
   gap beside it); the ink-free space is eroded by a disc wider than the largest line gap
   (`MAX_GAP_PX`): gaps no longer connect regions, and each connected core is a marker.
3. *Watershed* (`fit.extraction.regions`) of the blurred ink from those markers: every
   pixel, ink included, goes to the core it reaches through the least ink, so region
   boundaries settle on the centre of each stroke and thin tips (erased by the erosion)
   come back to their lock. Ink-free pockets that the erosion erased whole (a sliver of
   background or of a neighbour shut in between two outlines) get markers of their own.
4. *Merge*: a lock cut into several cores by a narrow neck (not by a line) is joined again
   (`_grow_through_necks`: neighbouring regions whose shared border is mostly ink-free).
   A pocket that touches the lock only through a pinch (a thin tip) joins it too; a sliver
   that shares a whole side with the lock does not, unless it is a child shut in by its
   outline and an inner contour (`_claim_pockets_and_children`). Tips narrower than their
   outline, whose two strokes merged into one line, are claimed from the ink's skeleton
   (`_claim_tip_strokes`).
5. *Settle*: within `_SETTLE_PX` of the boundary, a second watershed of the ink coverage
   (grey value relative to each side's plateau) moves the boundary onto the stroke's centre
   line, which the darkness alone misplaces towards dark hair (`_settle_on_line_centre`).

Then `fit.extraction.target.target_from_mask` turns the mask into the fitter's target
(step 6). Steps 1-5 run on the frame upsampled twice (for frames up to 1024 px), so the
boundary is placed to half a pixel before the mask is averaged back to the frame's size.
"""

from __future__ import annotations

import functools
import os
from dataclasses import replace

import cv2
import numpy as np
from scipy import ndimage as ndi
from skimage.morphology import skeletonize
from skimage.segmentation import watershed

from fit.errors import HairfitError
from fit.extraction.frame import Frame, load_frame, parse_color
from fit.extraction.pixels import (
    downscale_mask,
    largest_component,
    neighbour_count,
    path_length,
    trace,
)
from fit.extraction.regions import (
    _PAINTED_DELTA_E,
    _TIP_POCKET_SHARE,
    MAX_LINE_PX,
    _grow_through_necks,
    _is_lock_tone,
    _region_colours,
    _RegionColours,
    _Regions,
    _regions,
)
from fit.extraction.target import Target, target_from_mask
from fit.io.masks import read_mask

BOUNDARY_BIAS_PX = 0.1
"""How far outside the centre of its outline stroke the extraction puts a lock's boundary,
on average (frame pixels). It comes from averaging back: the boundary is placed on a grid
twice as fine, and a pixel half covered there is counted in (`downscale_mask`). A fit may
model it (`fit.solving.settings.LineArt.bias`); experiments.md has the measurements."""

INNER_MARGIN_PX = 3
"""How far inside a lock's outline ink counts as an inner line (`Target.inner_lines`): past
the inner half of an outline stroke up to `MAX_LINE_PX` wide."""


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
    nb = neighbour_count(ink_skel) * ink_skel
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
        path = trace(ink_skel, nb, (int(r0), int(c0)))
        d = np.array([outside[p] for p in path])
        inside = np.nonzero(d <= 0.5)[0]
        bridge = None
        if len(inside) == 0:
            # The fork where the tip's two outline strokes meet may sit just beyond the
            # lock: the tail is the lock's own only if it goes on along the tip's taper.
            fork = path[-1]
            if nb[fork] < 3 or d[-1] > _FORK_PX * s:
                continue  # a line that never reaches the lock
            if path_length(path) < MAX_LINE_PX * s:
                continue  # the ink of a sharp corner of the outline, not a tail
            bridge = (fork, (int(nearest[0][fork]), int(nearest[1][fork])))
            if not _continues_taper(lock, path, bridge[1], s):
                continue
            inside = [len(path)]
        path = path[: inside[0]]  # the tail beyond the lock, from its free end
        if len(path) < 2 or d[: inside[0]].max() < 3.0 * s or path_length(path) > max_len:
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
# How deep (frame px) a side's plateau is read: as deep as the boundary may move, so a
# narrow gap's plateau is not read from pixels its strokes partly cover (experiments.md).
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
width) the ½ level of the background's share lies, in frame pixels: `_outlined_distance`
moves the distance out by as much (measured on the recovery drawings: experiments.md)."""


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


def extract_lock(
    image: Frame | np.ndarray | str | os.PathLike,
    seed: tuple[float, float] | None = None,
    color: tuple[int, int, int] | str | None = None,
    mask: np.ndarray | str | os.PathLike | None = None,
    root: tuple[float, float] | None = None,
) -> Target:
    """Take one lock out of a drawn frame, as a person would see it.

    Args:
        image: a `Frame` from `load_frame`, a path, or an ``(H, W, 3)`` uint8 RGB array
            (``(H, W)`` grey and ``(H, W, 4)`` RGBA arrays are accepted too).
        seed: ``(x, y)`` pixel inside the lock.
        color: the lock's fill colour ``(r, g, b)`` or ``"#rrggbb"``: the lock is the region
            around the largest patch of (near) that colour.
        mask: a mask the user painted, ``(H, W)`` bool or an image file (`fit.io.masks.read_mask`):
            used as the lock's mask as it is.
        root: ``(x, y)`` where the lock meets the head, if known; else it is estimated.

    Exactly one of `seed`, `color`, `mask` is given.

    Raises:
        HairfitError: a seed outside the frame or on the background, no lock found.
    """
    frame = load_frame(image)
    name = frame.path or "frame"
    h, w = frame.rgb.shape[:2]
    given = [v is not None for v in (seed, color, mask)]
    if sum(given) != 1:
        raise ValueError("extract_lock takes exactly one of seed=, color=, mask=")
    if mask is not None:
        mask = np.asarray(mask) if isinstance(mask, np.ndarray) else read_mask(mask)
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
    s = regions.scale
    label = int(regions.labels[row * s + s // 2, col * s + s // 2])
    if frame.background[row, col] or label == regions.background_label:
        # Pale hair on white paper, a line layer on transparent paper, a lock whose fill
        # floods out between ink-strand tips: the hairstyle's segmentation may still see a
        # lock there (its hidden parts left out); else the seed is on the background.
        where = (
            "the transparent background"
            if frame.background[row, col]
            else "the background (the region around the frame's border), not on a lock"
        )
        refusal = HairfitError(f"{name}: seed ({sx:g}, {sy:g}) is on {where}")
        mask = _segmented_lock(frame, (sx, sy))
        if mask is None:
            raise refusal
        return target_from_mask(mask, root=root, name=name)
    big = _grow_through_necks(regions, label)
    colours = _region_colours(regions, frame.rgb)
    big = _claim_pockets_and_children(big, regions, colours)
    big = _claim_tip_strokes(big, regions, label, colours)
    big = _settle_on_line_centre(big, regions, frame.rgb)
    lock = downscale_mask(big, s, (h, w))
    lock &= ~frame.background
    if not lock.any():
        raise HairfitError(f"{name}: no lock found at seed ({sx:g}, {sy:g})")
    lock = largest_component(lock, near=(col, row))
    lock = ndi.binary_fill_holes(lock)
    if lock.sum() < 16:
        raise HairfitError(
            f"{name}: no lock found at seed ({sx:g}, {sy:g}): the region there has only "
            f"{int(lock.sum())} pixels"
        )
    target = target_from_mask(lock, root=root, name=name)
    ink = downscale_mask(regions.ink, s, (h, w))
    return replace(
        target,
        inner_lines=ink & (target.distance < -INNER_MARGIN_PX),
        outlined_distance=_outlined_distance(big, regions, frame),
    )


def _segmented_lock(frame: Frame, seed: tuple[float, float]) -> np.ndarray | None:
    """The mask of the lock under `seed` in the hairstyle's segmentation, or None."""
    from fit.extraction.segment import segment_hairstyle

    try:
        region = segment_hairstyle(frame).region_at(*seed)
    except HairfitError:
        return None
    if region is None or region.kind != "lock" or region.area < 16:
        return None
    return region.mask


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
    patch = largest_component(near)
    dist = cv2.distanceTransform(patch.astype(np.uint8), cv2.DIST_L2, 5)
    row, col = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return float(col) + 0.5, float(row) + 0.5
