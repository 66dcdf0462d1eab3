"""The head proxy and the locks placed on it in depth (hairstyle.md, "Fitting many bundles at once": "On the head", "Depth order").

An orthographic view does not see depth: moving a control point along the view axis
leaves the silhouette as it is. So the locks are fitted in the image plane first, and
placed in depth afterwards, here, without changing what the camera sees:

- `head_ellipse_px`: the head as an ellipse in the image, from the cap (its width and its
  top), the face click and the locks' roots (grown until every root lies within it);
  `head_in_world` makes it the file's `Head` ellipsoid (depth semi-axis = the width's).
- `place_bundles`: far to near (the segmentation's depth order), each bundle's guide gets
  new depths: the root control point on the ellipsoid's surface (front half for locks
  drawn in front of the cap, back half for locks drawn behind it), the rest as flat as it
  can be while not inside the head and, where it covers a farther bundle, in front of it.
  A small quadratic programme in the `c − 1` free depths (SLSQP). The child offsets are
  turned so that they stay the same world vectors (the frames tilt with the guide).
- `paint_far_first`: triangles filled far first through the camera (the painter's
  algorithm): which bundle each pixel shows, and the depth of what it shows.
- `plausibility`: root at 0.85–1.15 of the normalised radius, 3D control polygon at most
  1.5× its drawn (projected) length; and whether a guide sample lies inside the head.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fit.io.keyframes import Bundle, Camera, Head, Keyframe

ROOT_RANGE = (0.85, 1.15)
"""A plausible root's normalised radius on the head ellipsoid."""
CRUMPLE = 1.5
"""A plausible guide's 3D control polygon is at most this × its drawn (2D) length."""
MAX_GROW = 1.5
"""The head ellipse is grown at most this much to take in every lock root."""
ROOT_PULL = 1.1
"""A root whose image point lies farther out than this normalised radius (a later frame's
lock moved off the head) is pulled in to it (on the ellipsoid's equator there)."""
SLOPE = 0.9
"""The most a guide is lifted per unit of its drawn length to clear what it covers (keeps
the 3D length within ~1.35× the drawn one); what it would need beyond that is not asked for."""
ORDER_FROM = 0.05
ROOT_SHELL = (0.93, 1.1)
"""The root's normalised radius may move within this (its guide's depth solve) to let a
nearer lock that starts where a farther one does lie over it from the root on."""
"""Near its root (`t` below this) a lock is not lifted over what it covers: it starts on
the head, under the hair there."""
STEP_SLOPE = 1.0
"""Each control-polygon step rises in depth at most this × its drawn length (a penalty)."""
THICK = 0.3
"""How much of its own half-depth (beyond what it shows) a bundle keeps in front of a
farther one where it covers it."""
GAP = 0.004
"""World units kept between a bundle's back and a farther bundle's front where they overlap."""
CAP_DEPTH = 0.35
"""How deep the cap's front lies under the head's surface, in units of its own half-depth
`b`: it is the hair the locks lie on, so it is kept under them."""


