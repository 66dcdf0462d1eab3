"""The fit's residuals and loss (architecture.md, "Data flow", fit/loss: silhouette + priors).

Solver parameterisation (`FitParams`, one keyframe): guide control points free; `u` through
a sigmoid onto `U_RANGE`; ratios through a softmax (the simplex); `β` an angle; child edit
offsets `D_{j,g}` for `g ≥ 1` free (`D_{j,0} = 0`); the section scale `log a` and the taper
exponent `log v` free only where `FitData.shape_free` is 1 (the first frame of a sequence),
else held at the data's values. Sub-axes stay `+z`; `b / a` stays at the first guess's.

Residuals (`residuals`, one vector, `loss = ½ Σ r²`), all dimensionless:

- silhouette: `(A − M) · √(1 + λ_b |d| / r₀) / √area` per pixel, with `A` the soft
  silhouette, `M` the target mask at the fit's resolution (area-averaged), `d` the
  target's signed distance transform and `r₀` 5% of the frame: the distance weighting is the
  boundary term (a pixel wrongly covered far from the drawn outline costs more);
- root and tips: the guide's root and each child's tip against the target's (world units);
- priors: smooth child offsets (second differences along the child), small depth (`z` of
  control points and of the offsets), ratios away from 0, and across a sequence temporal
  smoothness to the previous frame's fit;
- inner lines (`inner_line_residuals`, where `LossWeights.inner` is set and the data has
  points to weigh): where the bundle would draw a child's outline inside the lock, its
  distance to the drawing's nearest inner line
  (`fit.solving.settings.SolveSettings.inner_steps`).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float

from fit.solving.init import U_RANGE, FirstGuess
from model import (
    Pose,
    Shape,
    SilhouetteSettings,
    Topology,
    build_mesh,
    mesh_faces,
    mesh_parts,
    soft_silhouette,
)


@dataclasses.dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms (static: part of the compiled function's key)."""

    boundary: float = 1.0
    root: float = 2.0
    tips: float = 1.0
    smooth: float = 0.5
    depth: float = 0.2
    ratio: float = 0.2
    ratio_floor: float = 0.08
    temporal: float = 0.3
    inner: float = 0.0
    """The drawing's inner lines (`inner_line_residuals`); 0 leaves them out of the loss."""
    reversal: float = 0.0
    """The guide's control polygon turning back on itself in the image (`guide_reversals`);
    0 leaves it out of the loss."""


class FitParams(eqx.Module):
    """The solver's unknowns for one keyframe (see the module docs).

    Attributes:
        control_points: `(c, 3)` world units.
        u_logit: `u = lo + (hi − lo) sigmoid(u_logit)`, `U_RANGE`.
        ratio_logits: `(q,)`, `ratios = softmax(ratio_logits)`.
        beta: radians.
        offsets: `(q, c − 1, 3)`, `D_{j,g}` for `g = 1..c−1`.
        log_a: log section semi-axis `a`; `log_exponent`: log taper exponent `v`.
    """

    control_points: Float[Array, "c 3"]
    u_logit: Float[Array, ""]
    ratio_logits: Float[Array, " q"]
    beta: Float[Array, ""]
    offsets: Float[Array, "q g 3"]
    log_a: Float[Array, ""]
    log_exponent: Float[Array, ""]


