"""`hairfit fit`: the command's contract (refusals, JSON, the keyframe file)."""

import json

import pytest

from fit.cli import main
from fit.io.keyframes import load_keyframes
from fit.solving import settings as solve
from tests.fit._fitdata import SMALL, SYNTHETIC


def _run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize(
    "args, message",
    [
        (["fit", "a.png"], "a.png: no such file"),  # no lock named: the whole hairstyle
        (["fit", "a.png", "--children", "2"], "--children is for one lock"),
        (["fit", "a.png", "--seed", "1,2", "--face", "3,4"], "--face is for whole hairstyles"),
        (["fit", "a.png", "--seed", "1,2", "--masks", "m.png"], "not both"),
        (["fit", "a.png", "b.png", "--masks", "m.png"], "1 mask(s) for 2 frame(s)"),
        (["fit", "a.png", "--seed", "1,2", "--children", "zero"], "--children"),
        (["fit", "a.png", "--seed", "1,2", "--children", "0"], "≥ 1"),
        (["fit", "missing.png", "--seed", "1,2"], "missing.png"),
        (["fit", "a.png", "--seed", "1,2", "--line-width", "-1"], "--line-width"),
        (["fit", "a.png", "--seed", "1,2", "--line-outside"], "needs --line-width"),
    ],
)
def test_refusals(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(args, capsys)
    assert code == 2 and message in err and err.count("\n") == 1, err


def test_fit_one_frame_json(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(solve, "DEFAULT_STAGES", SMALL.stages)
    out = tmp_path / "kf.json"
    frame = str(SYNTHETIC / "lock_000.png")
    mask = str(SYNTHETIC / "lock_000_mask.png")
    code, stdout, err = _run(
        ["fit", frame, "--masks", mask, "--children", "1", "--out", str(out), "--json"], capsys
    )
    assert code == 0, err
    obj = json.loads(stdout)
    (row,) = obj["frames"]
    assert set(row) >= {"iou", "loss", "iterations", "seconds"}
    assert row["iou"] >= 0.92 and row["iterations"] > 0
    assert row["mirrored"] is False  # one child: no depth order to read
    kf = load_keyframes(out)
    assert kf.camera.type == "orthographic" and kf.camera.matrix[1, 1] < 0
    assert len(kf.bundles[0].keyframes) == 1 and obj["children"] == 1


def test_fit_with_the_line_modelled(tmp_path, capsys, monkeypatch):
    """`--line-width` reaches the fit: the fit changes, and matches the drawing as well."""
    monkeypatch.setattr(solve, "DEFAULT_STAGES", SMALL.stages)
    # The unsplit lock of the test above: one start (no multi-start), and the plain fit's
    # compiled functions are that test's.
    frame = str(SYNTHETIC / "lock_000.png")
    mask = str(SYNTHETIC / "lock_000_mask.png")
    rows = {}
    for width in ("0", "2.2"):
        out = tmp_path / f"kf_{width}.json"
        args = ["fit", frame, "--masks", mask, "--children", "1", "--out", str(out), "--json"]
        code, stdout, err = _run([*args, "--line-width", width], capsys)
        assert code == 0, err
        (rows[width],) = json.loads(stdout)["frames"]
    assert rows["2.2"]["iou"] >= 0.92 and rows["2.2"]["loss"] != rows["0"]["loss"]


def _fit_thorough(tmp_path, capsys):
    """`hairfit fit --thorough` on the unsplit synthetic lock: its JSON and stderr."""
    frame = str(SYNTHETIC / "lock_000.png")
    mask = str(SYNTHETIC / "lock_000_mask.png")
    out = tmp_path / "kf.json"
    args = ["fit", frame, "--masks", mask, "--children", "1", "--out", str(out), "--json"]
    code, stdout, err = _run([*args, "--thorough"], capsys)
    assert code == 0, err
    return json.loads(stdout), err


def test_thorough_reaches_the_fit(tmp_path, capsys, monkeypatch):
    """`--thorough` fits with `fit.solving.settings.thorough_settings` for the frame's size
    (here a spy that returns the tests' small settings, told the command's solver)."""
    monkeypatch.setattr(solve, "DEFAULT_STAGES", SMALL.stages)
    asked = []

    def spy(image_size, **kw):
        asked.append((image_size, kw["solver"]))
        return solve.SolveSettings(stages=SMALL.stages, starts=(), **kw)

    monkeypatch.setattr(solve, "thorough_settings", spy)
    result, err = _fit_thorough(tmp_path, capsys)
    assert asked == [((256, 256), "bfgs")]
    (row,) = result["frames"]
    assert row["iou"] >= 0.92
    assert "--thorough" not in err


def test_thorough_says_when_it_keeps_the_shipped_settings(tmp_path, capsys, monkeypatch):
    """Where `thorough_settings` hands back the shipped settings (a drawn frame up to 256²),
    the command says so rather than ignore the flag in silence."""
    monkeypatch.setattr(solve, "DEFAULT_STAGES", SMALL.stages)
    monkeypatch.setattr(solve, "thorough_settings", lambda size, **kw: solve.SolveSettings(
        stages=solve.DEFAULT_STAGES, **kw
    ))  # fmt: skip
    result, err = _fit_thorough(tmp_path, capsys)
    assert "--thorough: frames up to 256 px are fitted with the shipped settings" in err
    assert result["frames"][0]["iou"] >= 0.92
