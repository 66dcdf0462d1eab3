"""`fit.rendering.preview` and its GL renderer `fit.rendering.toon`: exact coverage, toon
look, files, CLI."""

from __future__ import annotations

import json
import math

import imageio.v3 as iio
import numpy as np
import pytest

from fit import HairfitError
from fit.cli import main, spread_variadic_options
from fit.io.keyframes import (
    Bundle,
    Camera,
    Keyframe,
    KeyframeFile,
    load_keyframes,
    save_keyframes,
)
from fit.rendering.preview import (
    animation_frames,
    keyframe_meshes,
    overlay_sheet,
    preview,
    render_animation,
    silhouettes,
    write_animation,
)
from fit.rendering.toon import (
    Mesh,
    ToonRenderer,
    ToonStyle,
    clip_matrix,
    create_context,
)
from model import Topology
from tests.helpers import CURVED_GUIDE, THESIS

Q3 = THESIS / "fig3_1c2_q3_ratio.json"
BASE = THESIS / "fig3_1a_base.json"  # unsplit: a closed mesh without a junction


@pytest.fixture(scope="module")
def renderer():
    r = ToonRenderer(msaa=4)
    yield r
    r.release()


def _ortho(size=(32, 24), scale=10.0, origin=(0.0, 20.0)):
    """Orthographic camera: world (x, y) → pixel (origin_x + s x, origin_y − s y)."""
    m = np.array([[scale, 0, 0, origin[0]], [0, -scale, 0, origin[1]], [0, 0, -1, 0]])
    return Camera("orthographic", size, m)


def _quad(x0, x1, y0, y1, z=0.0):
    """A square facing +z (towards the camera), counter-clockwise seen from +z."""
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], np.float32)
    return v, np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def _inside_triangles(px, faces, size, tol=1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Naive reference: pixel centres inside any projected triangle, and those within `tol`
    pixels of an edge (where GL's fixed-point snapping may decide either way)."""
    w, h = size
    inside = np.zeros((h, w), bool)
    near = np.zeros((h, w), bool)
    for f in faces:
        tri = px[f]
        lo = np.clip(np.floor(tri.min(0) - 1).astype(int), 0, [w, h])
        hi = np.clip(np.ceil(tri.max(0) + 1).astype(int), 0, [w, h])
        yy, xx = np.mgrid[lo[1] : hi[1], lo[0] : hi[0]]
        centres = np.stack([xx + 0.5, yy + 0.5], -1).reshape(-1, 2)
        sides = []
        close = np.zeros(len(centres), bool)
        for p, q in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            e = q - p
            rel = centres - p
            sides.append(e[0] * rel[:, 1] - e[1] * rel[:, 0])  # which side of the edge
            t = np.clip(rel @ e / (e @ e), 0.0, 1.0)
            close |= np.linalg.norm(rel - t[:, None] * e, axis=1) < tol  # near the segment
        d = np.stack(sides)
        window = (slice(lo[1], hi[1]), slice(lo[0], hi[0]))
        shape = yy.shape
        inside[window] |= (np.all(d > 0, 0) | np.all(d < 0, 0)).reshape(shape)
        near[window] |= close.reshape(shape)
    return inside, near


def test_square_coverage_is_exact(renderer):
    # World x ∈ [0.23, 1.06] → pixels [2.3, 10.6]: centres 2.5 … 10.5 → columns 2..10.
    # World y ∈ [1.18, 1.63] → pixel y = 20 − 10 y ∈ [3.7, 8.2]: centres 4.5 … 7.5 → rows 4..7.
    v, f = _quad(0.23, 1.06, 1.18, 1.63)
    mask = renderer.silhouette([Mesh(v, f)], _ortho())
    expected = np.zeros((24, 32), bool)
    expected[4:8, 2:11] = True
    assert mask.shape == (24, 32)
    np.testing.assert_array_equal(mask, expected)


def test_buffers_follow_the_meshes(renderer):
    camera = _ortho()
    a = Mesh(*_quad(0.23, 1.06, 1.18, 1.63))
    b = Mesh(*_quad(1.5, 2.0, 0.5, 1.0))
    # Two meshes: the union; then one mesh of another size in the same slot; then back.
    both = renderer.silhouette([a, b], camera)
    tri = Mesh(np.array([[0.5, 0.5, 0], [2.5, 0.5, 0], [0.5, 1.8, 0]], np.float32), [[0, 1, 2]])
    alone = renderer.silhouette([tri], camera)
    again = renderer.silhouette([a], camera)
    fresh = ToonRenderer(msaa=1)
    try:
        for meshes, mask in (([a, b], both), ([tri], alone), ([a], again)):
            np.testing.assert_array_equal(mask, fresh.silhouette(meshes, camera))
    finally:
        fresh.release()
    assert both.sum() == again.sum() + 5 * 5  # b: x pixels 15..19, y pixels 10..14
    with pytest.raises(ValueError, match="outside 0..2"):
        renderer.silhouette([Mesh(tri.vertices, [[0, 1, 3]])], camera)
    with pytest.raises(ValueError, match="finite"):
        renderer.silhouette([Mesh(np.full((3, 3), np.nan, np.float32), [[0, 1, 2]])], camera)


@pytest.mark.parametrize("kind", ["orthographic", "perspective"])
def test_coverage_matches_naive_reference(renderer, kind):
    rng = np.random.default_rng(3)
    v = rng.uniform(-1, 1, (9, 3)).astype(np.float32)
    f = np.arange(9, dtype=np.int32).reshape(3, 3)
    if kind == "orthographic":
        camera = _ortho((40, 30), scale=12.0, origin=(20.0, 15.0))
    else:
        # Pinhole 5 units in front of the origin looking down −z: w = 5 − z > 0.
        k = np.array([[90.0, 0, 20.0], [0, -90.0, 15.0], [0, 0, 1.0]])
        rt = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 5.0]])
        camera = Camera("perspective", (40, 30), k @ rt)
    inside, near = _inside_triangles(camera.project(v.astype(np.float64)), f, (40, 30))
    mask = renderer.silhouette([Mesh(v, f)], camera)
    assert inside.sum() > 50
    np.testing.assert_array_equal(mask[~near], inside[~near])