class FitData(eqx.Module):
    """One frame's target at the fit's resolution, and the sequence context.

    Attributes:
        mask: `(H, W)` target coverage in `[0, 1]`.
        weight: `(H, W)` per-pixel residual weight `√(1 + λ_b |d| / r₀) / √area`.
        matrix: `(3, 4)` camera at this resolution.
        root: `(2,)` world `(x, y)` of the target's root.
        tips: `(q, 2)` world `(x, y)` of the target's tips in child order.
        tip_weight: 1 where the target has `q` tips, 0.3 where it has another count (the
            `q` targets spread between its outermost tips), 0 where it has none to use.
        previous: the previous frame's `FitParams` (temporal term).
        temporal_weight: 1 on a warm-started sequence frame, else 0.
        shape0: `(2,)` `(log a, log v)` held when `shape_free` is 0.
        shape_free: 1 to fit section and taper, 0 to hold them.
        b_over_a: section aspect `b / a`.
        grow: pixels at this resolution by which the rendered mesh is grown (static): the
            drawing's line art, `fit.solving.settings.LineArt`; 0 renders the bare
            silhouette.
        inner_distance: `(H, W)` pixels from each pixel to the middle of the drawing's
            nearest inner line (`fit.extraction.target.Target.inner_lines`).
        inner_weight: `(q, R, 2)` weight of each child outline point (`outline_points`) in
            `inner_line_residuals`: 0 where the point's line would not be drawn inside the
            lock (hidden, near the outline) or the term is not used; `(0,)` leaves the term
            out of the residuals whatever `LossWeights.inner` says
            (`fit.solving.stage_data.make_data` without a topology).
        inner_offset: pixels from a part's edge to the middle of its drawn line.
    """

    mask: Float[Array, "H W"]
    weight: Float[Array, "H W"]
    matrix: Float[Array, "3 4"]
    root: Float[Array, " 2"]
    tips: Float[Array, "q 2"]
    tip_weight: Float[Array, ""]
    previous: FitParams
    temporal_weight: Float[Array, ""]
    shape0: Float[Array, " 2"]
    shape_free: Float[Array, ""]
    b_over_a: Float[Array, ""]
    inner_distance: Float[Array, "H W"]
    inner_weight: Float[Array, "..."]
    inner_offset: Float[Array, ""]
    grow: float = eqx.field(static=True, default=0.0)


def _logit(p):
    p = np.clip(p, 1e-4, 1 - 1e-4)
    return np.log(p / (1 - p))


def encode(guess: FirstGuess) -> FitParams:
    """The solver's parameters of a first guess (float32)."""
    lo, hi = U_RANGE
    u = np.clip((guess.u - lo) / (hi - lo), 0.0, 0.985)
    f = np.asarray(guess.ratios, np.float64)
    return FitParams(
        control_points=jnp.asarray(guess.control_points, jnp.float32),
        u_logit=jnp.float32(_logit(u)),
        ratio_logits=jnp.asarray(
            np.log(np.maximum(f, 1e-4)) - np.log(np.maximum(f, 1e-4)).mean(), jnp.float32
        ),
        beta=jnp.float32(guess.beta),
        offsets=jnp.asarray(np.asarray(guess.child_offsets)[:, 1:], jnp.float32),
        log_a=jnp.float32(np.log(guess.a)),
        log_exponent=jnp.float32(np.log(max(guess.exponent, 1e-3))),
    )


def decode(params: FitParams, data: FitData) -> tuple[Shape, Pose]:
    """The model's `Shape` and `Pose` of solver parameters (differentiable)."""
    lo, hi = U_RANGE
    free = data.shape_free
    log_a = data.shape0[0] + free * (params.log_a - data.shape0[0])
    log_v = data.shape0[1] + free * (params.log_exponent - data.shape0[1])
    a = jnp.exp(log_a)
    shape = Shape(a, a * data.b_over_a, jnp.zeros_like(a), jnp.exp(log_v))
    q = params.ratio_logits.shape[0]
    c = params.control_points.shape[0]
    offsets = jnp.concatenate([jnp.zeros((q, 1, 3), params.offsets.dtype), params.offsets], 1)
    pose = Pose(
        params.control_points,
        jnp.tile(jnp.asarray([0.0, 0.0, 1.0], params.control_points.dtype), (c, 1)),
        lo + (hi - lo) * jax.nn.sigmoid(params.u_logit),
        jax.nn.softmax(params.ratio_logits),
        params.beta,
        offsets,
    )
    return shape, pose


def child_tip_indices(topology: Topology) -> np.ndarray:
    """Vertex index of each child's tip centre in `build_mesh`'s layout (`model/_mesh.py`)."""
    M, p, r, q = topology.sides, topology.rings, topology.child_rings, topology.children
    parent = (p + 1) * M + 1 if topology.root_cap else 1 + p * M
    child = (r + 1) * M + 1 if topology.tip_cap else r * M + 1
    return parent + child * (np.arange(q) + 1) - 1


def project_xy(matrix, vertices):
    """Pixel `(x, y)` of world `vertices` `(n, 3)` under an orthographic `(3, 4)` matrix."""
    return vertices @ matrix[:2, :3].T + matrix[:2, 3]


def child_rings(topology: Topology) -> np.ndarray:
    """`(q, R, M)` vertex indices of each child's full rings in `build_mesh`'s layout, from
    its root slice at the split to its last ring before the tip (`model/_mesh.py`)."""
    M, r = topology.sides, topology.child_rings
    rings = r + 1 if topology.tip_cap else r
    vertex_part, _ = mesh_parts(topology)
    return np.stack(
        [
            np.flatnonzero(vertex_part == j)[: rings * M].reshape(rings, M)
            for j in range(topology.children)
        ]
    )


