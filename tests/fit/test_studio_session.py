"""The studio's state on disk (issue 35), without a browser: the folder guard, uploads,
segmentation edits (merge, split, children) replayed on reopening, parameter edits saved
atomically, fit / refit / cancel keeping finished frames, and the exports.

The per-lock solve is replaced by its first guess (`fast_fit`): what is tested here is the
session's bookkeeping, not the fit (the browser test and `test_hairstyle` run real fits).
"""

from __future__ import annotations

import shutil
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fit.errors import HairfitError
from fit.extraction.edit import apply_edits, merge_regions, set_children, split_region
from fit.io.keyframes import load_keyframes
from fit.studio.session import StudioSession, _ratios_with

ROOT = Path(__file__).resolve().parents[2]
FRAMES = [ROOT / "data" / "hairstyles" / f"cel_00{k}.png" for k in (0, 1)]
FACE = (168.2, 244.6)


@pytest.fixture
def folder(tmp_path):
    for f in FRAMES:
        shutil.copy(f, tmp_path / f.name)
    return tmp_path


@pytest.fixture
def fast_fit(monkeypatch):
    """`_fit_region` as its first guess (no solve, no compile)."""
    import fit.solving.hairstyle as hairstyle
    from fit.io.keyframes import Keyframe
    from fit.solving.init import first_guess

    def guess(target, camera, settings, track, q):
        g = first_guess(target, camera, children=track.topology.children if track else q)
        k = Keyframe(0.0, g.control_points, g.sub_axes, g.u, g.ratios, g.beta, g.child_offsets)
        topology = track.topology if track else g.topology
        shape = track.shape if track else (g.a, g.b, g.peak, g.exponent)
        return topology, shape, k, SimpleNamespace(iou=0.5)

    monkeypatch.setattr(hairstyle, "_fit_region", guess)


def test_paths_outside_the_folder_are_refused(folder):
    s = StudioSession(folder, [FRAMES[0].name])
    assert s.inside("sub/x.png") == folder.resolve() / "sub" / "x.png"
    for bad in ("../x.png", "/etc/passwd", "sub/../../x.png"):
        with pytest.raises(HairfitError, match="outside the studio's folder"):
            s.inside(bad)
    with pytest.raises(HairfitError, match="outside"):
        s.add_frame(FRAMES[0])  # the repository's copy, not this folder's
    with pytest.raises(HairfitError, match="outside"):
        StudioSession(folder, out="../kf.json")


def test_uploads_are_checked_before_they_are_kept(folder):
    s = StudioSession(folder)
    with pytest.raises(HairfitError, match="not a readable image"):
        s.upload("bad.png", b"not an image")
    with pytest.raises(HairfitError, match="not a frame"):
        s.upload("notes.txt", b"hello")
    assert not (folder / "uploads" / "bad.png").exists() and s.frames == []
    k = s.upload("../../evil/cel.png", FRAMES[1].read_bytes())  # the name's folder is dropped
    assert k == 0 and s.frames[0] == folder.resolve() / "uploads" / "cel.png"


