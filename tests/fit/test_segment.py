"""Segmenting a drawn hair mass into locks (issue 33): generated frames of every style,
alpha layers, hair as dark as ink or as pale as paper, locks off the frame, a lock cut in
two by a nearer one, bad input, and the hand-labelled real drawings.

Generated frames use seeds that neither the shipped sample set (1000-4002) nor the
bench's held-out set (90000+) uses. The bars are what the current code reaches on these
frames with a margin, not the issue's acceptance figures (the bench reports those).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest

from fit.errors import HairfitError
from fit.extraction.segment import Hairstyle2D, draw_overlay, segment_hairstyle, write_labels
from fit.extraction.segment_metrics import match, rasterise_locks, score

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / "data" / "real"


def _gen():
    spec = importlib.util.spec_from_file_location(
        "make_hairstyles", ROOT / "data" / "hairstyles" / "make_hairstyles.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


GEN = _gen()


def _run(seed, style, **options):
    img, labels, truth = GEN.make_frame(seed, style, **options)
    hs = segment_hairstyle(img, face=truth["face"])
    return (
        img,
        labels,
        truth,
        hs,
        score(labels, truth["regions"], hs.labels, hs.to_json()["regions"]),
    )


# (style, seed, options): frames each test checks; the bars below hold on every one.
FRAMES = [
    ("cel", 7001, {}),
    ("cel", 7002, {}),
    ("lineart", 7101, {}),
    ("lineart", 7102, {}),
    ("sketch", 7201, {}),
    ("sketch", 7202, {}),
]


@pytest.mark.parametrize(("style", "seed", "options"), FRAMES)
def test_generated_frames(style, seed, options):
    _, _, truth, hs, sc = _run(seed, style, **options)
    assert abs(sc["count_error"]) <= 2, sc
    # Sketch: gaps and doubled strokes still lose a lock or two to the face (measured
    # 0.84 on seed 7201; cel and line art 0.90 and above).
    assert sc["hair_iou"] >= (0.8 if style == "sketch" else 0.85), sc
    assert sc["median_iou"] >= 0.8, sc
    if sc["depth_pairs"] >= 3:
        assert sc["depth_right"] / sc["depth_pairs"] >= 0.5, sc
    js = hs.to_json()
    for r in js["regions"]:
        assert r["kind"] in ("lock", "cap")
        assert set(r) >= {"label", "kind", "children", "depth", "root", "tips"}
    assert sorted(r["depth"] for r in js["regions"]) == list(range(len(js["regions"])))
    assert np.array_equal(np.unique(hs.labels[hs.labels > 0]), [r.label for r in hs.regions])


def test_alpha_layer_matches_lines_on_white():
    """A line-art layer on transparent paper segments as the same lines on white."""
    img_a, labels, truth = GEN.make_frame(7301, "lineart_alpha")
    img_w, _, _ = GEN.make_frame(7301, "lineart")
    assert img_a.shape[2] == 4 and (img_a[..., 3] == 0).mean() > 0.5
    hs_a = segment_hairstyle(img_a, face=truth["face"])
    hs_w = segment_hairstyle(img_w, face=truth["face"])
    sc = score(labels, truth["regions"], hs_a.labels, hs_a.to_json()["regions"])
    assert sc["hair_iou"] >= 0.85 and sc["median_iou"] >= 0.8, sc
    agree = ((hs_a.labels > 0) == (hs_w.labels > 0)).mean()
    assert agree > 0.99


@pytest.mark.parametrize("hair", ["black", "pale"])
def test_hair_as_dark_as_ink_or_as_pale_as_paper(hair):
    _, _, _, _, sc = _run(7401 if hair == "black" else 7402, "cel", hair=hair)
    assert sc["hair_iou"] >= 0.85, sc
    assert sc["median_iou"] >= 0.8, sc


def test_a_lock_drawn_all_in_the_shadow_tone_is_hair():
    # Seed 70000 (cel): two strands and a back lock painted wholly in the green's shadow
    # tone, darker and less saturated than `_hue_de` reaches: 0.862 before `_shade_of`.
    _, _, _, _, sc = _run(70000, "cel")
    assert sc["hair_iou"] >= 0.94, sc


def test_a_faint_stretch_of_a_pencil_stroke_still_parts_two_regions():
    # Seed 72001 (sketch): light pencil whose outline of the left locks fades to under the
    # ink threshold for stretches of a few pixels, so the paper flooded in: 0.642 before
    # the pencil hysteresis in `_ink_strength`.
    _, _, _, _, sc = _run(72001, "sketch")
    assert sc["hair_iou"] >= 0.90, sc


def test_a_pencil_lock_over_an_eye_stays_apart_from_the_face():
    # Seed 40029 (sketch): a lock hangs over the right eye; its light outline is lost in
    # the eye's darker fill, and the face flooded into the lock there: 0.831 before the
    # fills' edges were ink (`_ink_strength`).
    _, _, _, _, sc = _run(40029, "sketch")
    assert sc["hair_iou"] >= 0.92, sc


def test_shade_of_a_saturated_colour_keeps_its_hue():
    from fit.extraction.hair import _shade_of
    from fit.extraction.ink import _lab

    rgb = np.array([[[60, 200, 40], [42, 140, 28], [120, 120, 120], [230, 190, 170]]], np.uint8)
    lab = _lab(rgb)[0].astype(float)
    assert _shade_of(lab, lab[0]).tolist() == [True, True, False, False]
    assert not _shade_of(lab, lab[2]).any()  # grey hair: no hue to go by


def test_locks_off_the_frame_are_hair():
    _, labels, truth, hs, sc = _run(7501, "cel", zoom=1.5)
    border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    crossing = [int(v) for v in np.unique(border) if v > 0]
    assert crossing, "the frame was meant to have hair off its border"
    m = match(labels, hs.labels)
    assert all(m[v][1] >= 0.8 for v in crossing), (crossing, m)


def _crossing_frame(size=200):
    """A wide far lock hanging down, crossed by a nearer lock laid across it; paper white."""
    img = np.full((size, size, 3), 255, np.uint8)
    fill = (200, 120, 60)
    far = np.array([[80, 10], [120, 10], [125, 150], [100, 190], [75, 150]], np.int32)
    near = np.array([[20, 80], [180, 70], [185, 100], [25, 112]], np.int32)
    for poly in (far, near):
        cv2.fillPoly(img, [poly], fill)
        cv2.polylines(img, [poly], True, (20, 20, 20), 2, cv2.LINE_AA)
    return img


def test_a_lock_cut_in_two_by_a_nearer_one_is_one_region():
    hs = segment_hairstyle(_crossing_frame())
    far = hs.region_at(100, 40)
    far_below = hs.region_at(100, 150)
    near = hs.region_at(60, 92)
    assert far is not None and near is not None
    assert far is far_below, "the two visible pieces of the far lock are one region"
    assert far.pieces == 2
    assert near.depth > far.depth
    assert len(hs.regions) == 2


def test_region_under_a_seed_and_outputs(tmp_path):
    hs = segment_hairstyle(_crossing_frame())
    assert hs.region_at(5, 5) is None and hs.region_at(-1, 3) is None
    out = write_labels(tmp_path / "labels.png", hs)
    back = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint8 and np.array_equal(back, hs.labels)
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind
    ov = draw_overlay(_crossing_frame(), hs)
    assert ov.shape == (200, 200, 3) and ov.dtype == np.uint8
    assert isinstance(hs, Hairstyle2D)


def test_bad_input(tmp_path):
    missing = tmp_path / "nope.png"
    with pytest.raises(HairfitError, match="nope.png"):
        segment_hairstyle(missing)
    garbage = tmp_path / "garbage.png"
    garbage.write_bytes(b"not an image at all")
    with pytest.raises(HairfitError, match="garbage.png"):
        segment_hairstyle(garbage)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((64, 64, 3), 255, np.uint8))
    with pytest.raises(HairfitError, match=r"blank.png: no hair found"):
        segment_hairstyle(blank)
    img = _crossing_frame()
    with pytest.raises(HairfitError, match="outside"):
        segment_hairstyle(img, face=(250, 10))
    with pytest.raises(HairfitError, match="not on skin"):
        segment_hairstyle(img, face=(5, 5))


def test_real_drawings_at_the_measured_bar():
    """JoSTC key 0 (line art with open strokes): the ponytail is found, the hair mass is
    mostly found; the Morevna front view's one-region hair mass is found whole."""
    labels, regions, meta = rasterise_locks(REAL / "jostc-ponytail-key0_locks.json")
    hs = segment_hairstyle(REAL / meta["image"], face=meta["face"])
    m = match(labels, hs.labels)
    by_name = {r["name"]: r["label"] for r in regions}
    assert m[by_name["ponytail"]][1] >= 0.85, m
    labels, regions, meta = rasterise_locks(REAL / "morevna-saha-head-0_locks.json")
    hs = segment_hairstyle(REAL / meta["image"], face=meta["face"])
    m = match(labels, hs.labels)
    assert m[1][1] >= 0.9, m


