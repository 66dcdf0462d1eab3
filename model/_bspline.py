"""Clamped (open-uniform) cubic B-splines: basis, evaluation, derivative (`model.md` §2).

The guide curve `M(t)`, `t ∈ [0, 1]`, has `c ≥ 4` control points and knots
`[0, 0, 0, 0, 1/(c-3), …, (c-4)/(c-3), 1, 1, 1, 1]`, so `M(0) = C_0` and `M(1) = C_{c-1}`.
With `c = 4` the curve is a cubic Bézier. Knots are static (they depend on `c` only);
the parameter `t` may be traced.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

DEGREE = 3


@functools.cache
def clamped_knots(control_points: int) -> tuple[float, ...]:
    """The open-uniform knot vector of a clamped cubic B-spline with `control_points` points."""
    if control_points < 4:
        raise ValueError(f"control_points must be at least 4, got {control_points}")
    inner = np.linspace(0.0, 1.0, control_points - DEGREE + 1)
    return tuple([0.0] * DEGREE + inner.tolist() + [1.0] * DEGREE)


def _basis_of_degree(t, knots: tuple[float, ...], degree: int, xp=jnp):
    """Cox–de Boor recursion: every basis function of `degree` at `t`, shape
    (n, len(knots) - degree - 1).

    `xp` is `jax.numpy` (traced `t`) or `numpy` (static `t`, float64, for constant matrices).
    """
    k = knots
    last_span = max(i for i in range(len(k) - 1) if k[i] < k[i + 1])
    cols = []
    for i in range(len(k) - 1):
        if k[i] < k[i + 1]:
            # Half-open spans, except the last non-empty one, which also owns t = 1.
            upper = (t <= k[i + 1]) if i == last_span else (t < k[i + 1])
            cols.append(xp.where((t >= k[i]) & upper, 1.0, 0.0).astype(t.dtype))
        else:
            cols.append(xp.zeros_like(t))
    for d in range(1, degree + 1):
        nxt = []
        for i in range(len(k) - d - 1):
            term = xp.zeros_like(t)
            if k[i + d] > k[i]:
                term = term + (t - k[i]) / (k[i + d] - k[i]) * cols[i]
            if k[i + d + 1] > k[i + 1]:
                term = term + (k[i + d + 1] - t) / (k[i + d + 1] - k[i + 1]) * cols[i + 1]
            nxt.append(term)
        cols = nxt
    return xp.stack(cols, axis=-1)


def _is_static(t) -> bool:
    return isinstance(t, np.ndarray)


def basis(t: Float[ArrayLike, " n"], control_points: int) -> Float[Array | np.ndarray, "n c"]:
    """Cubic basis functions `N_{k,3}(t)` of the clamped spline, one column per control point.

    A NumPy `t` gives a constant NumPy matrix (computed in float64 at trace time); a JAX
    `t` is traced. Four control points take the Bernstein closed form (fewer kernels).
    """
    if _is_static(t):
        return _basis_of_degree(np.clip(t, 0.0, 1.0), clamped_knots(control_points), DEGREE, xp=np)
    t = jnp.clip(jnp.asarray(t), 0.0, 1.0)
    if control_points == 4:
        s = 1.0 - t
        return jnp.stack([s * s * s, 3.0 * t * s * s, 3.0 * t * t * s, t * t * t], axis=-1)
    return _basis_of_degree(t, clamped_knots(control_points), DEGREE)


def basis_derivative(
    t: Float[ArrayLike, " n"], control_points: int
) -> Float[Array | np.ndarray, "n c"]:
    """`d N_{k,3} / dt` at `t`, one column per control point."""
    if not _is_static(t):
        t = jnp.clip(jnp.asarray(t), 0.0, 1.0)
        if control_points == 4:
            s = 1.0 - t
            return 3.0 * jnp.stack(
                [-s * s, s * s - 2.0 * t * s, 2.0 * t * s - t * t, t * t], axis=-1
            )
    xp = np if _is_static(t) else jnp
    t = xp.clip(t, 0.0, 1.0)
    k = clamped_knots(control_points)
    lower = _basis_of_degree(t, k, DEGREE - 1, xp=xp)  # (n, c + 1)
    cols = []
    for i in range(control_points):
        term = xp.zeros_like(t)
        if k[i + DEGREE] > k[i]:
            term = term + DEGREE / (k[i + DEGREE] - k[i]) * lower[:, i]
        if k[i + DEGREE + 1] > k[i + 1]:
            term = term - DEGREE / (k[i + DEGREE + 1] - k[i + 1]) * lower[:, i + 1]
        cols.append(term)
    return xp.stack(cols, axis=-1)


def evaluate(points: Float[Array, "c 3"], t: Float[Array, " n"]) -> Float[Array, "n 3"]:
    """The curve `M(t) = Σ_k N_{k,3}(t) C_k` at each `t`."""
    return basis(t, points.shape[0]) @ points  # pyright: ignore[reportReturnType]


def evaluate_derivative(points: Float[Array, "c 3"], t: Float[Array, " n"]) -> Float[Array, "n 3"]:
    """The tangent `M'(t)` (not normalised) at each `t`."""
    return basis_derivative(t, points.shape[0]) @ points  # pyright: ignore[reportReturnType]


@functools.cache
def interpolation_matrix(control_points: int) -> np.ndarray:
    """`A` with `A @ samples = control points` of the clamped spline that passes through
    `samples[g]` at `t = g / (c - 1)`, `g = 0..c-1`.

    The uniform sample parameters satisfy the Schoenberg–Whitney condition for these knots,
    so the collocation matrix is invertible (checked: its condition number is small).
    """
    t = np.linspace(0.0, 1.0, control_points)
    collocation = _basis_of_degree(t, clamped_knots(control_points), DEGREE, xp=np)
    inverse = np.linalg.inv(collocation)
    inverse.setflags(write=False)
    return inverse
