"""Drawn hair mass -> its locks and cap, with depth order (`hairstyle.md`, "Segmenting one colour into locks").

Conventions as in `fit.extract`: images ``(H, W, 3)`` RGB uint8, points ``(x, y)`` with pixel
centres at ``+0.5``, a region's boundary on the centre of the line that parts it from its
neighbour. Steps:

1. *Regions*: ink as dark ridges relative to the local fill, gaps closed, watershed from
   the eroded ink-free cores (`fit.extract`'s region stage), so every pixel (ink included)
   has a region; regions parted by a neck and not by a line are merged back.
2. *Hair or not*: the background is the paper that reaches the frame border; the face is
   the region under the click, what it encloses and (in colour) what has its colour; in
   colour the hair is the hue family of the largest region beside the face; in line art
   it is every enclosed region that is not face, eye or neck.
3. *Depth*: T-junction votes (`fit.extraction.depth`), a DAG, a linear order.
4. *Joins*: two pieces of one lock on either side of a nearer lock that crosses it
   (facing each other, of like width) become one lock.
5. *Shape*: root, tips and children per lock from its skeleton (`fit.extract.target_from_mask`).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from PIL import Image
from scipy import ndimage as ndi

from fit.errors import HairfitError
from fit.extract import (
    MAX_GAP_PX,
    MIN_SIDE,
    Frame,
    _gap_links,
    MAX_LINE_PX,
    _pocket_markers,
    load_frame,
    target_from_mask,
)
from skimage.segmentation import watershed
from fit.extraction.depth import boundary_points, convexity_votes, junction_votes, order_from_votes


@dataclass(frozen=True, eq=False)
class Region:
    """One region of the hair mass.

    Attributes:
        label: its value in `Hairstyle2D.labels` (>= 1).
        kind: ``"lock"`` or ``"cap"`` (the hair over the skull, the farthest back piece
            that the face meets).
        mask: ``(H, W)`` bool, the visible part (hidden parts left out), ink included.
        depth: 0 = farthest back, larger = nearer (distinct per region).
        children: tips beyond the first fork (1 for an unsplit lock, 0 for the cap).
        root: ``(x, y)`` where the lock meets the head (the point nearest the head centre).
        tips: ``[(x, y), ...]`` the skeleton's other ends, on the boundary.
        pieces: how many separate visible pieces were joined into this lock.
    """

    label: int
    kind: str
    mask: np.ndarray
    depth: int
    children: int
    root: tuple[float, float]
    tips: list[tuple[float, float]]
    pieces: int = 1

    @property
    def area(self) -> int:
        return int(self.mask.sum())


@dataclass(frozen=True, eq=False)
class Hairstyle2D:
    """A segmented hair mass.

    Attributes:
        labels: ``(H, W)`` uint8 (uint16 above 255 regions): 0 = not hair, else a label.
        regions: per region, in label order.
        size: ``(H, W)`` of the frame.
        nearer: ``[(near_label, far_label), ...]`` the depth edges kept (the DAG).
        face: the face click ``(x, y)`` or None.
    """

    labels: np.ndarray
    regions: list[Region]
    size: tuple[int, int]
    nearer: list[tuple[int, int]] = field(default_factory=list)
    face: tuple[float, float] | None = None

    @property
    def hair(self) -> np.ndarray:
        """``(H, W)`` bool, the whole hair mass."""
        return self.labels > 0

    def region_at(self, x: float, y: float) -> Region | None:
        """The region under the pixel ``(x, y)`` (its visible part), or None off the hair."""
        h, w = self.size
        c, r = int(np.floor(x)), int(np.floor(y))
        if not (0 <= r < h and 0 <= c < w) or self.labels[r, c] == 0:
            return None
        lab = int(self.labels[r, c])
        return next(reg for reg in self.regions if reg.label == lab)

    def to_json(self) -> dict:
        """The summary ``hairfit segment --json`` prints."""
        return {
            "image_size": list(self.size),
            "regions": [
                {
                    "label": r.label,
                    "kind": r.kind,
                    "children": int(r.children),
                    "depth": int(r.depth),
                    "root": [round(float(v), 2) for v in r.root],
                    "tips": [[round(float(v), 2) for v in t] for t in r.tips],
                    "area": r.area,
                    "pieces": r.pieces,
                }
                for r in self.regions
            ],
            "nearer": [list(e) for e in self.nearer],
        }


# --------------------------------------------------------------------------------------------
# Input


def _frame(image) -> tuple[Frame, str]:
    """Frame (RGB on white, transparent background) and the name used in messages."""
    if isinstance(image, str | os.PathLike):
        frame = load_frame(image)
        name = str(image)
        with Image.open(image) as im:
            has_alpha = im.mode in ("RGBA", "LA", "PA") or "transparency" in im.info
            alpha = np.asarray(im.convert("RGBA"))[..., 3] if has_alpha else None
    else:
        name = "frame"
        arr = np.asarray(image)
        if arr.dtype != np.uint8:
            raise ValueError(f"image must be a uint8 array, got dtype {arr.dtype}")
        if arr.ndim == 2:
            arr = np.repeat(arr[..., None], 3, axis=2)
        if arr.ndim != 3 or arr.shape[2] not in (3, 4):
            raise ValueError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got {arr.shape}")
        if min(arr.shape[:2]) < MIN_SIDE:
            raise HairfitError(f"{name}: {arr.shape[1]}x{arr.shape[0]} pixels is too small")
        alpha = arr[..., 3] if arr.shape[2] == 4 else None
        if alpha is not None:
            a = alpha.astype(np.float32)[..., None] / 255.0
            rgb = np.round(arr[..., :3] * a + 255.0 * (1 - a)).astype(np.uint8)
        else:
            rgb = np.ascontiguousarray(arr)
        frame = Frame(rgb=rgb, background=np.zeros(rgb.shape[:2], bool))
    bg = np.zeros(frame.rgb.shape[:2], bool)
    if alpha is not None and alpha.shape == bg.shape:
        opaque = alpha >= 128
        filled = ndi.binary_fill_holes(opaque)
        # A line layer on transparent paper: the opaque part is thin lines enclosing
        # transparent areas, not a painted figure; its paper is no background.
        if opaque.sum() > 0.5 * max(int(filled.sum()), 1):
            bg = ~opaque
    return Frame(rgb=frame.rgb, background=bg, path=frame.path), name


def _lab(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)


def _hue_de(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Colour difference with lightness down-weighted: a shadow tone of a fill is near it."""
    d = np.asarray(a, float) - np.asarray(b, float)
    return np.sqrt((0.4 * d[..., 0]) ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)


