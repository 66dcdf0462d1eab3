"""One lock seen in two pieces, joined across the nearer lock that cuts it (`hairstyle.md`, "One lock in two pieces")."""

from __future__ import annotations

import numpy as np

from fit.extraction.depth import boundary_points


def _joins(labels, hair_ids, kept, cont, s):
    """Pairs (a, b) of pieces that continue each other across nearer regions: a lock in
    three pieces joins twice (each piece at most once per end, so twice in all)."""
    by, bx, ba, bb = boundary_points(labels)
    near_of: dict = {}
    for a, b in kept:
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
