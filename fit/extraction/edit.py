"""Hand edits of a segmented hairstyle: merge two locks, split one along a line, set a lock's
children (hairstyle.md, "Segmenting one colour into locks"; the studio's drawn-frame panel).

Each edit returns a new `Hairstyle2D` whose labels are renumbered so that, as the
segmentation makes them, label = depth + 1 (0 = not hair) and depths stay distinct. Edits
are plain dicts (`{"op": "merge", "a": 3, "b": 5}`, `{"op": "split", "label": 4, "line":
[[x0, y0], [x1, y1]]}`, `{"op": "children", "label": 2, "children": 3}`) so that a list of
them can be saved and replayed on a fresh segmentation (`apply_edits`).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from fit.errors import HairfitError
from fit.extraction.segment import Hairstyle2D, Region, describe_region, head_centre

MAX_CHILDREN = 8


def _region(hs: Hairstyle2D, label: int) -> Region:
    for r in hs.regions:
        if r.label == int(label):
            return r
    raise HairfitError(f"there is no region {label} (labels: {[r.label for r in hs.regions]})")


def _rebuild(
    hs: Hairstyle2D, parts: list[tuple[np.ndarray, str, float, int, Region | None]]
) -> Hairstyle2D:
    """Regions from `(mask, kind, depth key, pieces, unchanged region or None)`, far first;
    the depth edges carried over from `hs`."""
    order = sorted(range(len(parts)), key=lambda i: (parts[i][2], -int(parts[i][0].sum())))
    labels = np.zeros(hs.size, np.uint8 if len(parts) <= 255 else np.uint16)
    for new, i in enumerate(order, start=1):
        labels[parts[i][0]] = new
    cap = next((p[0] for p in parts if p[1] == "cap"), None)
    centre = head_centre(labels > 0, cap, hs.face)
    regions = []
    for new, i in enumerate(order, start=1):
        mask, kind, _, pieces, same = parts[i]
        if same is not None:
            regions.append(dataclasses.replace(same, label=new, depth=new - 1))
        else:
            regions.append(describe_region(mask, new, kind, new - 1, centre, pieces, cap))
    out = Hairstyle2D(labels=labels, regions=regions, size=hs.size, face=hs.face)
    return dataclasses.replace(out, nearer=_carried(hs, out))


def merge_regions(hs: Hairstyle2D, a: int, b: int) -> Hairstyle2D:
    """One lock from regions `a` and `b` (its depth the larger one's; a cap stays a cap)."""
    ra, rb = _region(hs, a), _region(hs, b)
    if ra.label == rb.label:
        raise HairfitError(f"cannot merge region {a} with itself")
    big = ra if ra.area >= rb.area else rb
    kind = "cap" if "cap" in (ra.kind, rb.kind) else "lock"
    parts = [(r.mask, r.kind, float(r.depth), r.pieces, r) for r in hs.regions
             if r.label not in (ra.label, rb.label)]  # fmt: skip
    parts.append((ra.mask | rb.mask, kind, float(big.depth), ra.pieces + rb.pieces, None))
    return _rebuild(hs, parts)


def split_region(hs: Hairstyle2D, label: int, line) -> Hairstyle2D:
    """Cut region `label` in two along the segment `line = [[x0, y0], [x1, y1]]` (pixels).

    The line is drawn 3 px wide across the region; the two largest pieces left become two
    regions and the cut's own pixels go to the nearer piece. Both keep the old depth, the
    larger one behind.
    """
    r = _region(hs, label)
    (x0, y0), (x1, y1) = (tuple(float(v) for v in p) for p in line)
    cut = np.zeros(hs.size, np.uint8)
    cv2.line(cut, (round(x0), round(y0)), (round(x1), round(y1)), 1, 3)
    rest = r.mask & ~cut.astype(bool)
    n, comp = cv2.connectedComponents(rest.astype(np.uint8), connectivity=4)
    sizes = np.bincount(comp[rest], minlength=n)
    sizes[0] = 0
    if n < 3 or np.sort(sizes)[-2] < 10:
        raise HairfitError(
            f"the line ({x0:.0f}, {y0:.0f})–({x1:.0f}, {y1:.0f}) does not cut region {label} in two: "
            "draw it across the lock, from outside one edge to outside the other"
        )
    first, second = np.argsort(sizes)[::-1][:2]
    seeds = np.zeros(hs.size, np.int32)
    seeds[comp == first], seeds[comp == second] = 1, 2
    # Everything else of the region (the cut, small crumbs) goes to the nearer piece.
    dist = [cv2.distanceTransform((seeds != k).astype(np.uint8), cv2.DIST_L2, 3) for k in (1, 2)]
    one = r.mask & (dist[0] <= dist[1])
    two = r.mask & ~one
    parts = [
        (q.mask, q.kind, float(q.depth), q.pieces, q) for q in hs.regions if q.label != r.label
    ]
    parts += [(one, r.kind, r.depth - 0.25, 1, None), (two, "lock", r.depth + 0.25, 1, None)]
    if one.sum() < two.sum():
        parts[-2], parts[-1] = (
            (two, r.kind, r.depth - 0.25, 1, None),
            (one, "lock", r.depth + 0.25, 1, None),
        )
    return _rebuild(hs, parts)


def _carried(old: Hairstyle2D, new: Hairstyle2D) -> list[tuple[int, int]]:
    """`old.nearer` in `new`'s labels (each old label → the new label covering most of it)."""
    to_new = {r.label: int(np.bincount(new.labels[r.mask].ravel()).argmax()) for r in old.regions}
    out: list[tuple[int, int]] = []
    for a, b in old.nearer:
        na, nb = to_new.get(a, 0), to_new.get(b, 0)
        if na and nb and na != nb and (na, nb) not in out:
            out.append((na, nb))
    return out


def set_children(hs: Hairstyle2D, label: int, children: int) -> Hairstyle2D:
    """Region `label` with `children` children (1 = unsplit)."""
    r = _region(hs, label)
    if r.kind == "cap":
        raise HairfitError(f"region {label} is the cap: it has no children")
    if not 1 <= int(children) <= MAX_CHILDREN:
        raise HairfitError(f"children must be 1 to {MAX_CHILDREN}, got {children}")
    regions = [dataclasses.replace(q, children=int(children)) if q is r else q for q in hs.regions]
    return dataclasses.replace(hs, regions=regions)


def apply_edit(hs: Hairstyle2D, edit: dict) -> Hairstyle2D:
    """One edit dict (see the module docstring) applied to `hs`."""
    op = edit.get("op")
    try:
        if op == "merge":
            return merge_regions(hs, int(edit["a"]), int(edit["b"]))
        if op == "split":
            return split_region(hs, int(edit["label"]), edit["line"])
        if op == "children":
            return set_children(hs, int(edit["label"]), int(edit["children"]))
    except (KeyError, TypeError, ValueError) as e:
        raise HairfitError(f"malformed {op} edit {edit!r}: {e}") from None
    raise HairfitError(f"unknown edit {op!r} (merge, split or children)")


def apply_edits(hs: Hairstyle2D, edits) -> Hairstyle2D:
    """`edits` applied in order."""
    for e in edits:
        hs = apply_edit(hs, e)
    return hs
