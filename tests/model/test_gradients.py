"""Invariant 6: gradients of a scalar of the vertices w.r.t. every continuous parameter are
finite and match float64 central finite differences, including the edge cases of §7."""

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from model import build_mesh, vertex_count
from tests.helpers import make_bundle

EPS = 1e-6
PARAMETERS = {
    "control_points": lambda b: b[2].control_points,
    "sub_axes": lambda b: b[2].sub_axes,
    "u": lambda b: b[2].u,
    "ratios": lambda b: b[2].ratios,
    "beta": lambda b: b[2].beta,
    "child_offsets": lambda b: b[2].child_offsets,
    "a": lambda b: b[1].a,
    "b": lambda b: b[1].b,
    "peak": lambda b: b[1].peak,
    "exponent": lambda b: b[1].exponent,
}


def small_bundle(**kwargs):
    """A float64 bundle with few rings: the checks are per parameter, not per ring."""
    return make_bundle(dtype=jnp.float64, rings=6, child_rings=6, **kwargs)


@functools.cache
def compiled(topology):
    """One jitted scalar and gradient per topology, shared by every check (compiles are slow)."""

    def f(shape, pose, weights):
        return jnp.sum(weights * build_mesh(topology, shape, pose))

    return jax.jit(f), jax.jit(jax.grad(f, argnums=(0, 1)))


def check(bundle, name, direction_seed=0, side="central"):
    topology, shape, pose = bundle
    n = vertex_count(topology)
    weights = jnp.asarray(np.random.default_rng(7).normal(size=(n, 3)))
    value_fn, grad_fn = compiled(topology)
    f = lambda shape, pose: value_fn(shape, pose, weights)  # noqa: E731
    grad_shape, grad_pose = grad_fn(shape, pose, weights)
    get = PARAMETERS[name]
    grad = get((None, grad_shape, grad_pose))
    assert bool(jnp.all(jnp.isfinite(grad))), f"non-finite gradient for {name}"
    value = get(bundle)
    direction = jnp.asarray(np.random.default_rng(direction_seed).normal(size=value.shape))
    if name == "ratios":  # stay on the simplex: a direction that sums to 0
        direction = direction - direction.mean()
    if name == "child_offsets":  # D_{j,0} is ignored by construction
        direction = direction.at[:, 0].set(0.0)

    def moved(h):
        new = eqx.tree_at(lambda b: get(b), bundle, value + h * direction)
        return f(new[1], new[2])

    if side == "central":
        fd = (moved(EPS) - moved(-EPS)) / (2 * EPS)
    elif side == "below":
        fd = (moved(0.0) - moved(-EPS)) / EPS
    else:
        fd = (moved(EPS) - moved(0.0)) / EPS
    analytic = jnp.sum(grad * direction)
    tol = 1e-4 if side == "central" else 1e-3  # one-sided differences are first order
    np.testing.assert_allclose(float(analytic), float(fd), rtol=tol, atol=tol * 0.1)


@pytest.mark.parametrize("name", list(PARAMETERS))
def test_gradient_matches_finite_differences(name, x64):
    bundle = small_bundle(
        q=3,
        u=0.45,
        beta=0.3,
        ratios=[0.5, 0.3, 0.2],
        offsets=np.full((3, 4, 3), 0.02),
        peak=0.2,
        exponent=0.8,
    )
    check(bundle, name)


@pytest.mark.parametrize("u", [0.02, 0.98])
@pytest.mark.parametrize("name", ["u", "beta", "ratios", "control_points"])
def test_gradient_near_the_ends_of_u(u, name, x64):
    check(
        small_bundle(q=2, u=u, ratios=[0.6, 0.4], beta=0.4),
        name,
    )


@pytest.mark.parametrize("beta", [0.0, math.pi / 2, math.pi, 3 * math.pi / 2])
@pytest.mark.parametrize("name", ["beta", "ratios", "u"])
def test_gradient_at_right_angles_of_beta(beta, name, x64):
    check(
        small_bundle(q=3, beta=beta, ratios=[0.45, 0.35, 0.2]),
        name,
    )


@pytest.mark.parametrize("name", ["exponent", "u", "a"])
def test_gradient_at_tips_of_zero_width(name, x64):
    # m = 0.3, v = 0.5: w = 0 at both ends, where x^v has an infinite slope.
    check(
        small_bundle(q=2, peak=0.3, exponent=0.5, ratios=[0.5, 0.5], beta=0.2),
        name,
    )


def test_gradient_at_peak_zero_and_one(x64):
    """w(t) of eq 2.5 jumps at the end ring as m leaves 0 (or 1) into [0, 1] when v > 0,
    so the derivative is the one-sided one from the continuous side, outside [0, 1]."""
    check(
        small_bundle(q=2, peak=0.0, exponent=0.6, ratios=[0.5, 0.5], beta=0.2),
        "peak",
        side="below",
    )
    check(
        small_bundle(q=2, peak=1.0, exponent=0.6, ratios=[0.5, 0.5], beta=0.2),
        "peak",
        side="above",
    )


def test_gradient_finite_for_coincident_control_points(x64):
    guide = [[0, 0, 0], [0, 0, 0], [0, -0.5, 0], [0, -1, 0]]
    bundle = small_bundle(q=2, guide=guide, ratios=[0.5, 0.5])
    for name in ("control_points", "u", "beta"):
        topology, shape, pose = bundle
        weights = jnp.ones((vertex_count(topology), 3))
        grads = compiled(topology)[1](shape, pose, weights)
        assert all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree.leaves(grads)), name