def test_unreadable_frame_names_the_file(folder):
    (folder / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    s = StudioSession(folder)
    with pytest.raises(HairfitError, match="broken.png"):
        s.add_frame("broken.png")
    assert s.frames == []


def test_edits_are_replayed_when_the_studio_is_reopened(folder):
    s = StudioSession(folder, [f.name for f in FRAMES])
    hs = s.set_face(*FACE)
    locks = [r for r in hs.regions if r.kind == "lock"]
    a, b = locks[0].label, locks[1].label
    merged = s.edit(0, {"op": "merge", "a": a, "b": b})
    assert len(merged.regions) == len(hs.regions) - 1
    big = max((r for r in merged.regions if r.kind == "lock"), key=lambda r: r.area)
    s.edit(0, {"op": "children", "label": big.label, "children": 3})
    with pytest.raises(HairfitError, match="no region 99"):
        s.edit(0, {"op": "merge", "a": 99, "b": a})
    assert len(s.edits[0]) == 2  # the refused edit is not kept

    again = StudioSession(folder)  # reopened: frames, face and edits come back
    assert again.frames == s.frames and again.face == FACE
    hs2 = again.segmentation(0)
    assert np.array_equal(hs2.labels, s.segmentation(0).labels)
    assert next(r for r in hs2.regions if r.label == big.label).children == 3
    again.undo_edit(0)
    assert len(StudioSession(folder).edits[0]) == 1


def test_merge_split_and_children_keep_labels_as_depths(folder):
    s = StudioSession(folder, [FRAMES[0].name])
    hs = s.set_face(*FACE)
    r = max((q for q in hs.regions if q.kind == "lock"), key=lambda q: q.area)
    ys, xs = np.nonzero(r.mask)
    row = int(np.median(ys))
    xr = xs[ys == row]
    cut = split_region(hs, r.label, [[xr.min() - 4, row], [xr.max() + 4, row]])
    assert len(cut.regions) == len(hs.regions) + 1
    assert (cut.labels > 0).sum() == (hs.labels > 0).sum()  # no pixel lost or gained
    for out in (cut, merge_regions(hs, hs.regions[1].label, hs.regions[2].label)):
        assert [q.label for q in out.regions] == list(range(1, len(out.regions) + 1))
        assert [q.depth for q in out.regions] == [q.label - 1 for q in out.regions]
        for q in out.regions:
            assert np.array_equal(out.labels == q.label, q.mask)
    with pytest.raises(HairfitError, match="does not cut"):
        split_region(hs, r.label, [[0, 0], [3, 3]])
    with pytest.raises(HairfitError, match="cap"):
        set_children(hs, next(q.label for q in hs.regions if q.kind == "cap"), 2)
    with pytest.raises(HairfitError, match="unknown edit"):
        apply_edits(hs, [{"op": "paint"}])


def test_a_figure_on_transparent_paper_is_segmented_as_hairfit_segment_does(tmp_path):
    """A real drawing whose surroundings are transparent: composited onto white they read
    as skin-coloured paper, and the face click was refused as "on the background"."""
    from fit.extraction.segment import segment_hairstyle

    real = ROOT / "data" / "real" / "morevna-saha-head-45-left.png"
    face = (380.0, 450.0)  # from its _locks.json
    shutil.copy(real, tmp_path / real.name)
    s = StudioSession(tmp_path, [real.name])
    assert np.array_equal(s.set_face(*face).labels, segment_hairstyle(real, face=face).labels)
    with pytest.raises(HairfitError, match=real.name):  # messages name the file
        s.set_face(1.0, 1.0)


def test_ratios_keep_their_sum():
    r = _ratios_with(np.array([0.5, 0.3, 0.2]), 0, 0.8)
    assert r[0] == pytest.approx(0.8) and r.sum() == pytest.approx(1.0)
    assert r[1] / r[2] == pytest.approx(1.5)
    assert _ratios_with(np.array([1.0]), 0, 0.3).tolist() == [1.0]


def test_fit_edit_refit_cancel_and_export(folder, fast_fit):
    s = StudioSession(folder, [f.name for f in FRAMES])
    s.set_face(*FACE)
    done = []
    result = s.fit(0, 1, on_lock=lambda *a: done.append(a))
    assert result is not None and len(result.reports) == 2
    assert s.keyframes is not None and s.keyframes.frames == [0.0, 1.0]
    assert done and all(0 <= loss <= 1 for *_, loss in done)
    names = {b.name for b in s.keyframes.bundles}
    assert set(s.lock_of_label[0].values()) <= names

    # A hand edit is saved at once, and survives reopening.
    lock = max((b for b in s.keyframes.bundles if b.kind == "lock"),
               key=lambda b: b.topology.children)  # fmt: skip
    bundle, kf = s.set_parameter(lock.name, 1.0, "u", 0.9)
    assert kf.u == pytest.approx(0.9)
    s.set_parameter(lock.name, 1.0, "control_point", (0.1, -0.2, 0.3), index=2)
    disk = load_keyframes(folder / "hairstyle.json")
    k1 = next(k for b in disk.bundles if b.name == lock.name for k in b.keyframes if k.frame == 1)
    assert k1.u == pytest.approx(0.9) and np.allclose(k1.control_points[2], (0.1, -0.2, 0.3))
    assert StudioSession(folder).keyframes.frames == [0.0, 1.0]
    with pytest.raises(HairfitError, match="unknown parameter"):
        s.set_parameter(lock.name, 1.0, "colour", 1)
    with pytest.raises(HairfitError, match="no keyframe at frame 5"):
        s.set_parameter(lock.name, 5.0, "u", 0.5)

    # Refitting frame 1 keeps frame 0; a cancel stops between bundles and keeps frame 0 too.
    before0 = [k.control_points for b in s.keyframes.bundles for k in b.keyframes if k.frame == 0]
    stop = threading.Event()
    stop.set()
    assert s.fit(1, 1, cancel=stop) is None
    kept = load_keyframes(folder / "hairstyle.json")
    assert kept.frames == [0.0]
    after0 = [k.control_points for b in kept.bundles for k in b.keyframes if k.frame == 0]
    assert all(np.array_equal(x, y) for x, y in zip(before0, after0, strict=True))
    assert s.fit(1, 1) is not None and s.keyframes.frames == [0.0, 1.0]

    glb = s.export("glb")[0]
    assert glb.read_bytes()[:4] == b"glTF"
    objs = s.export("obj")
    assert objs[0].suffix == ".zip" and len(objs) == 3  # the zip and one OBJ per keyframe
    sheet = s.export("sheet", 1)[0]
    assert sheet.name.endswith("_001.png") and sheet.stat().st_size > 1000
    gif = s.export("turntable")[0]
    assert gif.read_bytes()[:6] == b"GIF89a"
    with pytest.raises(HairfitError, match="unknown export"):
        s.export("fbx")
