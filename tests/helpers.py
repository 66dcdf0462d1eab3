"""Test helpers: a tiny CPU rasteriser for hard silhouettes, bundle builders, paths."""

from __future__ import annotations

from pathlib import Path

import cv2
import jax.numpy as jnp
import numpy as np

from fit.scoring import iou  # noqa: F401  (the one IoU, for the model's tests)
from model import Pose, Shape, Topology

REPO = Path(__file__).resolve().parents[1]
THESIS = REPO / "data" / "thesis"


def view_rotation(yaw: float, pitch: float = 0.0) -> np.ndarray:
    """A rotation taking world points into a view looking down −z after turning by yaw, pitch."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    yaw_m = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    pitch_m = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    return pitch_m @ yaw_m


def hard_mask(vertices, faces, rotation=None, size=256, scale=160.0, origin=(128.0, 40.0)):
    """Hard coverage mask of a mesh under an orthographic view (cv2 polygon fill, 1/16 px)."""
    v = np.asarray(vertices, np.float64)
    if rotation is not None:
        v = v @ np.asarray(rotation).T
    px = np.stack([origin[0] + scale * v[:, 0], origin[1] - scale * v[:, 1]], axis=1)
    fixed = np.round(px * 16 - 8).astype(np.int32)  # pixel centres at +0.5
    mask = np.zeros((size, size), np.uint8)
    for face in np.asarray(faces):  # one by one: fillPoly of many polygons fills their XOR
        cv2.fillConvexPoly(mask, fixed[face], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


CURVED_GUIDE = [[0.0, 0.0, 0.0], [0.06, -0.33, 0.0], [0.12, -0.66, 0.04], [0.04, -1.0, 0.08]]


def make_bundle(
    q=3,
    u=0.5,
    ratios=None,
    beta=0.0,
    peak=0.0,
    exponent=0.6,
    a=0.12,
    b=0.06,
    offsets=None,
    sides=8,
    rings=16,
    child_rings=16,
    guide=None,
    dtype=None,
):
    """(topology, shape, pose) of a gently curved lock; arrays in `dtype` (default JAX's)."""
    dtype = dtype or jnp.result_type(float)
    guide = np.asarray(CURVED_GUIDE if guide is None else guide)
    c = len(guide)
    ratios = np.full(q, 1.0 / q) if ratios is None else np.asarray(ratios)
    topology = Topology.for_taper(
        peak,
        exponent,
        sides=sides,
        rings=rings,
        child_rings=child_rings,
        children=q,
        control_points=c,
    )
    shape = Shape(*(jnp.asarray(x, dtype) for x in (a, b, peak, exponent)))
    pose = Pose(
        jnp.asarray(guide, dtype),
        jnp.asarray(np.tile([0.0, 0.0, 1.0], (c, 1)), dtype),
        jnp.asarray(u, dtype),
        jnp.asarray(ratios, dtype),
        jnp.asarray(beta, dtype),
        None if offsets is None else jnp.asarray(offsets, dtype),
    )
    return topology, shape, pose