def test_perspective_matrix_reproduces_pixels():
    k = np.array([[300.0, 0, 128.0], [0, -300.0, 96.0], [0, 0, 1.0]])
    rt = np.array([[1.0, 0, 0, 0.1], [0, 1, 0, -0.2], [0, 0, -1, 4.0]])
    camera = Camera("perspective", (256, 192), k @ rt)
    points = np.random.default_rng(0).uniform(-1, 1, (20, 3))
    clip = clip_matrix(camera, (2.0, 6.0)) @ np.concatenate([points, np.ones((20, 1))], 1).T
    ndc = clip[:3] / clip[3]
    px = np.stack([(ndc[0] + 1) * 128, (ndc[1] + 1) * 96], 1)
    np.testing.assert_allclose(px, camera.project(points), atol=1e-9)
    depth = camera.depths(points)
    np.testing.assert_allclose(ndc[2], (8 - 24 / depth) / 4, atol=1e-12)  # −1 at 2, +1 at 6


def test_silhouette_of_thesis_configuration_is_exact(renderer):
    kf = load_keyframes(Q3)
    meshes = keyframe_meshes(kf, 0.0)
    mask = renderer.silhouette(meshes, kf.camera)
    px = Camera.from_any(kf.camera).project(meshes[0].vertices.astype(np.float64))
    inside, near = _inside_triangles(px, meshes[0].faces, (256, 256), tol=0.02)
    assert inside.sum() > 3000
    np.testing.assert_array_equal(mask[~near], inside[~near])
    assert np.count_nonzero(mask ^ inside) <= 0.002 * inside.sum()


