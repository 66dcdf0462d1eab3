"""Sequences (`fit/sequence.py`): warm start, constant q, a file written per frame, resume."""

import numpy as np

from fit.io.keyframes import load_keyframes
from fit.solving.sequence import estimate_children, fit_sequence
from tests.fit._fitdata import SEQUENCES, SMALL, manifest, truth_target


def test_sequence_writes_each_frame_and_resumes(tmp_path):
    folder = SEQUENCES / "swing_b"
    entries = manifest(folder)[:3]  # unsplit, then opening (u 1 → 0.8 → 0.64), q = 2
    targets = [truth_target(folder, e) for e in entries]
    names = [e["file"] for e in entries]
    out = tmp_path / "fit.json"
    seen = []

    def on_frame(report):
        seen.append((report.frame, len(load_keyframes(out).bundles[0].keyframes)))

    kf, reports = fit_sequence(
        targets[:2], names[:2], out, children=2, settings=SMALL, on_frame=on_frame
    )
    assert seen == [(names[0], 1), (names[1], 2)]  # written as each frame finished
    assert [r.keyframe for r in reports] == [0.0, 1.0]
    assert all(np.isfinite(r.iou) and r.iou > 0.85 for r in reports), reports
    kf, more = fit_sequence(targets, names, out, children=2, settings=SMALL, resume=True)
    assert [r.frame for r in more] == [names[2]]  # only the missing frame
    track = kf.bundles[0]
    assert track.topology.children == 2 and len(track.keyframes) == 3
    assert kf.camera.image_size == (256, 256)
    # The split opens: the fitted u falls from the unsplit frame to the third.
    u = [k.u for k in track.keyframes]
    assert u[0] > u[2]
    for k in track.keyframes:
        assert np.isfinite(k.control_points).all() and abs(k.ratios.sum() - 1) < 1e-6


def test_children_of_a_sequence():
    class T:
        def __init__(self, c):
            self.children = c

    assert estimate_children([T(1), T(3), T(3), T(2), T(1)]) == 3
    assert estimate_children([T(1), T(1)]) == 1
    assert estimate_children([T(2), T(3)]) == 3


def test_a_drawn_sequence_fits_every_frame_and_the_split_follows(tmp_path):
    # Accuracy item 3 at full size: the shipped three-child sequence (a lock swings, splits
    # open and closes again), ground-truth masks as targets, the shipped default settings.
    # Of swing_b (two children) CI fits the first three frames, with the small settings
    # (`test_sequence_writes_each_frame_and_resumes`): all of it took 50 s more.
    from scipy.stats import spearmanr

    name, q = "swing_a", 3
    folder = SEQUENCES / name
    entries = manifest(folder)
    targets = [truth_target(folder, e) for e in entries]
    names = [e["file"] for e in entries]
    kf, reports = fit_sequence(targets, names, tmp_path / f"{name}.json", children=q)
    low = [(r.frame, round(r.iou, 3)) for r in reports if r.iou < 0.92]
    assert not low, (name, low)
    fitted_u = [k.u for k in kf.bundles[0].keyframes]
    rho = spearmanr(fitted_u, [e["u"] for e in entries]).statistic
    assert rho >= 0.8, (name, rho, fitted_u)
