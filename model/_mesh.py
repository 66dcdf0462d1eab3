"""`build_mesh`: rings, junction, caps; one constant face array per topology (`model.md` §3–§5).

Vertex layout (all counts depend on the topology only):

- parent: rings `h = 0..p` at `t = (h/p) u` (eq 2.15), `M` vertices each; with a root cap
  one centre vertex follows, without one ring 0 is a single apex vertex instead;
- child `j = 0..q−1`: rings `l = 0..r` at `t = u + (l/r)(1 − u)`; ring 0 is the slice of
  the parent's section at `M(u)`; with a tip cap a centre vertex follows ring `r`, without
  one ring `r` is a single apex vertex.

The parent's tube ends open at `M(u)`, where the children's slices (whose union is the
parent's section) take over. Triangles wind counter-clockwise seen from outside.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from model import _split
from model._bundle import Pose, Shape, Topology, check_pose
from model._frames import guide_frames
from model._stages import materialise

# The children blend from the root slice to their own ellipse over this part of their length.
BLEND_LENGTH = 0.25


def taper(t: Float[Array, " n"], peak, exponent) -> Float[Array, " n"]:
    """The width profile `w(t)` of eq 2.5, safe under differentiation.

    `(t/m)^v` for `t < m` and `((1−t)/(1−m))^v` for `t ≥ m`; at `m = 1` the first branch
    covers all `t` (so `w(1) = 1`), at `m = 0` the second (so `w(0) = 1`): `w = 1` at
    `t = m` without `0/0`. The power is taken on a base clamped away from 0, so
    `x^v` with `v < 1` has a finite gradient at the tips, where `w = 0` exactly.

    Note that eq 2.5 itself is discontinuous in `m` at the ends when `v > 0`: `w(0)` is 1
    at `m = 0` but 0 for every `m > 0` (likewise `w(1)` at `m = 1`).
    """
    t = jnp.asarray(t)
    rising = (t < peak) | (peak >= 1.0)
    numerator = jnp.where(rising, t, 1.0 - t)
    denominator = jnp.where(rising, peak, 1.0 - peak)
    safe_den = jnp.where(denominator > 0, denominator, 1.0)
    # The quotient is used once: XLA keeps a reused division as a kernel of its own.
    positive = numerator > 1e-30 * safe_den
    safe_base = jnp.where(positive, numerator / safe_den, 1.0)
    power = jnp.where(positive, safe_base**exponent, jnp.where(exponent > 0, 0.0, 1.0))
    return power.astype(t.dtype)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def build_mesh(topology: Topology, shape: Shape, pose: Pose) -> Float[Array, "V 3"]:
    """The bundle's vertices, a differentiable function of `shape` and `pose`.

    `jit`- and `vmap`-able (over `shape` and `pose`); the faces are `mesh_faces(topology)`.
    Works in the dtype of `pose.control_points` (float32 by default, float64 too).

    Always through `mesh_function(topology)`'s compiled program, inside a trace too (where
    it is inlined): run op by op, outside `jit`, a first call compiles each of its hundreds
    of small operations, several times slower than compiling the whole program, and every
    later call is slower too.
    """
    return mesh_function(topology)(shape, pose)


def _vertices(topology: Topology, shape: Shape, pose: Pose) -> Float[Array, "V 3"]:
    """`build_mesh`'s body (traced once per topology, dtype and batch shape; the pose's
    shapes are checked there, for `mesh_function`'s callers too)."""
    check_pose(topology, pose)
    M, p, r, q = topology.sides, topology.rings, topology.child_rings, topology.children
    c = topology.control_points
    dtype = pose.control_points.dtype
    u = pose.u
    ratios = pose.ratios
    polygon = _split.section_polygon(shape.a.astype(dtype), shape.b.astype(dtype), M)

    # Every parent parameter the mesh needs, evaluated in one pass: the parent's rings over
    # [0, u] (eq 2.15), the child samples t_g (eq 2.14) and the child rings' t(n).
    n = np.linspace(0.0, 1.0, r + 1)
    t_parent = u * jnp.asarray(np.linspace(0.0, 1.0, p + 1), dtype)
    t_samples = u + (1.0 - u) * jnp.asarray(np.linspace(0.0, 1.0, c), dtype)
    t_child = u + (1.0 - u) * jnp.asarray(n, dtype)
    t_all = jnp.concatenate([t_parent, t_samples, t_child, u[None]])
    frames_all = guide_frames(pose.control_points, pose.sub_axes, t_all)
    w_all = taper(t_all, shape.peak, shape.exponent)
    pieces = np.cumsum([p + 1, c, r + 1])
    centres, e_x, _, e_z = (f[: pieces[0]] for f in frames_all)
    samples, sx, sy, sz = (f[pieces[0] : pieces[1]] for f in frames_all)
    _, px, py, pz = (f[pieces[1] : pieces[2]] for f in frames_all)
    w_parent, w_child, w_u = w_all[: pieces[0]], w_all[pieces[1] : pieces[2]], w_all[-1]
    parent_axes = jnp.stack(
        [centres, w_parent[:, None] * e_x, w_parent[:, None] * e_z], axis=1
    )  # (p+1, 3, 3)
    parent_coefficients = jnp.concatenate([jnp.ones((M, 1), dtype), polygon], axis=1)  # (M, 3)
    parent = _combine_rings(parent_coefficients, parent_axes)  # (p+1, M, 3)
    parent_vertices = parent.reshape(-1, 3)
    if topology.root_cap:
        parent_vertices = jnp.concatenate([parent_vertices, centres[:1]])
    else:
        parent_vertices = jnp.concatenate([centres[:1], parent[1:].reshape(-1, 3)])

    # The split at M(u): chord, child guides (eqs 2.6–2.14).
    chord = _split.Chord(shape.a.astype(dtype), shape.b.astype(dtype), ratios, pose.beta)
    guides = _split.child_guides(
        pose.control_points,
        samples,
        (sx, sy, sz),
        chord.offsets * w_u,
        chord.axis,
        pose.child_offsets,
    )

    # Children: slice at the root, blending to their own ellipse (eqs 2.16–2.17).
    slices = _split.child_slices(polygon, chord)  # (q, M, 2)
    ellipses = _split.child_ellipses(chord, ratios, M)  # (q, M, 2)
    guides, slices, ellipses = materialise(guides, slices, ellipses)
    blend = jnp.asarray(_smoothstep(n / BLEND_LENGTH), dtype)

    # Child frames: the child's sub-axes are the parent's e_z at t_g; its own frame carries
    # the ellipse, the parent's frame at t(n) carries the slice so that ring 0 lies exactly
    # in the parent's section plane at M(u).
    centre, cx, _, cz = guide_frames(guides, sz, n, tangent_fallback=py)  # (q, r+1, 3) each
    slice_weight = ((1.0 - blend) * w_child)[:, None]  # (r+1, 1)
    ellipse_weight = (blend * w_child)[:, None]
    # Each ring vertex is centre + s_x (w' p_x) + s_z (w' p_z) + e_x (w'' c_x) + e_z (w'' c_z):
    # written as one small contraction per ring, which XLA runs as a matrix product. As a
    # plain elementwise expression it fuses the per-ring trigonometry and powers into the
    # per-vertex loop and recomputes them for every vertex.
    axes = jnp.stack(
        [
            centre,
            jnp.broadcast_to(slice_weight * px, centre.shape),
            jnp.broadcast_to(slice_weight * pz, centre.shape),
            ellipse_weight * cx,
            ellipse_weight * cz,
        ],
        axis=2,
    )  # (q, r+1, 5, 3)
    ones = jnp.ones(slices.shape[:2] + (1,), dtype)
    coefficients = jnp.concatenate([ones, slices, ellipses], axis=-1)  # (q, M, 5)
    rings = jax.vmap(_combine_rings)(coefficients, axes)  # (q, r+1, M, 3)
    if topology.tip_cap:
        children = jnp.concatenate([rings.reshape(q, -1, 3), centre[:, -1:]], axis=1)
    else:
        children = jnp.concatenate([rings[:, :-1].reshape(q, -1, 3), centre[:, -1:]], axis=1)
    return jnp.concatenate([parent_vertices, children.reshape(-1, 3)])