# --------------------------------------------------------------------------------------------
# Region graph


def _ink_strength(rgb: np.ndarray, scale: int) -> tuple[np.ndarray, np.ndarray]:
    """Ink mask and strength (>= 1 on ink) at the working scale.

    `fit.extract`'s black-hat (dark valleys narrower than a stroke) relative to the local
    fill, read on two channels and the stronger kept: Lab lightness, and the brightest
    RGB channel, on which a grey line stands out from a saturated dark fill (navy hair
    and its dark-grey outline have about the same lightness). The floor is low in dark
    fills, so the line between near-black hair and its neighbour still counts.
    """
    strength = None
    for channel in (_lab(rgb)[..., 0], rgb.max(axis=2).astype(np.float32) * (100.0 / 255.0)):
        if scale > 1:
            channel = cv2.resize(channel, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
        channel = cv2.GaussianBlur(channel, (0, 0), 0.35 * scale)
        size = int(2 * round(MAX_LINE_PX * scale / 2) + 1)
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        closed = cv2.morphologyEx(channel, cv2.MORPH_CLOSE, disc)
        one = (closed - channel) / np.maximum(_INK_FLOOR, _INK_SHARE * closed)
        strength = one if strength is None else np.maximum(strength, one)
    ink = strength > 1.0
    k = 2 * scale + 1
    ink = cv2.morphologyEx(
        ink.astype(np.uint8), cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    ).astype(bool)
    return ink, strength


# The least black-hat (Lab L units) that is ink, in the darkest fills.
_INK_FLOOR = 4.0
# The least black-hat that is ink, as a share of the local lightness (light pencil).
_INK_SHARE = 0.15


def _regions(rgb: np.ndarray, background: np.ndarray):
    """Labels (every pixel, ink included), ink and scale: `fit.extract`'s region stage,
    with the frame border eroded as if it were ink, so a line that stops a pixel short of
    the border does not join the regions on its two sides (an edge-replicated gap would)."""
    h, w = rgb.shape[:2]
    scale = 2 if max(h, w) <= 1024 else 1
    ink, strength = _ink_strength(rgb, scale)
    if background.any():
        bg = background
        if scale > 1:
            bg = cv2.resize(bg.astype(np.uint8), None, fx=scale, fy=scale,
                            interpolation=cv2.INTER_NEAREST).astype(bool)
        # The edge of a figure on transparent paper parts it from the paper like a line,
        # even where its own outline is faint or half transparent.
        edge = cv2.dilate(bg.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~bg
        ink = (ink & ~bg) | cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    links = _gap_links(ink, scale)
    ink = ink | links
    strength = np.where(links, np.maximum(strength, 2.0), strength)
    free = ~ink
    r = int(np.ceil((MAX_GAP_PX / 2 + 1.0) * scale))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    cores = cv2.erode(free.astype(np.uint8), disc, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    n, markers = cv2.connectedComponents(cores, connectivity=4)
    if n <= 1:
        markers = np.ones(ink.shape, np.int32)
        n = 2
    markers, _pockets = _pocket_markers(free, markers, n, scale)
    elevation = cv2.GaussianBlur(np.clip(strength, 0.0, 8.0).astype(np.float32), (0, 0), 0.5 * scale)
    labels = watershed(elevation, markers, connectivity=1).astype(np.int32)
    return labels, ink, scale


def _adjacency(labels: np.ndarray, ink: np.ndarray, n: int):
    """(contacts, inky): (n, n) counts of 4-neighbour pairs between labels, and how many
    of those pairs touch ink."""
    cont = np.zeros((n, n), np.int64)
    inky = np.zeros((n, n), np.int64)
    for a, b, ia, ib in (
        (labels[:, :-1], labels[:, 1:], ink[:, :-1], ink[:, 1:]),
        (labels[:-1], labels[1:], ink[:-1], ink[1:]),
    ):
        m = a != b
        la, lb = a[m], b[m]
        k = ia[m] | ib[m]
        np.add.at(cont, (la, lb), 1)
        np.add.at(inky, (la[k], lb[k]), 1)
    return cont + cont.T, inky + inky.T


def _centroids(labels: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean row and column per label (NaN for an empty label)."""
    cnt = np.bincount(labels.ravel(), minlength=n).astype(float)
    rows = np.bincount(labels.ravel(), np.repeat(np.arange(labels.shape[0]), labels.shape[1]), n)
    cols = np.bincount(labels.ravel(), np.tile(np.arange(labels.shape[1]), labels.shape[0]), n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return rows / cnt, cols / cnt


def _relabel(labels: np.ndarray, parent: np.ndarray) -> np.ndarray:
    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    roots = np.array([find(i) for i in range(len(parent))])
    return roots[labels]


# Mean colours (Lab ΔE) further apart than this are two regions even across a neck.
_NECK_DE = 15.0


def _merge_necks(labels: np.ndarray, ink: np.ndarray, s: int, lab_big: np.ndarray) -> np.ndarray:
    """Join neighbours whose shared border is mostly ink-free and whose mean colours agree:
    one region cut by a neck (a skin region and a hair region meeting at a gap in the
    line are not one)."""
    n = int(labels.max()) + 1
    cont, inky = _adjacency(labels, ink, n)
    free = ~ink
    cnt = np.maximum(np.bincount(labels[free], minlength=n), 1).astype(float)
    mean = np.stack([np.bincount(labels[free], lab_big[..., c][free], n) / cnt for c in range(3)], 1)
    de = np.linalg.norm(mean[:, None, :] - mean[None, :, :], axis=2)
    parent = np.arange(n)
    a_idx, b_idx = np.nonzero(np.triu(cont, 1))
    for a, b in zip(a_idx, b_idx, strict=True):
        free = cont[a, b] - inky[a, b]
        if free >= 3 * s and free > 0.5 * cont[a, b] and de[a, b] < _NECK_DE:
            ra, rb = a, b
            while parent[ra] != ra:
                ra = parent[ra]
            while parent[rb] != rb:
                rb = parent[rb]
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    return _relabel(labels, parent)


# --------------------------------------------------------------------------------------------
# Hair or not hair


def _classify(labels, ink, bg_alpha, lab_big, face_rc, s, name, pick_hair=True):
    """Hair labels (bool per label), the face labels, and whether the frame is line art."""
    n = int(labels.max()) + 1
    area = np.bincount(labels.ravel(), minlength=n).astype(float)
    free = ~ink
    cnt = np.bincount(labels[free], minlength=n).astype(float)
    colour = np.zeros((n, 3))
    for c in range(3):
        # Median fill colour per region (ink-free pixels), robust to a shadow band.
        vals = ndi.median(lab_big[..., c][free], labels[free], np.arange(n))
        colour[:, c] = np.nan_to_num(np.asarray(vals, float))
    border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    on_border = np.bincount(border, minlength=n).astype(float)
    transparent = np.bincount(labels[bg_alpha], minlength=n).astype(float) if bg_alpha.any() else np.zeros(n)
    background = int(np.argmax(on_border + transparent * 10))
    paper = colour[background]
    cont, inky = _adjacency(labels, ink, n)
    perim = cont.sum(axis=1).astype(float)

    not_hair = np.zeros(n, bool)
    not_hair[0] = True  # unused label
    not_hair[area == 0] = True
    not_hair[background] = True
    not_hair |= transparent > 0.5 * np.maximum(area, 1)
    paper_like = _hue_de(colour, paper) < 6.0
    paper_like &= np.abs(colour[:, 0] - paper[0]) < 8.0
    # Paper reaching the frame border elsewhere (split off by hair running off the frame)
    # is background too; a lock running off the frame touches it only across its width.
    not_hair |= paper_like & (on_border > 0.25 * np.maximum(perim, 1)) & (cnt > 0.3 * area)

    face = np.zeros(n, bool)
    if face_rc is not None:
        f = int(labels[face_rc])
        if f == background or not_hair[f]:
            raise HairfitError(f"{name}: the face click is on the background, not on skin")
        face[f] = True
    line_art = False
    if face.any():
        line_art = bool(_hue_de(colour[face][0], paper) < 5.0 and abs(colour[face][0][0] - paper[0]) < 6)
    else:
        cand = ~not_hair
        if cand.any():
            big = np.argmax(np.where(cand, area, -1))
            line_art = bool(paper_like[big])
    ref = None
    if not line_art:
        # The hair colour: the largest region beside the face not of the face's colour
        # (else the largest region), before skin is told from it: pale hair is near skin.
        cand = ~not_hair & ~face
        if face.any():
            skin = colour[face][0]
            cand &= np.linalg.norm(colour - skin, axis=1) > 3.0
            touch = cont[:, face].sum(axis=1) > 0
            if (cand & touch).any():
                cand &= touch
        if cand.any():
            ref = colour[int(np.argmax(np.where(cand, area, -1)))]
        if face.any():
            d_skin = np.linalg.norm(colour - skin, axis=1)
            d_hair = np.linalg.norm(colour - ref, axis=1) if ref is not None else np.inf
            face |= (d_skin < 12.0) & (d_skin < d_hair) & ~not_hair
    # What the face encloses (eyes, mouth): regions whose neighbours are all face.
    for _ in range(2):
        if not face.any():
            break
        fshare = cont[:, face].sum(axis=1) / np.maximum(perim, 1)
        face |= (fshare > 0.85) & ~not_hair
    if face.any() and line_art:
        # The neck: under the face, about its middle.
        f = int(labels[face_rc])
        fy, fx = np.nonzero(labels[:: 2, :: 2] == f)
        fy, fx = fy * 2, fx * 2
        fx0, fx1, fyb = np.percentile(fx, 10), np.percentile(fx, 90), np.percentile(fy, 97)
        cy, cx = _centroids(labels, n)
        rows = np.broadcast_to(np.arange(labels.shape[0])[:, None], labels.shape)
        top = np.full(n, labels.shape[0], np.int64)
        np.minimum.at(top, labels.ravel(), rows.ravel())
        mid = 0.5 * (fx0 + fx1)
        neck = (
            (cont[:, f] > 0)
            & (np.asarray(cy) > fyb)
            & (np.abs(np.asarray(cx) - mid) < 0.3 * (fx1 - fx0))
            & (np.asarray(top) > fyb - 0.45 * (fyb - np.percentile(fy, 3)))
        )
        face |= neck & ~not_hair
    hair = ~not_hair & ~face
    if ref is not None and hair.any() and pick_hair:
        tol = float(np.clip(0.8 * _hue_de(ref, paper), 10.0, 25.0))
        hair &= _hue_de(colour, ref) < tol
    return hair, face, background, area, cont, colour, line_art


def _circularity(mask: np.ndarray) -> float:
    """4π area / perimeter² of a mask's largest outer contour (1 for a disc, about 0.85 for
    a 2:1 ellipse, under 0.6 for a tapered or jagged lock)."""
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return 0.0
    c = max(cs, key=cv2.contourArea)
    per = cv2.arcLength(c, True)
    return float(4 * np.pi * cv2.contourArea(c) / max(per * per, 1e-9))


# A region smaller than this share of the frame is a sliver (between doubled strokes, at
# a crowded junction), not a lock: it joins its neighbour.
_MIN_LOCK_SHARE = 0.0012

# Net junction votes below this do not make a face piece a lock (they are noisy).
_FACE_PIECE_MARGIN = 0.15


def _guess_face(labels, ink, bg_alpha, lab_big, s, name):
    """A pixel on the face when no click is given (None where none is found): in colour,
    the largest region outside the hair's colour family, the family being the one with the
    most regions (a hairstyle is many locks of one colour, a face one region); in line
    art, the largest round region."""
    cand, _face, background, area, cont, colour, line_art = _classify(
        labels, ink, bg_alpha, lab_big, None, s, name, pick_hair=False
    )
    ids = [int(i) for i in np.nonzero(cand)[0] if area[i] >= 25 * s * s]
    if len(ids) < 2:
        return None
    if line_art:
        big = sorted(ids, key=lambda i: -area[i])[:4]
        round_ = [i for i in big if _circularity(labels == i) > 0.5]
        if not round_:
            return None
        f = round_[0]
    else:
        tol = 12.0
        fam = {i: [j for j in ids if _hue_de(colour[i], colour[j]) < tol] for i in ids}
        hair_ref = max(ids, key=lambda i: (len(fam[i]), sum(area[j] for j in fam[i])))
        others = [i for i in ids if i not in fam[hair_ref]]
        if not others:
            return None
        f = max(others, key=lambda i: area[i])
    d = cv2.distanceTransform((labels == f).astype(np.uint8), cv2.DIST_L2, 3)
    r, c = np.unravel_index(int(np.argmax(d)), d.shape)
    return (int(r), int(c))


def _drop_face_pieces(labels, hair_ids, relevant, votes, face_rc, background, cap, face_ids, cont):
    """In line art, the parts of the face seen between locks (white like the hair): inside
    the ellipse of the face's outline and behind every hair region they touch; the neck
    (under the face); eyes half under a bang (small and round)."""
    f = int(labels[face_rc])
    fm = (labels == f).astype(np.uint8)
    face_area = float(fm.sum())
    # The face's ellipse from where its outline meets the paper, if that is most of its
    # outline, else from its convex hull (locks lie over its sides).
    edge = cv2.dilate(fm, np.ones((3, 3), np.uint8)) > 0
    pts = np.argwhere(edge & (labels == background))[:, ::-1].astype(np.float32)
    hull = cv2.convexHull(cv2.findNonZero(fm)).reshape(-1, 2).astype(np.float32)
    if len(pts) < 0.5 * cv2.arcLength(hull.reshape(-1, 1, 2), True):
        pts = hull
    (ex, ey), (ea, eb), ang = cv2.fitEllipse(pts)
    ell = np.zeros(labels.shape, np.uint8)
    cv2.ellipse(ell, (int(ex), int(ey)), (int(0.5 * ea), int(0.5 * eb)), ang, 0, 360, 1, -1)
    ell = ell.astype(bool)
    cont_cap = np.zeros(int(labels.max()) + 1, np.int64)
    if cap is not None:
        capm = cv2.dilate((labels == cap).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        cont_cap = np.bincount(labels[capm], minlength=len(cont_cap))
    net: dict = {}
    for (a, b), v in votes.items():
        net[(a, b)] = net.get((a, b), 0.0) + v
        net[(b, a)] = net.get((b, a), 0.0) - v
    for i in list(hair_ids):
        if i == cap:
            continue
        m = labels == i
        n_px = float(m.sum())
        yy, xx = np.nonzero(m)
        # The neck: mostly in the strip under the face, off the cap.
        in_strip = (np.abs(xx - ex) < 0.35 * ea) & (yy > ey + 0.35 * eb)
        neck = in_strip.mean() > 0.6 and cont_cap[i] == 0
        # An eye half under a bang: a small, round region inside the face.
        eye = (
            (m & ell).sum() >= 0.8 * n_px
            and n_px < 0.08 * face_area
            and _circularity(m) > 0.8
            and cont_cap[i] == 0
            and cont[i, background] == 0
        )
        if neck or eye:
            hair_ids.remove(i)
            relevant[i] = False
            continue
        inside = (m & ell).sum() >= 0.6 * n_px
        # Or paper seen between locks beside the face: shut in by face and hair alone.
        pocket = (
            cont[i, face_ids].sum() > 0
            and cont[i, background] == 0
            and cont_cap[i] == 0
            and n_px < 0.05 * face_area
        )
        if not (inside or pocket):
            continue
        behind = [b for (a, b), v in net.items() if a == i and v > _FACE_PIECE_MARGIN and relevant[b]]
        if behind:
            continue  # something hair is behind it: a lock
        if cap is not None and cont_cap[i] > 0 and net.get((cap, i), 0.0) <= _FACE_PIECE_MARGIN:
            continue  # hangs from the cap, not shown to be under it: a bang
        hair_ids.remove(i)
        relevant[i] = False


# --------------------------------------------------------------------------------------------
# Joining the two pieces of a lock crossed by a nearer one


def _joins(labels, hair_ids, kept, cont, s):
    """Pairs (a, b) of pieces that continue each other across nearer regions: a lock in
    three pieces joins twice (each piece at most once per end, so twice in all)."""
    by, bx, ba, bb = boundary_points(labels)
    near_of: dict = {}
    for (a, b) in kept:
        near_of.setdefault(b, set()).add(a)  # b is behind a
    cands = []
    ids = list(hair_ids)
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            if cont[a, b] > 0:
                continue
            over = near_of.get(a, set()) & near_of.get(b, set())
            for c in over:
                score = _continuation(labels, by, bx, ba, bb, a, b, c, over, s)
                if score is not None:
                    cands.append((score, a, b))
    cands.sort(reverse=True)
    uses: dict = {}
    out, parent = [], {i: i for i in ids}

    def find(x):
        while parent[x] != x:
            x = parent[x]
        return x

    for _score, a, b in cands:
        if uses.get(a, 0) >= 2 or uses.get(b, 0) >= 2 or find(a) == find(b):
            continue
        uses[a] = uses.get(a, 0) + 1
        uses[b] = uses.get(b, 0) + 1
        parent[find(b)] = find(a)
        out.append((a, b))
    return out


def _shape(labels, lab):
    """Centroid, unit axis, length along it and mean width of a piece (PCA of its pixels)."""
    yy, xx = np.nonzero(labels == lab)
    if len(yy) < 10:
        return None
    pts = np.stack([xx, yy], 1).astype(float)
    c = pts.mean(0)
    q = pts - c
    w, v = np.linalg.eigh(q.T @ q / len(q))
    axis = v[:, 1]
    t = q @ axis
    length = float(np.ptp(t)) + 1.0
    return c, axis, length, len(pts) / length, pts


def _continuation(labels, by, bx, ba, bb, a, b, c, over, s):
    """How well piece b continues piece a across the nearer regions `over` (None: not)."""
    sa, sb = _shape(labels, a), _shape(labels, b)
    if sa is None or sb is None:
        return None
    (ca, ua, la, wa, pa), (cb, ub, lb, wb, pb) = sa, sb
    if max(wa, wb) > 2.2 * max(min(wa, wb), 1.0):
        return None  # unlike widths
    v = cb - ca
    dist = float(np.linalg.norm(v))
    if dist < 1.0:
        return None
    u = v / dist
    # Each elongated piece points at the other (a piece about as long as wide has no axis).
    cos = [abs(float(ax @ u)) for ax, ln, wd in ((ua, la, wa), (ub, lb, wb)) if ln > 1.5 * wd]
    if not cos or min(cos) < 0.8:
        return None
    # The gap between their nearest points is short and covered by the nearer regions.
    ka = pa[np.argmin(((pa - cb) ** 2).sum(1))]
    kb = pb[np.argmin(((pb - ka) ** 2).sum(1))]
    gap = kb - ka
    glen = float(np.linalg.norm(gap))
    if glen > 4.0 * max(wa, wb) + 10 * s:
        return None
    t = np.linspace(0.1, 0.9, 25)
    xs = np.clip((ka[0] + t * gap[0]).astype(int), 0, labels.shape[1] - 1)
    ys = np.clip((ka[1] + t * gap[1]).astype(int), 0, labels.shape[0] - 1)
    if glen > 2 * s and np.mean(np.isin(labels[ys, xs], list(over))) < 0.75:
        return None
    return float(np.mean(cos)) - 0.1 * glen / max(wa, wb)


# --------------------------------------------------------------------------------------------
# The whole thing


def segment_hairstyle(image, face: tuple[float, float] | None = None) -> Hairstyle2D:
    """Segment the drawn hair mass of a frame into its locks and cap.

    Args:
        image: a path, or an ``(H, W, 3|4)`` uint8 array (RGBA: transparent paper, either a
            line-art layer or a coloured figure on a transparent background).
        face: optional ``(x, y)`` pixel on the face, to tell skin (and the face's line-art
            region) from hair.

    Raises:
        HairfitError: unreadable image, `face` outside the frame or not on a face, or no
            hair found; the message names the file.
    """
    frame, name = _frame(image)
    rgb = frame.rgb
    h, w = rgb.shape[:2]
    if face is not None:
        fx, fy = float(face[0]), float(face[1])
        if not (0 <= fx < w and 0 <= fy < h):
            raise HairfitError(f"{name}: face point ({fx:g}, {fy:g}) is outside the {w}x{h} frame")
    labels, ink, s = _regions(rgb, frame.background)
    H, W = labels.shape
    lab_big = _lab(rgb)
    if s > 1:
        lab_big = cv2.resize(lab_big, (W, H), interpolation=cv2.INTER_NEAREST)
    labels = _merge_necks(labels, ink, s, lab_big)
    bg_alpha = frame.background
    if s > 1 and bg_alpha.any():
        bg_alpha = cv2.resize(bg_alpha.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0
    elif not bg_alpha.any():
        bg_alpha = np.zeros((H, W), bool)
    face_rc = None
    if face is not None:
        r, c = int(fy * s), int(fx * s)
        if ink[r, c]:
            d, idx = ndi.distance_transform_edt(ink, return_indices=True)
            r, c = int(idx[0][r, c]), int(idx[1][r, c])
        face_rc = (r, c)
    else:
        face_rc = _guess_face(labels, ink, bg_alpha, lab_big, s, name)
    hair, face_ids, background, area, cont, colour, line_art = _classify(
        labels, ink, bg_alpha, lab_big, face_rc, s, name
    )
    # Slivers (under a few px²) go to the hair neighbour they share most border with.
    min_area = max(25.0, _MIN_LOCK_SHARE * h * w) * s * s
    for i in np.nonzero(hair & (area < min_area))[0]:
        nb = np.where(hair, cont[i], 0)
        nb[i] = 0
        if nb.max() > 0:
            labels[labels == i] = int(np.argmax(nb))
            hair[i] = False
    # Small non-hair pockets shut in by hair alone (an ink blot, a gap between strands).
    n = len(hair)
    perim = cont.sum(axis=1)
    for i in np.nonzero(~hair & (area < 4 * min_area) & (area > 0))[0]:
        if i == background or face_ids[i]:
            continue
        hshare = cont[i, hair].sum() / max(perim[i], 1)
        if hshare > 0.95:
            labels[labels == i] = int(np.argmax(np.where(hair, cont[i], 0)))
    hair_ids = [int(i) for i in np.nonzero(hair)[0] if (labels == i).any()]
    if not hair_ids:
        raise HairfitError(f"{name}: no hair found (no region of the hair's colour enclosed by line art)")
    area = np.bincount(labels.ravel(), minlength=n).astype(float)
    cont, _ = _adjacency(labels, ink, n)
    on_border = np.bincount(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]), minlength=n)
    relevant = np.zeros(n, bool)
    relevant[hair_ids] = True
    votes = _votes(labels, relevant, s)
    # The cap: the largest hair region the face meets above its click (else the largest).
    cap = None
    if face_rc is not None:
        yy = _centroids(labels, n)[0][hair_ids]
        touching = [i for i, cy in zip(hair_ids, yy, strict=True) if cy < face_rc[0]]
        if touching:
            cap = max(touching, key=lambda i: area[i])
    elif len(hair_ids) > 1:
        cap = max(hair_ids, key=lambda i: area[i])

    if face_rc is not None:
        # Eyes and other face parts half covered by a bang: mostly bordered by the face,
        # small beside it, touching neither the cap nor the background (a lock reaches one).
        face_area = area[face_ids].sum()
        perim = cont.sum(axis=1)
        for i in list(hair_ids):
            if i == cap or cont[i, background] > 0 or (cap is not None and cont[i, cap] > 0):
                continue
            fshare = cont[i, face_ids].sum() / max(perim[i], 1)
            if fshare > 0.3 and area[i] < 0.12 * face_area:
                hair_ids.remove(i)
                relevant[i] = False
        # Paper between a lock and the neck, shut in by the frame border: it runs along
        # the face or neck and off the frame, but never reaches the cap (in colour, the
        # colour already tells paper from hair).
        for i in list(hair_ids) if line_art else []:
            if i == cap or (cap is not None and cont[i, cap] > 0) or on_border[i] == 0:
                continue
            if cont[i, background] > 0:
                continue  # reaches the paper outside: a lock's outline parts them
            if cont[i, face_ids].sum() > 0.2 * max(perim[i], 1):
                hair_ids.remove(i)
                relevant[i] = False
        if line_art:
            _drop_face_pieces(labels, hair_ids, relevant, votes, face_rc, background, cap, face_ids, cont)
        # The hair is one mass on the head: keep what reaches the cap or the face through
        # hair (arms and legs drawn in line art touch neither).
        f_click = int(labels[face_rc])
        reach = {i for i in hair_ids if i == cap or cont[i, f_click] > 0}
        todo = list(reach)
        while todo:
            u = todo.pop()
            for v in hair_ids:
                if v not in reach and cont[u, v] > 0:
                    reach.add(v)
                    todo.append(v)
        for i in [i for i in hair_ids if i not in reach]:
            hair_ids.remove(i)
            relevant[i] = False
        votes = {k: v for k, v in votes.items() if relevant[k[0]] and relevant[k[1]]}

    def tie(i):
        return (0 if i == cap else 1, -area[i])

    _order, kept = order_from_votes(hair_ids, votes, tie)
    joins = _joins(labels, [i for i in hair_ids if i != cap], kept, cont, s)
    pieces = {i: [i] for i in hair_ids}
    into = {i: i for i in hair_ids}
    for a, b in joins:
        while into[a] != a:
            a = into[a]
        while into[b] != b:
            b = into[b]
        if a == b:
            continue
        into[b] = a
        pieces[a].extend(pieces.pop(b))
        labels[labels == b] = a
        votes = {((a if x == b else x), (a if y == b else y)): v for (x, y), v in votes.items()}
    votes = {k: v for k, v in votes.items() if k[0] != k[1]}
    lock_ids = list(pieces)
    order, kept = order_from_votes(lock_ids, votes, tie)
    depth = {lab: d for d, lab in enumerate(order)}

    # Down to the frame's pixels.
    small = labels[s // 2 :: s, s // 2 :: s][:h, :w]
    new_label = {lab: depth[lab] + 1 for lab in lock_ids}
    lut = np.zeros(n, np.int64)
    for lab, v in new_label.items():
        lut[lab] = v
    out = lut[small]
    dtype = np.uint8 if len(lock_ids) <= 255 else np.uint16
    out = out.astype(dtype)
    if face is not None:
        centre = np.array([fx, fy])
    else:
        yy, xx = np.nonzero(out > 0)
        centre = np.array([xx.mean(), yy.min() + 0.3 * (yy.max() - yy.min())])
    regions = []
    for lab in sorted(lock_ids, key=lambda v: new_label[v]):
        m = out == new_label[lab]
        if not m.any():
            continue
        kind = "cap" if lab == cap else "lock"
        regions.append(_describe(m, new_label[lab], kind, depth[lab], centre, len(pieces[lab])))
    nearer = [(new_label[a], new_label[b]) for (a, b) in kept]
    face_xy = (fx, fy) if face is not None else None
    return Hairstyle2D(labels=out, regions=regions, size=(h, w), nearer=nearer, face=face_xy)


# How much a convexity vote counts against a T-junction vote, for a pair that has no
# T-junction vote (on generated frames convexity misleads beside thin slivers).
C_WEIGHT = 0.5


def _votes(labels, relevant, s):
    votes = junction_votes(labels, 5.0 * s, relevant)
    seen = {frozenset(k) for k in votes}
    for k, v in convexity_votes(labels, relevant, 3.0 * s).items():
        if frozenset(k) not in seen:
            votes[k] = votes.get(k, 0.0) + C_WEIGHT * v
    return votes


# Skeleton ends nearer the root than this many times the lock's largest inscribed radius
# are corners of its blunt root end.
_ROOT_CORNER_WIDTHS = 1.0


def _describe(mask, label, kind, depth, centre, n_pieces) -> Region:
    """Root, tips and children of one region from its skeleton."""
    whole = mask
    if n_pieces > 1:
        # Bridge the pieces (their convex hull) so that one skeleton runs through.
        pts = cv2.findNonZero(mask.astype(np.uint8))
        hull = cv2.convexHull(pts)
        whole = np.zeros(mask.shape, np.uint8)
        cv2.fillConvexPoly(whole, hull, 1)
        whole = whole.astype(bool)
        n_c, comp = cv2.connectedComponents(mask.astype(np.uint8))
        if n_c > 2:
            bridge = np.zeros(mask.shape, np.uint8)
            cents = [np.argwhere(comp == i).mean(0)[::-1] for i in range(1, n_c)]
            for i in range(len(cents) - 1):
                width = max(2, int(np.sqrt(mask.sum() / max(n_c, 1)) * 0.3))
                cv2.line(bridge, tuple(int(v) for v in cents[i]), tuple(int(v) for v in cents[i + 1]), 1, width)
            whole = mask | bridge.astype(bool)
    yy, xx = np.nonzero(mask)
    k = int(np.argmin((xx + 0.5 - centre[0]) ** 2 + (yy + 0.5 - centre[1]) ** 2))
    root = (float(xx[k]) + 0.5, float(yy[k]) + 0.5)
    if kind == "cap":
        return Region(label, kind, mask, depth, 0, root, [], n_pieces)
    try:
        t = target_from_mask(whole, root=root, name="segment")
        # A blunt root end forks the skeleton at its corners: ends within a lock's width
        # of the root are those corners, not tips.
        width = float(ndi.distance_transform_edt(whole).max())
        tips = [
            (float(x), float(y))
            for x, y in t.tips
            if np.hypot(x - root[0], y - root[1]) > _ROOT_CORNER_WIDTHS * width
        ]
        children = max(1, len(tips)) if len(t.tips) else int(t.children)
    except HairfitError:
        tips, children = [], 1
    return Region(label, kind, mask, depth, children, root, tips, n_pieces)


# --------------------------------------------------------------------------------------------
# Output


_PALETTE = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48],
     [145, 30, 180], [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212],
     [0, 128, 128], [220, 190, 255], [170, 110, 40], [128, 0, 0], [170, 255, 195],
     [128, 128, 0], [0, 0, 128]], np.uint8,
)


def write_labels(path: str | os.PathLike, hairstyle: Hairstyle2D) -> Path:
    """Write the label image as a PNG (8-bit, 16-bit above 255 regions), atomically."""
    p = Path(path)
    labels = hairstyle.labels
    arr = labels.astype(np.uint16) if labels.max() > 255 else labels.astype(np.uint8)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".png", dir=p.parent if str(p.parent) else ".")
    os.close(fd)
    try:
        if not cv2.imwrite(tmp, arr):
            raise HairfitError(f"{p}: could not write the label image")
        os.replace(tmp, p)
    except OSError as error:
        raise HairfitError(f"{p}: could not write the label image ({error})") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return p


def draw_overlay(rgb: np.ndarray, hairstyle: Hairstyle2D) -> np.ndarray:
    """Every region in its own colour over the drawing, its depth number at its root."""
    rgb = np.asarray(rgb)
    if rgb.ndim == 3 and rgb.shape[2] == 4:
        a = rgb[..., 3:].astype(np.float32) / 255.0
        rgb = np.round(rgb[..., :3] * a + 255.0 * (1 - a)).astype(np.uint8)
    out = rgb.astype(np.float32).copy()
    for r in hairstyle.regions:
        col = _PALETTE[(r.label - 1) % len(_PALETTE)].astype(np.float32)
        out[r.mask] = 0.45 * out[r.mask] + 0.55 * col
    out = np.clip(out, 0, 255).astype(np.uint8)
    scale = max(0.35, min(rgb.shape[:2]) / 800.0)
    for r in hairstyle.regions:
        x, y = int(r.root[0]), int(r.root[1])
        text = ("c" if r.kind == "cap" else "") + str(r.depth)
        cv2.putText(out, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
        for t in r.tips:
            cv2.circle(out, (int(t[0]), int(t[1])), 2, (255, 255, 255), -1)
    return out
