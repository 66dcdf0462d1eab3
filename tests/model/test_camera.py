"""Cameras: the keyframe file's matrix and pixel conventions (`architecture.md`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fit.io.keyframes import load_keyframes
from model import OrthographicCamera, PerspectiveCamera, from_matrix, project
from tests.helpers import THESIS


def test_orthographic_matches_the_file_convention():
    # s = 10 px per unit, world origin at pixel (32, 20), y up → image y down.
    matrix = [[10.0, 0, 0, 32.0], [0, -10.0, 0, 20.0], [0, 0, -1.0, 0]]
    camera = from_matrix("orthographic", matrix, (64, 48))
    xy, depth = project(camera, jnp.array([[0.0, 0.0, 0.0], [1.0, 1.0, 2.0], [-0.5, -1.0, -3.0]]))
    np.testing.assert_allclose(xy, [[32, 20], [42, 10], [27, 30]])
    np.testing.assert_allclose(depth, [0, -2, 3])
    assert camera.image_size == (64, 48) and camera.width == 64 and camera.height == 48


def test_perspective_divides_by_the_third_row():
    matrix = [[100.0, 0, 16, 0], [0, -100.0, 16, 0], [0, 0, 1.0, 0]]
    camera = from_matrix("perspective", matrix, (32, 32))
    xy, depth = camera.project(jnp.array([[0.0, 0.0, 2.0], [0.1, 0.2, 2.0]]))
    np.testing.assert_allclose(xy, [[16, 16], [21, 6]], rtol=1e-6)
    np.testing.assert_allclose(depth, [2, 2])


@pytest.mark.parametrize("name", sorted(p.stem for p in THESIS.glob("*.json")))
def test_matches_the_keyframe_files_numpy_twin(name):
    kf = load_keyframes(THESIS / f"{name}.json")
    points = np.random.default_rng(0).normal(size=(20, 3))
    camera = from_matrix(kf.camera.type, kf.camera.matrix, kf.camera.image_size)
    np.testing.assert_allclose(camera.project(points)[0], kf.camera.project(points), rtol=1e-5)


@pytest.mark.parametrize("cls", [OrthographicCamera, PerspectiveCamera])
@pytest.mark.parametrize("size", [(64, 64), (96, 48)])
def test_fit_to_frames_the_points_in_the_middle(cls, size):
    rng = np.random.default_rng(1)
    points = rng.normal(size=(200, 3)) * [0.2, 1.0, 0.3] + [0.4, -0.5, 0.1]
    camera = cls.fit_to(points, size, margin=0.25)
    xy, depth = camera.project(jnp.asarray(points))
    xy = np.asarray(xy)
    w, h = size
    lo, hi = xy.min(0), xy.max(0)
    assert cls is OrthographicCamera or np.all(np.asarray(depth) > 0)
    # Inside the middle half, touching it (ortho) or close to it (perspective) on one axis.
    assert np.all(lo >= [0.25 * w - 1e-3, 0.25 * h - 1e-3]) and np.all(
        hi <= [0.75 * w + 1e-3, 0.75 * h + 1e-3]
    )
    fill = max((hi - lo)[0] / w, (hi - lo)[1] / h)
    assert fill > (0.49 if cls is OrthographicCamera else 0.25)
    # Up stays up: the highest point has the smallest image row.
    assert np.argmin(xy[:, 1]) == np.argmax(points[:, 1])


def test_fit_to_accepts_a_bounding_box():
    box = np.array([[-1.0, -2.0, 0.0], [1.0, 0.0, 0.5]])
    camera = OrthographicCamera.fit_to(box, (100, 100), margin=0.1)
    xy, _ = camera.project(jnp.asarray(box))
    np.testing.assert_allclose(np.sort(np.asarray(xy)[:, 1]), [10, 90], atol=1e-4)


def test_perspective_gradient_is_finite_on_the_camera_plane():
    camera = from_matrix("perspective", [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0]], (8, 8))
    g = jax.grad(lambda p: jnp.sum(camera.project(p)[0]))(jnp.zeros((1, 3)))
    assert np.all(np.isfinite(g))


def test_cameras_jit_and_vmap():
    camera = OrthographicCamera.fit_to(np.eye(3), (32, 32))
    points = jnp.asarray(np.random.default_rng(2).normal(size=(4, 5, 3)))
    batched = jax.jit(jax.vmap(project, in_axes=(None, 0)))(camera, points)
    np.testing.assert_allclose(batched[0][1], camera.project(points[1])[0], rtol=1e-6)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: from_matrix("fisheye", np.zeros((3, 4)), (8, 8)), "camera kind"),
        (lambda: from_matrix("orthographic", np.zeros((4, 4)), (8, 8)), "shape \\(3, 4\\)"),
        (lambda: from_matrix("orthographic", np.zeros((3, 4)), (0, 8)), "image_size"),
        (lambda: OrthographicCamera.fit_to(np.zeros((3, 2)), (8, 8)), "points"),
        (lambda: OrthographicCamera.fit_to(np.zeros((3, 3)), (8, 8), margin=0.5), "margin"),
    ],
)
def test_bad_input_is_refused_with_the_argument_named(call, message):
    with pytest.raises(ValueError, match=message):
        call()