@dataclass(frozen=True)
class HeadPx:
    """The head in the image: centre `(x, y)` and semi-axes `(rx, ry)` in pixels."""

    centre: tuple[float, float]
    radii: tuple[float, float]

    def rho(self, xy: np.ndarray) -> np.ndarray:
        """Normalised 2D radius of pixel points `(N, 2)`."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        d = (xy - np.asarray(self.centre)) / np.asarray(self.radii)
        return np.linalg.norm(d, axis=1)


def head_ellipse_px(hairstyle, roots=None) -> HeadPx:
    """The head's ellipse in the image, from the cap, the face click and the lock roots.

    The cap spans the skull's width a little wider than the head (the hair's volume, ~10%)
    and its top is the hair's top; the head is taken 1.2× as tall as wide (anime heads),
    centred under the cap's middle (or the face click's x when there is no cap), and
    grown (at most 1.35×) until every lock root lies inside it, so that every root can sit
    on the ellipsoid's surface.
    """
    caps = [r for r in hairstyle.regions if r.kind == "cap" and r.mask.any()]
    locks = [r for r in hairstyle.regions if r.kind == "lock"]
    roots = np.asarray(roots if roots is not None else [r.root for r in locks], np.float64).reshape(
        -1, 2
    )
    face = getattr(hairstyle, "face", None)
    if caps:
        cap = np.logical_or.reduce([r.mask for r in caps])
        rows, cols = np.nonzero(cap)
        x0, x1 = np.percentile(cols, [1, 99]) + 0.5
        top = float(np.percentile(rows, 1)) + 0.5
        rx = 0.5 * (x1 - x0) / 1.1
        cx = 0.5 * (x0 + x1)
        ry = 1.2 * rx
        cy = top + 1.1 * ry
    else:
        hair = np.asarray(hairstyle.labels) > 0
        rows, cols = np.nonzero(hair)
        cx = float(face[0]) if face is not None else float(np.median(cols)) + 0.5
        top = float(np.percentile(rows, 1)) + 0.5 if len(rows) else 0.0
        span = max(float(np.ptp(roots[:, 0])) if len(roots) > 1 else 0.0, 0.2 * hairstyle.size[1])
        rx = 0.55 * span
        ry = 1.2 * rx
        cy = top + 1.1 * ry
    head = HeadPx((float(cx), float(cy)), (float(rx), float(ry)))
    if len(roots):
        grow = float(np.clip(np.max(head.rho(roots)) / 0.98, 1.0, MAX_GROW))
        head = HeadPx(head.centre, (rx * grow, ry * grow))
    return head


def head_in_world(head: HeadPx, camera: Camera) -> Head:
    """The file's `Head` (world units) of `head` seen by the orthographic `camera`."""
    m = camera.matrix
    a = m[:2, :2]
    centre = np.linalg.solve(a, np.asarray(head.centre) - m[:2, 3])
    scale = float(np.hypot(*m[0, :2]))
    rx, ry = head.radii[0] / scale, head.radii[1] / scale
    return Head((float(centre[0]), float(centre[1]), 0.0), (rx, ry, rx))


def normalised_radius(head: Head, points: np.ndarray) -> np.ndarray:
    """`|(p − c) / r|` of world points `(N, 3)`: 1 on the ellipsoid, < 1 inside."""
    d = (np.asarray(points, np.float64).reshape(-1, 3) - np.asarray(head.center)) / np.asarray(
        head.radii
    )
    return np.linalg.norm(d, axis=1)


