"""`fit.extraction`: one lock out of a drawn frame (issue 4).

Small frames drawn here test one difficulty each; the shipped synthetic set
(`data/synthetic`, made by `data/make_synthetic.py`) carries the accuracy figures.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from fit.errors import HairfitError
from fit.extraction.frame import load_frame
from fit.extraction.lock import extract_lock
from fit.extraction.target import Target, target_from_mask
from fit.io.masks import read_mask, save_mask
from fit.scoring import iou

DATA = Path(__file__).resolve().parents[2] / "data"
SS = 4
BG = (255, 255, 255)
HAIR = (238, 214, 150)
INK = (30, 24, 28)


# -- a tiny drawing kit: polygons at 4x, outlined, downsampled (anti-aliased) ----------------


def lock_polygon(x0=64.0, top=10.0, length=100.0, half=14.0, n=60) -> np.ndarray:
    """A lock hanging from `top`, tapering to a point: (x, y) vertices in frame px."""
    s = np.linspace(0, 1, n)
    half_w = half * np.clip((1 - s) / 0.4, 0, 1) ** 0.7
    y = top + s * length
    return np.concatenate([np.stack([x0 - half_w, y], 1), np.stack([x0 + half_w, y], 1)[::-1]])


def raster(poly: np.ndarray, size: int) -> np.ndarray:
    m = np.zeros((size * SS, size * SS), np.uint8)
    cv2.fillPoly(m, [np.round(poly * SS * 16).astype(np.int32)], 1, shift=4)
    return m.astype(bool)


def outline(canvas, mask, width=2.0, colour=INK, gap=None, offset=0.0):
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts = cs[0][:, 0, :].astype(float) + offset * SS
    r = max(1, int(round(width * SS / 2)))
    for i, (x, y) in enumerate(pts):
        if gap is not None and gap[0] <= i < gap[1]:
            continue
        cv2.circle(canvas, (int(x), int(y)), r, colour, -1)


def finish(canvas, size) -> np.ndarray:
    small = cv2.resize(canvas.astype(np.float32), (size, size), interpolation=cv2.INTER_AREA)
    return np.clip(np.round(small), 0, 255).astype(np.uint8)


def truth(mask4, size) -> np.ndarray:
    cover = cv2.resize(mask4.astype(np.float32), (size, size), interpolation=cv2.INTER_AREA)
    return cover >= 0.5


def draw_lock(size=128, bg=BG, hair=HAIR, ink=INK, width=2.0, gap=None, shade=False, **kw):
    poly = lock_polygon(**kw)
    m = raster(poly, size)
    canvas = np.empty((size * SS, size * SS, 3), np.float32)
    canvas[:] = bg
    # The head: a band over the top, so the lock has a root.
    head = np.zeros_like(m)
    head[: int(16 * SS)] = True
    canvas[m] = hair
    if shade:
        canvas[m & ~np.roll(m, 5 * SS, axis=1)] = np.array(hair) * 0.82
        hl = np.zeros(m.shape, np.uint8)
        cv2.ellipse(hl, (int(64 * SS), int(40 * SS)), (4 * SS, 10 * SS), 0, 0, 360, 1, -1)
        canvas[m & (hl > 0)] = np.minimum(np.array(hair) * 0.5 + 127, 255)
    outline(canvas, m, width, ink, gap)
    canvas[head] = hair
    canvas[int(16 * SS) - int(width * SS / 2) : int(16 * SS) + int(width * SS / 2)] = ink
    return canvas, m & ~head, size


# -- the target record ---------------------------------------------------------------------


def test_target_shapes_and_conventions():
    canvas, m, size = draw_lock()
    t = extract_lock(finish(canvas, size), seed=(64, 40))
    assert isinstance(t, Target)
    assert t.image_size == (size, size)
    assert t.mask.shape == (size, size) and t.mask.dtype == bool
    assert t.distance.shape == (size, size) and t.distance.dtype == np.float32
    assert t.skeleton.shape == (size, size) and t.skeleton.dtype == bool
    assert t.contour.ndim == 2 and t.contour.shape[1] == 2
    assert t.tips.shape == (1, 2) and t.root.shape == (2,)
    # Signed distance: negative inside, positive outside, |d| < 1 next to the boundary.
    assert (t.distance[t.mask] < 0).all() and (t.distance[~t.mask] > 0).all()
    # Contour in (x, y) pixel coordinates on the mask's edge: every vertex within half a
    # pixel (plus rounding) of a pixel centre inside and one outside.
    xy = t.contour
    assert xy[:, 0].min() > 40 and xy[:, 0].max() < 88 and xy[:, 1].min() > 10
    frac = np.abs((xy * 2) - np.round(xy * 2))
    assert (frac < 1e-6).all(), "contour on the 0.5 level: pixel edges or centres"
    # Root at the top of the lock, on the head's line; the tip at the bottom.
    assert abs(t.root[0] - 64) < 3 and abs(t.root[1] - 16) < 3
    assert abs(t.tips[0][0] - 64) < 3 and abs(t.tips[0][1] - 110) < 5
    assert t.children == 1
    summary = t.as_json()
    assert set(summary) >= {"area", "root", "tips", "children"}
    assert summary["area"] == int(t.mask.sum())


def test_boundary_on_the_centre_of_the_line():
    """The lock owns half of its outline stroke: with a 4 px line the extracted mask
    matches the drawn shape (stroke centre), not its inside (which would lose ~2 px)."""
    canvas, m, size = draw_lock(width=4.0)
    t = extract_lock(finish(canvas, size), seed=(64, 40))
    gt = truth(m, size)
    assert iou(t.mask, gt) >= 0.95
    # Area within 4 % of the stroke-centre shape (the fill alone is ~20 % smaller).
    assert abs(int(t.mask.sum()) - int(gt.sum())) < 0.04 * gt.sum()


# -- the difficulties of real drawings -----------------------------------------------------


@pytest.mark.parametrize("gap_px", [1, 2, 3])
def test_broken_line_does_not_leak(gap_px):
    canvas, m, size = draw_lock()
    # a gap on the lock's right side, about gap_px clear between the round caps
    cs, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    n = len(cs[0])
    start = n // 3
    canvas, m, size = draw_lock(gap=(start, start + int((gap_px + 2.0) * SS)))
    t = extract_lock(finish(canvas, size), seed=(64, 40))
    assert iou(t.mask, truth(m, size)) >= 0.95


def test_shadow_band_and_highlight_inside_the_lock():
    canvas, m, size = draw_lock(shade=True)
    t = extract_lock(finish(canvas, size), seed=(64, 40))
    assert iou(t.mask, truth(m, size)) >= 0.95
    assert t.children == 1


def test_jpeg_noise():
    canvas, m, size = draw_lock(shade=True)
    buf = io.BytesIO()
    Image.fromarray(finish(canvas, size)).save(buf, format="JPEG", quality=60)
    noisy = np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))
    t = extract_lock(noisy, seed=(64, 40))
    assert iou(t.mask, truth(m, size)) >= 0.95


def test_neighbour_of_the_same_colour_does_not_bleed():
    size = 128
    left = raster(lock_polygon(x0=50), size)
    right = raster(lock_polygon(x0=76), size)  # overlaps `left` by ~2 px: shares a line
    canvas = np.empty((size * SS, size * SS, 3), np.float32)
    canvas[:] = BG
    canvas[left] = HAIR
    outline(canvas, left)
    canvas[right] = HAIR
    outline(canvas, right)
    t = extract_lock(finish(canvas, size), seed=(50, 40))
    gt = truth(left & ~right, size)
    assert iou(t.mask, gt) >= 0.95
    assert (t.mask & truth(right, size)).sum() < 0.03 * truth(right, size).sum()


def test_inner_strands_are_not_boundaries():
    canvas, m, size = draw_lock()
    for dx, y0, y1 in ((-5, 24, 60), (4, 30, 75)):
        cv2.line(canvas, ((64 + dx) * SS, y0 * SS), ((64 + dx // 2) * SS, y1 * SS), INK, SS)
    t = extract_lock(finish(canvas, size), seed=(58, 40))
    assert iou(t.mask, truth(m, size)) >= 0.95
    assert t.children == 1


def test_split_lock_counts_children_and_keeps_thin_tips():
    size = 160
    trunk = lock_polygon(x0=80, length=60, half=18)
    trunk = trunk[np.abs(trunk[:, 1] - 10) < 45]
    body = np.array([[62, 10], [98, 10], [96, 60], [64, 60]], float)
    kids = [
        np.array([[64, 58], [75, 58], [60, 140]], float),
        np.array([[75, 58], [86, 58], [82, 145]], float),
        np.array([[86, 58], [96, 58], [106, 138]], float),
    ]
    m = raster(body, size)
    for k in kids:
        m |= raster(k, size)
    canvas = np.empty((size * SS, size * SS, 3), np.float32)
    canvas[:] = BG
    canvas[m] = HAIR
    outline(canvas, m, width=1.6)
    head = np.zeros_like(m)
    head[: 16 * SS] = True
    canvas[head] = HAIR
    canvas[16 * SS - 3 : 16 * SS + 3] = INK
    t = extract_lock(finish(canvas, size), seed=(80, 35))
    assert t.children == 3
    assert iou(t.mask, truth(m & ~head, size)) >= 0.93
    # each drawn tip has an extracted tip within 6 px
    for apex in ((60, 140), (82, 145), (106, 138)):
        assert np.min(np.linalg.norm(t.tips - np.array(apex), axis=1)) < 6.0
    assert len(t.branch_points) >= 1


def draw_child_over_lock(lock, child, lit, child_colour, shade=None, size=128):
    """A 128² frame: a lock (trunk and one child, polygon `lock`) under a head band, and
    a child (polygon `child`) painted over it in `child_colour`, each outlined all round
    (so the child's outline runs across the lock as an inner contour); `shade`: a shadow
    band down the lock's right side. Returns the frame and the lock's, the child's and
    the head's masks at 4x."""
    body = raster(np.asarray(lock, float), size)
    over = raster(np.asarray(child, float), size)
    canvas = np.empty((size * SS, size * SS, 3), np.float32)
    canvas[:] = BG
    canvas[body] = lit
    if shade is not None:
        canvas[body & ~np.roll(body, -6 * SS, axis=1)] = shade
    outline(canvas, body)
    canvas[over] = child_colour
    outline(canvas, over)
    head = np.zeros_like(body)
    head[: 16 * SS] = True
    canvas[head] = lit
    canvas[16 * SS - 4 : 16 * SS + 4] = INK
    return finish(canvas, size), body, over, head


def test_thin_child_in_the_shadow_tone_is_kept():
    """A thin child drawn in the hair's shadow tone over its lock, beside its lit sibling,
    outlined all round (so its outline runs across the lock as an inner contour): it is
    as narrow and dark as a stroke and shut in by ink, a pocket that shares a whole side
    with the lock, yet it is the lock's (its colour is the lock's shadow band's)."""
    lit, shadow = (204, 128, 76), (112, 70, 42)
    trunk_and_lit_child = [[50, 10], [80, 10], [78, 60], [72, 118], [60, 60], [52, 50]]
    image, body, thin, head = draw_child_over_lock(
        trunk_and_lit_child, [[52, 40], [59, 40], [48, 112]], lit, shadow, shade=shadow
    )
    t = extract_lock(image, seed=(65, 35), root=(65, 16))
    kept = truth(thin & ~body, 128)
    assert (t.mask & kept).sum() >= 0.9 * kept.sum()
    assert t.children == 2
    assert iou(t.mask, truth((body | thin) & ~head, 128)) >= 0.95


def test_a_child_wide_enough_for_cores_of_its_own_drawn_over_its_lock_is_kept():
    """A child drawn over its lock and outlined all round, as a 512² toon drawing draws
    one: wide enough for cores of its own (not a pocket), which its narrowing tip cuts
    into several regions joined by necks. It shares a whole side with the lock, across
    its inner contour, and touches nothing else but the background, in the lock's tone:
    it is the lock's. Claimed only as pockets, the lock lost it (a child of two)."""
    lit = (204, 128, 76)
    trunk_and_right_child = [[50, 10], [80, 10], [82, 60], [90, 120], [66, 60], [52, 50]]
    image, body, wide, head = draw_child_over_lock(
        trunk_and_right_child, [[52, 34], [66, 34], [40, 122]], lit, lit
    )
    t = extract_lock(image, seed=(70, 30), root=(65, 16))
    kept = truth(wide & ~body, 128)
    assert (t.mask & kept).sum() >= 0.9 * kept.sum()
    assert t.children == 2
    assert iou(t.mask, truth((body | wide) & ~head, 128)) >= 0.95
    # The head, painted in the lock's tone and touching only it and the background, runs
    # off the frame: it is not a child.
    assert not t.mask[: 16 - 2].any()


def test_pale_blonde_on_white():
    canvas, m, size = draw_lock(hair=(250, 242, 214), ink=(150, 140, 120), width=1.5)
    t = extract_lock(finish(canvas, size), seed=(64, 40))
    assert iou(t.mask, truth(m, size)) >= 0.95


@pytest.mark.parametrize(
    "style",
    [
        pytest.param(
            "sketchy_light",
            marks=pytest.mark.xfail(
                strict=True, reason="one light 1.2 px pencil pass: too faint to stop the fill"
            ),
        ),
        "coloured",
        "doubled",
        "line_art_only",
        "dark_hair",
    ],
)
def test_line_styles(style):
    size = 128
    if style == "sketchy_light":
        canvas, m, _ = draw_lock(ink=(120, 118, 128), width=1.2)
    elif style == "coloured":
        canvas, m, _ = draw_lock(ink=(120, 60, 40), width=2.5)
    elif style == "doubled":
        canvas, m, _ = draw_lock(width=1.0)
        outline(canvas, m, width=1.0, offset=1.2)
    elif style == "line_art_only":
        canvas, m, _ = draw_lock(hair=(255, 255, 255), ink=(0, 0, 0), width=1.8)
    else:
        canvas, m, _ = draw_lock(hair=(80, 88, 130), ink=(10, 10, 16), width=2.0)
    t = extract_lock(finish(canvas, size), seed=(64, 40))
    assert iou(t.mask, truth(m, size)) >= 0.95


def test_rgba_transparent_background_and_grey(tmp_path):
    canvas, m, size = draw_lock()
    rgb = finish(canvas, size)
    alpha = np.where(truth(m, size) | (np.arange(size)[:, None] < 18), 255, 0).astype(np.uint8)
    rgba = np.dstack([rgb, alpha])
    rgba[alpha == 0, :3] = 0  # black under the transparent pixels: must not read as ink
    Image.fromarray(rgba).save(tmp_path / "a.png")
    frame = load_frame(tmp_path / "a.png")
    assert frame.background.sum() == (alpha == 0).sum()
    t = extract_lock(frame, seed=(64, 40))
    assert iou(t.mask, truth(m, size)) >= 0.9
    outlined = t.outlined_distance < 0  # the lock with its strokes' outer half: none here
    assert not (outlined & frame.background).any() and iou(outlined, t.mask) >= 0.9
    with pytest.raises(HairfitError, match="transparent background"):
        extract_lock(frame, seed=(5, 100))
    Image.fromarray(rgb).convert("L").save(tmp_path / "g.png")
    t = extract_lock(load_frame(tmp_path / "g.png"), seed=(64, 40))
    assert iou(t.mask, truth(m, size)) >= 0.95


def test_webp_and_colour_and_mask_modes(tmp_path):
    canvas, m, size = draw_lock()
    Image.fromarray(finish(canvas, size)).save(tmp_path / "f.webp", lossless=True)
    frame = load_frame(tmp_path / "f.webp")
    by_seed = extract_lock(frame, seed=(64, 40))
    by_colour = extract_lock(frame, color="#eed696")
    assert iou(by_seed.mask, by_colour.mask) > 0.99
    save_mask(tmp_path / "m.png", by_seed.mask)
    painted = read_mask(tmp_path / "m.png")
    assert (painted == by_seed.mask).all()
    by_mask = extract_lock(frame, mask=painted)
    assert (by_mask.mask == by_seed.mask).all()
    with pytest.raises(HairfitError, match="no lock of colour"):
        extract_lock(frame, color=(0, 120, 255))


def test_target_from_mask_root_given_and_estimated():
    m = np.zeros((120, 80), bool)
    m[10:100, 30:50] = True  # a blunt bar: no taper, the root is ambiguous
    t = target_from_mask(m, root=(40, 10))
    assert np.allclose(t.root, (40, 10))
    assert len(t.tips) == 1 and t.tips[0][1] > 90
    with pytest.raises(HairfitError, match="empty"):
        target_from_mask(np.zeros((20, 20), bool))


# -- bad input -----------------------------------------------------------------------------


def _png_header_only(path: Path, w: int, h: int) -> None:
    """A PNG that claims w x h pixels but holds no image data (decoding it would fail)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b""))


def test_bad_inputs(tmp_path):
    with pytest.raises(HairfitError, match=r"missing\.png: no such file"):
        load_frame(tmp_path / "missing.png")
    (tmp_path / "text.png").write_text("not an image at all")
    with pytest.raises(HairfitError, match=r"text\.png: not an image"):
        load_frame(tmp_path / "text.png")
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(HairfitError, match=r"empty\.png: empty file"):
        load_frame(tmp_path / "empty.png")
    Image.new("RGB", (1, 1)).save(tmp_path / "one.png")
    with pytest.raises(HairfitError, match=r"one\.png: 1x1 pixels is too small"):
        load_frame(tmp_path / "one.png")
    _png_header_only(tmp_path / "bomb.png", 9000, 9000)
    with pytest.raises(HairfitError, match=r"bomb\.png: 9000x9000 pixels is over the 8192x8192"):
        load_frame(tmp_path / "bomb.png")
    canvas, m, size = draw_lock()
    Image.fromarray(finish(canvas, size)).save(tmp_path / "f.png")
    frame = load_frame(tmp_path / "f.png")
    with pytest.raises(HairfitError, match=r"f\.png: seed \(200, 5\) is outside the 128x128"):
        extract_lock(frame, seed=(200, 5))
    with pytest.raises(HairfitError, match=r"f\.png: seed \(5, 120\) is on the background"):
        extract_lock(frame, seed=(5, 120))
    blank = np.full((64, 64, 3), 255, np.uint8)
    with pytest.raises(HairfitError, match="background"):
        extract_lock(blank, seed=(30, 30))


# -- the shipped set: accuracy (issue 4) ---------------------------------------------------


def _shipped(folder: str):
    man = json.loads((DATA / folder / "manifest.json").read_text())
    return [(folder, f) for f in man["frames"]]


SYNTHETIC = _shipped("synthetic")


@pytest.fixture(scope="module")
def synthetic_results():
    out = {}
    for folder, f in SYNTHETIC:
        frame = load_frame(DATA / folder / f["file"])
        t = extract_lock(frame, seed=tuple(f["seed_xy"]))
        gt = read_mask(DATA / folder / f["mask"])
        out[f["file"]] = (t, iou(t.mask, gt), f)
    return out


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(
            f["file"],
            id=f"{f['file']}-{f['style']}-{f['hair']}" + ("-jpeg" if f["jpeg_quality"] else ""),
        )
        for _, f in SYNTHETIC
    ],
)
def test_synthetic_frame_iou(synthetic_results, name):
    _, iou, _ = synthetic_results[name]
    assert iou >= 0.95


def test_synthetic_median_iou(synthetic_results):
    assert np.median([r[1] for r in synthetic_results.values()]) >= 0.97


def test_synthetic_no_frame_far_off(synthetic_results):
    """Not the issue's bar: a floor that catches a leak or a lost lock on any frame."""
    assert min(r[1] for r in synthetic_results.values()) >= 0.80


def test_synthetic_children(synthetic_results):
    exact = [r[0].children == r[2]["k"] for r in synthetic_results.values()]
    assert np.mean(exact) >= 0.90


def test_synthetic_root_within_5px(synthetic_results):
    errors = [
        np.linalg.norm(r[0].root - np.array(r[2]["root"])) for r in synthetic_results.values()
    ]
    assert max(errors) <= 5.0


def test_synthetic_roots_mostly_within_5px(synthetic_results):
    errors = [
        np.linalg.norm(r[0].root - np.array(r[2]["root"])) for r in synthetic_results.values()
    ]
    assert np.mean(np.array(errors) <= 5.0) >= 0.95


def test_sequences_have_ground_truth():
    for name in ("swing_a", "swing_b"):
        frames = _shipped(f"sequences/{name}")
        assert len(frames) >= 6
        us = [f["u"] for _, f in frames]
        assert us[0] == 1.0 and us[-1] == 1.0 and min(us) < 0.6  # splits open and closes
        for folder, f in frames:
            assert (DATA / folder / f["file"]).exists() and (DATA / folder / f["mask"]).exists()


def test_real_drawings_match_painted_masks():
    """No bar in the issue (it asks for the figures): a floor (IoU ≥ 0.90) under the
    figures measured when it was written."""
    man = json.loads((DATA / "real" / "manifest.json").read_text())
    for f in man["frames"]:
        frame = load_frame(DATA / "real" / f["file"])
        t = extract_lock(frame, seed=tuple(f["seed_xy"]), root=tuple(f["root_xy"]))
        score = iou(t.mask, read_mask(DATA / "real" / f["mask"]))
        assert score >= 0.90, (f["file"], score)