def _combine_rings(coefficients: Float[Array, "M k"], axes: Float[Array, "n k 3"]):
    """Ring vertices `Σ_k coefficients[m, k] · axes[h, k]`, shape `(n, M, 3)`.

    The axes are materialised first (barrier): left to itself XLA fuses the per-ring
    trigonometry and powers that produce them into the per-vertex loop and recomputes them
    for every vertex. As a sum of `k` broadcast products the assembly is one loop kernel
    that fuses into the final concatenation; as a contraction it is a matrix-product
    custom call plus a transpose copy, three kernels.
    """
    axes = jax.lax.optimization_barrier(axes)
    total = coefficients[None, :, 0, None] * axes[:, None, 0, :]
    for k in range(1, coefficients.shape[-1]):
        total = total + coefficients[None, :, k, None] * axes[:, None, k, :]
    return total


def _tube(first: int, rings: int, sides: int) -> list[tuple[int, int, int]]:
    """Faces joining `rings` consecutive rings of `sides` vertices starting at index `first`."""
    faces = []
    for k in range(rings - 1):
        for i in range(sides):
            a, a1 = first + k * sides + i, first + k * sides + (i + 1) % sides
            b, b1 = a + sides, a1 + sides
            faces += [(a, b, a1), (a1, b, b1)]
    return faces


