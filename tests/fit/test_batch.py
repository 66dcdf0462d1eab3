"""`hairfit batch`: cuts fitted by local workers or Ray, resumed, reported (fit/batch.py)."""

import dataclasses
import json
import os
import shutil

import pytest

from fit.batch import CutSpec, cut_fingerprint, read_cut_spec, run_batch
from fit.cli import main
from fit.errors import HairfitError
from fit.io.keyframes import load_keyframes, save_keyframes
from fit.solving.settings import SolveSettings, Stage
from tests.fit._fitdata import SEQUENCES, manifest

TINY = SolveSettings(stages=(Stage(64, 0.5, 8),), starts=())
"""One 64² stage of 8 steps, one start: the batch's plumbing, not the fit, is under test."""


def make_cut(folder, sequence, frames, spec=True):
    """A cut of the first `frames` frames of a shipped sequence (as drawn, 256²), with its
    seeds in `cut.json` (one child: one compile for every cut); `spec`, if a string, is
    written there instead."""
    folder.mkdir(parents=True)
    entries = manifest(SEQUENCES / sequence)[:frames]
    for e in entries:
        shutil.copyfile(SEQUENCES / sequence / e["file"], folder / e["file"])
    if isinstance(spec, str):
        (folder / "cut.json").write_text(spec)
    elif spec:
        seeds = [e["seed_xy"] for e in entries]
        (folder / "cut.json").write_text(json.dumps({"seeds": seeds, "children": 1}))


def _rows(report):
    """The report's rows without what differs between runs (times, memory)."""
    return [
        {k: v for k, v in r.items() if k not in ("seconds", "peak_rss_mb")} for r in report["cuts"]
    ]


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """Two cuts and one whose `cut.json` is wrong, fitted by two local workers (a cut without
    one is a whole hairstyle: `tests/fit/test_hairstyle.py`)."""
    root = tmp_path_factory.mktemp("batch")
    make_cut(root / "cuts" / "a", "swing_a", 2)
    make_cut(root / "cuts" / "b", "swing_b", 2)
    make_cut(root / "cuts" / "c_bad_spec", "swing_a", 1, spec='{"seed": [1]}')
    report = run_batch(root / "cuts", root / "out", workers=2, settings=TINY)
    return root / "cuts", root / "out", report


def test_two_workers_fit_every_cut_and_write_the_report(batch):
    cuts, out, report = batch
    assert [r["name"] for r in report["cuts"]] == ["a", "b", "c_bad_spec"]
    assert (report["ok"], report["failed"], report["skipped"], report["pending"]) == (2, 1, 0, 0)
    assert json.loads((out / "report.json").read_text()) == report
    page = (out / "index.html").read_text()
    for r in report["cuts"][:2]:
        assert r["status"] == "ok" and r["reason"] == ""
        assert r["frames"] == r["fitted"] == 2
        assert 0.0 < r["iou_worst"] <= r["iou_median"] <= 1.0
        assert len(load_keyframes(out / r["name"] / "keyframes.json").bundles[0].keyframes) == 2
        assert (out / r["name"] / "sheet.png").read_bytes()[:4] == b"\x89PNG"
        assert f"src='{r['name']}/sheet.png'" in page
        status = json.loads((out / r["name"] / "status.json").read_text())
        assert status["status"] == "ok"
        assert status["fingerprint"] == cut_fingerprint(cuts / r["name"])
    assert "c_bad_spec" in page


def test_a_failing_cut_is_reported_and_the_others_go_on(batch):
    _, out, report = batch
    row = report["cuts"][2]
    assert row["status"] == "failed" and row["iou_worst"] is None and row["fitted"] == 0
    assert "cut.json: a seed is [x, y]" in row["reason"] and '"seeds"' in row["reason"]
    assert json.loads((out / "c_bad_spec" / "status.json").read_text())["status"] == "failed"


def test_a_rerun_fits_no_finished_frame_again(batch, tmp_path):
    """A run stopped after cut `a` and `b`'s first frame (simulated: `b`'s files cut back
    to what a kill there leaves): the rerun skips `a` and fits only `b`'s second frame."""
    cuts, out, first = batch
    shutil.copytree(out, tmp_path / "out")
    out = tmp_path / "out"
    kf = load_keyframes(out / "b" / "keyframes.json")
    kf.bundles[0] = dataclasses.replace(kf.bundles[0], keyframes=kf.bundles[0].keyframes[:1])
    save_keyframes(out / "b" / "keyframes.json", kf)
    rows = json.loads((out / "b" / "frames.json").read_text())
    (out / "b" / "frames.json").write_text(json.dumps(rows[:1]))
    fingerprint = cut_fingerprint(cuts / "b")
    (out / "b" / "status.json").write_text(
        json.dumps({"status": "running", "fingerprint": fingerprint})
    )
    (out / "b" / "sheet.png").unlink()
    kept = (out / "a" / "keyframes.json").stat().st_mtime_ns

    report = run_batch(cuts, out, workers=1, settings=TINY)
    a, b, c = report["cuts"]
    assert (a["status"], a["fitted"], a["iou_median"]) == (
        "skipped",
        0,
        first["cuts"][0]["iou_median"],
    )
    assert (out / "a" / "keyframes.json").stat().st_mtime_ns == kept
    assert (b["status"], b["fitted"], b["frames"]) == ("ok", 1, 2)
    assert json.loads((out / "b" / "frames.json").read_text())[0] == rows[0]
    assert len(load_keyframes(out / "b" / "keyframes.json").bundles[0].keyframes) == 2
    assert (out / "b" / "sheet.png").is_file()
    assert c["status"] == "failed"  # a failed cut is tried again


