"""Sub-axis frames along a guide curve (`model.md` §2, eqs 2.1–2.2).

`e_y` is the unit tangent; `e_z` is the B-spline blend of the sub-axes `d_k` (eq 2.1),
made orthogonal to `e_y` and normalised (Gram–Schmidt — the thesis omits this, and without
it the section shears); `e_x = e_y × e_z` (eq 2.2). Frames are right-handed and
orthonormal. Degenerate inputs (a zero tangent where control points coincide, a blended
sub-axis parallel to the tangent) fall back to a given direction with NaN-free gradients.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from model import _bspline

_TINY = 1e-20


def safe_normalize(v: Float[Array, "*batch 3"], fallback: Float[Array, "*batch 3"]):
    """`v / |v|`, or `fallback` (assumed unit) where `|v|` is ~0; gradients stay finite."""
    norm2 = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = norm2 > _TINY
    # Double `where`: the unused branch never sees a zero norm, so its gradient is finite.
    v_safe = jnp.where(ok, v, jnp.ones_like(v))
    return jnp.where(ok, v_safe / jnp.sqrt(jnp.where(ok, norm2, 1.0)), fallback)


def any_perpendicular(v: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3"]:
    """A unit vector perpendicular to the unit vector `v` (for degenerate sub-axes)."""
    helper = jnp.where(
        jnp.abs(v[..., 2:3]) < 0.9,
        jnp.array([0.0, 0.0, 1.0], v.dtype),
        jnp.array([1.0, 0.0, 0.0], v.dtype),
    )
    w = helper - jnp.sum(helper * v, axis=-1, keepdims=True) * v
    return w / jnp.linalg.norm(w, axis=-1, keepdims=True)


def frames_from(
    tangent: Float[Array, "n 3"],
    sub_axis: Float[Array, "n 3"],
    tangent_fallback: Float[Array, "n 3"],
) -> tuple[Float[Array, "n 3"], Float[Array, "n 3"], Float[Array, "n 3"]]:
    """Orthonormal right-handed `(e_x, e_y, e_z)` from a tangent and a blended sub-axis."""
    e_y = safe_normalize(tangent, tangent_fallback)
    z = sub_axis - jnp.sum(sub_axis * e_y, axis=-1, keepdims=True) * e_y
    e_z = safe_normalize(z, any_perpendicular(e_y))
    e_x = jnp.cross(e_y, e_z)
    return e_x, e_y, e_z


def guide_frames(
    control_points: Float[Array, "c 3"],
    sub_axes: Float[Array, "c 3"],
    t: Float[Array, " n"],
    tangent_fallback: Float[Array, "n 3"] | None = None,
):
    """Centre `M(t)` and frame `(e_x, e_y, e_z)` at each `t` of a guide (eqs 2.1–2.2).

    Returns four arrays of shape `(n, 3)`. Where the curve has no tangent (coincident
    control points), `e_y` is `tangent_fallback` (default: the root-to-tip direction, or
    `-y` if that is zero too).
    """
    c = control_points.shape[0]
    centre = _bspline.basis(t, c) @ control_points
    tangent = _bspline.basis_derivative(t, c) @ control_points
    sub_axis = _bspline.basis(t, c) @ sub_axes
    if tangent_fallback is None:
        down = jnp.array([0.0, -1.0, 0.0], control_points.dtype)
        chord = safe_normalize(control_points[-1] - control_points[0], down)
        tangent_fallback = jnp.broadcast_to(chord, tangent.shape)
    e_x, e_y, e_z = frames_from(tangent, sub_axis, tangent_fallback)
    return centre, e_x, e_y, e_z
