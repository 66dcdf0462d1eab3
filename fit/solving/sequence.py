"""A sequence of drawn frames → one keyframe each (architecture.md, "Data flow", fit/sequence).

Warm start and smoothness between frames; nothing finished is lost ("Failure policy").

Frames are fitted in order: the first from its first guess (section and taper fitted
there, then held for the sequence), every later one warm-started from the previous fit
with a temporal smoothness term towards it. `q` and the camera are constant over the
sequence. Each finished frame is written to the keyframe file at once (atomically), so an
interrupted fit keeps what it finished; `resume` continues after the frames already in
the file. The number of children may be chosen by `choose_children` (`--children auto`):
the extraction's estimate and its neighbours are fitted on one frame and the best by a
penalised score (`1 − IoU + CHILD_PENALTY (q − 1)`) is kept.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import equinox as eqx

from fit.errors import HairfitError
from fit.extraction.target import Target
from fit.io.keyframes import (
    Bundle,
    Camera,
    Keyframe,
    KeyframeFile,
    load_keyframes,
    save_keyframes,
)
from fit.solving.init import first_guess, frame_camera
from fit.solving.loss import FitParams, encode
from fit.solving.settings import FitResult, SolveSettings
from fit.solving.solve import fit_frame

CHILD_PENALTY = 0.01
"""IoU one more child must gain to be kept by `--children auto`."""


@dataclass(frozen=True)
class FrameReport:
    """What `hairfit fit --json` reports per frame."""

    frame: str
    keyframe: float
    iou: float
    loss: float
    iterations: int
    seconds: float
    fallback: bool
    message: str
    mirrored: bool = False
    """The solve was turned to its mirror image in depth by the drawing's inner lines
    (`fit.solving.depth.orient_in_depth`): the outline alone cannot tell which child is in
    front."""

    def as_dict(self) -> dict:
        return {
            "frame": self.frame,
            "keyframe": self.keyframe,
            "iou": round(self.iou, 5),
            "loss": round(self.loss, 6),
            "iterations": self.iterations,
            "seconds": round(self.seconds, 3),
            "fallback": self.fallback,
            "message": self.message,
            "mirrored": self.mirrored,
        }


def estimate_children(targets: Sequence[Target]) -> int:
    """`q` of a sequence from the extraction: the commonest estimate among split frames."""
    split = [t.children for t in targets if t.children > 1]
    if not split:
        return 1
    counts = Counter(split)
    best = max(counts.values())
    return max(q for q, n in counts.items() if n == best)


def _params_of_keyframe(kf: Keyframe, track: Bundle) -> FitParams:
    from fit.solving.init import FirstGuess

    guess = FirstGuess(
        track.topology,
        track.a,
        track.b,
        track.peak,
        track.exponent,
        kf.control_points,
        kf.sub_axes,
        kf.u,
        kf.ratios,
        kf.beta,
        kf.child_offsets,
    )
    return encode(guess)


def choose_children(
    target: Target, camera: Camera, candidates: Sequence[int], settings: SolveSettings
) -> tuple[int, dict[int, float]]:
    """Fit `target` with each `q` of `candidates`; the best by
    `1 − IoU + CHILD_PENALTY (q − 1)`, and every candidate's score."""
    scores = {}
    for q in sorted(set(max(1, int(c)) for c in candidates)):
        guess = first_guess(target, camera, children=q, hidden_gap=settings.line.hidden_gap)
        result = fit_frame(
            target, camera, guess.topology, encode(guess), settings, b_over_a=guess.b / guess.a
        )
        scores[q] = (1.0 - result.iou) + CHILD_PENALTY * (q - 1)
    return min(scores, key=scores.get), scores


