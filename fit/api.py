"""hairfit's Python API: every job the `hairfit` command does, in memory (`architecture.md`).

Arrays or paths in, typed results out; nothing is written unless an `out` is given. The
command line (`fit.cli`) is a thin layer over these functions.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from fit.errors import HairfitError
from fit.extraction.frame import Frame
from fit.extraction.lock import extract_lock
from fit.io.keyframes import KeyframeFile, load_keyframes
from fit.solving.sequence import FrameReport
from fit.solving.settings import SolveSettings

Image = str | os.PathLike | np.ndarray | Frame
"""A drawn frame: a path, an ``(H, W[, 3|4])`` uint8 array, or a loaded `Frame`."""
Keyframes = str | os.PathLike | KeyframeFile
"""Keyframes: a keyframe file's path, or the loaded `KeyframeFile`."""


def _keyframes(keyframes: Keyframes) -> KeyframeFile:
    return keyframes if isinstance(keyframes, KeyframeFile) else load_keyframes(keyframes)


def _name(image: Image, k: int) -> str:
    if isinstance(image, str | os.PathLike):
        return str(image)
    if isinstance(image, Frame) and image.path:
        return image.path
    return f"frame {k}"


@dataclass(frozen=True)
class FitFrames:
    """What `fit_frames` returns.

    Attributes:
        keyframes: the fitted keyframe file (one bundle, one keyframe per frame).
        reports: one `FrameReport` per frame (IoU, loss, iterations, seconds, fallback).
        children_scores: with `children="auto"`, the score of each `q` tried (lower is
            better), else None.
    """

    keyframes: KeyframeFile
    reports: list[FrameReport]
    children_scores: dict[int, float] | None = None

    def as_json(self) -> dict:
        """The object `hairfit fit --json` prints (without `out`)."""
        obj = {
            "children": self.keyframes.bundles[0].topology.children,
            "frames": [r.as_dict() for r in self.reports],
        }
        if self.children_scores is not None:
            obj["children_scores"] = {str(k): round(v, 5) for k, v in self.children_scores.items()}
        return obj


def _children(children: int | str | None) -> int | str | None:
    if children is None or children == "auto":
        return children
    if isinstance(children, str):
        try:
            children = int(children)
        except ValueError:
            raise HairfitError(f"--children takes a number ≥ 1 or auto, got {children!r}") from None
    if children < 1:
        raise HairfitError(f"--children must be ≥ 1, got {children}")
    return children


def fit_frames(
    frames: Sequence[Image],
    *,
    seed: tuple[float, float] | Sequence[tuple[float, float]] | None = None,
    masks: Sequence[str | os.PathLike | np.ndarray] | None = None,
    root: tuple[float, float] | None = None,
    children: int | str | None = None,
    init: Keyframes | None = None,
    solver: str = "bfgs",
    line_width: float = 0.0,
    line_outside: bool = False,
    thorough: bool = False,
    settings: SolveSettings | None = None,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    on_frame: Callable[[FrameReport], None] | None = None,
    on_note: Callable[[str], None] | None = None,
) -> FitFrames:
    """Fit one lock through drawn frames: one keyframe per frame, each warm-started.

    Args:
        frames: the drawn frames, in order.
        seed: `(x, y)`, a pixel inside the lock in every frame, or one per frame; or
            give `masks`.
        masks: the lock's masks, one per frame (paths or ``(H, W)`` bool arrays).
        root: `(x, y)` where the lock meets the head (default: found by the extraction).
        children: `q`, `"auto"` (the estimate and its neighbours, best by a penalised
            score), or None (the extraction's estimate).
        init: keyframes whose first bundle's last keyframe starts the fit.
        solver: `"bfgs"` or `"lm"` (Levenberg–Marquardt).
        line_width: the drawing's line width in pixels (0: not modelled).
        line_outside: the line lies outside the shape (toon renders).
        thorough: `fit.solving.settings.thorough_settings` for the frames' size.
        settings: the solve's settings in full, instead of `solver`, `line_width`,
            `line_outside` and `thorough` (research: other stages, weights, starts).
        out: a keyframe file written after every frame (atomically); None writes nothing.
        resume: continue after the keyframes already in `out`.
        on_frame: called with each frame's report as soon as it is fitted.
        on_note: called with a line to tell the user (a flag that changes nothing).
    """
    from fit.solving import settings as solve
    from fit.solving.init import frame_camera
    from fit.solving.sequence import choose_children, estimate_children, fit_sequence

    frames = list(frames)
    if not frames:
        raise HairfitError("no frames to fit")
    if masks is not None and seed is not None:
        raise HairfitError("give either --masks or --seed, not both")
    if masks is None and seed is None:
        raise HairfitError("give --seed X,Y (a pixel inside the lock) or --masks MASK...")
    if masks is not None and len(masks) != len(frames):
        raise HairfitError(f"--masks: {len(masks)} mask(s) for {len(frames)} frame(s)")
    if solver not in ("bfgs", "lm"):
        raise HairfitError(f"--solver must be bfgs or lm, got {solver!r}")
    if not 0.0 <= line_width <= 64.0:
        raise HairfitError(f"--line-width must be between 0 and 64 pixels, got {line_width}")
    if line_outside and line_width == 0.0:
        raise HairfitError("--line-outside needs --line-width")
    if resume and out is None:
        raise HairfitError("--resume needs --out, the keyframe file to continue")
    seeds: list[tuple[float, float]] | None = None
    if seed is not None:
        pairs = [seed] * len(frames) if np.ndim(seed) == 1 else list(seed)
        seeds = [(float(x), float(y)) for x, y in pairs]  # type: ignore[misc]
        if len(seeds) != len(frames):
            raise HairfitError(f"seed: {len(seeds)} seed(s) for {len(frames)} frame(s)")
    q = _children(children)
    targets = [
        extract_lock(
            image,
            **({"mask": masks[k]} if masks is not None else {"seed": seeds[k]}),  # type: ignore[index]
            root=root,
        )
        for k, image in enumerate(frames)
    ]
    init_kf = _keyframes(init) if init is not None else None
    if settings is not None:
        if thorough or solver != "bfgs" or line_width or line_outside:
            raise ValueError("give settings= alone, or solver/line_width/thorough without it")
    else:
        line = solve.LineArt(line_width, outside=line_outside)
        settings = solve.SolveSettings(stages=solve.DEFAULT_STAGES, solver=solver, line=line)
    if thorough:
        shipped = settings
        settings = solve.thorough_settings(targets[0].image_size, solver=solver, line=line)
        if settings == shipped and on_note is not None:
            on_note(
                "--thorough: frames up to 256 px are fitted with the shipped settings "
                "unless their line is drawn outside the shape (--line-outside, toon renders): "
                "on drawn frames the thorough ones fitted looser"
            )
    scores = None
    if q == "auto":
        estimate = estimate_children(targets)
        probe = max(range(len(targets)), key=lambda k: (targets[k].children, -k))
        camera = init_kf.camera if init_kf else frame_camera(targets[0].image_size, targets[0].root)
        quick = dataclasses.replace(settings, stages=settings.stages[:2])
        q, scores = choose_children(
            targets[probe], camera, [estimate - 1, estimate, estimate + 1], quick
        )
    keyframes, reports = fit_sequence(
        targets,
        [_name(image, k) for k, image in enumerate(frames)],
        out,
        children=cast(int | None, q),  # "auto" is resolved above
        init=init_kf,
        resume=resume,
        settings=settings,
        on_frame=on_frame,
    )
    return FitFrames(keyframes, reports, scores)