def test_without_a_face_click():
    """Without a click the face is guessed (in colour: the largest region outside the hair's
    colour family, the family with the most regions). Measured on this frame: hair IoU
    0.93, lock IoU median 0.73 (with the click 0.9 and above: the face's own parts are
    less well told from hair without it)."""
    img, labels, truth = GEN.make_frame(7601, "cel")
    hs = segment_hairstyle(img)
    sc = score(labels, truth["regions"], hs.labels, hs.to_json()["regions"])
    assert sc["hair_iou"] >= 0.9 and sc["median_iou"] >= 0.7, sc


def test_extract_on_a_line_layer_shares_the_segmentation():
    """A seed in a lock of line art on transparent paper was refused ("on the transparent
    background"); `extract_lock` now asks the hairstyle's segmentation for the lock there.
    Measured on the shipped `lineart_alpha_000`: IoU 0.949, 0.922, 0.858."""
    import json

    from fit.extraction.lock import extract_lock
    from fit.scoring import iou

    folder = Path(__file__).resolve().parents[2] / "data" / "hairstyles"
    truth = json.loads((folder / "lineart_alpha_000.json").read_text())
    labels = cv2.imread(str(folder / truth["labels"]), cv2.IMREAD_UNCHANGED)
    scores = []
    for region in (r for r in truth["regions"] if r["kind"] == "lock"):
        lock = labels == region["label"]
        ys, xs = np.nonzero(cv2.erode(lock.astype(np.uint8), np.ones((5, 5), np.uint8)))
        k = len(xs) // 2
        target = extract_lock(folder / truth["file"], seed=(xs[k] + 0.5, ys[k] + 0.5))
        scores.append(iou(target.mask, lock))
    assert len(scores) == 3 and min(scores) >= 0.8 and np.median(scores) >= 0.9, scores


