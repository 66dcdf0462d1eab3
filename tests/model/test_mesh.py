"""The invariants of `model.md` §7 and the mesh's structural guarantees."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from model import (
    Topology,
    build_mesh,
    guide_frames,
    mesh_faces,
    mesh_parts,
    taper,
    vertex_count,
)
from tests.helpers import hard_mask, iou, make_bundle, view_rotation

VIEWS = [
    view_rotation(yaw, pitch)
    for yaw, pitch in [(0, 0), (math.pi / 2, 0), (0.7, 0.3), (2.2, -0.4), (4.0, 0.9)]
]
mesh = jax.jit(build_mesh, static_argnums=0)


def split_blocks(topology, vertices):
    """(parent ring at u (M, 3), [child ring 0 (M, 3)], [child vertex blocks])."""
    M, p, r, q = topology.sides, topology.rings, topology.child_rings, topology.children
    parent = (p + 1) * M + 1 if topology.root_cap else 1 + p * M
    end = p * M if topology.root_cap else 1 + (p - 1) * M
    child = (r + 1) * M + 1 if topology.tip_cap else r * M + 1
    blocks = [vertices[parent + j * child : parent + (j + 1) * child] for j in range(q)]
    return vertices[end : end + M], [b[:M] for b in blocks], blocks


def face_normals(vertices, faces):
    v = np.asarray(vertices, np.float64)
    return np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])


# ------------------------------------------------------------------ structure


@pytest.mark.parametrize("q", [1, 2, 3, 5])
@pytest.mark.parametrize("peak,exponent", [(0.0, 0.6), (0.4, 1.5), (1.0, 0.5), (0.3, 0.0)])
def test_fixed_topology_counts_and_valid_faces(q, peak, exponent):
    topology, shape, pose = make_bundle(q=q, peak=peak, exponent=exponent)
    faces = mesh_faces(topology)
    vertices = mesh(topology, shape, pose)
    assert vertices.shape == (vertex_count(topology), 3)
    assert faces.dtype == np.int32 and faces.min() == 0 and faces.max() == vertices.shape[0] - 1
    assert not faces.flags.writeable
    # Every vertex is used and no face repeats a vertex.
    assert len(np.unique(faces)) == vertices.shape[0]
    assert np.all(
        (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    )
    # The face array does not depend on the continuous parameters.
    _, _, other = make_bundle(q=q, u=0.8, beta=1.0, peak=peak, exponent=exponent)
    assert mesh(topology, shape, other).shape == vertices.shape


@pytest.mark.parametrize("q", [1, 3])
@pytest.mark.parametrize("peak,exponent", [(0.0, 0.6), (1.0, 0.5), (0.3, 0.0)])
def test_each_face_lies_in_one_part_and_the_parts_are_the_vertex_blocks(q, peak, exponent):
    topology, shape, pose = make_bundle(q=q, peak=peak, exponent=exponent)
    faces = mesh_faces(topology)
    vertex_part, face_part = mesh_parts(topology)
    assert vertex_part.shape == (vertex_count(topology),) and face_part.shape == (len(faces),)
    assert not vertex_part.flags.writeable and not face_part.flags.writeable
    # Each child starts with its own copy of the junction ring, so no face spans two parts.
    assert np.all(vertex_part[faces] == face_part[:, None])
    _, _, blocks = split_blocks(topology, np.arange(vertex_count(topology)))
    for j, block in enumerate(blocks):
        assert np.all(vertex_part[block] == j)
    assert np.count_nonzero(vertex_part == -1) == vertex_count(topology) - sum(map(len, blocks))
    assert set(np.unique(face_part)) == set(range(-1, q))


def test_end_types_follow_the_taper():
    assert Topology.for_taper(0.0, 0.6).root_cap and not Topology.for_taper(0.0, 0.6).tip_cap
    assert not Topology.for_taper(0.4, 0.6).root_cap
    assert Topology.for_taper(1.0, 0.6).tip_cap
    assert Topology.for_taper(0.5, 0.0).root_cap and Topology.for_taper(0.5, 0.0).tip_cap


@pytest.mark.parametrize(
    "kwargs,message",
    [
        (dict(sides=7), "sides must be an even number"),
        (dict(sides=2), "sides must be an even number"),
        (dict(children=0), "children must be ≥ 1"),
        (dict(control_points=3), "control_points must be ≥ 4"),
        (dict(rings=0), "rings must be ≥ 1"),
    ],
)
def test_impossible_topology_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Topology(**kwargs)


def test_pose_shape_mismatch_refused():
    topology, shape, pose = make_bundle(q=3)
    with pytest.raises(ValueError, match="ratios must have shape"):
        build_mesh(topology, shape, eqx.tree_at(lambda p: p.ratios, pose, jnp.ones(2) / 2))


@pytest.mark.parametrize("q,beta,u", [(1, 0.0, 1.0), (2, 0.0, 0.5), (3, 0.6, 0.4), (4, 2.0, 0.2)])
def test_outward_winding_and_no_degenerate_junction_faces(q, beta, u):
    topology, shape, pose = make_bundle(
        q=q, u=u, beta=beta, ratios=np.arange(1, q + 1) / sum(range(1, q + 1))
    )
    vertices = np.asarray(mesh(topology, shape, pose), np.float64)
    faces = mesh_faces(topology)
    # Consistent orientation: no directed edge is used twice (two neighbours agree)...
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)
    # ...and outward rather than inward: the enclosed signed volume is positive.
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6 > 0
    # Tube faces of the parent point away from the guide.
    M, p = topology.sides, topology.rings
    tube = slice(0, 2 * p * M) if topology.root_cap else slice(M, M + 2 * (p - 1) * M)
    t = jnp.linspace(0, 1, 2000) * u
    guide = np.asarray(guide_frames(pose.control_points, pose.sub_axes, t)[0])
    centres = ((a + b + c) / 3)[tube]
    nearest = guide[np.argmin(np.linalg.norm(centres[:, None] - guide[None], axis=2), axis=1)]
    normals = face_normals(vertices, faces)[tube]
    # At u = 1 the parent's last row meets the zero-width tip: those faces have no area.
    proper = np.linalg.norm(normals, axis=1) > 1e-9
    assert proper.sum() > 0.9 * len(normals)
    assert np.all(np.einsum("ij,ij->i", normals, centres - nearest)[proper] > 0)
    # No zero-area triangles near the junction (the first rings of every child).
    _, rings0, blocks = split_blocks(topology, vertices)
    if u < 1:
        junction = faces[
            np.isin(faces, np.arange(len(vertices) - q * len(blocks[0]), len(vertices))).any(1)
        ]
        junction_area = 0.5 * np.linalg.norm(face_normals(vertices, junction), axis=1)
        assert junction_area.min() > 1e-9


# ------------------------------------------------------------------ §7 invariants


@settings(max_examples=25, deadline=None)
@given(
    guide=st.lists(st.tuples(*[st.floats(-1, 1)] * 3), min_size=4, max_size=6),
    subs=st.lists(st.tuples(*[st.floats(-1, 1)] * 3), min_size=6, max_size=6),
)
# Found by hypothesis in CI: a blended sub-axis just outside the old `_PARALLEL` (1e-5) of
# the tangent, where one float32 Gram–Schmidt step left e_y · e_z = −2.04e-5.
@example(
    guide=[(0.0, -1.0, -0.703125), (0.78125, 0.3125, -0.78125), (0.0, 1.0, -0.375), (0, 0, 0)],
    subs=[(-0.390625, -0.84375, 0.0), (-1.0, -0.625, 0.3125)] + [(0, 0, 0)] * 4,
)
# Found by hypothesis: a sub-axis exactly along the tangent, whose orthogonal part is
# float round-off (it gave e_z = e_y before the fallback threshold became relative).
@example(guide=[(0, 0, 0)] * 3 + [(0, 0, 1)], subs=[(0, 0, 0)] * 3 + [(0, 0, 1)] + [(0, 0, 0)] * 2)
def test_frames_orthonormal_right_handed(guide, subs):
    """Invariant 1 for any guide and sub-axes, degenerate ones included (coincident points)."""
    points = jnp.asarray(guide, jnp.float32)
    sub = jnp.asarray(subs[: len(guide)], jnp.float32)
    _, ex, ey, ez = guide_frames(points, sub, jnp.linspace(0.0, 1.0, 33))
    frame = jnp.stack([ex, ey, ez], axis=-1)
    assert bool(jnp.all(jnp.isfinite(frame)))
    np.testing.assert_allclose(
        frame.transpose(0, 2, 1) @ frame, np.broadcast_to(np.eye(3), frame.shape), atol=2e-5
    )
    np.testing.assert_allclose(jnp.linalg.det(frame), 1.0, atol=2e-5)


def test_frames_of_several_guides_at_once_match_one_by_one():
    """`guide_frames` over leading guide axes (how the children's frames are computed)."""
    rng = np.random.default_rng(3)
    guides = rng.normal(size=(2, 3, 4, 3)).astype(np.float32)
    guides[0, 1] = guides[0, 1, :1]  # coincident points: the default fallback, per guide
    sub = rng.normal(size=(4, 3)).astype(np.float32)
    t = jnp.linspace(0.0, 1.0, 9)
    together = guide_frames(jnp.asarray(guides), jnp.asarray(sub), t)
    assert all(v.shape == (2, 3, 9, 3) for v in together)
    for i in range(2):
        for j in range(3):
            alone = guide_frames(jnp.asarray(guides[i, j]), jnp.asarray(sub), t)
            for a, b in zip(together, alone, strict=True):
                np.testing.assert_allclose(a[i, j], b, atol=1e-6)


def test_degenerate_guides_fall_back_to_the_chord_then_down():
    """Where a guide has no tangent, `e_y` is its root-to-tip direction, else `−y`; a
    sub-axis along the tangent still gives a unit `e_z` perpendicular to it."""
    t = jnp.linspace(0.0, 1.0, 5)
    up = jnp.tile(jnp.float32([0.0, 0.0, 1.0]), (4, 1))
    point = jnp.zeros((4, 3), jnp.float32)  # exactly no tangent and no chord
    _, _, e_y, _ = guide_frames(point, up, t)
    np.testing.assert_allclose(e_y, np.tile([0.0, -1.0, 0.0], (5, 1)), atol=1e-6)
    ends = jnp.float32([[0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0]])  # no tangent at t = 0, 1
    _, _, e_y, _ = guide_frames(ends, up, t)
    np.testing.assert_allclose(np.asarray(e_y)[[0, -1]], [[1.0, 0.0, 0.0]] * 2, atol=1e-6)
    along = jnp.tile(jnp.float32([0.0, -1.0, 0.0]), (4, 1))
    line = jnp.float32([[0, 0, 0], [0, -1, 0], [0, -2, 0], [0, -3, 0]])
    _, e_x, e_y, e_z = guide_frames(line, along, t)
    np.testing.assert_allclose(jnp.sum(e_z * e_y, -1), 0.0, atol=1e-6)
    np.testing.assert_allclose(jnp.linalg.norm(e_z, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(jnp.linalg.norm(e_x, axis=-1), 1.0, atol=1e-6)


@settings(max_examples=15, deadline=None)
@given(
    q=st.integers(1, 4),
    u=st.floats(0.05, 0.95),
    beta=st.floats(0, 2 * math.pi),
    seed=st.integers(0, 1000),
)
def test_child_frames_orthonormal(q, u, beta, seed):
    """Invariant 1 for the children: their guides built from the split give proper frames."""
    from model import _split
    from model._frames import guide_frames as frames

    rng = np.random.default_rng(seed)
    topology, shape, pose = make_bundle(
        q=q,
        u=u,
        beta=beta,
        ratios=rng.dirichlet(np.ones(q)),
        offsets=rng.normal(0, 0.05, (q, 4, 3)),
    )
    chord = _split.Chord(shape.a, shape.b, pose.ratios, pose.beta)
    ts = u + (1 - u) * jnp.linspace(0, 1, 4)
    samples, sx, sy, sz = frames(pose.control_points, pose.sub_axes, ts)
    guides = _split.child_guides(
        pose.control_points, samples, (sx, sy, sz), chord.offsets, chord.axis, pose.child_offsets
    )
    for guide in guides:
        _, ex, ey, ez = frames(guide, sz, jnp.linspace(0, 1, 17))
        frame = jnp.stack([ex, ey, ez], axis=-1)
        np.testing.assert_allclose(jnp.linalg.det(frame), 1.0, atol=2e-5)
        np.testing.assert_allclose(
            frame.transpose(0, 2, 1) @ frame, np.broadcast_to(np.eye(3), frame.shape), atol=2e-5
        )


def reference_tube(shape, pose, rings=200, sides=8):
    """The unsplit base shape swept independently (eqs 2.3–2.5): dense rings, pointed tip."""
    t = jnp.linspace(0.0, 1.0, rings + 1)
    centre, ex, _, ez = guide_frames(pose.control_points, pose.sub_axes, t)
    w = taper(t, shape.peak, shape.exponent)
    theta = 2 * np.pi * np.arange(sides) / sides
    ring = centre[:, None] + w[:, None, None] * (
        shape.a * np.cos(theta)[None, :, None] * ex[:, None]
        + shape.b * np.sin(theta)[None, :, None] * ez[:, None]
    )
    vertices = np.asarray(ring).reshape(-1, 3)
    faces = []
    for k in range(rings):
        for i in range(sides):
            a0, a1 = k * sides + i, k * sides + (i + 1) % sides
            faces += [(a0, a0 + sides, a1), (a1, a0 + sides, a1 + sides)]
    faces += [(0, i, i + 1) for i in range(1, sides - 1)]
    return vertices, np.asarray(faces)


@pytest.mark.parametrize("q", [1, 2, 3])
def test_u_one_is_the_base_shape(q):
    """Invariant 2: u = 1 renders like the unsplit base shape, in every view."""
    topology, shape, pose = make_bundle(q=q, u=1.0, rings=64)
    vertices, faces = mesh(topology, shape, pose), mesh_faces(topology)
    ref_v, ref_f = reference_tube(shape, pose, rings=64)
    for rotation in VIEWS:
        assert iou(hard_mask(vertices, faces, rotation), hard_mask(ref_v, ref_f, rotation)) > 0.995


def test_vertices_continuous_in_u_up_to_one():
    topology, shape, _ = make_bundle(q=3)
    at = lambda u: np.asarray(mesh(topology, shape, make_bundle(q=3, u=u)[2]))  # noqa: E731
    end = at(1.0)
    gaps = [np.abs(at(1.0 - eps) - end).max() for eps in (1e-1, 1e-2, 1e-3)]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 5e-3
    # And continuous in the interior too.
    assert np.abs(at(0.5) - at(0.5 + 1e-4)).max() < 1e-3


@settings(max_examples=20, deadline=None)
@given(
    q=st.integers(2, 5),
    beta=st.floats(0, 2 * math.pi),
    seed=st.integers(0, 10_000),
    u=st.floats(0.1, 0.9),
)
def test_thickness_kept_at_the_split(q, beta, seed, u):
    """Invariant 3: Σ 2 W∥ = 2 h∥ w(u), and the children's first rings carry every vertex of
    the parent's section at M(u), so the outline's extent matches in every direction."""
    from model import _split

    ratios = np.random.default_rng(seed).dirichlet(np.ones(q)) * 0.9 + 0.1 / q
    topology, shape, pose = make_bundle(q=q, u=u, beta=beta, ratios=ratios)
    chord = _split.Chord(shape.a, shape.b, pose.ratios, pose.beta)
    np.testing.assert_allclose(
        float(jnp.sum(2 * pose.ratios * chord.half)), 2 * float(chord.half), rtol=1e-6
    )
    vertices = np.asarray(mesh(topology, shape, pose))
    parent_end, rings0, _ = split_blocks(topology, vertices)
    union = np.concatenate(rings0)
    nearest = np.linalg.norm(parent_end[:, None] - union[None], axis=2).min(axis=1)
    assert nearest.max() < 1e-5
    directions = np.random.default_rng(seed + 1).normal(size=(64, 3))
    np.testing.assert_allclose(
        (union @ directions.T).max(0), (parent_end @ directions.T).max(0), atol=1e-5
    )


@pytest.mark.parametrize("q", [2, 3, 4])
@pytest.mark.parametrize("beta", [0.0, 0.7, math.pi / 2, 4.0])
def test_mirror_symmetry(q, beta):
    """Invariant 4: β → β + π with the ratios reversed gives the same surface."""
    rng = np.random.default_rng(q)
    ratios = rng.dirichlet(np.ones(q))
    offsets = rng.normal(0, 0.03, (q, 4, 3))
    topology, shape, pose = make_bundle(q=q, beta=beta, ratios=ratios, offsets=offsets)
    _, _, mirrored = make_bundle(
        q=q, beta=beta + math.pi, ratios=ratios[::-1], offsets=offsets[::-1]
    )
    _, _, blocks = split_blocks(topology, np.asarray(mesh(topology, shape, pose)))
    _, _, mirror_blocks = split_blocks(topology, np.asarray(mesh(topology, shape, mirrored)))
    for j in range(q):
        np.testing.assert_allclose(blocks[j], mirror_blocks[q - 1 - j], atol=2e-5)


def test_single_child_continues_the_parent():
    """Invariant 5: q = 1, f = (1), β = 0 matches the base shape (up to the junction)."""
    topology, shape, pose = make_bundle(q=1, u=0.5, ratios=[1.0], rings=32, child_rings=32)
    vertices, faces = mesh(topology, shape, pose), mesh_faces(topology)
    ref_v, ref_f = reference_tube(shape, pose, rings=64)
    for rotation in VIEWS:
        assert iou(hard_mask(vertices, faces, rotation), hard_mask(ref_v, ref_f, rotation)) > 0.99


def test_float64_works(x64):
    topology, shape, pose = make_bundle(q=2, dtype=jnp.float64)
    vertices = build_mesh(topology, shape, pose)
    assert vertices.dtype == jnp.float64 and bool(jnp.all(jnp.isfinite(vertices)))


def test_float32_by_default():
    topology, shape, pose = make_bundle(q=2)
    assert build_mesh(topology, shape, pose).dtype == jnp.float32


def test_vmap_over_parameter_sets():
    topology, shape, _ = make_bundle(q=3)
    poses = [make_bundle(q=3, u=u, beta=b)[2] for u, b in [(0.3, 0.0), (0.6, 1.0), (0.9, 2.0)]]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *poses)
    batched = jax.jit(jax.vmap(build_mesh, in_axes=(None, None, 0)), static_argnums=0)(
        topology, shape, stacked
    )
    for k, pose in enumerate(poses):
        np.testing.assert_allclose(batched[k], build_mesh(topology, shape, pose), atol=1e-5)


def test_mesh_function_does_not_retrace():
    topology, shape, pose = make_bundle(q=2)
    counted = eqx.debug.assert_max_traces(build_mesh, max_traces=1)
    jitted = eqx.filter_jit(counted)
    for u in (0.2, 0.5, 0.8):
        jitted(topology, shape, eqx.tree_at(lambda p: p.u, pose, jnp.float32(u)))