def score(
    keyframes: Keyframes,
    frames: Sequence[str | os.PathLike],
    *,
    masks: Sequence[str | os.PathLike] | None = None,
    seed: tuple[float, float] | None = None,
) -> dict:
    """Each keyframe's silhouette against its drawn frame's lock: IoU, boundary F (2 px),
    chamfer and 95 % Hausdorff (px), per frame and mean (`hairfit score --json`'s object)."""
    from fit.scoring import score_keyframe_file

    if masks and seed is not None:
        raise HairfitError("give either --masks or --seed, not both")
    return score_keyframe_file(
        keyframes, [str(f) for f in frames], [str(m) for m in masks] if masks else None, seed
    )


def _toon_style(outline: float, background: str):
    """The toon style of `render` and `preview`: outline width (px, ≥ 0) and background."""
    from fit.rendering.preview import parse_background
    from fit.rendering.toon import ToonStyle

    if not outline >= 0:
        raise HairfitError(f"--outline must be ≥ 0 pixels, got {outline}")
    return ToonStyle(outline_px=outline, background=parse_background(background))


def render(
    keyframes: Keyframes,
    *,
    fps: float | None = None,
    size: int | None = None,
    turntable: bool = False,
    outline: float = 2.0,
    background: str = "white",
) -> list[np.ndarray]:
    """The interpolated animation as ``(H, W, 4)`` uint8 RGBA frames (toon-shaded)."""
    from fit.rendering.preview import render_animation
    from fit.rendering.toon import ToonRenderer

    renderer = ToonRenderer(_toon_style(outline, background))
    try:
        return list(
            render_animation(
                _keyframes(keyframes), fps=fps, size=size, turntable=turntable, renderer=renderer
            )
        )
    finally:
        renderer.release()


def preview(
    keyframes: str | os.PathLike,
    *,
    out: str | os.PathLike | None = None,
    frames: Sequence[str] | None = None,
    mode: str = "toon",
    fps: float | None = None,
    size: int | None = None,
    turntable: bool = False,
    outline: float = 2.0,
    background: str = "white",
    progress: bool = False,
) -> dict:
    """Write what `hairfit preview` writes (a GIF/MP4, silhouettes, or overlay sheets);
    returns the summary (`out`, `kind`, `frames`, `size`, `mode`). `render` keeps it in
    memory."""
    from fit.rendering.preview import preview as write_preview

    style = _toon_style(outline, background)
    return write_preview(
        keyframes,
        frames=list(frames) if frames else None,
        out=out,
        fps=fps,
        size=size,
        mode=mode,
        turntable=turntable,
        style=style,
        progress=progress,
    )


def export(
    keyframes: Keyframes, out: str | os.PathLike, *, format: str = "glb", fps: float | None = None
) -> list[Path]:
    """Write glTF 2.0 (`format="glb"`: the animation baked as morph targets, at `fps`) or one
    OBJ per keyframe (`format="obj"`, into the folder `out`); returns the files written."""
    from fit.io.export import export_glb, export_obj

    if fps is not None and fps <= 0:
        raise HairfitError(f"--fps must be positive, got {fps}")
    kf = _keyframes(keyframes)
    if format == "obj":
        return list(export_obj(kf, Path(out)))
    if format == "glb":
        return [Path(export_glb(kf, Path(out), fps))]
    raise HairfitError(f"--format must be glb or obj, got {format!r}")