def test_the_segment_command_json_files_and_refusals(tmp_path, capsys):
    """`hairfit segment`: one JSON object with the contract's keys, the label image and the
    overlay; bad input is one line, exit code 1, and nothing written."""
    import json

    from fit.cli import main

    frame = Path(__file__).resolve().parents[2] / "data" / "hairstyles" / "cel_001.png"
    labels, overlay = tmp_path / "labels.png", tmp_path / "overlay.png"
    code = main(["segment", str(frame), "--out", str(labels), "--overlay", str(overlay), "--json"])
    assert code == 0
    regions = json.loads(capsys.readouterr().out)["regions"]
    assert regions and {"label", "kind", "children", "depth", "root", "tips"} <= set(regions[0])
    written = cv2.imread(str(labels), cv2.IMREAD_UNCHANGED)
    assert written.dtype == np.uint8 and set(np.unique(written)) - {0} == {
        r["label"] for r in regions
    }
    assert cv2.imread(str(overlay)).shape == written.shape + (3,)
    for args, message in [
        ([str(tmp_path / "absent.png")], "absent.png: no such file"),
        ([str(frame), "--face", "9999,10"], "outside"),
    ]:
        out = tmp_path / "never.png"
        assert main(["segment", *args, "--out", str(out)]) == 1
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1 and not out.exists()
