"""`fit.scoring` against values worked out by hand, and against brute-force references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fit.scoring import (
    boundary_map,
    boundary_scores,
    contour,
    contour_distances,
    iou,
    mean_scores,
    score_masks,
)


def _square(x0: int, y0: int, side: int = 20, size: int = 64) -> np.ndarray:
    m = np.zeros((size, size), bool)
    m[y0 : y0 + side, x0 : x0 + side] = True
    return m


# Two 20×20 squares, rows 10..29; A in columns 10..29, B in columns 15..34 (offset 5 px in x).
A = _square(10, 10)
B = _square(15, 10)


def test_squares_iou():
    # overlap 20 rows × 15 columns = 300; union 20 × 25 = 500.
    assert iou(A, B) == pytest.approx(300 / 500)


def test_squares_boundary_f():
    # DAVIS boundary of A (80 px): row 9 x=9..29 (21, outside), column 9 y=10..29 (20,
    # outside), row 29 x=10..29 (20, inside), column 29 y=10..28 (19, inside); B's is the same
    # shifted 5 px right.
    # Matched within 2 px, A's pixels: row 9 x=12..29 (18, near B's row 9 from x=14);
    # column 9 none (5 px from B's column 14); row 29 x=12..29 (18, B's column 14 reaches
    # (14, 29)); column 29 y=10,11,27,28 (4, near B's rows 9 and 29) → P = 40/80.
    # B's pixels: row 9 x=14..31 (18); column 14 y=10,11 (A's (14, 9)) and y=27,28,29
    # (A's row 29) (5); row 29 x=15..31 (17); column 34 none → R = 40/80.
    assert boundary_map(A).sum() == 80
    f, p, r = boundary_scores(A, B, 2.0)
    assert (p, r) == (0.5, 0.5)
    assert f == 0.5


def test_squares_contour_distances():
    # A's contour (76 px) to B's contour:
    #   column 10 (20 px): 5 each to B's column 15                     → 100
    #   column 29 (20 px): min(5, y-10, 29-y) to B's rows 10, 29 / column 34
    #                      = 0,1,2,3,4, 5×10, 4,3,2,1,0                 → 70
    #   row 10, x=11..28 (18 px): 4,3,2,1 (to (15, 10)), then 0 ×14     → 10
    #   row 29, x=11..28: the same                                       → 10
    # mean 190/76 = 2.5; B → A is the mirror image: 2.5. Chamfer = 2.5.
    # A → B sorted: 30 zeros, 4 each of 1..4, 30 fives; the 95th percentile sits at rank
    # 0.95 × 75 = 71.25, among the fives → 5. Hausdorff95 = 5.
    assert contour(A).sum() == 76
    chamfer, hd95 = contour_distances(A, B)
    assert chamfer == pytest.approx(2.5)
    assert hd95 == pytest.approx(5.0)


def _disc_ring(size=101, r_out=20.0, r_in=10.0):
    yy, xx = np.mgrid[:size, :size]
    d = np.hypot(yy - size // 2, xx - size // 2)
    return d <= r_out, (d <= r_out) & (d > r_in)


def test_disc_against_ring():
    disc, ring = _disc_ring()
    s = score_masks(ring, disc)
    # IoU: the ring's area over the disc's, π(20² − 10²) / π 20² = 0.75 (lattice counts
    # 940 / 1257 = 0.748).
    assert s.iou == pytest.approx(0.75, abs=0.005)
    # The outer boundaries coincide; the ring's inner one is 10 px from anything of the disc.
    # Precision (ring) = outer / (outer + inner) ≈ 20 / 30; recall (disc) = 1;
    # F = 2 · (2/3) / (1 + 2/3) = 0.8.
    assert s.boundary_recall == 1.0
    assert s.boundary_precision == pytest.approx(2 / 3, abs=0.02)
    assert s.boundary_f == pytest.approx(0.8, abs=0.015)
    # Contours: disc → ring all 0. Ring → disc: outer ring 0, the inner third ≈ 20 − 10.5
    # away. Chamfer ≈ (0 + 9.5/3) / 2 ≈ 1.58; Hausdorff95 ≈ 9.5 (the inner third is > 5 %).
    assert s.chamfer_px == pytest.approx(9.5 / 6, abs=0.15)
    assert s.hausdorff95_px == pytest.approx(9.5, abs=0.6)
    # Scores are symmetric in the two masks except precision and recall, which swap.
    t = score_masks(disc, ring)
    assert (t.iou, t.boundary_f, t.chamfer_px, t.hausdorff95_px) == pytest.approx(
        (s.iou, s.boundary_f, s.chamfer_px, s.hausdorff95_px)
    )
    assert (t.boundary_precision, t.boundary_recall) == (s.boundary_recall, s.boundary_precision)


def test_identical_and_empty():
    disc, _ = _disc_ring()
    same = score_masks(disc, disc)
    assert (same.iou, same.boundary_f, same.chamfer_px, same.hausdorff95_px) == (1, 1, 0, 0)
    empty = np.zeros_like(disc)
    both = score_masks(empty, empty)
    assert (both.iou, both.boundary_f, both.chamfer_px) == (1, 1, 0)
    one = score_masks(empty, disc)
    assert (one.iou, one.boundary_f) == (0, 0)
    assert one.chamfer_px == one.hausdorff95_px == pytest.approx(math.hypot(101, 101))


def test_boundary_map_layout():
    # A 2×2 square at rows/columns 1..2 of a 4×4 image: DAVIS marks the pixels above and to
    # the left of it (outside) and its own bottom row and right column (inside).
    m = np.zeros((4, 4), bool)
    m[1:3, 1:3] = True
    expected = np.array(
        [[1, 1, 1, 0], [1, 0, 1, 0], [1, 1, 1, 0], [0, 0, 0, 0]],
        bool,
    )
    np.testing.assert_array_equal(boundary_map(m), expected)


def _blobs(seed: int, size: int = 24) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:size, :size]
    out = []
    for _ in range(2):
        m = np.zeros((size, size), bool)
        for _ in range(3):
            cy, cx, r = rng.uniform(4, size - 4), rng.uniform(4, size - 4), rng.uniform(2, 7)
            m |= np.hypot(yy - cy, xx - cx) <= r
        out.append(m)
    return out[0], out[1]


def _naive_distances(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    ps = np.argwhere(src).astype(float)
    pd = np.argwhere(dst).astype(float)
    return np.sqrt(((ps[:, None, :] - pd[None, :, :]) ** 2).sum(-1)).min(1)


@pytest.mark.parametrize("seed", range(4))
def test_against_brute_force(seed):
    pred, ref = _blobs(seed)
    bp, br = boundary_map(pred), boundary_map(ref)
    p = np.mean(_naive_distances(bp, br) <= 2.0)
    r = np.mean(_naive_distances(br, bp) <= 2.0)
    f, p_fast, r_fast = boundary_scores(pred, ref)
    assert (p_fast, r_fast) == pytest.approx((p, r))
    assert f == pytest.approx(2 * p * r / (p + r))
    cp, cr = contour(pred), contour(ref)
    d1, d2 = _naive_distances(cp, cr), _naive_distances(cr, cp)
    chamfer, hd95 = contour_distances(pred, ref)
    assert chamfer == pytest.approx(0.5 * (d1.mean() + d2.mean()), abs=1e-4)
    assert hd95 == pytest.approx(max(np.percentile(d1, 95), np.percentile(d2, 95)), abs=1e-4)


def test_mean_and_checks():
    s1 = score_masks(A, B)
    s2 = score_masks(A, A)
    mean = mean_scores([s1, s2])
    assert mean["iou"] == pytest.approx(0.8)
    assert set(mean) == set(s1.as_dict())
    with pytest.raises(ValueError, match="same size"):
        score_masks(A, A[:10])
    with pytest.raises(ValueError, match="2D"):
        iou(A[None], A[None])


def test_keyframe_file_against_masks_and_seed():
    import cv2

    from fit.io.masks import read_mask
    from fit.scoring import score_keyframe_file
    from tests.helpers import REPO, THESIS

    frame = REPO / "data" / "synthetic" / "lock_002.jpg"
    mask_path = REPO / "data" / "synthetic" / "lock_002_mask.png"
    keyframes = THESIS / "fig3_1c2_q3_ratio.json"
    by_mask = score_keyframe_file(keyframes, [str(frame)], masks=[str(mask_path)])
    assert set(by_mask) == {"frames", "mean"} and len(by_mask["frames"]) == 1
    row = by_mask["frames"][0]
    assert row["frame"] == str(frame) and row["keyframe"] == 0.0
    assert 0.0 < row["iou"] < 1.0 and row["chamfer_px"] > 0
    assert by_mask["mean"]["iou"] == row["iou"]
    # With --seed the reference is extracted from the drawing: close to the drawn mask's score.
    mask = read_mask(mask_path)
    inside = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    y, x = np.unravel_index(np.argmax(inside), mask.shape)
    by_seed = score_keyframe_file(keyframes, [str(frame)], seed=(x + 0.5, y + 0.5))
    assert by_seed["frames"][0]["iou"] == pytest.approx(row["iou"], abs=0.05)


def test_keyframe_file_refusals(tmp_path):
    from fit import HairfitError
    from fit.scoring import score_keyframe_file
    from tests.helpers import REPO, THESIS

    keyframes = THESIS / "fig3_1a_base.json"
    frame = str(REPO / "data" / "synthetic" / "lock_000.png")
    with pytest.raises(HairfitError, match="--masks MASK... or --seed"):
        score_keyframe_file(keyframes, [frame])
    with pytest.raises(HairfitError, match="1 keyframes but 2 drawn frames"):
        score_keyframe_file(keyframes, [frame, frame], masks=[frame, frame])
    import imageio.v3 as iio

    small = tmp_path / "small.png"
    iio.imwrite(small, np.zeros((100, 120), np.uint8))
    with pytest.raises(HairfitError, match="120x100 pixels"):
        score_keyframe_file(keyframes, [str(small)], masks=[str(small)])