def test_the_command_prints_one_json_object_and_exits_2_on_a_failed_cut(batch, tmp_path, capsys):
    cuts, out, _ = batch
    shutil.copytree(out, tmp_path / "out")
    code = main(["batch", str(cuts), "--out", str(tmp_path / "out"), "--json"])
    printed = capsys.readouterr()
    report = json.loads(printed.out)
    assert code == 2 and "1 of 3 cut(s) failed" in printed.err
    assert [r["status"] for r in report["cuts"]] == ["skipped", "skipped", "failed"]


@pytest.mark.skipif(
    os.environ.get("HAIRFIT_TEST_RAY") != "1",
    reason="a local Ray takes minutes on 2 cores: HAIRFIT_TEST_RAY=1 runs it",
)
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # Ray forks
def test_the_ray_path_gives_the_local_report(batch, tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")
    cuts, _, local = batch
    report = run_batch(cuts, tmp_path / "out", workers=2, ray="local", settings=TINY)
    assert _rows(report) == _rows(local)


@pytest.mark.parametrize(
    "spec, message",
    [
        ('{"face": [1, 2], "seed": [1, 2]}', "face is for the whole hairstyle"),
        ('{"face": [1, 2, 3]}', "face is [x, y]"),
        ("[1, 2]", "must be an object"),
        ('{"seed": [1, 2], "seeds": [[1, 2]]}', "one of seed or seeds"),
        ('{"seed": [1]}', "[x, y]"),
        ('{"seeds": [[1, 2]]}', "1 seed(s) for 2 frame(s)"),
        ('{"seed": [1, 2], "children": 0}', "children"),
        ('{"seed": [1, 2], "sede": 1}', "unknown key(s) sede"),
        ("{", "not JSON"),
    ],
)
def test_cut_json_is_refused_with_the_reason(tmp_path, spec, message):
    (tmp_path / "cut.json").write_text(spec)
    with pytest.raises(HairfitError) as error:
        read_cut_spec(tmp_path, 2)
    assert message in str(error.value)


def test_cut_json_gives_a_seed_per_frame_or_the_whole_hairstyle(tmp_path):
    assert read_cut_spec(tmp_path, 2) == CutSpec()  # none: the whole hairstyle
    (tmp_path / "cut.json").write_text('{"face": [3, 4.5]}')
    assert read_cut_spec(tmp_path, 2) == CutSpec(face=(3.0, 4.5))
    (tmp_path / "cut.json").write_text('{"seed": [3, 4.5], "children": "auto"}')
    assert read_cut_spec(tmp_path, 2) == CutSpec([(3.0, 4.5), (3.0, 4.5)], "auto")


def test_without_ray_the_message_names_the_extra(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError
    make_cut(tmp_path / "cuts" / "a", "swing_a", 1)
    with pytest.raises(HairfitError, match=r"\[ray\] extra"):
        run_batch(tmp_path / "cuts", tmp_path / "out", ray="auto", settings=TINY)


def test_the_gpu_check_runs_small_on_the_cpu():
    """`fit/bench/gpu_check.py` is for a machine with a GPU; small, it runs here too."""
    from fit.bench.gpu_check import gpu_check

    figures = gpu_check(small=True, fits=False)  # the fits' own path is fit_guess's
    assert figures["backend"] == "cpu" and figures["devices"]
    assert figures["raster_bundles_per_second"] > 0


def test_the_batch_bench_makes_one_frame_lock_cuts(tmp_path):
    """`hairfit bench batch`'s cuts: one shipped lock each, named by its seed and children."""
    from fit.batch import cut_frames
    from fit.bench.batch import make_cuts

    make_cuts(tmp_path, 26)  # past the 24 shipped locks: they cycle
    cuts = sorted(tmp_path.iterdir())
    assert len(cuts) == 26
    for cut in (cuts[0], cuts[25]):
        (frame,) = cut_frames(cut)
        spec = read_cut_spec(cut, 1)
        assert len(spec.seeds) == 1 and spec.children in (1, 2, 3, 4) and spec.face is None
    assert cut_frames(cuts[0])[0].name == cut_frames(cuts[24])[0].name