def fit_sequence(
    targets: Sequence[Target],
    names: Sequence[str],
    out: str | os.PathLike | None,
    *,
    children: int | None = None,
    camera: Camera | None = None,
    init: KeyframeFile | None = None,
    resume: bool = False,
    settings: SolveSettings = SolveSettings(),
    fps: float = 24.0,
    on_frame: Callable[[FrameReport], None] | None = None,
) -> tuple[KeyframeFile, list[FrameReport]]:
    """Fit `targets` in order into the keyframe file `out` (keyframe `k` for frame `k`).

    Args:
        targets: one per frame, all of one size.
        names: the frames' file names (for the reports).
        out: the keyframe file, rewritten atomically after every frame (None: none).
        children: `q` for the whole sequence (None: `estimate_children`).
        camera: the camera (None: `init`'s, or `frame_camera` of the first frame).
        init: a keyframe file whose first bundle's last keyframe starts the first frame
            (its topology, section and taper are kept).
        resume: continue after the keyframes already in `out`.
        on_frame: called with each frame's report as soon as it is written.
    """
    if not targets:
        raise HairfitError("no frames to fit")
    sizes = {t.image_size for t in targets}
    if len(sizes) > 1:
        raise HairfitError(
            f"{names[0]}: the frames have different sizes ({', '.join(f'{w}x{h}' for h, w in sorted(sizes))})"
        )
    done: list[Keyframe] = []
    track: Bundle | None = None
    if resume and out is not None and Path(out).exists():
        existing = load_keyframes(out)
        if existing.bundles:
            track = existing.bundles[0]
            done = list(track.keyframes)
            camera = existing.camera
            if len(done) > len(targets):
                raise HairfitError(
                    f"{out}: holds {len(done)} keyframes, more than the {len(targets)} frames given"
                )
    if camera is None and init is not None:
        camera = init.camera
    if camera is None:
        camera = frame_camera(targets[0].image_size, targets[0].root)
    h, w = targets[0].image_size
    if tuple(camera.image_size) != (w, h):
        raise HairfitError(
            f"{names[0]}: the frame is {w}x{h} pixels, the camera's image is "
            f"{camera.image_size[0]}x{camera.image_size[1]}"
        )

    def guess_of(target: Target, q: int):
        return first_guess(target, camera, children=q, hidden_gap=settings.line.hidden_gap)

    previous: FitParams | None = None
    if track is not None:
        topology, shape = track.topology, (track.a, track.b, track.peak, track.exponent)
        if done:
            previous = _params_of_keyframe(done[-1], track)
    elif init is not None and init.bundles:
        track0 = init.bundles[0]
        topology = track0.topology
        shape = (track0.a, track0.b, track0.peak, track0.exponent)
        previous = _params_of_keyframe(track0.keyframes[-1], track0)
    else:
        q = children if children is not None else estimate_children(targets)
        guess = guess_of(targets[0], q)
        topology, shape = guess.topology, (guess.a, guess.b, guess.peak, guess.exponent)

    reports: list[FrameReport] = []
    kf_file = KeyframeFile(fps, camera, [])
    for k in range(len(done), len(targets)):
        target = targets[k]
        first = previous is None
        if first:
            guess = guess_of(target, topology.children)
            start = encode(guess)
            b_over_a = guess.b / guess.a
        else:
            start = previous
            b_over_a = shape[1] / shape[0]
            alternatives = None
            if topology.children > 1:
                # Take u and the children's bend from this frame's own guess: a warm start
                # from an unsplit frame never finds the split alone, and in an unsplit
                # drawing u is unseen (children side by side look like one lock), so the
                # guess's "split near the tip" is what lets u follow the drawing back up
                # as the lock closes. Solve this frame's whole own guess beside it (the
                # previous guide's frames turn the own guess's offsets elsewhere when the
                # lock swings).
                own = encode(guess_of(target, topology.children))
                start = eqx.tree_at(
                    lambda p: (p.u_logit, p.offsets), start, (own.u_logit, own.offsets)
                )
                own = eqx.tree_at(
                    lambda p: (p.log_a, p.log_exponent), own, (start.log_a, start.log_exponent)
                )
                alternatives = [own]
        result: FitResult = fit_frame(
            target,
            camera,
            topology,
            start,
            settings,
            previous=None if first or (init is not None and k == 0) else previous,
            shape_free=first and track is None,
            b_over_a=b_over_a,
            multistart=first,
            alternatives=None if first else alternatives,
        )
        if first and track is None:
            shape = (result.a, result.b, result.peak, result.exponent)
        done.append(result.keyframe.as_stored(k))
        bundle = Bundle("lock", topology, shape[0], shape[1], shape[2], shape[3], list(done))
        kf_file = KeyframeFile(fps, camera, [bundle])
        if out is not None:
            save_keyframes(out, kf_file)
        previous = result.params
        report = FrameReport(
            names[k],
            float(k),
            result.iou,
            result.loss,
            result.iterations,
            result.seconds,
            result.fallback,
            result.message,
            result.mirrored,
        )
        reports.append(report)
        if on_frame is not None:
            on_frame(report)
    if not reports and done:
        kf_file = load_keyframes(out)
    return kf_file, reports