def outline_points(topology: Topology, xy):
    """Each child ring's two outline points in the image and their outward normals,
    `(q, R, 2, 2)` each (side 0 along `+n`, side 1 along `−n`; `n` the child's image
    direction turned left): the ring's vertices farthest out on either side of its centre."""
    ring_xy = xy[child_rings(topology)]  # (q, R, M, 2)
    centre = ring_xy.mean(axis=2)
    along = jnp.concatenate(
        [
            centre[:, 1:2] - centre[:, :1],
            centre[:, 2:] - centre[:, :-2],
            centre[:, -1:] - centre[:, -2:-1],
        ],
        axis=1,
    )
    along = along / jnp.maximum(jnp.linalg.norm(along, axis=-1, keepdims=True), 1e-6)
    n = jnp.stack([-along[..., 1], along[..., 0]], axis=-1)
    n = jax.lax.stop_gradient(n)
    reach = jnp.einsum("qrmc,qrc->qrm", ring_xy - centre[:, :, None], n)
    sides = jnp.stack([jnp.argmax(reach, axis=-1), jnp.argmin(reach, axis=-1)], axis=-1)
    points = jnp.take_along_axis(ring_xy, sides[..., None], axis=2)  # (q, R, 2, 2)
    normals = jnp.stack([n, -n], axis=2)
    return points, normals


INNER_CAP_PX = 2.0
"""Stage pixels past which a point's distance to the drawing's inner lines stops pulling
(`inner_line_residuals`): a line drawn elsewhere, or none, is not chased."""


def inner_line_residuals(topology: Topology, xy, data: FitData):
    """Where the bundle would draw a child's outline inside the lock, the distance (stage
    px, softly capped at `INNER_CAP_PX`) from its line's middle to the drawing's nearest
    inner line, weighted by `FitData.inner_weight` (`(q · R · 2,)`).

    Where children overlap in the view, the nearer child's outline is drawn across the
    farther one: the inner lines place the children's edges where the outline cannot,
    near the split, where the ratios (not the child offsets) set them."""
    points, normals = outline_points(topology, xy)
    middle = points + normals * data.inner_offset
    # Pixel centres lie at +0.5 (`model.soft_silhouette`).
    coords = [middle[..., 1].ravel() - 0.5, middle[..., 0].ravel() - 0.5]
    d = jax.scipy.ndimage.map_coordinates(data.inner_distance, coords, order=1, mode="nearest")
    return data.inner_weight.ravel() * INNER_CAP_PX * jnp.tanh(d / INNER_CAP_PX)


MESH_FD_STEP = 1e-3
"""Central-difference step of the mesh Jacobian (solver units; float32 round-off ~1e-4)."""


def vertices(topology: Topology, params: FitParams, data: FitData) -> Float[Array, "n 3"]:
    """The mesh's world vertices of solver parameters, differentiable in `params`.

    The derivative is the mesh's Jacobian by central differences (a `custom_vjp`: one
    batched forward pass over `2n + 1` parameter sets, `n` ≈ 45) contracted with the
    rasteriser's exact cotangent. Why not autodiff: XLA compiles the solve several times
    faster this way at the same run time, and the gradient agrees with reverse mode to
    float32 accuracy (`tests/fit/test_loss.py`). `data` gets a zero cotangent (it is not
    solved for).
    """
    flat, unravel = ravel_pytree(params)
    return _differenced_mesh(topology, unravel)(flat, data)


def _differenced_mesh(topology: Topology, unravel):
    def mesh(flat, data):
        return build_mesh(topology, *decode(unravel(flat), data))

    @jax.custom_vjp
    def f(flat, data):
        return mesh(flat, data)

    def f_fwd(flat, data):
        n = flat.shape[0]
        steps = jnp.eye(n, dtype=flat.dtype) * MESH_FD_STEP
        meshes = jax.vmap(mesh, (0, None))(
            jnp.concatenate([flat[None], flat + steps, flat - steps]), data
        )
        jacobian = (meshes[1 : n + 1] - meshes[n + 1 :]) / (2 * MESH_FD_STEP)  # (n, V, 3)
        return meshes[0], (jacobian, data)

    def f_bwd(residual, cotangent):
        jacobian, data = residual
        return jnp.einsum("nvc,vc->n", jacobian, cotangent), jax.tree.map(jnp.zeros_like, data)

    f.defvjp(f_fwd, f_bwd)
    return f


