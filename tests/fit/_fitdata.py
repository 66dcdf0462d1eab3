"""Shared small settings and targets for the fitter's tests (one compile per topology)."""

from __future__ import annotations

import json

from fit.extract import read_mask, target_from_mask
from fit.solve import SolveSettings, Stage
from tests.helpers import REPO

SYNTHETIC = REPO / "data" / "synthetic"
SEQUENCES = REPO / "data" / "sequences"
SMALL = SolveSettings(stages=(Stage(128, 0.5, 60), Stage(128, 0.12, 40)), starts=())
"""The tests' fit: two sharp stages at 128² (the shipped default adds a 256² polish)."""


def manifest(folder):
    return json.loads((folder / "manifest.json").read_text())["frames"]


def truth_target(folder, entry):
    """The target of a shipped frame from its ground-truth mask (not the extraction)."""
    return target_from_mask(read_mask(folder / entry["mask"]))
