"""Target → first guess of the bundle (architecture.md, "Data flow", fit/init; model.md §2-4).

The first guess is read off the extracted target, in the camera's world units:

- the camera: orthographic, y up, `CAMERA_SCALE × min(W, H)` pixels per world unit (a
  lock of about 60% of the frame is about 1 long), origin at the lock's root;
- the guide: the skeleton paths from the root to every tip, resampled by arc length and
  averaged (one centre line through the trunk to the tips' centroid), then the clamped
  B-spline's control points by least squares, the first one held on the root;
- section and taper: half the mask's covered width across the guide (`section_profile`:
  the children share the parent's width, so this holds past the split too), fitted as
  `a (1 − t)^v` (eq 2.5, peak `m = 0`: thick root, pointed tips); `b = a / 2` (the depth
  of a lock cannot be seen in one front view);
- `u`: a little before where the drawn children part (`split_parameter`, `SPLIT_LEAD`),
  or earlier where their gaps, taken back, open earlier than the line art shows
  (`split_extrapolated`); else the first skeleton branch point past the root, projected
  onto the guide; `q` from the tips (or given); ratios from the children's widths past
  the split (`ratio_guess`), else equal; `β = 0`;
- child offsets: each child's guide is bent linearly toward its tip (tips ordered along
  the split axis); depth starts flat (`z = 0`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from fit.extraction.target import Target
from fit.io.keyframes import Camera
from model import Topology

CAMERA_SCALE = 0.625
"""World units: pixels per unit = `CAMERA_SCALE × min(W, H)` (as
`data/make_thesis_configs.py`)."""
SIDES, RINGS, CHILD_RINGS, CONTROL_POINTS = 8, 16, 16, 4
"""The topology fits use (the keyframe file's defaults)."""
U_RANGE = (0.05, 1.0)
"""`u` is kept in this range by the solver's sigmoid."""


@dataclass(frozen=True)
class FirstGuess:
    """A bundle guess in plain NumPy (float64).

    Attributes:
        topology: the `Topology` (`q` children, ends from the taper).
        a, b, peak, exponent: section semi-axes (world units) and taper (eq 2.5).
        control_points: `(c, 3)` guide control points; `sub_axes` `(c, 3)`.
        u: split origin; `ratios` `(q,)`; `beta` radians.
        child_offsets: `(q, c, 3)` in the parent's local frames (`model.md` §4).
    """

    topology: Topology
    a: float
    b: float
    peak: float
    exponent: float
    control_points: np.ndarray
    sub_axes: np.ndarray
    u: float
    ratios: np.ndarray
    beta: float
    child_offsets: np.ndarray


def guide_frames_np(guide, sub_axes, t) -> tuple[np.ndarray, ...]:
    """`model.guide_frames` from NumPy to NumPy: `(centre, e_x, e_y, e_z)`, each `(len(t), 3)`
    float64, of the guide with control points `guide` `(c, 3)` at parameters `t`."""
    import jax.numpy as jnp

    from model import guide_frames

    return tuple(
        np.asarray(v, np.float64)
        for v in guide_frames(
            jnp.asarray(guide, jnp.float32),
            jnp.asarray(sub_axes, jnp.float32),
            jnp.asarray(np.asarray(t, np.float64).reshape(-1), jnp.float32),
        )
    )


def frame_camera(image_size: tuple[int, int], root_xy) -> Camera:
    """The orthographic camera of a fit: y up, `CAMERA_SCALE × min(H, W)` px/unit, origin at
    the root pixel. `image_size` is the target's `(H, W)`."""
    h, w = (int(v) for v in image_size)
    scale = CAMERA_SCALE * min(h, w)
    return Camera.orthographic(scale, (float(root_xy[0]), float(root_xy[1])), (w, h))


def pixels_to_world(camera: Camera, xy: np.ndarray) -> np.ndarray:
    """`(N, 2)` pixel points → `(N, 3)` world points on the plane `z = 0` (orthographic)."""
    m = np.asarray(camera.matrix, np.float64)
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    a = m[:2, :2]
    world_xy = np.linalg.solve(a, (xy - m[:2, 3]).T).T
    return np.concatenate([world_xy, np.zeros((len(xy), 1))], axis=1)


def _skeleton_graph(skel: np.ndarray):
    rows, cols = np.nonzero(skel)
    index = -np.ones(skel.shape, np.int64)
    index[rows, cols] = np.arange(len(rows))
    src, dst, wts = [], [], []
    h, w = skel.shape
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r2, c2 = rows + dr, cols + dc
        ok = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
        ok[ok] &= skel[r2[ok], c2[ok]]
        src.append(index[rows[ok], cols[ok]])
        dst.append(index[r2[ok], c2[ok]])
        wts.append(np.full(int(ok.sum()), np.hypot(dr, dc)))
    src, dst, wts = np.concatenate(src), np.concatenate(dst), np.concatenate(wts)
    n = len(rows)
    graph = coo_matrix((np.r_[wts, wts], (np.r_[src, dst], np.r_[dst, src])), shape=(n, n))
    return graph.tocsr(), np.stack([cols + 0.5, rows + 0.5], axis=1)


def _resample(path: np.ndarray, n: int) -> np.ndarray:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if arc[-1] <= 0:
        return np.repeat(path[:1], n, axis=0)
    s = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(s, arc, path[:, k]) for k in range(2)], axis=1)


