"""The split: chord, child guides and child sections (`model.md` §4, eqs 2.6–2.17).

All section geometry is 2D in the local `(x, z)` plane of a frame (`e_x`, `e_z`), measured
on the *untapered* section polygon; callers scale by the taper `w(t)`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from model import _bspline
from model._stages import materialise


def ring_angles(sides: int) -> np.ndarray:
    """`θ_i = 2πi/M`, the vertex angles of the section polygon (eq 2.3)."""
    return 2.0 * np.pi * np.arange(sides) / sides


def section_polygon(a, b, sides: int) -> Float[Array, "M 2"]:
    """The untapered section `P_i = (a cos θ_i, b sin θ_i)` in local `(x, z)` (eq 2.3)."""
    theta = jnp.asarray(ring_angles(sides), dtype=jnp.result_type(a))
    return jnp.stack([a * jnp.cos(theta), b * jnp.sin(theta)], axis=-1)


def ellipse_radius(a, b, direction: Float[Array, " 2"]) -> Float[Array, ""]:
    """Distance from the centre to the ellipse `(x/a)² + (z/b)² = 1` along unit `direction`."""
    return jax.lax.rsqrt((direction[0] / a) ** 2 + (direction[1] / b) ** 2)


def polygon_exit(a, b, sides: int, direction: Float[Array, " 2"]) -> Float[Array, ""]:
    """Distance from the centre to the section polygon's boundary along unit `direction`.

    The polygon is `P_i = (a cos θ_i, b sin θ_i)`: the ray crosses the edge `P_k P_{k+1}`
    whose parametric angles bracket the ray's own parametric angle
    `atan2(d_z / b, d_x / a)` (the affine image of a regular polygon keeps the order), and
    meets it at `Q0` of eqs 2.9–2.11. Written without reductions, so it fuses into one kernel.
    """
    step = 2.0 * np.pi / sides
    theta = jnp.arctan2(direction[1] / b, direction[0] / a)
    k = jnp.floor(theta / step)
    t0, t1 = k * step, (k + 1.0) * step
    ax, az = a * jnp.cos(t0), b * jnp.sin(t0)
    bx, bz = a * jnp.cos(t1), b * jnp.sin(t1)
    # The ray s·d meets the line A + λ(B − A) at s = (A × B) / (d × (B − A)).
    return (ax * bz - az * bx) / (direction[0] * (bz - az) - direction[1] * (bx - ax))


class Chord:
    """Half-chords and child placement on the untapered section (eqs 2.6–2.13, corrected).

    The half-chords are measured on the ellipse the section polygon is inscribed in,
    not on the polygon's edges (eqs 2.7–2.11). The two agree whenever `L` points at a
    polygon vertex, but the polygon's chord has a kink in `β` at every vertex direction
    (at every multiple of π/2 when 4 divides `M`), which would make `β` non-differentiable
    exactly where a fit starts; the ellipse's chord is smooth in `β`.

    Attributes (all untapered, local `(x, z)`):
        a, b: the section's semi-axes.
        axis: split direction `L = (cos β, sin β)`.
        normal: `L⊥ = (−sin β, cos β)`.
        half: `h∥ = |Q0|`; `half_normal`: `h⊥ = |V|`.
        cuts: `(q + 1,)` cut positions along `L`, from `+h∥` (Q0) to `−h∥` (Q1).
        offsets: `(q,)` child centre offsets along `L`, `h∥ (1 − 2 c_j)` (corrected eq 2.13).
    """

    def __init__(self, a, b, ratios: Float[Array, " q"], beta):
        self.a, self.b = a, b
        self.axis = jnp.stack([jnp.cos(beta), jnp.sin(beta)])  # materialised below
        self.normal = jnp.stack([-self.axis[1], self.axis[0]])
        self.half = ellipse_radius(a, b, self.axis)
        self.half_normal = ellipse_radius(a, b, self.normal)
        # Prefix sums written out (q is small): a cumsum is a kernel of its own on CPU.
        partial = [jnp.zeros((), ratios.dtype)]
        for j in range(ratios.shape[0]):
            partial.append(partial[-1] + ratios[j])
        before = jnp.stack(partial)
        self.cuts = self.half * (1.0 - 2.0 * before)
        centre_fraction = before[:-1] + 0.5 * ratios
        self.offsets = self.half * (1.0 - 2.0 * centre_fraction)
        # One stage (`model._stages`): every consumer reads these from one buffer.
        fields = ("axis", "normal", "half", "half_normal", "cuts", "offsets")
        for name, value in zip(
            fields, materialise(*(getattr(self, f) for f in fields)), strict=True
        ):
            setattr(self, name, value)


def child_slices(polygon: Float[Array, "M 2"], chord: Chord) -> Float[Array, "q M 2"]:
    """Each child's root ring: the slice of the section between its two cut lines.

    Vertex `i` of child `j` is where the segment from the child's centre (on the chord) to
    the parent vertex `P_i` leaves child `j`'s band: `P_i` itself when it lies in the band,
    else the crossing with the cut line. The parent polygon is convex, so these points lie
    on the slice's boundary, in order, all distinct, and move continuously with the
    parameters. Every parent vertex lies unchanged on exactly one child's ring, so the
    union's extent in every direction is the parent's. (The slice's corners themselves are
    not vertices: the resampled rings miss slivers there, inside the outline.) Returned
    relative to each child's centre, untapered, in local `(x, z)`.
    """
    along = polygon[:, 0] * chord.axis[0] + polygon[:, 1] * chord.axis[1]  # (M,)
    # Cuts and ray origins must lie inside the polygon. The ellipse's chord reaches past the
    # polygon's between vertices, so a thin outer child's cut or centre may fall outside:
    # clamp them just inside the polygon's own chord (this only acts for such children).
    edge = 0.999 * polygon_exit(chord.a, chord.b, polygon.shape[0], chord.axis)
    # Each band's extent on the chord; the outermost cuts (±h∥) clip to ±edge.
    high = jnp.clip(chord.cuts[:-1], -edge, edge)  # (q,)
    low = jnp.clip(chord.cuts[1:], -edge, edge)
    # The outer children own everything beyond the first and last interior cuts: the
    # polygon reaches past ±h∥ along L when L is not one of the ellipse's axes.
    child = np.arange(high.shape[0])
    upper = jnp.where(child == 0, jnp.inf, high)[:, None]  # (q, 1)
    lower = jnp.where(child == child[-1], -jnp.inf, low)[:, None]
    margin = 0.01 * (high - low)
    centre = jnp.clip(chord.offsets, low + margin, high - margin)[:, None]  # ray origins, along L
    upper, lower, centre = materialise(upper, lower, centre)
    reach = along[None, :] - centre  # (q, M)
    beyond_upper = along[None, :] > upper
    beyond_lower = along[None, :] < lower
    beyond = beyond_upper | beyond_lower
    # Double `where` keeps the outer sides' infinite cuts out of the gradient.
    safe_reach = jnp.where(beyond, reach, 1.0)
    cut = jnp.where(beyond_upper, upper, jnp.where(beyond_lower, lower, centre + 1.0))
    fraction = jnp.where(beyond, (cut - centre) / safe_reach, 1.0)
    origin = centre[..., None] * chord.axis  # (q, 1, 2)
    child_centre = chord.offsets[:, None, None] * chord.axis
    return origin - child_centre + fraction[..., None] * (polygon[None] - origin)


def child_ellipses(chord: Chord, ratios: Float[Array, " q"], sides: int) -> Float[Array, "q M 2"]:
    """Each child's own section away from the root (eqs 2.16–2.17, restated), untapered.

    Semi-axes `f_j h∥` along `L` and `h⊥` along `L⊥`. Vertex `i` sits at angle
    `θ_i − β` from `L`, i.e. near the parent's vertex `i`, so the blend from the slice does
    not twist (and at `β = 0` this is exactly eq 2.16's `2πi/M`). The angle differences are
    expanded with `L = (cos β, sin β)`, which the chord has already evaluated.
    """
    theta = ring_angles(sides)
    cos_t = jnp.asarray(np.cos(theta), ratios.dtype)
    sin_t = jnp.asarray(np.sin(theta), ratios.dtype)
    cos_phi = cos_t * chord.axis[0] + sin_t * chord.axis[1]  # cos(θ − β)
    sin_phi = sin_t * chord.axis[0] - cos_t * chord.axis[1]  # sin(θ − β)
    along = (ratios * chord.half)[:, None] * cos_phi[None, :]
    across = chord.half_normal * sin_phi[None, :]
    return (
        along[..., None] * chord.axis
        + jnp.broadcast_to(across, along.shape)[..., None] * chord.normal
    )


def child_guides(
    control_points: Float[Array, "c 3"],
    samples: Float[Array, "c 3"],
    frames: tuple[Float[Array, "c 3"], Float[Array, "c 3"], Float[Array, "c 3"]],
    offsets_world: Float[Array, " q"],
    axis: Float[Array, " 2"],
    child_offsets: Float[Array, "q c 3"],
) -> Float[Array, "q c 3"]:
    """Child guide control points (eq 2.14, corrected).

    `samples[g] = M(t_g)` at `t_g = u + g/(c−1)(1 − u)`; each is offset by `δ_j` along the
    split direction `axis = L = (cos β, sin β)` transported to `t_g`, `cos β e_x + sin β e_z`,
    plus the edit offset `R(t_g) D_{j,g}` (`D_{j,0}` forced to 0 so the root stays on the
    chord).

    Deviation from the printed eq 2.14: the offset points are the points the child guide
    *passes through* at `n = g/(c−1)`, not its control points. Using samples of a curve as
    control points does not reproduce the curve, so a child of a curved parent would leave
    the junction along the chord with a kink; interpolating them makes an unedited child
    (`δ = 0`, `D = 0`) continue the parent exactly for `c = 4`, as invariant 5 wants.
    """
    e_x, e_y, e_z = frames
    split_dir = axis[0] * e_x + axis[1] * e_z  # (c, 3)
    keep = jnp.asarray(np.arange(control_points.shape[0]) > 0, samples.dtype)[None, :, None]
    edits = child_offsets * keep  # (q, c, 3)
    # R(t_g) D_{j,g}: the offset's local (x, y, z) along the frame's axes.
    edits_world = edits[..., 0:1] * e_x + edits[..., 1:2] * e_y + edits[..., 2:3] * e_z
    through = samples[None] + offsets_world[:, None, None] * split_dir[None] + edits_world
    solve = _bspline.interpolation_matrix(control_points.shape[0])  # constant (c, c)
    rows = []
    for k in range(solve.shape[0]):  # written out: c is small and the weights are constants
        terms = [
            float(solve[k, g]) * through[:, g] for g in range(solve.shape[1]) if solve[k, g] != 0
        ]
        rows.append(sum(terms[1:], terms[0]))
    return jnp.stack(rows, axis=1)
