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
from jaxtyping import Array, ArrayLike, Float

from model import _bspline
from model._stages import materialise

_TINY = 1e-20
_PARALLEL = 1e-4
"""A blended sub-axis whose part orthogonal to the tangent is shorter than `√_PARALLEL` of
its length (within ~0.6° of the tangent) counts as parallel to it. One float32 Gram–Schmidt
step leaves the orthogonal part off by ~ε·|sub-axis| (ε = 6e-8), so the normalised `e_z`
is off orthogonal by ~ε/√_PARALLEL: 6e-6 here (a smaller threshold let hypothesis find
frames visibly off orthogonal: `tests/model/test_mesh.py`' examples). A second step would
fix it too, but it changes every frame by round-off (and every fit's path with
it); the threshold changes nothing away from the tangent."""

# Vectors inside the frame computation are kept as their three component arrays. Normalising
# an `(n, 3)` array broadcasts each row's norm over the row, and XLA:CPU does not fuse an
# expensive op (the reciprocal square root) through a broadcast: every norm became a kernel
# of its own. With components, each stage below (`materialise`) is one kernel.
Components = tuple[Float[Array, "*n"], Float[Array, "*n"], Float[Array, "*n"]]


def _components(v: Float[Array, "*n 3"]) -> Components:
    return v[..., 0], v[..., 1], v[..., 2]


def _dot(a: Components, b: Components):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Components, b: Components) -> Components:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _combine(weights: Float[Array, "n c"], points: Float[Array, "*guides c 3"]) -> Components:
    """`weights @ points` per component, `(*guides, n)`, as a sum of `c` terms (c is small)."""
    c = points.shape[-2]
    x, y, z = (
        sum(
            (weights[:, k] * points[..., k, i, None] for k in range(1, c)),
            weights[:, 0] * points[..., 0, i, None],
        )
        for i in range(3)
    )
    return x, y, z


def _normalised(v: Components, fallback: Components, floor=_TINY) -> Components:
    """`v / |v|`, or `fallback` (assumed unit) where `|v|²` is not above `floor`; gradients
    stay finite."""
    norm2 = _dot(v, v)
    ok = norm2 > floor
    # Double `where`: the unused branch never sees a zero norm, so its gradient is finite.
    inverse = jax.lax.rsqrt(jnp.where(ok, norm2, 1.0))
    x, y, z = (
        jnp.where(ok, jnp.where(ok, x, 1.0) * inverse, f) for x, f in zip(v, fallback, strict=True)
    )
    return x, y, z


def _perpendicular(v: Components) -> Components:
    """A unit vector perpendicular to the unit vector `v` (for degenerate sub-axes).

    `h − (h·v) v` normalised, for `h = z` (or `x` where `v` is near `z`); for a unit `v` its
    squared length is `1 − (h·v)²`, which keeps the expression free of reused temporaries.
    """
    near_z = jnp.abs(v[2]) >= 0.9
    along = jnp.where(near_z, v[0], v[2])  # h·v
    inverse = jax.lax.rsqrt(1.0 - along * along)
    w = (
        jnp.where(near_z, 1.0, 0.0) - along * v[0],
        -along * v[1],
        jnp.where(near_z, 0.0, 1.0) - along * v[2],
    )
    return w[0] * inverse, w[1] * inverse, w[2] * inverse


def _stack(v: Components) -> Float[Array, "*n 3"]:
    return jnp.stack(v, axis=-1)


def _orthogonal_part(v: Components, unit: Components) -> Components:
    """`v` less its component along `unit` (Gram–Schmidt)."""
    along = _dot(v, unit)
    return v[0] - along * unit[0], v[1] - along * unit[1], v[2] - along * unit[2]


def guide_frames(
    control_points: Float[Array, "*guides c 3"],
    sub_axes: Float[Array, "c 3"],
    t: Float[ArrayLike, " n"],
    tangent_fallback: Float[Array, "n 3"] | None = None,
):
    """Centre `M(t)` and frame `(e_x, e_y, e_z)` at each `t` of a guide (eqs 2.1–2.2).

    Returns four arrays of shape `(*guides, n, 3)`: leading axes of `control_points` are
    several guides sharing `sub_axes` and `t` (the children of a split). Where a curve has
    no tangent (coincident control points), `e_y` is `tangent_fallback` (default: the
    root-to-tip direction, or `-y` if that is zero too). Computed in three stages
    (`materialise`, one kernel each): centre and `e_y`; the blended sub-axis' part
    orthogonal to `e_y`; `e_z`, that part normalised. (With the first two in one stage,
    every element of the second re-evaluated `e_y` and its norm.)
    """
    c = control_points.shape[-2]
    basis = _bspline.basis(t, c)
    dtype = control_points.dtype
    if isinstance(basis, np.ndarray):  # static parameters: constant matrices
        basis = jnp.asarray(basis, dtype)
    derivative = jnp.asarray(_bspline.basis_derivative(t, c), dtype)
    if tangent_fallback is None:
        chord = _components(control_points[..., -1:, :] - control_points[..., :1, :])
        down = (
            jnp.full_like(chord[0], 0.0),
            jnp.full_like(chord[0], -1.0),
            jnp.full_like(chord[0], 0.0),
        )
        fallback = _normalised(chord, down)  # (*guides, 1): broadcasts along t
    else:
        fallback = _components(tangent_fallback)
    centre = _combine(basis, control_points)
    e_y = _normalised(_combine(derivative, control_points), fallback)
    centre, e_y = materialise(_stack(centre), _stack(e_y))
    e_y = _components(e_y)
    blend = _combine(basis, sub_axes)
    z, floor = materialise(
        _stack(_orthogonal_part(blend, e_y)), _PARALLEL * _dot(blend, blend) + _TINY
    )
    (e_z,) = materialise(_stack(_normalised(_components(z), _perpendicular(e_y), floor)))
    # e_x is cheap given e_y and e_z: left to fuse into whatever uses it.
    e_x = _stack(_cross(e_y, _components(e_z)))
    return centre, e_x, _stack(e_y), e_z