def surface_depth(head: Head, xy: np.ndarray) -> np.ndarray:
    """`(N,)` half-depth of the ellipsoid at world `(x, y)`: `z − c_z` of its front surface
    (NaN outside its outline)."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    d = (xy - np.asarray(head.center[:2])) / np.asarray(head.radii[:2])
    s = 1.0 - np.sum(d * d, axis=1)
    return np.where(s >= 0, head.radii[2] * np.sqrt(np.clip(s, 0, None)), np.nan)


# ------------------------------------------------------------------ meshes and painting


def bundle_mesh(bundle: Bundle, keyframe: Keyframe) -> tuple[np.ndarray, np.ndarray]:
    """`(vertices (V, 3) float64, faces (F, 3))` of `bundle` at `keyframe`."""
    from model import build_mesh, mesh_faces

    v = np.asarray(build_mesh(bundle.topology, bundle.shape(), keyframe.pose()), np.float64)
    return v, mesh_faces(bundle.topology)


def paint_far_first(meshes, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Fill the triangles of `meshes` (a list of `(vertices, faces)`) far first.

    Returns `(labels (H, W) int32: 1 + the index of the mesh each pixel shows, 0 none;
    depth (H, W) float64: the world z of what it shows, −inf none)`. Triangles are sorted
    by their centroid's depth (`Camera.depths`; larger is farther) and filled one by one
    at 1/16 px (`cv2.fillConvexPoly`), so nearer triangles overwrite farther ones.
    """
    w, h = camera.image_size
    tris, order_depth, owner, zval = [], [], [], []
    for k, (v, f) in enumerate(meshes):
        px = camera.project(v)
        tri = px[f]  # (F, 3, 2)
        tris.append(tri)
        cen = v[f].mean(axis=1)
        order_depth.append(camera.depths(cen))
        owner.append(np.full(len(f), k + 1, np.int32))
        zval.append(cen[:, 2])
    labels = np.zeros((h, w), np.int32)
    depth = np.full((h, w), -np.inf)
    if not tris:
        return labels, depth
    tri = np.concatenate(tris)
    d = np.concatenate(order_depth)
    own = np.concatenate(owner)
    zz = np.concatenate(zval)
    fixed = np.round(tri * 16 - 8).astype(np.int32)
    stamp = np.zeros((h, w), np.int32)
    index = np.argsort(-d, kind="stable")
    for n, i in enumerate(index):
        cv2.fillConvexPoly(stamp, fixed[i], int(n + 1), lineType=cv2.LINE_8, shift=4)
    hit = stamp > 0
    which = index[stamp[hit] - 1]
    labels[hit] = own[which]
    depth[hit] = zz[which]
    return labels, depth


# ------------------------------------------------------------------ placing in depth


def _frames_at(guide, sub_axes, t):
    from fit.solving.init import guide_frames_np

    c, ex, ey, ez = guide_frames_np(guide, sub_axes, t)
    return c, np.stack([ex, ey, ez], axis=-1)  # rotation: columns e_x, e_y, e_z


def with_depths(keyframe: Keyframe, z: np.ndarray) -> Keyframe:
    """`keyframe` with its control points' depths `z` `(c,)`, the child offsets turned so
    that each stays the same world vector (`R_new^T R_old D`, at the child samples)."""
    cp = np.array(keyframe.control_points, np.float64)
    c = len(cp)
    new = cp.copy()
    new[:, 2] = z
    t_g = keyframe.u + (1.0 - keyframe.u) * np.linspace(0.0, 1.0, c)
    _, r_old = _frames_at(cp, keyframe.sub_axes, t_g)
    _, r_new = _frames_at(new, keyframe.sub_axes, t_g)
    offsets = np.einsum("gji,gjk,qgk->qgi", r_new, r_old, keyframe.child_offsets)
    return Keyframe(
        keyframe.frame, new, keyframe.sub_axes, keyframe.u, keyframe.ratios, keyframe.beta, offsets
    )


def _pull_root(kf: Keyframe, head: Head) -> Keyframe:
    cp = np.array(kf.control_points, np.float64)
    d = (cp[0, :2] - np.asarray(head.center[:2])) / np.asarray(head.radii[:2])
    rho = float(np.linalg.norm(d))
    if rho <= ROOT_PULL:
        return kf
    cp[0, :2] = np.asarray(head.center[:2]) + d * (ROOT_PULL / rho) * np.asarray(head.radii[:2])
    return Keyframe(kf.frame, cp, kf.sub_axes, kf.u, kf.ratios, kf.beta, kf.child_offsets)


def _basis(t: np.ndarray, c: int) -> np.ndarray:
    from model import basis

    return np.asarray(basis(np.asarray(t, np.float32), c), np.float64)


SAMPLES = 32


