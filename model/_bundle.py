"""Bundle parameters: static topology, per-bundle shape, per-keyframe pose (`model.md` §3–§6).

- `Topology`: the integers that fix the mesh (and so the face array), plus the two end
  types that the taper implies. Static: hashable, no array leaves.
- `Shape`: per bundle and constant over a sequence — section semi-axes `a`, `b` and taper
  peak `m` and exponent `v` (eq 2.5). Arrays, so a fit may free them.
- `Pose`: what a keyframe stores — guide control points `C_k`, sub-axes `d_k`, split origin
  `u`, child ratios `f_j`, split angle `β`, child edit offsets `D_{j,g}`.

Only trace-time checks happen here (`ValueError` on shapes and integers); values are
checked by `fit.io.keyframes` at the file boundary.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


class Topology(eqx.Module):
    """The integers that fix a bundle's mesh; equal topologies share one face array.

    Attributes:
        sides: vertices per cross-section ring, `M` (even, ≥ 4).
        rings: parent segments, `p` (≥ 1); the parent has `p + 1` rings over `[0, u]`.
        child_rings: segments per child, `r` (≥ 1).
        children: number of children `q` (≥ 1).
        control_points: guide control points `c` (≥ 4).
        root_cap: the root ring has non-zero width (`w(0) > 0`) and is closed with a fan
            cap; otherwise it collapses to one apex vertex.
        tip_cap: the tips have non-zero width (`w(1) > 0`) and are capped; otherwise each
            child ends in one apex vertex.
    """

    sides: int = eqx.field(static=True, default=8)
    rings: int = eqx.field(static=True, default=16)
    child_rings: int = eqx.field(static=True, default=16)
    children: int = eqx.field(static=True, default=1)
    control_points: int = eqx.field(static=True, default=4)
    root_cap: bool = eqx.field(static=True, default=True)
    tip_cap: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        checks = [
            ("sides", self.sides, self.sides >= 4 and self.sides % 2 == 0, "an even number ≥ 4"),
            ("rings", self.rings, self.rings >= 1, "≥ 1"),
            ("child_rings", self.child_rings, self.child_rings >= 1, "≥ 1"),
            ("children", self.children, self.children >= 1, "≥ 1"),
            ("control_points", self.control_points, self.control_points >= 4, "≥ 4"),
        ]
        for name, value, ok, want in checks:
            if not isinstance(value, int) or isinstance(value, bool) or not ok:
                raise ValueError(f"Topology.{name} must be {want}, got {value!r}")

    @classmethod
    def for_taper(
        cls,
        peak: float,
        exponent: float,
        *,
        sides: int = 8,
        rings: int = 16,
        child_rings: int = 16,
        children: int = 1,
        control_points: int = 4,
    ) -> Topology:
        """The topology whose end types match the taper `(peak m, exponent v)` of eq 2.5.

        `w(0) = 0` exactly when `m > 0` and `v > 0`; `w(1) = 0` when `m < 1` and `v > 0`.
        """
        return cls(
            sides=sides,
            rings=rings,
            child_rings=child_rings,
            children=children,
            control_points=control_points,
            root_cap=not (float(peak) > 0.0 and float(exponent) > 0.0),
            tip_cap=not (float(peak) < 1.0 and float(exponent) > 0.0),
        )


class Shape(eqx.Module):
    """Per-bundle constants: elliptical section and taper (eqs 2.3, 2.5). Scalars.

    Attributes:
        a: semi-axis along `e_x` (world units).
        b: semi-axis along `e_z` (world units).
        peak: taper peak position `m ∈ [0, 1]`.
        exponent: taper exponent `v ≥ 0`.
    """

    a: Float[Array, ""]
    b: Float[Array, ""]
    peak: Float[Array, ""]
    exponent: Float[Array, ""]

    def __init__(self, a: ArrayLike, b: ArrayLike, peak: ArrayLike, exponent: ArrayLike):
        self.a = jnp.asarray(a, dtype=_float_dtype(a))
        self.b = jnp.asarray(b, dtype=_float_dtype(b))
        self.peak = jnp.asarray(peak, dtype=_float_dtype(peak))
        self.exponent = jnp.asarray(exponent, dtype=_float_dtype(exponent))


class Pose(eqx.Module):
    """One keyframe's continuous parameters (`model.md` §6).

    Attributes:
        control_points: guide control points `C_k`, shape `(c, 3)`, world units.
        sub_axes: sub-axis vectors `d_k`, shape `(c, 3)` (need not be unit or orthogonal).
        u: split origin on the guide, `[0, 1]`; `1` is the unsplit base shape.
        ratios: child width ratios `f_j`, shape `(q,)`, positive, summing to 1.
        beta: split-axis angle `β` in radians (eq 2.6).
        child_offsets: edit offsets `D_{j,g}`, shape `(q, c, 3)`, in the parent's local
            frame at `t_g`; `D_{j,0}` is ignored (each child's root stays on the chord).
    """

    control_points: Float[Array, "c 3"]
    sub_axes: Float[Array, "c 3"]
    u: Float[Array, ""]
    ratios: Float[Array, " q"]
    beta: Float[Array, ""]
    child_offsets: Float[Array, "q c 3"]

    def __init__(self, control_points, sub_axes, u, ratios, beta, child_offsets=None):
        self.control_points = jnp.asarray(control_points, dtype=_float_dtype(control_points))
        dtype = self.control_points.dtype
        self.sub_axes = jnp.asarray(sub_axes, dtype=dtype)
        self.u = jnp.asarray(u, dtype=dtype)
        self.ratios = jnp.asarray(ratios, dtype=dtype)
        self.beta = jnp.asarray(beta, dtype=dtype)
        if child_offsets is None:
            child_offsets = jnp.zeros(
                self.ratios.shape[-1:] + self.control_points.shape[-2:], dtype=dtype
            )
        self.child_offsets = jnp.asarray(child_offsets, dtype=dtype)


def _float_dtype(x) -> jnp.dtype:
    """Keep a float array's dtype (float64 stays float64); anything else gets JAX's default."""
    dtype = getattr(x, "dtype", None)
    if dtype is not None and jnp.issubdtype(dtype, jnp.floating):
        return jax.dtypes.canonicalize_dtype(dtype)  # float64 only where x64 is enabled
    return jnp.result_type(float)


def check_pose(topology: Topology, pose: Pose) -> None:
    """Raise `ValueError` (trace time) when the pose's array shapes do not fit `topology`."""
    c, q = topology.control_points, topology.children
    expected = {
        "control_points": (c, 3),
        "sub_axes": (c, 3),
        "u": (),
        "ratios": (q,),
        "beta": (),
        "child_offsets": (q, c, 3),
    }
    for name, shape in expected.items():
        got = getattr(pose, name).shape
        if got != shape:
            raise ValueError(f"Pose.{name} must have shape {shape} for {topology}, got {got}")
