"""Sub-axis frames along a guide curve (`model.md` §2, eqs 2.1–2.2).

`e_y` is the unit tangent; `e_z` is the B-spline blend of the sub-axes `d_k` (eq 2.1),
made orthogonal to `e_y` and normalised (Gram–Schmidt — the thesis omits this, and without
it the section shears); `e_x = e_y × e_z` (eq 2.2). Frames are right-handed and
orthonormal. Degenerate inputs (a zero tangent where control points coincide, a blended
sub-axis parallel to the tangent) fall back to a given direction with NaN-free gradients.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from model import _bspline

_TINY = 1e-20


# Small fixed-size contractions written out: on CPU, XLA runs these as one fused elementwise
# kernel, where a batched matmul or reduction over an axis of 3 or 4 is a kernel of its own.
def dot3(a, b):
    """`Σ a_i b_i` over the last axis (size 3), keeping it as size 1."""
    return a[..., 0:1] * b[..., 0:1] + a[..., 1:2] * b[..., 1:2] + a[..., 2:3] * b[..., 2:3]


def cross3(a, b):
    """`a × b` over the last axis."""
    ax, ay, az = a[..., 0:1], a[..., 1:2], a[..., 2:3]
    bx, by, bz = b[..., 0:1], b[..., 1:2], b[..., 2:3]
    return jnp.concatenate([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def combine(weights, points):
    """`weights @ points` for `(n, c)` weights and `(c, 3)` points, as a sum of `c` terms."""
    total = weights[:, 0:1] * points[0]
    for k in range(1, points.shape[0]):
        total = total + weights[:, k : k + 1] * points[k]
    return total


def safe_normalize(v: Float[Array, "*batch 3"], fallback: Float[Array, "*batch 3"]):
    """`v / |v|`, or `fallback` (assumed unit) where `|v|` is ~0; gradients stay finite."""
    norm2 = dot3(v, v)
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
    w = helper - dot3(helper, v) * v
    return w * jax.lax.rsqrt(dot3(w, w))


def frames_from(
    tangent: Float[Array, "n 3"],
    sub_axis: Float[Array, "n 3"],
    tangent_fallback: Float[Array, "n 3"],
) -> tuple[Float[Array, "n 3"], Float[Array, "n 3"], Float[Array, "n 3"]]:
    """Orthonormal right-handed `(e_x, e_y, e_z)` from a tangent and a blended sub-axis."""
    e_y = safe_normalize(tangent, tangent_fallback)
    z = sub_axis - dot3(sub_axis, e_y) * e_y
    e_z = safe_normalize(z, any_perpendicular(e_y))
    e_x = cross3(e_y, e_z)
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
    basis = _bspline.basis(t, c)
    dtype = control_points.dtype
    if isinstance(basis, np.ndarray):  # static parameters: constant matrices
        basis = jnp.asarray(basis, dtype)
    derivative = jnp.asarray(_bspline.basis_derivative(t, c), dtype)
    centre = combine(basis, control_points)
    tangent = combine(derivative, control_points)
    sub_axis = combine(basis, sub_axes)
    if tangent_fallback is None:
        down = jnp.array([0.0, -1.0, 0.0], control_points.dtype)
        chord = safe_normalize(control_points[-1] - control_points[0], down)
        tangent_fallback = jnp.broadcast_to(chord, tangent.shape)
    e_x, e_y, e_z = frames_from(tangent, sub_axis, tangent_fallback)
    return centre, e_x, e_y, e_z