def test_toon_render_has_three_tones_and_background():
    kf = load_keyframes(BASE)
    meshes = keyframe_meshes(kf, 0.0)
    plain = ToonRenderer(ToonStyle(outline_px=0.0), msaa=1)
    try:
        mask = plain.silhouette(meshes, kf.camera)
        flat = plain.render(meshes, kf.camera).copy()
    finally:
        plain.release()
    # Without outline or antialiasing: the three tones inside, the background outside.
    assert len({tuple(c) for c in flat[mask][:, :3]}) == 3
    assert np.all(flat[~mask] == 255)


def test_toon_render_has_an_outline(renderer):
    import cv2

    kf = load_keyframes(Q3)
    meshes = keyframe_meshes(kf, 0.0)
    mask = renderer.silhouette(meshes, kf.camera)
    image = renderer.render(meshes, kf.camera)
    # The pixels just outside the silhouette are dark; the lock itself keeps its tones.
    ring = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~mask
    dark = image[..., :3].astype(int).sum(-1) < 3 * 128
    assert dark[ring].mean() > 0.9
    assert dark[mask].mean() < 0.5
    assert not dark[
        ~cv2.dilate(mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    ].any()


def test_a_renderer_draws_the_same_after_another_was_made_and_released(renderer):
    """Each renderer has a GL context of its own and makes it current for each drawing:
    another one made (which makes its own current) and released leaves this one drawing
    what it is given, its buffers filled in its own context, not in none (there, the
    last mesh drawn was drawn again: `python -m fit.bench.recovery` called in a test beside the
    test's own renderer)."""
    first, then = (
        keyframe_meshes(load_keyframes(Q3), 0.0),
        keyframe_meshes(load_keyframes(BASE), 0.0),
    )
    camera = load_keyframes(Q3).camera
    renderer.render(first, camera)
    other = ToonRenderer(msaa=renderer.msaa)
    expected = other.render(then, camera).copy(), other.silhouette(then, camera)
    other.release()
    assert not np.array_equal(expected[1], renderer.silhouette(first, camera))
    np.testing.assert_array_equal(renderer.render(then, camera), expected[0])
    np.testing.assert_array_equal(renderer.silhouette(then, camera), expected[1])


def test_two_tones_and_transparent_background():
    kf = load_keyframes(BASE)
    r = ToonRenderer(ToonStyle(tones=2, outline_px=0.0, background=(0, 0, 0, 0)), msaa=1)
    try:
        image = r.render(keyframe_meshes(kf, 0.0), kf.camera)
        mask = r.silhouette(keyframe_meshes(kf, 0.0), kf.camera)
    finally:
        r.release()
    assert len({tuple(c) for c in image[mask][:, :3]}) == 2
    assert np.all(image[~mask][:, 3] == 0) and np.all(image[mask][:, 3] == 255)


def _two_keyframes(tmp_path, size=(64, 64)):
    """A q = 3 lock splitting (u 1 → 0.5) over frames 0..5 at 24 fps."""
    guide = np.asarray(CURVED_GUIDE)
    sub = np.tile([0.0, 0.0, 1.0], (4, 1))
    keys = [
        Keyframe(0.0, guide, sub, 1.0, np.array([0.4, 0.3, 0.3]), 0.0, np.zeros((3, 4, 3))),
        Keyframe(5.0, guide, sub, 0.5, np.array([0.6, 0.2, 0.2]), 0.5, np.zeros((3, 4, 3))),
    ]
    bundle = Bundle("lock", Topology.for_taper(0.0, 0.6, children=3), 0.12, 0.06, 0.0, 0.6, keys)
    camera = Camera.orthographic(0.625 * size[0], (0.5 * size[0], 0.1875 * size[1]), size)
    path = tmp_path / "two.json"
    save_keyframes(path, KeyframeFile(24.0, camera, [bundle]))
    return path


def _read_video(path) -> np.ndarray:
    """All frames of a video through OpenCV (imageio-ffmpeg's reader leaves its pipes open)."""
    import cv2

    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame[..., ::-1])
    capture.release()
    return np.stack(frames)