def _solve_depths(
    z0: float, root: tuple[float, float], lower, upper, n: np.ndarray, seg: np.ndarray
) -> np.ndarray:
    """The guide's depths `(c,)`: least `Σ (z_i − z0)²` plus penalties on the root's depth
    within `root` (`(lo, hi)`, weight 1e6: its normalised radius in `ROOT_SHELL`), on each
    control-polygon step's depth beyond `STEP_SLOPE ×` its drawn length `seg` (1e6: the 3D
    polygon within ~1.4× the drawn one, `CRUMPLE`), and on `lower ≤ N z ≤ upper` at the
    samples (NaN: no bound; 1e4).

    Newton on the convex piecewise quadratic (active-set least squares): a bound that
    cannot be met costs a compromise, never a wild answer."""
    c = n.shape[1]
    d = np.zeros((c - 1, c))  # z_{i+1} − z_i
    d[np.arange(c - 1), np.arange(c - 1)] = -1.0
    d[np.arange(c - 1), np.arange(1, c)] = 1.0
    e0 = np.eye(c)[:1]
    a = np.concatenate([n, d, e0])
    lo = np.concatenate([np.nan_to_num(lower, nan=-np.inf), -STEP_SLOPE * seg, [root[0]]])
    hi = np.concatenate([np.nan_to_num(upper, nan=np.inf), STEP_SLOPE * seg, [root[1]]])
    w = np.concatenate([np.full(len(n), 1e2), np.full(c - 1, 1e3), [1e3]])
    x = np.full(c, z0)
    for _ in range(40):
        zz = a @ x
        low, high = zz < lo - 1e-9, zz > hi + 1e-9
        rows = low | high
        target = np.where(low, lo, np.where(high, hi, 0.0))
        lhs = np.concatenate([np.eye(c), w[rows, None] * a[rows]])
        rhs = np.concatenate([np.full(c, z0), w[rows] * target[rows]])
        new = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        if np.allclose(new, x, atol=1e-8):
            break
        x = new
    return x


