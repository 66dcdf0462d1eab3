"""hairfit: drawn anime key frames of hair in, 3D keyframes of the branching bundle out.

The public API, every job of the `hairfit` command in memory (arrays or paths in, typed
results out; files written only where an `out` is given):

- `load_frame(image)` → `Frame`: a drawn frame, alpha composited onto white.
- `extract_lock(image, seed=…)` → `Target`: one lock's mask, contour, tips, root, children.
- `segment_hairstyle(image, face=…)` → `Hairstyle2D`: a drawn hair mass split into its
  locks (`Region`s: mask, kind, depth, children, root, tips) and a label image.
- `fit_frames(frames, seed=…)` → `FitFrames`: one lock fitted through frames, as keyframes
  (`SolveSettings` and `Stage` to set the solve up in full).
- `fit_hairstyle(frames, face=…)` → `FitHairstyle`: every lock of a drawn hairstyle a
  bundle, on a head ellipsoid, tracked through the frames.
- `score(keyframes, frames, masks=…)`: IoU, boundary F, chamfer, Hausdorff per frame.
- `render(keyframes)` → RGBA frames; `preview(keyframes, out=…)` writes GIF/MP4/PNGs.
- `export(keyframes, out, format="glb"|"obj")`: glTF 2.0 with morph targets, or OBJ.
- `load_keyframes`, `save_keyframes` and the records `KeyframeFile`, `Bundle`,
  `Keyframe`, `Camera`, `Head`; `read_mask`, `save_mask`; `HairfitError`.

Stages (`docs/architecture.md`): `fit.extraction` (drawn frame → target), `fit.solving`
(target → keyframes), `fit.rendering` (keyframes → pictures), `fit.io` (files),
`fit.scoring`, `fit.bench`, and `fit.cli` on top. `fit` imports `model` (the pure JAX
forward model); `model` never imports `fit`. Names load on first use, so `hairfit --help`
does not pay for JAX.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from fit.errors import HairfitError

_PUBLIC = {
    "load_frame": "fit.extraction.frame",
    "Frame": "fit.extraction.frame",
    "extract_lock": "fit.extraction.lock",
    "Target": "fit.extraction.target",
    "segment_hairstyle": "fit.extraction.segment",
    "Hairstyle2D": "fit.extraction.segment",
    "Region": "fit.extraction.segment",
    "fit_frames": "fit.api",
    "FitFrames": "fit.api",
    "fit_hairstyle": "fit.solving.hairstyle",
    "FitHairstyle": "fit.solving.hairstyle",
    "FrameReport": "fit.solving.sequence",
    "SolveSettings": "fit.solving.settings",
    "Stage": "fit.solving.settings",
    "score": "fit.api",
    "render": "fit.api",
    "preview": "fit.api",
    "export": "fit.api",
    "load_keyframes": "fit.io.keyframes",
    "save_keyframes": "fit.io.keyframes",
    "KeyframeFile": "fit.io.keyframes",
    "Bundle": "fit.io.keyframes",
    "Keyframe": "fit.io.keyframes",
    "Camera": "fit.io.keyframes",
    "Head": "fit.io.keyframes",
    "read_mask": "fit.io.masks",
    "save_mask": "fit.io.masks",
}

__all__ = [
    "HairfitError",
    "load_frame",
    "Frame",
    "extract_lock",
    "Target",
    "segment_hairstyle",
    "Hairstyle2D",
    "Region",
    "fit_frames",
    "FitFrames",
    "fit_hairstyle",
    "FitHairstyle",
    "FrameReport",
    "SolveSettings",
    "Stage",
    "score",
    "render",
    "preview",
    "export",
    "load_keyframes",
    "save_keyframes",
    "KeyframeFile",
    "Bundle",
    "Keyframe",
    "Camera",
    "Head",
    "read_mask",
    "save_mask",
]

if TYPE_CHECKING:
    from fit.api import FitFrames, export, fit_frames, preview, render, score
    from fit.extraction.frame import Frame, load_frame
    from fit.extraction.lock import extract_lock
    from fit.extraction.segment import Hairstyle2D, Region, segment_hairstyle
    from fit.extraction.target import Target
    from fit.io.keyframes import (
        Bundle,
        Camera,
        Head,
        Keyframe,
        KeyframeFile,
        load_keyframes,
        save_keyframes,
    )
    from fit.io.masks import read_mask, save_mask
    from fit.solving.hairstyle import FitHairstyle, fit_hairstyle
    from fit.solving.sequence import FrameReport
    from fit.solving.settings import SolveSettings, Stage


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'fit' has no attribute {name!r}")
    value = getattr(importlib.import_module(_PUBLIC[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
