import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model import basis, basis_derivative, evaluate
from model._bspline import clamped_knots, interpolation_matrix


@pytest.mark.parametrize("c", [4, 5, 7])
def test_partition_of_unity_and_clamped_ends(c, x64):
    t = jnp.linspace(0.0, 1.0, 101)
    n = basis(t, c)
    np.testing.assert_allclose(n.sum(axis=1), 1.0, atol=1e-12)
    assert float(n.min()) >= -1e-15
    points = jnp.asarray(np.random.default_rng(c).normal(size=(c, 3)))
    curve = evaluate(points, jnp.array([0.0, 1.0]))
    np.testing.assert_allclose(curve[0], points[0], atol=1e-12)
    np.testing.assert_allclose(curve[1], points[-1], atol=1e-12)


def test_four_points_is_cubic_bezier(x64):
    t = jnp.linspace(0, 1, 17)
    bernstein = jnp.stack([(1 - t) ** 3, 3 * t * (1 - t) ** 2, 3 * t**2 * (1 - t), t**3], axis=1)
    np.testing.assert_allclose(basis(t, 4), bernstein, atol=1e-12)


@pytest.mark.parametrize("c", [4, 6])
def test_derivative_matches_finite_differences(c, x64):
    t = jnp.linspace(0.01, 0.99, 23)
    h = 1e-6
    fd = (basis(t + h, c) - basis(t - h, c)) / (2 * h)
    np.testing.assert_allclose(basis_derivative(t, c), fd, atol=1e-6)
    grad = jax.vmap(jax.jacfwd(lambda s: basis(s[None], c)[0]))(t)
    np.testing.assert_allclose(basis_derivative(t, c), grad, atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(st.integers(4, 9))
def test_interpolation_matrix_passes_through_samples(c):
    samples = np.random.default_rng(c).normal(size=(c, 3))
    control = interpolation_matrix(c) @ samples
    with jax.enable_x64(True):
        curve = np.asarray(evaluate(jnp.asarray(control), jnp.linspace(0.0, 1.0, c)))
    np.testing.assert_allclose(curve, samples, atol=1e-9)


def test_fewer_than_four_control_points_refused():
    with pytest.raises(ValueError, match="control_points must be at least 4"):
        clamped_knots(3)
