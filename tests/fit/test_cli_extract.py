"""`hairfit extract`: the command line contract (architecture.md, "The command line")."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from fit.cli import main

DATA = Path(__file__).resolve().parents[2] / "data"


def test_extract_json_and_mask(tmp_path, capsys):
    entry = json.loads((DATA / "synthetic" / "manifest.json").read_text())["frames"][1]
    frame = DATA / "synthetic" / entry["file"]
    x, y = entry["seed_xy"]
    out = tmp_path / "mask.png"
    rc = main(["extract", str(frame), "--seed", f"{x},{y}", "--out", str(out), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary) >= {"area", "root", "tips", "children"}
    assert summary["children"] == entry["k"]
    mask = np.asarray(Image.open(out))
    assert mask.shape == (256, 256) and mask.dtype == np.uint8
    assert set(np.unique(mask)) == {0, 255}
    assert int((mask == 255).sum()) == summary["area"]
    # --root is taken as given
    rc = main(["extract", str(frame), "--seed", f"{x},{y}", "--root", "120,30", "--json"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["root"] == [120.0, 30.0]
    # a painted mask in, the same target out
    rc = main(["extract", str(frame), "--mask", str(out), "--json"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["area"] == summary["area"]


def test_extract_refuses_bad_input_with_one_line(tmp_path, capsys):
    frame = DATA / "synthetic" / "lock_000.png"
    (tmp_path / "notes.png").write_text("hello")
    cases = [
        (["extract", str(tmp_path / "missing.png"), "--seed", "1,1"], "missing.png: no such file"),
        (["extract", str(tmp_path / "notes.png"), "--seed", "1,1"], "notes.png: not an image"),
        (["extract", str(frame), "--seed", "999,5"], "is outside the 256x256 frame"),
        (["extract", str(frame), "--seed", "2,250"], "is on the background"),
        (["extract", str(frame), "--seed", "one,two"], "--seed takes X,Y"),
        (["extract", str(frame)], "give exactly one of --seed"),
        (["extract", str(frame), "--color", "#00ff00"], "no lock of colour #00ff00"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, (argv, err)
