"""Soft silhouette rasteriser: triangles → differentiable coverage (architecture.md, "Data flow").

The soft silhouette of SoftRas (Liu et al. 2019, "Soft Rasterizer", eqs 1 and 5): for the
centre `p` of every pixel and every triangle `k`,

    D_k(p) = sigmoid(δ_k(p) · d_k(p)² / σ),     A(p) = 1 − Π_k (1 − D_k(p)),

with `d_k(p)` the 2D distance from `p` to the triangle's boundary, `δ = +1` inside and
`−1` outside, and `σ` in pixels². As `σ → 0` the image tends to the hard coverage (the
union of the triangles, sampled at pixel centres).

How it is computed (never every pixel against every triangle):

- Binning (no gradient). The image is cut into square tiles. A triangle whose distance to
  a pixel exceeds the cut-off radius `r = √(σ · logit(1 − cutoff))` has `D < cutoff` there
  and is skipped. Each triangle is paired with every tile that its bounding box, grown by
  `r`, reaches; the pairs are listed in one flat array of static length `capacity`
  (static shapes under `jit`). If more pairs are needed, `SilhouetteResult.overflow` says
  how many were dropped and the caller retries with more capacity (`soft_silhouette_auto`
  does that outside `jit`). Memory is `capacity × tile²`, never pixels × triangles.
- Per pair, every pixel of the tile gets `x = δ d² / σ`; where `x < logit(cutoff)`
  (`D < cutoff`) the triangle is skipped exactly as if it had not been binned, so the
  result does not depend on the tiling.
- The product is a sum of logs: `log(1 − D) = log sigmoid(−x) = −softplus(x)`, so
  `A = −expm1(−S)` with `S = Σ softplus(x_k)` per pixel: no underflow, no `1 − D` near 0.
- Backward (`custom_vjp`): `∂A/∂x_k = Π_{i≠k}(1 − D_i) · D_k(1 − D_k) = exp(−S) · D_k`,
  with no division by `1 − D_k`; the distance's gradient is written out (the nearest edge
  `a→b` at parameter `t`, `q = p − a − t(b − a)`: `∂d²/∂a = −2(1 − t) q`,
  `∂d²/∂b = −2 t q`), summed over each tile's pixels, and scattered to the vertices.
  Nothing of size `capacity × tile²` is kept between the passes; it is recomputed.

Layout: `xy` are continuous pixel coordinates from `model._camera` (origin top-left, y
down, pixel `(i, j)` centred at `(j + 0.5, i + 0.5)`); the image is `(height, width)`,
values in `[0, 1]`. Faces may have either winding; zero-area triangles cover nothing
inside (they have no interior) and blur like a line outside.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from model._types import Faces, Image


def _as_sigma(sigma) -> Float[Array, ""]:
    sigma = jnp.asarray(sigma)
    if sigma.shape != ():
        raise ValueError(f"SilhouetteSettings.sigma must be a scalar, got shape {sigma.shape}")
    if not jnp.issubdtype(sigma.dtype, jnp.floating):
        sigma = sigma.astype(float)
    return sigma


class SilhouetteSettings(eqx.Module):
    """How to render a soft silhouette.

    Attributes:
        sigma: `Float[Array, ""]`, the blur `σ` in pixels² (dynamic: a schedule from
            blurry to sharp does not recompile; see `sigma_schedule`).
        tile: side of the square screen tiles in pixels; static. The default, 8, was the
            fastest measured on the thesis bundle c-1 (`hairfit bench raster`).
        capacity: the number of (tile, triangle) pairs that fit, over the whole image;
            static. `soft_silhouette_auto` or `pairs_needed` size it.
        cutoff: `D` below which a triangle is skipped at a pixel (and so the radius around
            each triangle that is binned); static.
        grow: pixels by which every triangle is grown (its Minkowski sum with a disc);
            static. The signed distance to the grown triangle replaces `δ d`, so that
            `x = s |s| / σ` with `s = δ d + grow` (0: SoftRas' `δ d² / σ` exactly). A fit
            uses it for drawn line art: a drawing's line, of a width in pixels whatever the
            depth, widens the shape it outlines and shuts gaps narrower than itself.
        union: how the triangles' `D_k` make one image; static.
            `"product"`: SoftRas' `A = 1 − Π_k (1 − D_k)`. Where `n` triangles meet the
            outline (a tube's front and back faces, neighbours along it) they all have
            the same distance outside it, and `A` passes ½ where each `D_k` is
            `1 − 2^{−1/n}`: `√(σ · 1.7)` ≈ 0.18 px outside at σ = 0.02 for `n = 4`,
            3–5 % of the area of a lock whose children are a few pixels wide.
            `"nearest"`: `A = D(max_k x_k)`, the nearest triangle's, which outside the
            mesh is the soft step of the exact distance to the union, so `A > ½` is the
            union's pixels (what OpenGL fills) at every `σ`. Inside, a triangle measures
            its distance only to its *contour* edges (those between a face turned to the
            viewer and one turned away, in projection), so that the edges shared inside
            the mesh leave no seam. No derivative (zero): `A` jumps where a pixel passes
            from a triangle with a contour edge to a neighbour without one, which stalled
            BFGS when a fit's loss used it; it is for near-hard silhouettes.
    """

    sigma: Float[Array, ""] = eqx.field(converter=_as_sigma)
    tile: int = eqx.field(static=True, default=8)
    capacity: int = eqx.field(static=True, default=8192)
    cutoff: float = eqx.field(static=True, default=1e-4)
    grow: float = eqx.field(static=True, default=0.0)
    union: str = eqx.field(static=True, default="product")

    def __check_init__(self):
        if not isinstance(self.tile, int) or isinstance(self.tile, bool) or self.tile < 1:
            raise ValueError(f"SilhouetteSettings.tile must be a positive int, got {self.tile!r}")
        if (
            not isinstance(self.capacity, int)
            or isinstance(self.capacity, bool)
            or self.capacity < 1
        ):
            raise ValueError(
                f"SilhouetteSettings.capacity must be a positive int, got {self.capacity!r}"
            )
        if not 0.0 < float(self.cutoff) < 0.5:
            raise ValueError(f"SilhouetteSettings.cutoff must be in (0, 0.5), got {self.cutoff!r}")
        if not 0.0 <= float(self.grow) < math.inf:
            raise ValueError(f"SilhouetteSettings.grow must be ≥ 0 and finite, got {self.grow!r}")
        if self.union not in ("product", "nearest"):
            raise ValueError(
                f"SilhouetteSettings.union must be 'product' or 'nearest', got {self.union!r}"
            )
        if not isinstance(self.sigma, jax.core.Tracer) and not bool(self.sigma > 0):  # pyright: ignore[reportAttributeAccessIssue]
            raise ValueError(f"SilhouetteSettings.sigma must be > 0, got {float(self.sigma)!r}")

    @property
    def x_cut(self) -> float:
        """`logit(cutoff)`: `x = δ d²/σ` below this is skipped (negative)."""
        return math.log(self.cutoff / (1.0 - self.cutoff))

    def radius(self) -> Float[Array, ""]:
        """Cut-off distance in pixels: outside a triangle by more than this, `D < cutoff`."""
        return jnp.sqrt(self.sigma * -self.x_cut) + self.grow


class SilhouetteResult(eqx.Module):
    """A soft silhouette and the binning's bookkeeping.

    Attributes:
        image: `Float[Array, "height width"]`, coverage `A` in `[0, 1]`.
        needed: `Int[Array, ""]`, (tile, triangle) pairs the mesh needs at this `σ`.
        overflow: `Int[Array, ""]`, pairs that did not fit in `capacity` and were dropped
            (`max(needed − capacity, 0)`); the image is only right when it is 0.
    """

    image: Image
    needed: Int[Array, ""]
    overflow: Int[Array, ""]


def sigma_schedule(
    image_size: tuple[int, int],
    stages: int = 4,
    start: float | None = None,
    end: float = 0.25,
) -> tuple[float, ...]:
    """Blurry-to-sharp `σ` values (pixels²) for a fit in stages, geometrically spaced.

    `√σ` is roughly the blur's width in pixels. The default start blurs over 3% of the
    image's smaller side (`σ = (0.03·min(W, H))²`, 59 px² at 256²), wide enough to pull a
    bundle towards a target it barely overlaps; the default end, 0.25 px² (half a pixel),
    is close to the hard silhouette. A blurry `σ` bins each triangle into more tiles (the
    radius grows like `√σ`), so the early stages cost more per image: fit them at a lower
    resolution where that matters.
    """
    width, height = (int(v) for v in image_size)
    if start is None:
        start = (0.03 * min(width, height)) ** 2
    if stages < 1:
        raise ValueError(f"stages must be ≥ 1, got {stages!r}")
    if not (start > 0 and end > 0):
        raise ValueError(f"start and end must be > 0, got start={start!r}, end={end!r}")
    if stages == 1:
        return (float(end),)
    return tuple(float(v) for v in np.geomspace(start, end, stages))


# ---------------------------------------------------------------------------- binning


def _grid(image_size: tuple[int, int], tile: int) -> tuple[int, int]:
    width, height = image_size
    return -(-width // tile), -(-height // tile)


def _tile_ranges(tri, radius, image_size, tile):
    """Per triangle, the inclusive range of tiles whose pixel centres it may reach."""
    tiles_x, tiles_y = _grid(image_size, tile)
    # A little slack so float rounding can only add pairs (the per-pixel test decides).
    pad = radius + 1e-3 + 1e-6 * jnp.max(jnp.abs(tri), axis=(1, 2))
    lo = jnp.min(tri, axis=1) - pad[:, None]
    hi = jnp.max(tri, axis=1) + pad[:, None]
    # Tile t holds pixel centres t·tile + 0.5 … (t + 1)·tile − 0.5.
    t0 = jnp.ceil((lo + 0.5) / tile - 1.0)
    t1 = jnp.floor((hi - 0.5) / tile)
    limit = jnp.array([tiles_x - 1, tiles_y - 1], dtype=t0.dtype)
    t0 = jnp.clip(t0, 0, limit)
    t1 = jnp.clip(t1, -1, limit)
    finite = jnp.all(jnp.isfinite(tri), axis=(1, 2))
    t0 = jnp.where(finite[:, None], t0, 0).astype(jnp.int32)
    t1 = jnp.where(finite[:, None], t1, -1).astype(jnp.int32)
    return t0, t1


def _bin(tri, radius, image_size, tile, capacity):
    """The (tile, triangle) pairs as flat arrays of length `capacity`, and the count needed."""
    tiles_x, _ = _grid(image_size, tile)
    t0, t1 = _tile_ranges(tri, radius, image_size, tile)
    span = jnp.maximum(t1 - t0 + 1, 0)
    count = span[:, 0] * span[:, 1]
    end = jnp.cumsum(count)
    needed = end[-1]
    slot = jnp.arange(capacity, dtype=end.dtype)
    k = jnp.searchsorted(end, slot, side="right")
    k = jnp.minimum(k, tri.shape[0] - 1)
    local = slot - (end[k] - count[k])
    wide = jnp.maximum(span[k, 0], 1)
    tx = t0[k, 0] + local % wide
    ty = t0[k, 1] + local // wide
    valid = slot < needed
    tile_id = jnp.where(valid, ty * tiles_x + tx, 0)
    return k, tile_id, valid, needed


def _tile_offsets(tile: int, dtype) -> Float[Array, "pixels 2"]:
    j, i = np.meshgrid(np.arange(tile), np.arange(tile))
    return jnp.asarray(np.stack([j.ravel(), i.ravel()], axis=-1) + 0.5, dtype=dtype)


def _tile_origins(image_size, tile, dtype) -> Float[Array, "tiles 2"]:
    tiles_x, tiles_y = _grid(image_size, tile)
    tx, ty = np.meshgrid(np.arange(tiles_x), np.arange(tiles_y))
    return jnp.asarray(np.stack([tx.ravel(), ty.ravel()], axis=-1) * tile, dtype=dtype)


# ------------------------------------------------------------------ per pixel geometry


FAR = 1e6
"""Squared distance (px²) given to a pixel inside a triangle that has no contour edge
(`union="nearest"`): far inside, `D = 1`."""


def _geometry(tri, px, py, contour=None):
    """`x`-ingredients for pairs: triangles (N, 3, 2) against pixels (N, P) each.

    Returns `(d2, inside, edge, t, qx, qy)`, each (N, P): the squared distance to the
    nearest edge, whether the pixel is strictly inside, which edge (0: v0→v1, 1: v1→v2,
    2: v2→v0), the parameter of the nearest point on it and the vector from it to the pixel.
    With `contour` ((N, 3) bool, edge `e` from vertex `e` to `e + 1`), `d2` of a pixel
    inside is to the nearest contour edge (`FAR` when there is none; the rest is unchanged).
    """
    best = None
    signs = []
    d2_contour = jnp.inf
    for e in range(3):
        ax, ay = tri[:, e, 0, None], tri[:, e, 1, None]
        bx, by = tri[:, (e + 1) % 3, 0, None], tri[:, (e + 1) % 3, 1, None]
        ex, ey = bx - ax, by - ay
        ee = ex * ex + ey * ey
        # A zero-length edge is a point (t = 0); `tiny` keeps 1/ee finite, so no 0·inf.
        inv = jnp.where(ee > jnp.finfo(ee.dtype).tiny, 1.0 / ee, 0.0)
        apx, apy = px - ax, py - ay
        t = jnp.clip((apx * ex + apy * ey) * inv, 0.0, 1.0)
        qx, qy = apx - t * ex, apy - t * ey
        d2 = qx * qx + qy * qy
        signs.append(ex * apy - ey * apx)
        if contour is not None:
            d2_contour = jnp.minimum(d2_contour, jnp.where(contour[:, e, None], d2, jnp.inf))
        if best is None:
            best = (d2, jnp.zeros(d2.shape, jnp.int8), t, qx, qy)
        else:
            closer = d2 < best[0]
            best = (
                jnp.where(closer, d2, best[0]),
                jnp.where(closer, jnp.int8(e), best[1]),
                jnp.where(closer, t, best[2]),
                jnp.where(closer, qx, best[3]),
                jnp.where(closer, qy, best[4]),
            )
    c0, c1, c2 = signs
    inside = ((c0 > 0) & (c1 > 0) & (c2 > 0)) | ((c0 < 0) & (c1 < 0) & (c2 < 0))
    d2, edge, t, qx, qy = best  # pyright: ignore[reportGeneralTypeIssues]  (set by e = 0)
    if contour is not None:
        d2 = jnp.where(inside, jnp.where(jnp.isfinite(d2_contour), d2_contour, FAR), d2)
    return d2, inside, edge, t, qx, qy


def contour_edges(xy, faces) -> Array:
    """`(faces, 3)` bool: edge `e` (vertex `e` → `e + 1`) of each face is a contour edge,
    shared with a face of the other facing in projection (one turned to the viewer, one
    away). Open edges are not: the parent tube's open end and the children's first rings
    meet inside the bundle (`model/_mesh.py`). No derivative (the facings are discrete)."""
    xy = jax.lax.stop_gradient(xy)
    a, b = faces, jnp.roll(faces, -1, axis=1)
    n = jnp.max(faces) + 1
    key = (jnp.minimum(a, b) * n + jnp.maximum(a, b)).ravel()
    order = jnp.argsort(key)
    ordered = key[order]
    same = ordered[1:] == ordered[:-1]
    after = jnp.concatenate([same, jnp.zeros(1, bool)])
    before = jnp.concatenate([jnp.zeros(1, bool), same])
    slots = jnp.arange(key.shape[0])
    partner_sorted = jnp.where(
        after,
        order[jnp.minimum(slots + 1, key.shape[0] - 1)],
        jnp.where(before, order[jnp.maximum(slots - 1, 0)], -1),
    )
    partner = jnp.zeros_like(order).at[order].set(partner_sorted)
    tri = xy[faces]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    facing = jnp.sign(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    own = jnp.repeat(facing, 3)
    other = jnp.where(partner >= 0, facing[jnp.maximum(partner, 0) // 3], 0.0)
    return (own * other < 0).reshape(faces.shape)


def _pixels(origins, offsets, tile_id):
    o = origins[tile_id]
    return o[:, 0, None] + offsets[None, :, 0], o[:, 1, None] + offsets[None, :, 1]


# -------------------------------------------------------------------- forward/backward


def _x(d2, inside, sigma, grow):
    """`x` per pair and pixel, and `|s| / d` (the chain rule's factor from `d²` to `x`)."""
    if not grow:
        return jnp.where(inside, d2, -d2) / sigma, None
    d = jnp.sqrt(d2)
    s = jnp.where(inside, d, -d) + grow
    # ∂x/∂(d²) = |s| / (σ d) · (±1); where d = 0 the nearest point is the pixel itself and
    # the direction `q` is 0, so the factor's value there does not matter.
    ratio = jnp.where(d > 0, jnp.abs(s) / jnp.where(d > 0, d, 1.0), 0.0)
    return s * jnp.abs(s) / sigma, ratio


def _pair_x(tri_pairs, tile_id, valid, sigma, origins, offsets, x_cut, grow, contour=None):
    """`x` per pair and pixel (N, P), and which of them count (above the cut-off, valid)."""
    px, py = _pixels(origins, offsets, tile_id)
    d2, inside, *_ = _geometry(tri_pairs, px, py, contour)
    x, _ = _x(d2, inside, sigma, grow)
    return x, (x >= x_cut) & valid[:, None]


def _log_transmittance(tri_pairs, tile_id, valid, sigma, origins, offsets, tiles, x_cut, grow):
    """`S = Σ softplus(x_k)` per tile pixel (tiles, P), and nothing else."""
    x, keep = _pair_x(tri_pairs, tile_id, valid, sigma, origins, offsets, x_cut, grow)
    terms = jnp.where(keep, jax.nn.softplus(x), 0.0)
    return jax.ops.segment_sum(terms, tile_id, num_segments=tiles)


def _make_core(image_size, tile, x_cut, grow):
    tiles_x, tiles_y = _grid(image_size, tile)
    tiles = tiles_x * tiles_y

    @jax.custom_vjp
    def core(tri_pairs, sigma, tile_id, valid):
        origins = _tile_origins(image_size, tile, tri_pairs.dtype)
        offsets = _tile_offsets(tile, tri_pairs.dtype)
        s = _log_transmittance(
            tri_pairs, tile_id, valid, sigma, origins, offsets, tiles, x_cut, grow
        )
        return -jnp.expm1(-s)

    def fwd(tri_pairs, sigma, tile_id, valid):
        origins = _tile_origins(image_size, tile, tri_pairs.dtype)
        offsets = _tile_offsets(tile, tri_pairs.dtype)
        s = _log_transmittance(
            tri_pairs, tile_id, valid, sigma, origins, offsets, tiles, x_cut, grow
        )
        return -jnp.expm1(-s), (tri_pairs, sigma, tile_id, valid, s)

    def bwd(res, g):
        tri_pairs, sigma, tile_id, valid, s = res
        origins = _tile_origins(image_size, tile, tri_pairs.dtype)
        offsets = _tile_offsets(tile, tri_pairs.dtype)
        # ∂A/∂x_k = exp(−S) · D_k at every pixel; first the per-pixel factor g · exp(−S).
        w = (g * jnp.exp(-s))[tile_id]
        px, py = _pixels(origins, offsets, tile_id)
        d2, inside, edge, t, qx, qy = _geometry(tri_pairs, px, py)
        x, ratio = _x(d2, inside, sigma, grow)
        keep = (x >= x_cut) & valid[:, None]
        gx = jnp.where(keep, w * jax.nn.sigmoid(x), 0.0)  # ∂L/∂x per pair and pixel
        g_sigma = -jnp.sum(gx * x) / sigma
        # x = ±d²/σ (times |s|/d when grown) and ∂d²/∂a = −2(1 − t) q, ∂d²/∂b = −2 t q on
        # the nearest edge a→b.
        c = jnp.where(inside, gx, -gx) * (-2.0 / sigma)
        if ratio is not None:
            c = c * ratio
        ct, c1t = c * t, c * (1.0 - t)
        m0, m1, m2 = edge == 0, edge == 1, edge == 2
        weights = (
            jnp.where(m0, c1t, 0.0) + jnp.where(m2, ct, 0.0),  # vertex 0: a of e0, b of e2
            jnp.where(m0, ct, 0.0) + jnp.where(m1, c1t, 0.0),  # vertex 1: b of e0, a of e1
            jnp.where(m1, ct, 0.0) + jnp.where(m2, c1t, 0.0),  # vertex 2: b of e1, a of e2
        )
        g_tri = jnp.stack(
            [jnp.stack([jnp.sum(wv * qx, axis=1), jnp.sum(wv * qy, axis=1)], -1) for wv in weights],
            axis=1,
        )
        return g_tri, g_sigma.astype(sigma.dtype), None, None

    core.defvjp(fwd, bwd)
    return core


def _nearest_image(tri_pairs, contour, sigma, tile_id, valid, image_size, tile, x_cut, grow):
    """`A = D(max_k x_k)` per tile pixel (`union="nearest"`), without a derivative."""
    tiles_x, tiles_y = _grid(image_size, tile)
    origins = _tile_origins(image_size, tile, tri_pairs.dtype)
    offsets = _tile_offsets(tile, tri_pairs.dtype)
    x, keep = _pair_x(tri_pairs, tile_id, valid, sigma, origins, offsets, x_cut, grow, contour)
    x = jnp.where(keep, x, -jnp.inf)
    top = jax.ops.segment_max(x, tile_id, num_segments=tiles_x * tiles_y)  # −inf: no pair
    return jax.nn.sigmoid(top)


def _untile(a, image_size, tile):
    width, height = image_size
    tiles_x, tiles_y = _grid(image_size, tile)
    a = a.reshape(tiles_y, tiles_x, tile, tile).transpose(0, 2, 1, 3)
    return a.reshape(tiles_y * tile, tiles_x * tile)[:height, :width]


def _check_inputs(xy, faces, image_size):
    xy = jnp.asarray(xy)
    faces = jnp.asarray(faces)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy must have shape (vertices, 2), got {xy.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] < 1:
        raise ValueError(
            f"faces must have shape (faces, 3) with at least one face, got {faces.shape}"
        )
    if not jnp.issubdtype(faces.dtype, jnp.integer):
        raise TypeError(f"faces must be integers, got dtype {faces.dtype}")
    if not jnp.issubdtype(xy.dtype, jnp.floating):
        xy = xy.astype(float)
    try:
        width, height = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (width, height), got {image_size!r}") from None
    if width < 1 or height < 1:
        raise ValueError(f"image_size must be positive, got {image_size!r}")
    return xy, faces, (width, height)


def soft_silhouette(
    xy: Float[Array, "vertices 2"] | ArrayLike,
    faces: Faces | ArrayLike,
    image_size: tuple[int, int],
    settings: SilhouetteSettings,
) -> SilhouetteResult:
    """The soft silhouette of a projected mesh (SoftRas eqs 1 and 5, see the module docs).

    Args:
        xy: `(vertices, 2)` pixel coordinates of the vertices (`project(camera, v)[0]`).
        faces: `(faces, 3)` vertex indices, any winding; constant per topology.
        image_size: `(width, height)` in pixels; static.
        settings: `σ`, tiling, capacity and cut-off.

    Returns:
        `SilhouetteResult` with `image` `(height, width)` in `[0, 1]`. Check `overflow`:
        when it is not 0, pairs were dropped and the image is wrong; render again with
        `capacity ≥ needed` (`soft_silhouette_auto` does). Differentiable in `xy` and
        `settings.sigma` with `union="product"` (`"nearest"` has no derivative); `jit`
        and `vmap` work (tested over vertices: bundles, frames).

    Example:
        >>> import jax.numpy as jnp
        >>> xy = jnp.array([[2.0, 2.0], [14.0, 2.0], [2.0, 14.0]])
        >>> out = soft_silhouette(xy, jnp.array([[0, 1, 2]]), (16, 16), SilhouetteSettings(0.5))
        >>> round(float(out.image[4, 4]), 3), int(out.overflow)
        (1.0, 0)

    Always through one compiled program per image size and static settings, inside a trace
    too (where it is inlined): run op by op outside `jit`, each call dispatched its many
    small operations one by one.
    """
    xy, faces, image_size = _check_inputs(xy, faces, image_size)
    return _compiled_silhouette(xy, faces, image_size, settings)


@eqx.filter_jit
def _compiled_silhouette(xy, faces, image_size, settings) -> SilhouetteResult:
    """`soft_silhouette`'s body, on checked inputs (`image_size` a static pair of ints)."""
    tri = xy[faces]
    sigma = settings.sigma.astype(xy.dtype)
    k, tile_id, valid, needed = _bin(
        jax.lax.stop_gradient(tri),
        jax.lax.stop_gradient(jnp.sqrt(sigma * -settings.x_cut) + settings.grow),
        image_size,
        settings.tile,
        settings.capacity,
    )
    if settings.union == "nearest":
        tiled = _nearest_image(
            jax.lax.stop_gradient(tri[k]), contour_edges(xy, faces)[k],
            jax.lax.stop_gradient(sigma), tile_id, valid, image_size, settings.tile,
            settings.x_cut, settings.grow,
        )  # fmt: skip
    else:
        core = _make_core(image_size, settings.tile, settings.x_cut, settings.grow)
        tri_pairs, tile_id, valid = jax.lax.optimization_barrier((tri[k], tile_id, valid))
        tiled = core(tri_pairs, sigma, tile_id, valid)
    image = _untile(tiled, image_size, settings.tile)
    overflow = jnp.maximum(needed - settings.capacity, 0)
    return SilhouetteResult(image=image, needed=needed, overflow=overflow)


def pairs_needed(
    xy: Float[Array, "*batch vertices 2"] | ArrayLike,
    faces: Faces | ArrayLike,
    image_size: tuple[int, int],
    settings: SilhouetteSettings,
) -> Int[Array, "*batch"]:
    """How many (tile, triangle) pairs `soft_silhouette` needs: the capacity that suffices.

    Cheap (a bounding-box pass, no pixels); `xy` may carry leading batch axes.
    """
    xy = jnp.asarray(xy)
    faces = jnp.asarray(faces)
    radius = settings.radius()
    _, _, image_size = _check_inputs(xy.reshape(-1, xy.shape[-1]), faces, image_size)

    def one(v):
        t0, t1 = _tile_ranges(v[faces], radius, image_size, settings.tile)
        span = jnp.maximum(t1 - t0 + 1, 0)
        return jnp.sum(span[:, 0] * span[:, 1])

    flat = xy.reshape(-1, *xy.shape[-2:])
    return jax.vmap(one)(flat).reshape(xy.shape[:-2])


def _round_capacity(n: int) -> int:
    """Capacity for `n` pairs, rounded up to 1, 1.5 × a power of two (few distinct traces)."""
    n = max(int(n), 256)
    p = 1 << (n - 1).bit_length()
    return p * 3 // 4 if p * 3 // 4 >= n else p


def soft_silhouette_auto(
    render: Callable[[SilhouetteSettings], SilhouetteResult],
    settings: SilhouetteSettings,
    max_capacity: int = 1 << 22,
) -> tuple[SilhouetteResult, SilhouetteSettings]:
    """Call `render(settings)` and retry with more capacity until nothing overflows.

    Python-level (outside `jit`): `render` is typically a jitted function of the settings
    that projects and rasterises (possibly `vmap`ped; the largest `needed` wins). Returns the
    result and the settings that sufficed, to reuse for the next iterations of a fit.
    Capacities are rounded to a few sizes so that retries retrace rarely.

    Raises:
        ValueError: if more than `max_capacity` pairs would be needed.
    """
    while True:
        result = render(settings)
        needed = int(jnp.max(result.needed))
        if needed <= settings.capacity:
            return result, settings
        capacity = _round_capacity(needed)
        if capacity > max_capacity:
            raise ValueError(
                f"soft silhouette needs {needed} (tile, triangle) pairs, more than "
                f"max_capacity={max_capacity}; lower sigma or the resolution"
            )
        settings = dataclasses.replace(settings, capacity=capacity)


__all__ = [
    "SilhouetteSettings",
    "SilhouetteResult",
    "soft_silhouette",
    "soft_silhouette_auto",
    "pairs_needed",
    "sigma_schedule",
]