def render(topology: Topology, params: FitParams, data: FitData, sigma, capacity: int):
    """Soft silhouette `(H, W)` of the parameters and the pairs the rasteriser needed."""
    vertices_ = vertices(topology, params, data)
    xy = project_xy(data.matrix, vertices_)
    h, w = data.mask.shape
    settings = SilhouetteSettings(sigma, capacity=capacity, grow=data.grow)
    out = soft_silhouette(xy, jnp.asarray(mesh_faces(topology)), (w, h), settings)
    return out.image, out.needed, vertices_


def _pose_vector(params: FitParams) -> Float[Array, " n"]:
    lo, hi = U_RANGE
    return jnp.concatenate(
        [
            params.control_points.ravel(),
            # A light pull on u: a silhouette barely shows u, so a strong one holds it at
            # the previous frame's as the lock closes.
            (lo + (hi - lo) * jax.nn.sigmoid(params.u_logit))[None] * 0.5,
            jax.nn.softmax(params.ratio_logits) * 2.0,
            params.offsets.ravel(),
            jnp.sin(params.beta)[None] * 0.2,
            jnp.cos(params.beta)[None] * 0.2,
        ]
    )


def guide_reversals(control_points) -> Float[Array, " n"]:
    """Per inner control point, how far the polygon turns back there in the image plane:
    `relu(−cos)` of the angle between its two steps (0 up to a right angle, 1 reversed).
    A silhouette is matched as well by a guide that runs out and back inside it."""
    d = control_points[1:, :2] - control_points[:-1, :2]
    dot = jnp.sum(d[:-1] * d[1:], axis=1)
    norm = jnp.sqrt(jnp.sum(d[:-1] ** 2, axis=1) * jnp.sum(d[1:] ** 2, axis=1) + 1e-12)
    return jax.nn.relu(-dot / norm)


def residuals(
    topology: Topology,
    weights: LossWeights,
    capacity: int,
    params: FitParams,
    data: FitData,
    sigma,
) -> tuple[Float[Array, " n"], Array]:
    """The residual vector of `params` against `data` at blur `sigma`, and the pairs needed."""
    image, needed, vertices = render(topology, params, data, sigma, capacity)
    silhouette = ((image - data.mask) * data.weight).ravel()
    priors = prior_residuals(topology, weights, params, data, vertices)
    return jnp.concatenate([silhouette, priors]), needed


def prior_residuals(
    topology: Topology, weights: LossWeights, params: FitParams, data: FitData, vertices
) -> Float[Array, " n"]:
    """Every residual but the silhouette's: root, tips, smoothness, depth, ratios, the
    temporal pull, and (where weighted) reversals and inner lines; `vertices` the mesh's."""
    root = weights.root * (params.control_points[0, :2] - data.root)
    tip_xy = vertices[child_tip_indices(topology), :2]
    tips = (weights.tips * data.tip_weight) * (tip_xy - data.tips).ravel()
    q = topology.children
    full = jnp.concatenate([jnp.zeros((q, 1, 3), params.offsets.dtype), params.offsets], 1)
    smooth = weights.smooth * (full[:, 2:] - 2 * full[:, 1:-1] + full[:, :-2]).ravel()
    depth = weights.depth * jnp.concatenate(
        [params.control_points[:, 2], params.offsets[..., 2].ravel()]
    )
    f = jax.nn.softmax(params.ratio_logits)
    ratio = weights.ratio * jax.nn.relu(weights.ratio_floor - f) / weights.ratio_floor
    temporal = (weights.temporal * data.temporal_weight) * (
        _pose_vector(params) - _pose_vector(data.previous)
    )
    parts = [root, tips, smooth, depth, ratio, temporal]
    if weights.reversal > 0:
        parts.append(weights.reversal * guide_reversals(params.control_points))
    if weights.inner > 0 and data.inner_weight.size:
        xy = project_xy(data.matrix, vertices)
        parts.append(weights.inner * inner_line_residuals(topology, xy, data))
    return jnp.concatenate(parts)


def loss(topology, weights, capacity, params, data, sigma) -> Float[Array, ""]:
    """`½ Σ r²` of `residuals`."""
    r, _ = residuals(topology, weights, capacity, params, data, sigma)
    return 0.5 * jnp.sum(r * r)
