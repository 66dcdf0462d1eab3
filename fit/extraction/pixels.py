"""Pixel-grid helpers for extraction (architecture.md, "Data flow", fit/extract).

Skeleton walks, connected components, mask downscaling.

Pixels are addressed ``(row, col)`` here; skeletons and masks are ``(H, W)`` bool.
"""

from __future__ import annotations

import cv2
import numpy as np

NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def neighbour_count(skel: np.ndarray) -> np.ndarray:
    """How many of each pixel's 8 neighbours are set in `skel` (``(H, W)`` int)."""
    k = np.ones((3, 3), np.float32)
    k[1, 1] = 0
    return cv2.filter2D(skel.astype(np.float32), -1, k, borderType=cv2.BORDER_CONSTANT).astype(int)


def trace(skel: np.ndarray, nb: np.ndarray, start: tuple[int, int]) -> list[tuple[int, int]]:
    """Pixels from an end point up to (and including) the first junction or other end."""
    path = [start]
    seen = {start}
    cur = start
    h, w = skel.shape
    while True:
        nxt = None
        for dr, dc in NEIGHBOURS:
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


def farthest_path(skel: np.ndarray, start: tuple[int, int]) -> list[tuple[int, int]]:
    """Pixels from `start` to the skeleton pixel farthest from it along the skeleton (a
    breadth-first walk of its 8-connected pixels)."""
    h, w = skel.shape
    parent = {start: start}
    frontier = [start]
    last = start
    while frontier:
        nxt = []
        for cur in frontier:
            for dr, dc in NEIGHBOURS:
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


def path_length(path: list[tuple[int, int]]) -> float:
    """Length of a pixel path in pixels (diagonal steps count √2)."""
    if len(path) < 2:
        return 0.0
    p = np.asarray(path, float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def downscale_mask(mask: np.ndarray, scale: int, shape: tuple[int, int]) -> np.ndarray:
    """A mask at `scale` times the frame's size back to `shape`: area-averaged, a pixel
    at least half covered counts in."""
    if scale == 1:
        return mask
    cover = cv2.resize(mask.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    return cover >= 0.5


def largest_component(mask: np.ndarray, near: tuple[int, int] | None = None) -> np.ndarray:
    """The 8-connected component of `mask` holding pixel `near` (``(x, y)``), or else the
    largest one."""
    n, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask.astype(bool)
    if near is not None and comp[near[1], near[0]] > 0:
        return comp == comp[near[1], near[0]]
    sizes = np.bincount(comp.ravel())
    sizes[0] = 0
    return comp == int(np.argmax(sizes))
