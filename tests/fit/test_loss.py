"""Residuals and parameterisation of the fit (`fit/loss.py`)."""

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest

from fit.solving.init import first_guess, frame_camera
from fit.solving.loss import LossWeights, child_tip_indices, decode, encode, loss
from fit.solving.stage_data import make_data
from model import build_mesh
from tests.fit._fitdata import SYNTHETIC, manifest, truth_target


@pytest.fixture(scope="module")
def setup():
    entry = manifest(SYNTHETIC)[1]  # q = 2
    target = truth_target(SYNTHETIC, entry)
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam)
    return target, cam, guess


def test_encode_decode_round_trip(setup):
    target, cam, guess = setup
    params = encode(guess)
    data = make_data(target, cam, 64, params, LossWeights())
    shape, pose = decode(params, data)
    assert float(pose.u) == pytest.approx(guess.u, abs=1e-4)
    np.testing.assert_allclose(pose.ratios, guess.ratios, atol=1e-6)
    np.testing.assert_allclose(pose.child_offsets, guess.child_offsets, atol=1e-6)
    assert float(shape.a) == pytest.approx(guess.a, rel=1e-5)
    assert float(shape.b) == pytest.approx(guess.b, rel=1e-5)
    # Out-of-range raw values still decode to a valid pose: u in range, ratios on the simplex.
    wild = jax.tree.map(lambda x: x + 50.0, params)
    _, pose = decode(wild, data)
    assert 0.0 < float(pose.u) <= 1.0
    assert float(jnp.sum(pose.ratios)) == pytest.approx(1.0, abs=1e-6)


def test_tip_indices_are_the_child_ends(setup):
    target, cam, guess = setup
    params = encode(guess)
    data = make_data(target, cam, 64, params, LossWeights())
    shape, pose = decode(params, data)
    v = np.asarray(build_mesh(guess.topology, shape, pose))
    tips = v[child_tip_indices(guess.topology)]
    # The guess bends each child toward a drawn tip: the model's tips lie near them.
    px = cam.project(tips)
    for tip in target.tips:
        assert np.min(np.linalg.norm(px - tip, axis=1)) < 10.0


def test_loss_prefers_the_guess_to_a_shifted_guess_and_has_finite_gradients(setup):
    target, cam, guess = setup
    params = encode(guess)
    data = make_data(target, cam, 64, params, LossWeights())
    topology = guess.topology

    @jax.jit
    def value_and_grad(p):
        return jax.value_and_grad(lambda p: loss(topology, LossWeights(), 4096, p, data, 0.5))(p)

    base, grad = value_and_grad(params)
    shifted = jax.tree_util.tree_map(lambda x: x, params)
    shifted = type(params)(
        params.control_points + jnp.asarray([0.08, 0.0, 0.0]),
        params.u_logit,
        params.ratio_logits,
        params.beta,
        params.offsets,
        params.log_a,
        params.log_exponent,
    )
    moved, _ = value_and_grad(shifted)
    assert float(moved) > 2 * float(base)
    leaves = jax.tree_util.tree_leaves(grad)
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in leaves)
    # Moving the whole guide right is penalised: the gradient points back left.
    assert float(jnp.sum(grad.control_points[:, 0])) != 0.0


def test_differenced_mesh_jacobian_matches_reverse_mode(setup, monkeypatch):
    # The loss differentiates the mesh by central differences (for compile time); its
    # gradient must agree with plain reverse-mode autodiff through `build_mesh`.
    import fit.solving.loss as fit_loss

    target, cam, guess = setup
    params = encode(guess)
    params = type(params)(
        params.control_points,
        params.u_logit + 0.3,
        params.ratio_logits + jnp.asarray([0.2, -0.1]),
        params.beta + 0.4,
        params.offsets + 0.02,
        params.log_a,
        params.log_exponent,
    )
    data = make_data(target, cam, 64, params, LossWeights())
    topology = guess.topology

    def grad():
        f = lambda p: loss(topology, LossWeights(), 4096, p, data, 0.5)  # noqa: E731
        return jax.flatten_util.ravel_pytree(jax.jit(jax.grad(f))(params))[0]

    differenced = grad()
    monkeypatch.setattr(fit_loss, "vertices", lambda t, p, d: build_mesh(t, *decode(p, d)))
    reverse = grad()
    assert float(jnp.linalg.norm(reverse)) > 0.01
    error = float(jnp.linalg.norm(differenced - reverse) / jnp.linalg.norm(reverse))
    assert error < 1e-3, error
    np.testing.assert_allclose(differenced, reverse, atol=2e-3 * float(jnp.max(jnp.abs(reverse))))


def test_guide_reversals_score_a_polygon_turning_back():
    from fit.solving.loss import guide_reversals

    straight = jnp.array([[0.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.1, -2.0, 0.0], [0.3, -3.0, 0.0]])
    out_and_back = jnp.array(
        [[0.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, -0.5, 0.3], [0.5, -0.5, 0.0]]
    )
    assert np.allclose(guide_reversals(straight), 0.0)
    r = np.asarray(guide_reversals(out_and_back))
    assert r[0] == pytest.approx(1.0) and r[1] == pytest.approx(0.0)  # reversed, then a right angle
    grad = jax.grad(lambda cp: jnp.sum(guide_reversals(cp) ** 2))(out_and_back + 1e-3)
    assert np.isfinite(np.asarray(grad)).all()