def place_bundles(
    bundles: list[Bundle],
    keyframes: list[Keyframe],
    order: list[int],
    sides: list[str],
    head: Head,
    camera: Camera,
) -> list[Keyframe]:
    """Give each bundle's keyframe its depths on the head, far to near (see the module).

    Args:
        bundles, keyframes: one keyframe per bundle, fitted in the image plane.
        order: the segmentation's depth per bundle (0 farthest back).
        sides: per bundle `"front"` (a lock drawn over the cap), `"back"` (drawn under
            it: behind the head) or `"cap"`.
    Returns the placed keyframes (same order).
    """
    placed: list[Keyframe | None] = [None] * len(bundles)
    meshes: list = []
    zbuf = None
    w, h = camera.image_size
    m = camera.matrix
    for k in sorted(range(len(bundles)), key=lambda i: (order[i], i)):
        b, kf = bundles[k], keyframes[k]
        c = len(kf.control_points)
        if sides[k] != "cap":
            kf = _pull_root(kf, head)
        t = np.linspace(0.0, 1.0, SAMPLES)
        n = _basis(t, c)
        guide = n @ kf.control_points
        xy = guide[:, :2]
        s = surface_depth(head, xy)
        cz = head.center[2]
        from model import taper

        wt = np.asarray(taper(np.asarray(t, np.float32), b.peak, b.exponent), np.float64)
        thick = b.b * wt
        lower = np.full(SAMPLES, np.nan)
        upper = np.full(SAMPLES, np.nan)
        root_s = surface_depth(head, kf.control_points[:1, :2])[0]
        root_s = 0.0 if not np.isfinite(root_s) else root_s
        if sides[k] == "cap":
            # Just under the head's surface (what lies outside the outline: at the middle).
            target = np.where(np.isfinite(s), cz + s, cz) - (1.0 + CAP_DEPTH) * thick
            fit_n = n
            z = np.linalg.lstsq(fit_n, target, rcond=None)[0]
            placed[k] = with_depths(kf, z)
        else:
            front = sides[k] != "back"
            z0 = cz + root_s if front else cz - root_s
            inside = np.isfinite(s) & (t > 0.02)
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
            # Off the head as far as a plausible slope allows (a back lock whose drawn part
            # runs inward behind the face would otherwise have to dive round the skull).
            if front:
                lower[inside] = np.minimum(cz + s[inside], z0 + SLOPE * arc[inside])
            else:
                upper[inside] = np.maximum(cz - s[inside], z0 - SLOPE * arc[inside])
            if zbuf is not None:
                # Where this bundle covers a farther one: its back in front of that one's
                # front. Each covered pixel is given to the nearest guide sample.
                v0, f0 = bundle_mesh(b, kf)
                lab, own = paint_far_first([(v0, f0)], camera)
                cover = (lab > 0) & np.isfinite(zbuf)
                if cover.any():
                    rr, cc = np.nonzero(cover)
                    pix = np.stack([cc + 0.5, rr + 0.5], 1)
                    gpx = guide @ m[:2, :3].T + m[:2, 3]
                    near = np.argmin(
                        np.linalg.norm(pix[:, None, :] - gpx[None, :, :], axis=2), axis=1
                    )
                    need = np.full(SAMPLES, -np.inf)
                    # What this bundle shows at a pixel lies `own − guide z` off its guide
                    # there (its section, its children's offsets): the guide must rise by
                    # what that misses of the farther front.
                    rel = own[rr, cc] - guide[near, 2]
                    np.maximum.at(need, near, zbuf[rr, cc] + GAP - rel + THICK * thick[near])
                    need = np.minimum(need, z0 + SLOPE * arc)  # as much as a plausible lift gives
                    ok = np.isfinite(need) & (t > ORDER_FROM)
                    if front:
                        lower[ok] = np.fmax(lower[ok], need[ok])
                    else:
                        # Behind the head wins over the order among back locks.
                        up = upper[ok]
                        take = ~np.isfinite(up) | (need[ok] < up)
                        sel = np.nonzero(ok)[0][take]
                        lower[sel] = need[sel]
            seg = np.linalg.norm(np.diff(kf.control_points[:, :2], axis=0), axis=1)
            rho2 = float(
                np.sum(((kf.control_points[0, :2] - head.center[:2]) / head.radii[:2]) ** 2)
            )
            shell = [head.radii[2] * np.sqrt(max(0.0, r * r - rho2)) for r in ROOT_SHELL]
            root = (cz + shell[0], cz + shell[1]) if front else (cz - shell[1], cz - shell[0])
            z = _solve_depths(z0, root, lower, upper, n, seg)
            placed[k] = with_depths(kf, z)
        v, f = bundle_mesh(b, placed[k])
        meshes.append((v, f))
        _, zb = paint_far_first([(v, f)], camera)
        zbuf = zb if zbuf is None else np.fmax(zbuf, zb)
    return placed  # type: ignore[return-value]


def plausibility(keyframe: Keyframe, head: Head) -> dict:
    """A lock keyframe's plausibility: root's normalised radius, 3D / drawn length of its
    control polygon, `ok` (both in range: the issue's test), and the least normalised
    radius of its guide with `inside` (below 0.98: the guide dips into the head)."""
    cp = np.asarray(keyframe.control_points, np.float64)
    rho = float(normalised_radius(head, cp[:1])[0])
    seg3 = float(np.sum(np.linalg.norm(np.diff(cp, axis=0), axis=1)))
    seg2 = float(np.sum(np.linalg.norm(np.diff(cp[:, :2], axis=0), axis=1)))
    ratio = seg3 / max(seg2, 1e-9)
    t = np.linspace(0.05, 1.0, SAMPLES)
    guide = _basis(t, len(cp)) @ cp
    least = float(np.min(normalised_radius(head, guide)))
    ok = ROOT_RANGE[0] <= rho <= ROOT_RANGE[1] and ratio <= CRUMPLE
    from fit.solving.loss import guide_reversals

    reversals = int(np.count_nonzero(np.asarray(guide_reversals(cp)) > 0))
    return {"root_radius": rho, "length_ratio": ratio, "least_radius": least, "ok": bool(ok),
            "inside": bool(least < 0.98), "reversals": reversals}  # fmt: skip
