"""First guess from a target (`fit/init.py`)."""

import numpy as np
import pytest

from fit.solving.init import (
    CAMERA_SCALE,
    centre_line,
    first_guess,
    fit_guide,
    frame_camera,
    pixels_to_world,
)
from model import basis
from tests.fit._fitdata import SYNTHETIC, manifest, truth_target


def test_camera_puts_the_root_at_the_origin_y_up():
    cam = frame_camera((256, 200), (120.0, 40.0))
    assert cam.image_size == (200, 256)
    assert cam.matrix[0, 0] == pytest.approx(CAMERA_SCALE * 200)
    assert cam.matrix[1, 1] == pytest.approx(-CAMERA_SCALE * 200)
    w = pixels_to_world(cam, np.array([[120.0, 40.0], [120.0, 165.0]]))
    np.testing.assert_allclose(w[0], 0.0, atol=1e-12)
    assert w[1, 1] == pytest.approx(-1.0)  # 125 px down is one unit down (y up)
    np.testing.assert_allclose(cam.project(w), [[120.0, 40.0], [120.0, 165.0]])


def test_fit_guide_recovers_a_clamped_spline():
    ctrl = np.array([[0.0, 0.0], [0.1, -0.3], [0.3, -0.7], [0.2, -1.0]])
    t = np.linspace(0, 1, 200)
    pts = np.asarray(basis(np.asarray(t, np.float32), 4), np.float64) @ ctrl
    # Chord-length parameters differ from t, so the fit is close, not exact.
    got = fit_guide(pts)
    np.testing.assert_allclose(got[0], ctrl[0])
    np.testing.assert_allclose(got[-1], ctrl[-1], atol=0.02)


@pytest.mark.parametrize("index", [0, 3])
def test_first_guess_follows_the_drawn_lock(index):
    entry = manifest(SYNTHETIC)[index]
    target = truth_target(SYNTHETIC, entry)
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam)
    k = entry["k"]
    assert guess.topology.children == target.children == k
    np.testing.assert_allclose(cam.project(guess.control_points[:1]), [target.root], atol=1e-6)
    tip_mean = np.mean(target.tips, axis=0)
    assert np.linalg.norm(cam.project(guess.control_points[-1:])[0] - tip_mean) < 12.0
    assert np.all(guess.control_points[:, 2] == 0) and np.all(guess.child_offsets[:, :, 2] == 0)
    assert np.all(guess.child_offsets[:, 0] == 0)
    # The section is about as wide as the drawn trunk (the truth's half-width is 8–20 px).
    assert 5.0 < guess.a * cam.matrix[0, 0] < 25.0
    if k == 1:
        assert guess.u == 1.0 and np.all(guess.child_offsets == 0)
    else:
        assert 0.15 <= guess.u <= 0.9
        assert abs(guess.u - entry["u"]) < 0.25
        assert np.abs(guess.child_offsets).max() > 0.01  # children bent toward the tips


def test_centre_line_runs_root_to_tips():
    entry = manifest(SYNTHETIC)[1]
    target = truth_target(SYNTHETIC, entry)
    line = centre_line(target)
    np.testing.assert_allclose(line[0], target.root)
    np.testing.assert_allclose(line[-1], np.mean(target.tips, axis=0), atol=1e-9)


def test_children_given_override_the_estimate():
    entry = manifest(SYNTHETIC)[3]
    target = truth_target(SYNTHETIC, entry)
    guess = first_guess(target, frame_camera(target.image_size, target.root), children=2)
    assert guess.topology.children == 2 and guess.ratios.shape == (2,)


@pytest.mark.parametrize("index", [1, 3])
def test_first_guess_is_as_wide_as_the_drawn_lock(index):
    # The bundle's full width 2 a w(t) matches the drawn lock's width across the trunk
    # (rows of the mask: the synthetic locks hang roughly down). The inscribed radius along
    # the skeleton's mean line read it about half as wide.
    from model import taper

    entry = manifest(SYNTHETIC)[index]
    target = truth_target(SYNTHETIC, entry)
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam, children=entry["k"])
    scale = cam.matrix[0, 0]
    for t in (0.25, 0.4):
        centre = cam.project(_curve_at(guess.control_points, t))[0]
        row = target.mask[int(centre[1])]
        w = float(taper(np.asarray([t], np.float32), 0.0, guess.exponent)[0])
        assert 2 * guess.a * w * scale == pytest.approx(row.sum(), rel=0.12), (t, row.sum())
    assert abs(guess.u - entry["u"]) < 0.06


def _curve_at(control_points, t):
    n = np.asarray(basis(np.asarray([t], np.float32), len(control_points)), np.float64)
    return n @ control_points


def test_the_split_is_taken_back_to_where_the_gaps_open():
    from fit.solving.init import split_extrapolated

    t = np.linspace(0.0, 1.0, 101)
    # Children part from t = 0.4 at 40 px per unit of t; the target shows each gap 2 px
    # narrower than it is (the line's middle) and nothing before it is 4 px wide (t = 0.5).
    gaps = np.where(t >= 0.5, 40.0 * (t - 0.4) - 2.0, 0.0)
    assert split_extrapolated(t, gaps, 0.5, hidden=2.0) == pytest.approx(0.4, abs=1e-6)
    assert split_extrapolated(t, gaps, 0.5, hidden=0.0) == pytest.approx(0.45, abs=1e-6)
    closing = np.where(t >= 0.5, 40.0 * (0.9 - t), 0.0)  # narrowing: no opening to read
    assert split_extrapolated(t, closing, 0.5, hidden=0.0) is None
    assert split_extrapolated(t, np.zeros_like(t), 0.5, hidden=0.0) is None
