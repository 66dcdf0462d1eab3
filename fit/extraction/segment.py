"""Drawn hair mass -> its locks and cap, with depth order (`hairstyle.md`, "Segmenting one colour into locks")."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage as ndi

from fit.errors import HairfitError
from fit.extraction.depth import convexity_votes, junction_votes, order_from_votes
from fit.extraction.frame import Frame, load_frame
from fit.extraction.hair import _MIN_LOCK_SHARE, _classify, _drop_face_pieces, _guess_face
from fit.extraction.ink import _adjacency, _centroids, _lab, _merge_necks, _regions
from fit.extraction.pieces import _joins
from fit.extraction.target import target_from_mask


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
    """Frame (RGB on white, transparent background) and the name used in messages.

    Of a file's or array's transparency only a painted figure's surroundings are background:
    a line layer on transparent paper is thin lines enclosing transparent areas, and its
    paper is no background.
    """
    frame = load_frame(image)
    name = frame.path or "frame"
    bg = np.zeros(frame.rgb.shape[:2], bool)
    if frame.background.any():
        opaque = ~frame.background
        filled = ndi.binary_fill_holes(opaque)
        if opaque.sum() > 0.5 * max(int(filled.sum()), 1):
            bg = frame.background
    return Frame(rgb=frame.rgb, background=bg, path=frame.path), name


# --------------------------------------------------------------------------------------------
# The whole thing


def segment_hairstyle(image, face: tuple[float, float] | None = None) -> Hairstyle2D:
    """Segment the drawn hair mass of a frame into its locks and cap.

    Regions are parted by ink only (`fit.extraction.ink`: dark ridges relative to the local
    fill, gaps closed, watershed from eroded cores, so ink belongs to a region too); hair is
    told from paper, face, eyes and neck (`fit.extraction.hair`); depth comes from
    T-junctions (`fit.extraction.depth`); two pieces of a lock cut by a nearer one are
    joined (`fit.extraction.pieces`); root, tips and children come from each lock's
    skeleton (`fit.extraction.target.target_from_mask`). `Hairstyle2D.region_at` answers "the region
    under this seed" for the single-lock path.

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
        bg_alpha = (
            cv2.resize(bg_alpha.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0
        )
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
        raise HairfitError(
            f"{name}: no hair found (no region of the hair's colour enclosed by line art)"
        )
    area = np.bincount(labels.ravel(), minlength=n).astype(float)
    cont, _ = _adjacency(labels, ink, n)
    on_border = np.bincount(
        np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]), minlength=n
    )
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
            _drop_face_pieces(
                labels, hair_ids, relevant, votes, face_rc, background, cap, face_ids, cont
            )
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

    if cap is not None and face_rc is not None:
        _back_or_front(labels, votes, hair_ids, cap, int(labels[face_rc]), s)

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
    cap_mask = out == new_label[cap] if cap in new_label else None
    centre = head_centre(out > 0, cap_mask, (fx, fy) if face is not None else None)
    regions = []
    for lab in sorted(lock_ids, key=lambda v: new_label[v]):
        m = out == new_label[lab]
        if not m.any():
            continue
        kind = "cap" if lab == cap else "lock"
        regions.append(
            describe_region(m, new_label[lab], kind, depth[lab], centre, len(pieces[lab]), cap_mask)
        )
    nearer = [(new_label[a], new_label[b]) for (a, b) in kept]
    face_xy = (fx, fy) if face is not None else None
    return Hairstyle2D(labels=out, regions=regions, size=(h, w), nearer=nearer, face=face_xy)


# How much a convexity vote counts against a T-junction vote, for a pair that has no
# T-junction vote (on generated frames convexity misleads beside thin slivers).
C_WEIGHT = 0.5


# Weight of the face's word on a lock against the cap (`_back_or_front`).
_FACE_HINT = 0.2


def _back_or_front(labels, votes, hair_ids, cap, face, s):
    """The face's word on a lock against the cap, added to their junction votes (alone
    where there are none): a lock the face covers is a back lock (behind the cap), one
    that covers the face hangs in front."""
    relevant = np.zeros(int(labels.max()) + 1, bool)
    relevant[hair_ids] = True
    relevant[face] = True
    fv = junction_votes(labels, 5.0 * s, relevant)
    for i in hair_ids:
        if i == cap:
            continue
        net = fv.get((face, i), 0.0) - fv.get((i, face), 0.0)
        if net > 0:
            votes[(cap, i)] = votes.get((cap, i), 0.0) + _FACE_HINT
        elif net < 0:
            votes[(i, cap)] = votes.get((i, cap), 0.0) + _FACE_HINT


def _votes(labels, relevant, s):
    votes = junction_votes(labels, 5.0 * s, relevant)
    seen = {frozenset(k) for k in votes}
    for k, v in convexity_votes(labels, relevant, 3.0 * s).items():
        if frozenset(k) not in seen:
            votes[k] = votes.get(k, 0.0) + C_WEIGHT * v
    return votes


# Skeleton ends nearer the root than this many times the lock's largest inscribed radius
# are corners of its blunt root end.
_ROOT_CORNER_WIDTHS = 2.0


def head_centre(hair: np.ndarray, cap_mask: np.ndarray | None, face) -> np.ndarray:
    """The head's centre in pixels: under the cap's middle (the skull), else the face click,
    else a third of the way down the hair mass."""
    if cap_mask is not None and cap_mask.any():
        yy, xx = np.nonzero(cap_mask)
        return np.array([xx.mean() + 0.5, yy.max() + 0.5])
    if face is not None:
        return np.array([float(face[0]), float(face[1])])
    yy, xx = np.nonzero(hair)
    return np.array([xx.mean(), yy.min() + 0.3 * (yy.max() - yy.min())])


def describe_region(mask, label, kind, depth, centre, n_pieces, cap_mask=None) -> Region:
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
                cv2.line(
                    bridge,
                    tuple(int(v) for v in cents[i]),
                    tuple(int(v) for v in cents[i + 1]),
                    1,
                    width,
                )
            whole = mask | bridge.astype(bool)
    yy, xx = np.nonzero(mask)
    # The root: where the lock meets the cap (the middle of their shared border), else
    # its point nearest the head's centre (it leaves under another lock toward the head).
    touch = None
    if cap_mask is not None and kind != "cap":
        near_cap = cv2.dilate(cap_mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        touch = np.argwhere(mask & near_cap)
    if touch is not None and len(touch) >= 3:
        mid = touch.mean(0)
        k = int(np.argmin(((touch - mid) ** 2).sum(1)))
        root = (float(touch[k][1]) + 0.5, float(touch[k][0]) + 0.5)
    else:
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
    [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
        [0, 128, 128],
        [220, 190, 255],
        [170, 110, 40],
        [128, 0, 0],
        [170, 255, 195],
        [128, 128, 0],
        [0, 0, 128],
    ],
    np.uint8,
)


def write_labels(path: str | os.PathLike, hairstyle: Hairstyle2D) -> Path:
    """Write the label image as a PNG (8-bit, 16-bit above 255 regions), atomically."""
    p = Path(path)
    labels = hairstyle.labels
    arr = labels.astype(np.uint16) if labels.max() > 255 else labels.astype(np.uint8)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{p.name}.", suffix=".png", dir=p.parent if str(p.parent) else "."
    )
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
        cv2.putText(
            out, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA
        )
        for t in r.tips:
            cv2.circle(out, (int(t[0]), int(t[1])), 2, (255, 255, 255), -1)
    return out