@pytest.mark.parametrize("suffix", [".gif", ".mp4", ""])
def test_animation_files_have_the_right_frames(tmp_path, suffix):
    path = _two_keyframes(tmp_path)
    out = tmp_path / f"anim{suffix}"
    summary = preview(path, out=out, fps=12)  # 5 frames at 24 fps → 3 frames at 12 fps
    assert summary["frames"] == 3
    if suffix == ".mp4":
        frames = _read_video(out)
    elif suffix:
        frames = iio.imread(out, index=None)
    else:
        frames = np.stack([iio.imread(p) for p in sorted(out.glob("frame_*.png"))])
    assert frames.shape[:3] == (3, 64, 64)
    assert frames[..., :3].min() < 100  # something was drawn
    assert not np.array_equal(frames[0], frames[-1])  # and it moves


def test_turntable_and_size(tmp_path):
    path = _two_keyframes(tmp_path)
    kf = load_keyframes(path)
    frames = animation_frames(kf, 8.0, turntable=True)
    assert len(frames) == 16  # 2 s at 8 fps, though the animation has 2 frames at 8 fps
    images = list(render_animation(kf, fps=8.0, size=40, turntable=True))
    assert len(images) == 16 and images[0].shape == (40, 40, 4)
    # A quarter turn shows the lock edge-on: a narrower silhouette than the first frame.
    width = [np.count_nonzero((im[..., :3] < 250).any(-1).any(0)) for im in images]
    assert width[4] < width[0]


def test_silhouette_mode_writes_one_mask_per_keyframe(tmp_path):
    path = _two_keyframes(tmp_path, size=(80, 60))
    summary = preview(path, out=tmp_path / "sil", mode="silhouette")
    files = sorted((tmp_path / "sil").glob("silhouette_*.png"))
    assert summary["frames"] == 2 and len(files) == 2
    masks = [iio.imread(p) for p in files]
    assert all(m.shape == (60, 80) and set(np.unique(m)) == {0, 255} for m in masks)
    expected = silhouettes(load_keyframes(path))
    for m, e in zip(masks, expected, strict=True):
        np.testing.assert_array_equal(m == 255, e)


def test_overlay_sheet(tmp_path):
    drawn = np.full((32, 40, 3), 250, np.uint8)
    toon = np.zeros((32, 40, 4), np.uint8)
    mask = np.zeros((32, 40), bool)
    mask[8:24, 10:30] = True
    sheet = overlay_sheet(drawn, toon, mask)
    assert sheet.shape == (32, 3 * 40 + 8, 3)
    third = sheet[:, 2 * 40 + 8 :]
    assert (third != 250).any(-1)[mask ^ np.pad(mask[1:-1, 1:-1], 1)].all()  # contour drawn
    path = _two_keyframes(tmp_path)
    frame = tmp_path / "drawn.png"
    iio.imwrite(frame, np.full((64, 64, 3), 240, np.uint8))
    summary = preview(path, frames=[str(frame), str(frame)], out=tmp_path / "ov", mode="overlay")
    sheets = sorted((tmp_path / "ov").glob("overlay_*.png"))
    assert summary["frames"] == 2 and len(sheets) == 2
    assert iio.imread(sheets[0]).shape == (64, 3 * 64 + 8, 3)
    with pytest.raises(HairfitError, match="2 keyframes but 1 drawn frames"):
        preview(path, frames=[str(frame)], out=tmp_path / "ov", mode="overlay")
    small = tmp_path / "small.png"
    iio.imwrite(small, np.full((48, 64, 3), 240, np.uint8))
    with pytest.raises(HairfitError, match="64x48 pixels"):
        preview(path, frames=[str(small)] * 2, out=tmp_path / "ov", mode="overlay")


def test_no_gl_is_one_clear_error(monkeypatch):
    import moderngl

    def missing(*args, **kwargs):
        raise Exception("libEGL.so: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_standalone_context", missing)
    with pytest.raises(HairfitError, match="libEGL.*apt-get install libegl1 libgl1-mesa-dri"):
        create_context()