def centre_line(target: Target, samples: int = 64) -> np.ndarray:
    """`(samples, 2)` pixel points from the root through the trunk to the tips' centroid.

    The mean of the skeleton paths root → tip, each resampled by arc length; for a lock
    without usable skeleton, the mask's principal axis from the root to its far end.
    """
    root = np.asarray(target.root, np.float64)
    tips = np.asarray(target.tips, np.float64).reshape(-1, 2)
    if target.skeleton.sum() >= 3 and len(tips):
        graph, points = _skeleton_graph(target.skeleton)
        start = int(np.argmin(np.linalg.norm(points - root, axis=1)))
        dist, pred = dijkstra(graph, indices=start, return_predecessors=True)
        paths = []
        for tip in tips:
            reach = np.isfinite(dist)
            near = np.where(reach)[0][np.argmin(np.linalg.norm(points[reach] - tip, axis=1))]
            chain = [near]
            while chain[-1] != start and pred[chain[-1]] >= 0:
                chain.append(pred[chain[-1]])
            path = np.concatenate([[root], points[chain[::-1]], [tip]])
            paths.append(_resample(path, samples))
        if paths:
            return np.mean(paths, axis=0)
    rr, cc = np.nonzero(target.mask)
    pts = np.stack([cc + 0.5, rr + 0.5], axis=1)
    far = pts[np.argmax(np.linalg.norm(pts - root, axis=1))]
    return _resample(np.stack([root, far]), samples)


def fit_guide(points: np.ndarray, control_points: int = CONTROL_POINTS) -> np.ndarray:
    """Least-squares clamped B-spline control points `(c, D)` through ordered `points`
    `(N, D)`, chord-length parameters, the first control point held on `points[0]`."""
    from model import basis

    points = np.asarray(points, np.float64)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    t = arc / arc[-1] if arc[-1] > 0 else np.linspace(0, 1, len(points))
    n = np.asarray(basis(np.asarray(t, np.float32), control_points), np.float64)
    rhs = points - n[:, :1] * points[0]
    rest, *_ = np.linalg.lstsq(n[:, 1:], rhs, rcond=None)
    return np.concatenate([points[:1], rest])


def _curve(control_points: np.ndarray, t: np.ndarray) -> np.ndarray:
    from model import basis

    n = np.asarray(basis(np.asarray(t, np.float32), len(control_points)), np.float64)
    return n @ control_points


def _param_of(control_points: np.ndarray, xy: np.ndarray) -> float:
    t = np.linspace(0.0, 1.0, 401)
    curve = _curve(control_points, t)
    return float(t[np.argmin(np.linalg.norm(curve[:, :2] - xy[:2], axis=1))])


