"""Hair or not hair among a frame's regions (`hairstyle.md`, "Segmenting one colour into locks": hair vs not hair)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage as ndi

from fit.errors import HairfitError
from fit.extraction.ink import _adjacency, _centroids, _hue_de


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
    transparent = (
        np.bincount(labels[bg_alpha], minlength=n).astype(float) if bg_alpha.any() else np.zeros(n)
    )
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
        line_art = bool(
            _hue_de(colour[face][0], paper) < 5.0 and abs(colour[face][0][0] - paper[0]) < 6
        )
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
        fy, fx = np.nonzero(labels[::2, ::2] == f)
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
        hair &= (_hue_de(colour, ref) < tol) | _shade_of(colour, ref)
    return hair, face, background, area, cont, colour, line_art


def _shade_of(colour: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per Lab colour, whether it is a shadow tone of the saturated colour `ref`: its hue
    angle, darker, its chroma shrunk with it (a multiplied shade of a strong green leaves
    `_hue_de`'s reach while its hue stays put)."""
    c_ref = float(np.hypot(ref[1], ref[2]))
    if c_ref < _SHADE_MIN_CHROMA:
        return np.zeros(len(colour), bool)
    c = np.hypot(colour[:, 1], colour[:, 2])
    turn = np.abs(np.angle(np.exp(1j * (np.arctan2(colour[:, 2], colour[:, 1])
                                        - np.arctan2(ref[2], ref[1])))))  # fmt: skip
    dark = ref[0] - colour[:, 0]
    return (
        (turn < np.radians(10.0))
        & (dark > -2.0)
        & (dark < 45.0)
        & (c > 0.4 * c_ref)
        & (c < 1.1 * c_ref)
    )


# The least chroma of a hair colour whose shades are told by their hue (`_shade_of`).
_SHADE_MIN_CHROMA = 20.0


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


def necks(labels, cont, face, hair_ids, background) -> list[int]:
    """The regions told from hair already (skin or paper) that meet the face region
    `face` and lie under it: the neck (in line art the paper between its lines, often
    cut in two by the frame's border or a lock)."""
    rows = np.nonzero(labels[::2] == face)[0] * 2
    below = rows.max() - 0.15 * (rows.max() - rows.min())
    cy, _cx = _centroids(labels, len(cont))
    hair_now = set(hair_ids)
    return [
        int(j)
        for j in np.nonzero(cont[face])[0]
        if j not in hair_now and j != background and j != face and cy[j] > below
    ]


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
    # The neck already told from hair (`_classify`): a region across its side line that
    # also meets paper along a fifth of its border (its own outline, its tips) is not the
    # neck, though it lies in the strip under the face: a back lock behind the neck.
    known_necks = necks(labels, cont, f, hair_ids, background)
    paper = np.ones(len(cont), bool)
    paper[list(hair_ids)] = False
    paper[face_ids] = False
    paper[known_necks] = False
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
        own_line = cont[i, paper].sum() > 0.2 * cont[i].sum()
        beside_neck = cont[i, known_necks].sum() > 0 and own_line
        neck = neck and not beside_neck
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
        behind = [
            b for (a, b), v in net.items() if a == i and v > _FACE_PIECE_MARGIN and relevant[b]
        ]
        if behind:
            continue  # something hair is behind it: a lock
        if cap is not None and cont_cap[i] > 0:
            continue  # hangs from the cap: a bang (junction votes with the cap are unsure)
        hair_ids.remove(i)
        relevant[i] = False