def test_bad_options_are_refused(tmp_path):
    path = _two_keyframes(tmp_path)
    with pytest.raises(HairfitError, match=r"\.gif or \.mp4"):
        preview(path, out=tmp_path / "x.avi")
    with pytest.raises(HairfitError, match="--frames is for --mode overlay"):
        preview(path, frames=["a.png"])
    with pytest.raises(HairfitError, match="--size is for --mode toon"):
        preview(path, mode="silhouette", size=32)
    with pytest.raises(HairfitError, match="--mode must be"):
        preview(path, mode="wireframe")


def test_spread_variadic_options():
    argv = ["score", "K.json", "--frames", "a.png", "b.png", "--masks", "m1", "m2", "--json"]
    assert spread_variadic_options(argv) == [
        "score",
        "K.json",
        "--frames",
        "a.png",
        "--frames",
        "b.png",
        "--masks",
        "m1",
        "--masks",
        "m2",
        "--json",
    ]


def test_cli_preview_and_score(tmp_path, capsys):
    path = _two_keyframes(tmp_path)
    sil = tmp_path / "sil"
    assert main(["preview", str(path), "--mode", "silhouette", "--out", str(sil), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 2
    masks = [str(p) for p in sorted(sil.glob("*.png"))]
    # The keyframes against their own silhouettes score perfectly; swapped, they do not.
    argv = ["score", str(path), "--frames", *masks, "--masks", *masks, "--json"]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert [r["iou"] for r in result["frames"]] == [1.0, 1.0]
    assert result["mean"]["hausdorff95_px"] == 0.0
    argv = ["score", str(path), "--frames", *masks, "--masks", *masks[::-1], "--json"]
    assert main(argv) == 0
    swapped = json.loads(capsys.readouterr().out)
    assert swapped["mean"]["iou"] < 1.0 and math.isfinite(swapped["mean"]["chamfer_px"])
    assert main(["score", str(path), "--frames", masks[0], "--masks", masks[0]]) == 2
    assert "2 keyframes but 1 drawn frames" in capsys.readouterr().err
    out = tmp_path / "a.gif"
    assert main(["preview", str(path), "--out", str(out), "--size", "48", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["size"] == [48, 48]
    assert iio.imread(out, index=None).shape == (6, 48, 48, 3)


def test_write_animation_counts_frames(tmp_path):
    frames = (np.full((10, 14, 4), k * 40, np.uint8) for k in range(4))
    written = write_animation(frames, tmp_path / "f", fps=10)
    assert written.frames == 4 and len(list((tmp_path / "f").glob("*.png"))) == 4
    # H.264 needs even sides: an odd-sized animation is padded by one row and column.
    frames = (np.full((11, 15, 4), 255, np.uint8) for _ in range(3))
    written = write_animation(frames, tmp_path / "odd.mp4", fps=10)
    assert written.frames == 3 and _read_video(tmp_path / "odd.mp4").shape == (3, 12, 16, 3)
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary file left behind


def test_background_option(tmp_path, capsys):
    from fit.rendering.preview import parse_background

    assert parse_background("transparent") == (0.0, 0.0, 0.0, 0.0)
    assert parse_background("#ff0000") == (1.0, 0.0, 0.0, 1.0)
    with pytest.raises(HairfitError, match="--background takes"):
        parse_background("mauve")
    path = _two_keyframes(tmp_path)
    out = tmp_path / "png"
    argv = [
        "preview",
        str(path),
        "--out",
        str(out),
        "--background",
        "transparent",
        "--outline",
        "1",
    ]
    assert main(argv) == 0
    first = iio.imread(out / "frame_0000.png")
    assert first.shape == (64, 64, 4) and first[0, 0, 3] == 0 and first[..., 3].max() == 255
    assert main(["preview", str(path), "--outline", "-1"]) == 2
    assert "--outline must be" in capsys.readouterr().err