SPLIT_LEAD = 0.03
"""The drawn children part visibly a little after the model's `u` (they start touching)."""


def section_profile(target: Target, line_px: np.ndarray, reach: float | None = None):
    """Covered width (px) and number of mask runs along the normal at each centre-line point.

    `reach`: how far each side the normal is sampled (default 4× the largest inscribed
    radius). Returns `(width, runs, gaps)`, each `(N,)`: `gaps` is the uncovered length
    between the first and the last covered sample (the gaps between the children), px.
    """
    line_px = np.asarray(line_px, np.float64)
    if reach is None:
        reach = 4.0 * max(float(-np.min(target.distance)), 2.0)
    d = np.gradient(line_px, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-9
    normal = np.stack([-d[:, 1], d[:, 0]], axis=1)
    s = np.arange(-reach, reach + 0.25, 0.5)
    pts = line_px[:, None, :] + s[None, :, None] * normal[:, None, :]
    vals = (
        ndi.map_coordinates(
            target.mask.astype(np.float32), [pts[..., 1] - 0.5, pts[..., 0] - 0.5], order=1, cval=0
        )
        > 0.5
    )
    runs = (np.diff(vals.astype(np.int64), axis=1) == 1).sum(1) + vals[:, 0]
    first = np.argmax(vals, axis=1)
    last = vals.shape[1] - 1 - np.argmax(vals[:, ::-1], axis=1)
    span = np.where(vals.any(axis=1), last - first + 1, 0)
    return vals.sum(1) * 0.5, runs, (span - vals.sum(1)) * 0.5


def taper_fit(t: np.ndarray, half_width: np.ndarray) -> tuple[float, float]:
    """`(log a, v)` of the least-squares `a (1 − t)^v` through `half_width` (linear in the
    widths, so the tip's few thin samples don't dominate as they would in log space)."""
    best = None
    for v in np.linspace(0.1, 1.6, 151):
        basis_v = (1.0 - t) ** v
        a = float(basis_v @ half_width / max(basis_v @ basis_v, 1e-12))
        err = float(np.sum((a * basis_v - half_width) ** 2))
        if a > 0 and (best is None or err < best[0]):
            best = (err, np.log(a), float(v))
    return best[1], best[2]


def ratio_guess(target, camera, guide, sub_axes, u, q, default, after=(0.08, 0.14, 0.2)):
    """`(q,)` child ratios from the drawn children's widths a little past the split.

    Along the normal at `t = u + after` the mask's runs are the children; where there are
    `q` of them, their widths in child order (child 0 most along `+L`, `β = 0`) are
    averaged; else `default`.
    """
    m = np.asarray(camera.matrix, np.float64)
    reach = 4.0 * max(float(-np.min(target.distance)), 2.0)
    found = []
    for dt in after:
        t = min(u + dt, 0.97)
        centre, e_x, e_y, _ = (v[0] for v in guide_frames_np(guide, sub_axes, [t]))
        c_px = centre @ m[:2, :3].T + m[:2, 3]
        x_px = (centre + e_x) @ m[:2, :3].T + m[:2, 3] - c_px
        x_px /= np.linalg.norm(x_px) + 1e-12
        s = np.arange(-reach, reach + 0.25, 0.5)
        pts = c_px[None] + s[:, None] * x_px[None]
        vals = (
            ndi.map_coordinates(
                target.mask.astype(np.float32), [pts[:, 1] - 0.5, pts[:, 0] - 0.5], order=1
            )
            > 0.5
        )
        labels, n = ndi.label(vals)
        if n != q:
            continue
        widths = np.asarray(ndi.sum(vals, labels, np.arange(1, n + 1)), np.float64)
        centres = np.asarray(ndi.mean(s, labels, np.arange(1, n + 1)), np.float64)
        found.append(widths[np.argsort(-centres)])  # child 0: most along +e_x (+L)
    if not found:
        return default
    f = np.mean([w / w.sum() for w in found], axis=0)
    return np.clip(f, 0.1, 1.0) / np.clip(f, 0.1, 1.0).sum()


def split_parameter(t_line: np.ndarray, runs: np.ndarray, hold: int = 3) -> float | None:
    """The first `t` in (0.1, 0.97) from which the normal crosses ≥ 2 runs for `hold`
    samples in a row, or None."""
    ok = (runs >= 2) & (t_line > 0.1) & (t_line < 0.97)
    for k in range(len(ok) - hold + 1):
        if ok[k : k + hold].all():
            return float(t_line[k])
    return None


SPLIT_REACH = 0.2
"""How far past the visible parting (in `t`) the opening of the gaps is read."""


def split_extrapolated(
    t_line: np.ndarray, gaps: np.ndarray, parted: float, hidden: float
) -> float | None:
    """Where the children's gaps, read past the visible parting, open from: `t` or None.

    The model's children start side by side and part gradually, so the drawing shows a gap
    only some way past `u`, and further still where the line art shuts gaps narrower than
    itself (`hidden`: how much narrower the total gap looks than it is, px). The total gap
    grows about linearly past the parting: a straight line through it, taken back to
    `−hidden`.
    """
    near = (t_line >= parted) & (t_line <= min(parted + SPLIT_REACH, 0.9)) & (gaps > 0)
    if near.sum() < 4:
        return None
    slope, at = np.polyfit(t_line[near], gaps[near], 1)
    if slope <= 0:
        return None
    return float((-hidden - at) / slope)


def first_guess(
    target: Target, camera: Camera, children: int | None = None, hidden_gap: float = 0.0
) -> FirstGuess:
    """The first bundle guess for `target` seen by `camera` (world units of `frame_camera`).

    Args:
        target: the extracted lock.
        camera: an orthographic camera of the target's frame.
        children: `q`, or None for the extraction's estimate (`target.children`, ≥ 1).
        hidden_gap: how much narrower than it is each gap between two children looks in
            the target, because of the drawing's line art (px;
            `fit.solving.settings.LineArt.hidden_gap`).
    """
    q = max(1, int(children if children is not None else target.children))
    scale = float(np.hypot(*camera.matrix[0, :2]))
    line_px = centre_line(target)
    line = pixels_to_world(camera, line_px)
    guide = fit_guide(line)
    guide[:, 2] = 0.0

    # Width and split from the mask across the centre line (`section_profile`): the
    # covered width along each normal is the bundle's full width `2 a w(t)` (the children
    # share the parent's width, `model.md` §4), wherever the line runs; the inscribed radius
    # is not (the mean line leaves the trunk's middle near the fork and runs between the
    # children after it).
    # Measured along the fitted guide (smooth: the skeleton's mean line wiggles near the
    # root, and slanted normals read the width too wide), at the guide's own parameter.
    t_line = np.linspace(0.0, 1.0, len(line_px))
    m = np.asarray(camera.matrix, np.float64)
    guide_px = _curve(guide, t_line)[:, :3] @ m[:2, :3].T + m[:2, 3]
    width_px, runs, gaps_px = section_profile(target, guide_px)
    u = 1.0
    if q > 1:
        # u: where the drawing's children part (the normal crosses two runs of the mask for
        # a while), a little before it; else the first skeleton branch point past the root.
        gap = split_parameter(t_line, runs)
        ts = [
            _param_of(guide, pixels_to_world(camera, bp)[0])
            for bp in np.asarray(target.branch_points).reshape(-1, 2)
        ]
        ts = [t for t in ts if 0.12 < t < 0.97]
        if gap is not None and target.children > 1:
            u = gap - SPLIT_LEAD
            opened = split_extrapolated(t_line, gaps_px, gap, (q - 1) * hidden_gap)
            if opened is not None:  # the gaps opened earlier than the drawing shows
                u = max(min(u, opened), gap - 0.3)
            u = float(np.clip(u, 0.15, 0.9))
        elif ts and target.children > 1:
            u = float(np.clip(min(ts), 0.15, 0.9))
        else:
            u = 0.95  # no fork in the drawing (one tip): the split starts near the tip

    # Section and taper: half the covered width, fitted as a (1 − t)^v.
    keep = (t_line > 0.08) & (t_line < 0.92) & (width_px > 1.0)
    if keep.sum() >= 3:
        log_a, v = taper_fit(t_line[keep], 0.5 * width_px[keep] / scale)
    else:
        inside = np.maximum(-np.asarray(target.distance, np.float64), 0.0) + 0.5
        log_a, v = np.log(max(float(inside.max()), 1.0) / scale), 0.6
    a = float(np.clip(np.exp(log_a), 0.01, 0.5))
    exponent = float(np.clip(v, 0.2, 1.6))
    topology = Topology.for_taper(
        0.0,
        exponent,
        sides=SIDES,
        rings=RINGS,
        child_rings=CHILD_RINGS,
        children=q,
        control_points=CONTROL_POINTS,
    )
    sub_axes = np.tile([0.0, 0.0, 1.0], (CONTROL_POINTS, 1))
    ratios = np.full(q, 1.0 / q)
    if q > 1 and u < 0.95:
        ratios = ratio_guess(target, camera, guide, sub_axes, u, q, ratios)
    offsets = child_offsets_toward(
        guide, sub_axes, u, ratios, 0.0, a, 0.5 * a, exponent, target, camera
    )
    return FirstGuess(topology, a, 0.5 * a, 0.0, exponent, guide, sub_axes, u, ratios, 0.0, offsets)


def child_offsets_toward(
    guide, sub_axes, u, ratios, beta, a, b, exponent, target: Target, camera: Camera
) -> np.ndarray:
    """`(q, c, 3)` edit offsets that bend each child linearly toward a tip of the target.

    Tips are ordered along the split axis at the guide's end (child 0 on the `+L` side);
    with a tip count other than `q`, the `q` targets are spread evenly between the two
    outermost tips; with fewer than two tips the offsets are 0.
    """
    import jax.numpy as jnp

    from model import Chord, taper

    q, c = len(ratios), len(guide)
    tips = np.asarray(target.tips, np.float64).reshape(-1, 2)
    if q < 2 or len(tips) < 2:
        return np.zeros((q, c, 3))
    t_g = u + (1.0 - u) * np.linspace(0.0, 1.0, c)
    centre, e_x, e_y, e_z = guide_frames_np(guide, sub_axes, t_g)
    split_dir = np.cos(beta) * e_x + np.sin(beta) * e_z
    chord = Chord(jnp.float32(a), jnp.float32(b), jnp.asarray(ratios, jnp.float32), beta)
    w_u = float(taper(jnp.asarray([u], jnp.float32), 0.0, exponent)[0])
    delta = np.asarray(chord.offsets, np.float64) * w_u
    tips_w = order_tips(target, camera, centre[-1], split_dir[-1], q)
    offsets = np.zeros((q, c, 3))
    for j in range(q):
        end = centre[-1] + delta[j] * split_dir[-1]
        move = tips_w[j] - end
        move[2] = 0.0
        for g in range(1, c):
            rotation = np.stack([e_x[g], e_y[g], e_z[g]], axis=1)
            offsets[j, g] = rotation.T @ (move * g / (c - 1))
    return offsets


def order_tips(target: Target, camera: Camera, end, split_dir, q: int) -> np.ndarray:
    """`(q, 3)` world targets for the children's tips, child 0 most along `+split_dir`.

    The target's tips sorted along the split axis; with a count other than `q`, `q` points
    spread evenly between the two outermost tips.
    """
    tips = np.asarray(target.tips, np.float64).reshape(-1, 2)
    tips_w = pixels_to_world(camera, tips)
    along = (tips_w - end) @ split_dir
    tips_w = tips_w[np.argsort(-along)]
    if len(tips_w) != q:
        idx = np.linspace(0, len(tips_w) - 1, q)
        tips_w = np.stack(
            [np.interp(idx, np.arange(len(tips_w)), tips_w[:, k]) for k in range(3)], 1
        )
    return tips_w
