"""The joint loss of a hairstyle's bundles, minimised block by block (`fit.solving.hairstyle`).

The bundles' silhouettes are composited in the segmentation's depth order (the nearer one
owns the pixel): each bundle's visible part is scored against its region, the whole
against the hair. `region_target` is a lock's target in the first pass (the nearer
regions free); `joint_sweeps` then refits each bundle against its exact per-pixel target
with the others held (`joint_target`).
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from fit.scoring import iou
from fit.solving.head import bundle_mesh, paint_far_first

HIDDEN_GROW_PX = 2
"""How far (px) past a nearer region's edge a farther bundle is free (`hidden_by_nearer`)."""
JOINT_HAIR = 0.5
"""Weight of the hair-mass term against each bundle's visible-part term (`joint_target`)."""
JOINT_SWEEPS = 1
"""Gauss-Seidel sweeps on the joint loss after the first, block-by-block fit
(`joint_sweeps`); on the bench's 8 frames a second sweep gained lock IoU, lost hair IoU."""


def region_target(region, hidden=None):
    """The fit's target of a region: its visible mask, every piece of it (a lock cut in two
    by a nearer one), with the nearer hair over it `hidden` (free: neither for nor against).
    The guide's first guess follows the pieces bridged through the hair between them."""
    from fit.extraction.target import signed_distance, target_from_mask

    visible = np.asarray(region.mask, bool)
    if hidden is None or not hidden.any():
        return target_from_mask(visible, root=root_on(region))
    hidden = hidden & ~visible
    whole = visible
    if cv2.connectedComponents(visible.astype(np.uint8))[0] > 2:
        hull = np.zeros(visible.shape, np.uint8)
        cv2.fillConvexPoly(hull, cv2.convexHull(cv2.findNonZero(visible.astype(np.uint8))), 1)
        whole = visible | (hidden & hull.astype(bool))
    target = target_from_mask(whole, root=root_on(region))
    return replace(target, mask=visible, distance=signed_distance(visible), hidden=hidden)


def hidden_by_nearer(region, regions, grow: int = HIDDEN_GROW_PX) -> np.ndarray:
    """Where the regions nearer than `region` lie, grown by `grow` px (the line between
    them, drawn on the nearer one's edge, hides the far one too)."""
    nearer = np.zeros(np.asarray(region.mask).shape, np.uint8)
    for r in regions:
        if r.depth > region.depth:
            nearer |= np.asarray(r.mask, np.uint8)
    if grow > 0:
        nearer = cv2.dilate(nearer, np.ones((2 * grow + 1, 2 * grow + 1), np.uint8))
    return nearer.astype(bool)


def root_on(region) -> tuple[float, float]:
    """The region's root, moved onto its visible mask where it lies off it (a back lock's
    root hidden behind the face): the nearest visible pixel."""
    mask = np.asarray(region.mask, bool)
    rows, cols = np.nonzero(mask)
    x, y = region.root
    ix, iy = int(np.clip(x, 0, mask.shape[1] - 1)), int(np.clip(y, 0, mask.shape[0] - 1))
    if mask[iy, ix]:
        return float(x), float(y)
    k = int(np.argmin((cols + 0.5 - x) ** 2 + (rows + 0.5 - y) ** 2))
    return float(cols[k]) + 0.5, float(rows[k]) + 0.5


def cover(track, keyframe, camera) -> np.ndarray:
    """The pixels one bundle's keyframe covers (OpenGL's silhouette, the frame's size)."""
    return paint_far_first([bundle_mesh(track.bundle([keyframe]), keyframe)], camera)[0] > 0


def joint_sweeps(fitted, region_of, target_of, hs, camera, settings, sweeps, fit_iou):
    """Gauss-Seidel sweeps on the joint loss (`joint_target`), nearest bundle first, each
    refitted from its keyframe through the last stage with the others held. `region_of`,
    `target_of`: each bundle's region and its first-pass target, by name."""
    from fit.solving.sequence import _params_of_keyframe
    from fit.solving.solve import fit_frame

    items = list(fitted)
    order = [t.depth for t, _ in items]
    regions = [np.asarray(region_of[t.name].mask, bool) for t, _ in items]
    hair = np.asarray(hs.labels) > 0

    covers = [cover(t, kf, camera) for t, kf in items]
    last = replace(settings, stages=settings.stages[-1:])
    for _ in range(sweeps):
        for j in sorted(range(len(items)), key=lambda i: -order[i]):
            t, kf = items[j]
            target = joint_target(j, covers, order, regions, hair, target_of[t.name])
            start = _params_of_keyframe(kf, t.bundle([kf]))
            result = fit_frame(target, camera, t.topology, start, last, shape_free=False,
                               b_over_a=t.shape[1] / t.shape[0], multistart=False)  # fmt: skip
            kf = result.keyframe.as_stored(kf.frame)
            items[j] = (t, kf)
            covers[j] = cover(t, kf, camera)
            fit_iou[t.name] = iou(covers[j], regions[j])
    return items


def joint_target(j, covers, order, regions, hair, base):
    """Bundle `j`'s target with the others held (one Gauss-Seidel step on the joint loss).

    The joint loss composites the bundles' hard silhouettes `covers` in the depth `order`
    (larger nearer): each bundle's visible part against its region, and the whole against
    the `hair` (weight `JOINT_HAIR`). With the others held it is, per pixel, `α (s − β/α)²`
    in bundle `j`'s coverage `s`: its own term where nothing nearer covers the pixel
    (target: its region), a farther bundle's term where that one shows there (target: not
    to hide what is that one's region, to hide its overshoot), the hair term where no
    other covers it. The pixel's target is `β/α > ½`, and it is free where `α = 0` or the
    terms pull evenly. `base` is the target of the first sweep (its root and tips kept).
    """
    n = len(covers)
    alpha = np.zeros(hair.shape, np.float32)
    beta = np.zeros(hair.shape, np.float32)
    nearer_j = np.zeros(hair.shape, bool)
    others = np.zeros(hair.shape, bool)
    for k in range(n):
        if k != j:
            others |= covers[k]
            if order[k] > order[j]:
                nearer_j |= covers[k]
    own = ~nearer_j
    alpha += own
    beta += own & regions[j]
    for f in range(n):
        if f == j or order[f] >= order[j]:
            continue
        shown = covers[f].copy()
        for k in range(n):
            if k not in (j, f) and order[k] > order[f]:
                shown &= ~covers[k]
        alpha += shown
        beta += shown & ~regions[f]
    free_of_others = ~others
    alpha += JOINT_HAIR * free_of_others
    beta += JOINT_HAIR * (free_of_others & hair)
    m = np.where(alpha > 0, beta / np.maximum(alpha, 1e-9), 0.5)
    mask = m > 0.5 + 1e-6
    hidden = (alpha == 0) | (np.abs(m - 0.5) <= 1e-6)
    if not mask.any():
        return base
    from fit.extraction.target import signed_distance

    return replace(base, mask=mask, distance=signed_distance(mask), hidden=hidden & ~mask)
