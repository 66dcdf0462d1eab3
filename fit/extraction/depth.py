"""Depth order of drawn regions from T-junctions, as a DAG (`hairstyle.md`, "Depth from T-junctions")."""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi

# Two boundaries continue each other when their directions out of the junction are at
# least this anti-parallel (cos below minus this).
_THROUGH_COS = 0.6


def boundary_points(labels: np.ndarray):
    """Points between 4-neighbours of different label: (ys, xs, label_a, label_b), a < b."""
    ys, xs, la, lb = [], [], [], []
    for dy, dx in ((0, 1), (1, 0)):
        a = labels[: labels.shape[0] - dy, : labels.shape[1] - dx]
        b = labels[dy:, dx:]
        r, c = np.nonzero(a != b)
        ys.append(r + 0.5 * dy)
        xs.append(c + 0.5 * dx)
        va, vb = a[r, c], b[r, c]
        la.append(np.minimum(va, vb))
        lb.append(np.maximum(va, vb))
    return np.concatenate(ys), np.concatenate(xs), np.concatenate(la), np.concatenate(lb)


def junction_votes(labels: np.ndarray, radius: float, relevant: np.ndarray) -> dict:
    """Votes ``{(near, far): weight}`` read from the T-junctions of a label image.

    Where one outline ends on another, the line that runs through the junction is the
    nearer region's outline: of the region boundaries meeting there, the two that continue
    each other (opposite directions out of the junction) share the nearer region.

    Args:
        labels: ``(H, W)`` int label image (every pixel labelled).
        radius: how far (px) from a junction its boundaries' directions are read.
        relevant: bool per label: only votes between two relevant labels are kept (a
            third, irrelevant region still makes the junction).
    """
    h, w = labels.shape
    # Junctions: 2x2 blocks holding three or more labels.
    q = np.stack([labels[:-1, :-1], labels[:-1, 1:], labels[1:, :-1], labels[1:, 1:]], 0)
    qs = np.sort(q, axis=0)
    distinct = 1 + (qs[1] != qs[0]) + (qs[2] != qs[1]) + (qs[3] != qs[2])
    jmask = distinct >= 3
    if not jmask.any():
        return {}
    jl, nj = ndi.label(ndi.binary_dilation(jmask, iterations=2))
    centres = ndi.center_of_mass(jmask, jl, np.arange(1, nj + 1))
    by, bx, ba, bb = boundary_points(labels)
    pair_key = ba.astype(np.int64) * 65536 + bb
    votes: dict = {}
    r_in = 0.4 * radius
    for cy, cx in centres:
        cy, cx = cy + 0.5, cx + 0.5  # block centre
        sel = (np.abs(by - cy) <= radius) & (np.abs(bx - cx) <= radius)
        if not sel.any():
            continue
        dy, dx = by[sel] - cy, bx[sel] - cx
        d = np.hypot(dy, dx)
        ring = (d >= r_in) & (d <= radius)
        keys = pair_key[sel][ring]
        if len(keys) == 0:
            continue
        dirs = {}
        for k in np.unique(keys):
            m = keys == k
            if m.sum() < 0.3 * radius:
                continue
            v = np.array([dx[ring][m].mean(), dy[ring][m].mean()])
            n = np.linalg.norm(v)
            # A boundary that leaves the junction in one direction has its mean far out.
            if n < 0.35 * radius:
                continue
            dirs[(int(k // 65536), int(k % 65536))] = v / n
        if len(dirs) < 3:
            continue
        labs = sorted({x for p in dirs for x in p})
        for x in labs:
            own = [(p, v) for p, v in dirs.items() if x in p]
            for i in range(len(own)):
                for j in range(i + 1, len(own)):
                    (p1, v1), (p2, v2) = own[i], own[j]
                    c = float(v1 @ v2)
                    if c > -_THROUGH_COS:
                        continue
                    wgt = -c - _THROUGH_COS
                    for y in (p1[0] if p1[1] == x else p1[1], p2[0] if p2[1] == x else p2[1]):
                        if y != x and relevant[x] and relevant[y]:
                            votes[(x, y)] = votes.get((x, y), 0.0) + wgt
    return votes


def order_from_votes(nodes: list[int], votes: dict, tie_key) -> tuple[list[int], dict]:
    """A linear order of `nodes`, farthest first, agreeing with the strongest net votes.

    Net votes ``v(a>b) - v(b>a)`` are edges; they are added strongest first and one that
    would close a cycle is dropped (a greedy feedback-arc set). Nodes with no order
    between them follow `tie_key` (smaller first = farther back).

    Returns:
        (order, edges): the order, and the kept edges ``{(near, far): net weight}``.
    """
    net: dict = {}
    for (a, b), wgt in votes.items():
        if a in nodes and b in nodes:
            net[(a, b)] = net.get((a, b), 0.0) + wgt
            net[(b, a)] = net.get((b, a), 0.0) - wgt
    edges = sorted(((wgt, a, b) for (a, b), wgt in net.items() if wgt > 1e-6), reverse=True)
    nearer: dict = {n: set() for n in nodes}  # far -> set of nearer nodes
    kept = {}

    def reaches(src, dst):  # is dst nearer than src already (src -> ... -> dst)?
        stack, seen = [src], {src}
        while stack:
            u = stack.pop()
            if u == dst:
                return True
            for v in nearer[u]:
                if v not in seen:
                    seen.add(v)
                    stack.append(v)
        return False

    for wgt, a, b in edges:  # a nearer than b
        if reaches(a, b):
            continue  # b already nearer than a
        nearer[b].add(a)
        kept[(a, b)] = wgt
    farther = {n: {b for (a, b) in kept if a == n} for n in nodes}
    order, placed = [], set()
    while len(order) < len(nodes):
        ready = [n for n in nodes if n not in placed and farther[n] <= placed]
        nxt = min(ready, key=tie_key)
        order.append(nxt)
        placed.add(nxt)
    return order, kept


def convexity_votes(labels: np.ndarray, relevant: np.ndarray, sigma: float) -> dict:
    """Votes ``{(near, far): weight}`` from the shape of each shared border.

    A shared border is a piece of the nearer region's own outline, and a lock's outline is
    convex (a tapered stroke, a rounded root): along it the nearer region fills less of a
    small disc than the farther one. The weight is that difference, averaged over the
    border, times the border's length in units of `sigma` (long borders count more).
    """
    import cv2

    ids = np.nonzero(relevant)[0]
    if len(ids) < 2:
        return {}
    blurred = {}
    for i in ids:
        blurred[int(i)] = cv2.GaussianBlur((labels == i).astype(np.float32), (0, 0), sigma)
    votes: dict = {}
    acc: dict = {}
    for dy, dx in ((0, 1), (1, 0)):
        a = labels[: labels.shape[0] - dy, : labels.shape[1] - dx]
        b = labels[dy:, dx:]
        r, c = np.nonzero((a != b) & relevant[a] & relevant[b])
        la, lb = a[r, c], b[r, c]
        lo, hi = np.minimum(la, lb), np.maximum(la, lb)
        key = lo.astype(np.int64) * 65536 + hi
        for k in np.unique(key):
            m = key == k
            x, y = int(k // 65536), int(k % 65536)
            # Read on both sides of the border, so neither side is favoured.
            rr, cc = np.concatenate([r[m], r[m] + dy]), np.concatenate([c[m], c[m] + dx])
            fx = blurred[x][rr, cc]
            fy = blurred[y][rr, cc]
            d = (fy - fx) / np.maximum(fx + fy, 1e-6)  # > 0: x convex here, x nearer
            s, n = acc.get((x, y), (0.0, 0))
            acc[(x, y)] = (s + float(d.sum()), n + len(d))
    for (x, y), (s, n) in acc.items():
        mean = s / max(n, 1)
        wgt = abs(mean) * min(n / sigma, 20.0)
        if mean > 0:
            votes[(x, y)] = wgt
        elif mean < 0:
            votes[(y, x)] = wgt
    return votes
