"""One frame with Optimistix (`fit/solve.py`): accuracy on drawn locks, both solvers."""

import dataclasses

import numpy as np
import pytest

from fit.init import first_guess, frame_camera
from fit.solve import fit_guess
from tests.fit._fitdata import SMALL, SYNTHETIC, manifest, truth_target


def _fit(index, settings=SMALL):
    entry = manifest(SYNTHETIC)[index]
    target = truth_target(SYNTHETIC, entry)
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam, children=entry["k"])
    return entry, guess, fit_guess(target, cam, guess, settings)


def test_unsplit_drawn_lock_bfgs():
    # Accuracy item 2 on an unsplit drawn lock (ground-truth mask as the target).
    entry, guess, result = _fit(0)
    assert result.iou >= 0.92, result
    assert np.isfinite(result.loss) and result.iterations > 0 and not result.fallback
    assert result.keyframe.u > 0.9
    assert np.all(np.isfinite(result.keyframe.control_points))


def test_levenberg_marquardt_improves_on_the_first_guess():
    # The sharp stage: with the first guess now as wide as the drawing, the blurry σ = 0.5
    # stage lowers its own loss but not the near-hard IoU (0.918 → 0.888 in 8 LM steps).
    lm = dataclasses.replace(SMALL, solver="lm", stages=SMALL.stages[1:2])
    entry, guess, result = _fit(
        0, dataclasses.replace(lm, stages=(dataclasses.replace(lm.stages[0], steps=0),))
    )
    entry, guess, fitted = _fit(
        0, dataclasses.replace(lm, stages=(dataclasses.replace(lm.stages[0], steps=8),))
    )
    assert fitted.iou > result.iou + 0.01
    assert fitted.iterations == 8 or not fitted.fallback


def test_split_drawn_lock():
    # lock_001 (q = 2): 0.86 before the first guess read the width from the covered mask
    # and the ratios from the drawn children; 0.938 after.
    entry, guess, result = _fit(1)
    assert result.iou >= 0.92, result.iou
    assert abs(result.keyframe.u - entry["u"]) <= 0.03


@pytest.mark.xfail(
    strict=True,
    reason="not every split drawn lock reaches IoU 0.92 yet: lock_004 (q = 2) measured 0.853 "
    "with the tests' stages (lock_001 0.938, lock_007 0.931)",
)
def test_split_drawn_lock_004():
    entry, guess, result = _fit(4)
    assert result.iou >= 0.92, result.iou