def _fan(centre: int, ring_first: int, sides: int, outward_is_start: bool):
    """A fan between one vertex and a ring; `outward_is_start` when it closes the root side."""
    faces = []
    for i in range(sides):
        a, a1 = ring_first + i, ring_first + (i + 1) % sides
        faces.append((centre, a, a1) if outward_is_start else (centre, a1, a))
    return faces


@functools.cache
def _faces(topology: Topology) -> np.ndarray:
    M, p, r, q = topology.sides, topology.rings, topology.child_rings, topology.children
    faces: list[tuple[int, int, int]] = []
    if topology.root_cap:
        faces += _tube(0, p + 1, M)
        faces += _fan((p + 1) * M, 0, M, outward_is_start=True)
        parent_count = (p + 1) * M + 1
    else:
        faces += _fan(0, 1, M, outward_is_start=True)
        faces += _tube(1, p, M)
        parent_count = 1 + p * M
    child_count = (r + 1) * M + 1 if topology.tip_cap else r * M + 1
    for j in range(q):
        first = parent_count + j * child_count
        if topology.tip_cap:
            faces += _tube(first, r + 1, M)
            faces += _fan(first + (r + 1) * M, first + r * M, M, outward_is_start=False)
        else:
            faces += _tube(first, r, M)
            faces += _fan(first + r * M, first + (r - 1) * M, M, outward_is_start=False)
    array = np.asarray(faces, dtype=np.int32)
    array.setflags(write=False)
    return array


@functools.cache
def mesh_function(topology: Topology):
    """The jitted `(shape, pose) -> vertices` of `topology` (one per topology, cached).

    Closing over the topology instead of passing it as a static argument saves hashing it
    on every call, which is a measurable part of a ~100 µs call.
    """
    return jax.jit(functools.partial(_vertices, topology))


def mesh_faces(topology: Topology) -> np.ndarray:
    """The constant face array `(F, 3)` (int32, read-only) of every mesh with `topology`."""
    return _faces(topology)


def _part_sizes(topology: Topology) -> tuple[int, int]:
    """Vertices of the parent and of each child in `build_mesh`'s layout."""
    M, p, r = topology.sides, topology.rings, topology.child_rings
    parent = (p + 1) * M + 1 if topology.root_cap else 1 + p * M
    child = (r + 1) * M + 1 if topology.tip_cap else r * M + 1
    return parent, child


def vertex_count(topology: Topology) -> int:
    """Number of vertices `build_mesh` returns for `topology`."""
    parent, child = _part_sizes(topology)
    return parent + topology.children * child


@functools.cache
def mesh_parts(topology: Topology) -> tuple[np.ndarray, np.ndarray]:
    """Which part each vertex and each face of `mesh_faces` belongs to: `(V,)` and `(F,)`
    int32 (read-only), −1 for the parent (the trunk), `j` for child `j`."""
    parent, child = _part_sizes(topology)
    vertex = np.arange(vertex_count(topology))
    vertex_part = np.where(vertex < parent, -1, (vertex - parent) // child).astype(np.int32)
    face_part = vertex_part[_faces(topology).min(axis=1)]
    for a in (vertex_part, face_part):
        a.setflags(write=False)
    return vertex_part, face_part


def vertex_normals(vertices: Float[Array, "V 3"], faces) -> Float[Array, "V 3"]:
    """Area-weighted vertex normals (unit; zero where a vertex has no non-degenerate face)."""
    faces = jnp.asarray(faces)
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    face_normal = jnp.cross(b - a, c - a)
    summed = jnp.zeros_like(vertices)
    for k in range(3):
        summed = summed.at[faces[:, k]].add(face_normal)
    norm = jnp.linalg.norm(summed, axis=-1, keepdims=True)
    return jnp.where(norm > 0, summed / jnp.where(norm > 0, norm, 1.0), 0.0)
