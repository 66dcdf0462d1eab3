"""Shared small settings and targets for the fitter's tests (one compile per topology)."""

from __future__ import annotations

import json

from fit.extraction.target import target_from_mask
from fit.io.masks import read_mask
from fit.solving.settings import SolveSettings, Stage
from tests.helpers import REPO

SYNTHETIC = REPO / "data" / "synthetic"
SEQUENCES = REPO / "data" / "sequences"
SMALL = SolveSettings(stages=(Stage(128, 0.3, 80), Stage(128, 0.02, 80)), starts=())
"""The tests' fit: two stages at 128², one start (the shipped default polishes at 256²).
One size: one compile per topology serves both stages and every test (steps are dynamic)."""


def manifest(folder):
    return json.loads((folder / "manifest.json").read_text())["frames"]


def truth_target(folder, entry):
    """The target of a shipped frame from its ground-truth mask (not the extraction)."""
    return target_from_mask(read_mask(folder / entry["mask"]))
