"""Whole hairstyles: segmented locks → bundles on a head, frame by frame (hairstyle.md, "Data flow", "Through a sequence").

Each lock is fitted in the image plane with the single-lock solve
(`fit.solving.solve.fit_frame`), through one orthographic camera for the whole file; the
cap is two bundles of `kind="cap"` fitted the same way. Then every bundle is placed in
depth on the head ellipsoid (`fit.solving.head.place_bundles`), which an orthographic
camera does not see, in the segmentation's depth order.

`hairstyle.md`'s joint loss is minimised block by block, not in one solve: the bundles'
silhouettes are composited in the segmentation's depth order (the nearer one owns the
pixel, a hard z-order rather than a soft z-buffer), each bundle's visible part scored
against its region and the whole against the hair. The first pass takes the nearer
*regions* as what hides a lock (there its fit counts coverage neither for nor against
it, `fit.extraction.target.Target.hidden`, so a far bundle may run on under a near one
and a lock seen in two pieces is fitted to both); then `sweeps` Gauss-Seidel sweeps refit
each bundle, nearest first, against its exact per-pixel target with the others' fitted
silhouettes held (`fit.solving.joint.joint_target`).

Through a sequence, each frame's locks are matched to the previous frame's painted
bundles (Hungarian on IoU, `scipy.optimize.linear_sum_assignment`); a matched bundle
keeps its name and is warm-started from its previous keyframe (with the smoothness prior
towards it), an unmatched region gets a new bundle, an unmatched bundle holds its pose.
Each finished frame is written to `out` at once (atomically); `resume` continues.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from fit.errors import HairfitError
from fit.io.keyframes import Bundle, Camera, Keyframe, KeyframeFile, load_keyframes, save_keyframes
from fit.scoring import iou as _iou
from fit.solving.head import (
    bundle_mesh,
    head_ellipse_px,
    head_in_world,
    paint_far_first,
    place_bundles,
    plausibility,
)
from fit.solving.joint import JOINT_SWEEPS, hidden_by_nearer, joint_sweeps, region_target
from fit.solving.loss import LossWeights
from fit.solving.settings import SolveSettings, Stage

HAIRSTYLE_SETTINGS = SolveSettings(
    stages=(Stage(128, 0.3, 60), Stage(256, 0.02, 250)),
    starts=((0.0, 0.0), (0.4, 0.0)),
    weights=LossWeights(reversal=1.0),
)
"""The default per-lock solve: short, two `(β, u)` starts instead of five. On 384² truth
frames (2 shared CPU cores, compiles cached) 250 steps at 256² gave a lock IoU median
+0.05 over 80 steps for ~1.6× the time; 500 steps gained ~0.01 more for 2× again."""
MATCH_IOU = 0.05
"""Least IoU of a region with a previous bundle's painted part for them to be matched."""
MAX_CHILDREN = 4
CAP_HALVES = ("cap_left", "cap_right")
"""The cap is two unsplit bundles of `kind="cap"`, one each side of the crown, each rooted
there and hanging to its temple (a quarter of a dome is a thick, bent, tapered tube; one
tube, or one fanning into children, fitted the dome's outline looser)."""
MIN_CAP_HALF_PX = 30
MIN_LOCK_PX = 20
"""A lock region smaller than this (pixels) gets no bundle: too small to fit a guide to."""


# ------------------------------------------------------------------ segmentation records


@dataclass(frozen=True, eq=False)
class TruthRegion:
    """One region, duck-typed as `fit.extraction.segment.Region`."""

    label: int
    kind: str
    mask: np.ndarray
    depth: int
    children: int
    root: tuple[float, float]
    tips: list
    pieces: int = 1


@dataclass(frozen=True, eq=False)
class TruthHairstyle:
    """A segmentation, duck-typed as `fit.extraction.segment.Hairstyle2D`."""

    labels: np.ndarray
    regions: list
    size: tuple[int, int]
    nearer: list = field(default_factory=list)
    face: tuple[float, float] | None = None


def hairstyle_from_truth(labels_png, truth_json, size: int | None = None) -> TruthHairstyle:
    """The generator's truth (`<name>_labels.png`, `<name>.json`) as a segmentation record.

    Either may be given loaded (the label array, the decoded JSON). `size`: resample to
    this longer side (labels nearest-neighbour, points scaled). `nearer` holds
    `(near, far)` for every pair of regions that touch, by their depths.
    """
    if isinstance(labels_png, np.ndarray):
        labels = labels_png
    else:
        labels = cv2.imread(str(labels_png), cv2.IMREAD_UNCHANGED)
        if labels is None:
            raise HairfitError(f"{labels_png}: cannot read the label image")
    if labels.ndim == 3:
        labels = labels[..., 0]
    truth = truth_json if isinstance(truth_json, dict) else json.loads(Path(truth_json).read_text())
    h, w = labels.shape
    f = 1.0
    if size is not None and size != max(h, w):
        f = size / max(h, w)
        labels = cv2.resize(labels, (round(w * f), round(h * f)), interpolation=cv2.INTER_NEAREST)
    return _record(labels, truth["regions"], truth.get("face"), f)


def _record(labels, regions, face, f=1.0) -> TruthHairstyle:
    out = []
    for r in regions:
        mask = labels == r["label"]
        if not mask.any():
            continue
        out.append(
            TruthRegion(
                int(r["label"]), r["kind"], mask, int(r["depth"]), int(r["children"]),
                (r["root"][0] * f, r["root"][1] * f), [(x * f, y * f) for x, y in r["tips"]],
                int(r.get("pieces", 1)),
            )
        )  # fmt: skip
    depth = {r.label: r.depth for r in out}
    kernel = np.ones((3, 3), np.uint8)
    nearer = []
    for r in out:
        grown = cv2.dilate(r.mask.astype(np.uint8), kernel).astype(bool)
        for other in set(np.unique(labels[grown & ~r.mask]).tolist()) - {0, r.label}:
            if other in depth and depth[r.label] > depth[other]:
                nearer.append((r.label, int(other)))
    face_xy = (face[0] * f, face[1] * f) if face is not None else None
    return TruthHairstyle(labels, out, labels.shape, sorted(nearer), face_xy)


# ------------------------------------------------------------------ results


@dataclass(frozen=True)
class HairstyleFrameReport:
    """One frame: per-lock visible IoU (painted far first vs its region), hair IoU (the
    union vs the hair mass), plausibility, seconds (segmentation included)."""

    frame: str
    keyframe: float
    seconds: float
    hair_iou: float
    locks: list[dict]
    new: list[str]
    held: list[str]

    def as_dict(self) -> dict:
        return {
            "frame": self.frame,
            "keyframe": self.keyframe,
            "seconds": round(self.seconds, 3),
            "hair_iou": round(self.hair_iou, 5),
            "locks": self.locks,
            "new": self.new,
            "held": self.held,
        }


@dataclass(frozen=True)
class FitHairstyle:
    """What `fit_hairstyle` returns: the keyframe file and one report per frame fitted."""

    keyframes: KeyframeFile
    reports: list[HairstyleFrameReport]

    def as_json(self) -> dict:
        """The object `hairfit fit --json` prints for a hairstyle."""
        return {
            "bundles": [
                {"name": b.name, "kind": b.kind, "children": b.topology.children}
                for b in self.keyframes.bundles
            ],  # fmt: skip
            "head": None
            if self.keyframes.head is None
            else {
                "center": [round(v, 5) for v in self.keyframes.head.center],
                "radii": [round(v, 5) for v in self.keyframes.head.radii],
            },  # fmt: skip
            "frames": [r.as_dict() for r in self.reports],
        }


# ------------------------------------------------------------------ fitting


@dataclass
class _Track:
    """A bundle being fitted through the sequence."""

    name: str
    kind: str
    topology: object
    shape: tuple[float, float, float, float]
    keyframes: list[Keyframe]
    depth: int = 0
    side: str = "front"

    def bundle(self, keyframes=None) -> Bundle:
        a, b, peak, exponent = self.shape
        kfs = self.keyframes if keyframes is None else keyframes
        return Bundle(self.name, self.topology, a, b, peak, exponent, list(kfs), self.kind)  # type: ignore[arg-type]


def _fit_region(target, camera, settings, track: _Track | None, q: int):
    """Fit one region's `target` (`fit.solving.joint.region_target`) alone: a first guess,
    or warm from `track`."""
    import equinox as eqx

    from fit.solving.init import first_guess
    from fit.solving.loss import encode
    from fit.solving.sequence import _params_of_keyframe
    from fit.solving.solve import fit_frame

    hidden = settings.line.hidden_gap
    if track is None:
        guess = first_guess(target, camera, children=q, hidden_gap=hidden)
        result = fit_frame(
            target, camera, guess.topology, encode(guess), settings, b_over_a=guess.b / guess.a
        )
        topology, shape = guess.topology, (result.a, result.b, result.peak, result.exponent)
    else:
        topology, shape = track.topology, track.shape
        start = _params_of_keyframe(track.keyframes[-1], track.bundle())
        alternatives = None
        if topology.children > 1:  # as fit_sequence: this frame's own u and offsets beside
            own = encode(first_guess(target, camera, children=topology.children, hidden_gap=hidden))
            own = eqx.tree_at(
                lambda p: (p.log_a, p.log_exponent), own, (start.log_a, start.log_exponent)
            )
            alternatives = [own]
        result = fit_frame(
            target, camera, topology, start, settings, previous=start, shape_free=False,
            b_over_a=shape[1] / shape[0], multistart=False, alternatives=alternatives,
        )  # fmt: skip
    return topology, shape, result.keyframe.as_stored(0.0), result


def _cap_halves(cap) -> list:
    """The cap region cut at its crown (the top row's middle) into a left and a right
    region, each rooted at the crown (None for a half under `MIN_CAP_HALF_PX`)."""
    rows, cols = np.nonzero(cap.mask)
    top = rows.min()
    crown_x = float(np.median(cols[rows <= top + 2])) + 0.5
    xs = np.arange(cap.mask.shape[1])[None, :] + 0.5
    out = []
    for side in (xs < crown_x, xs >= crown_x):
        half = cap.mask & side
        if half.sum() < MIN_CAP_HALF_PX:
            out.append(None)
            continue
        out.append(TruthRegion(cap.label, "cap", half, int(cap.depth), 0,
                               (crown_x, float(top) + 0.5), []))  # fmt: skip
    return out


def _match(previous: dict[str, np.ndarray], regions: list) -> dict[int, str]:
    """Region index → bundle name: Hungarian on the IoU of the regions with the previous
    frame's painted parts (`MATCH_IOU` at least)."""
    from scipy.optimize import linear_sum_assignment

    names = list(previous)
    if not names or not regions:
        return {}
    cost = np.zeros((len(regions), len(names)))
    for i, r in enumerate(regions):
        for j, n in enumerate(names):
            inter = np.logical_and(r.mask, previous[n]).sum()
            union = np.logical_or(r.mask, previous[n]).sum()
            cost[i, j] = -(inter / union if union else 0.0)
    rows, cols = linear_sum_assignment(cost)
    return {int(i): names[j] for i, j in zip(rows, cols, strict=True) if -cost[i, j] >= MATCH_IOU}


def _painted(tracks: list[_Track], keyframes: list[Keyframe], camera: Camera):
    meshes = [bundle_mesh(t.bundle(), kf) for t, kf in zip(tracks, keyframes, strict=True)]
    labels, _ = paint_far_first(meshes, camera)
    return labels


def _default_segment(image, face=None):
    from fit.extraction.segment import segment_hairstyle  # issue 33: imported when used

    return segment_hairstyle(image, face=face)


def fit_hairstyle(
    frames: Sequence,
    *,
    face: tuple[float, float] | None = None,
    segment: Callable | Sequence | None = None,
    settings: SolveSettings | None = None,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    fps: float = 24.0,
    on_progress: Callable[[HairstyleFrameReport], None] | None = None,
    on_lock: Callable[[int, int, int, float], None] | None = None,
    sweeps: int = JOINT_SWEEPS,
    joint_steps: int = 0,
) -> FitHairstyle:
    """Fit whole hairstyles through `frames` (paths or arrays), one keyframe per frame.

    Args:
        face: `(x, y)`, a click on the face (passed to the segmentation).
        segment: image → `Hairstyle2D` (default `fit.extraction.segment.segment_hairstyle`),
            or a list of ready segmentations, one per frame.
        settings: the per-lock solve (default `HAIRSTYLE_SETTINGS`).
        out: the keyframe file, rewritten atomically after every frame (None: none).
        resume: continue after the frames already in `out`.
        on_progress: called with each frame's report as soon as it is written.
        on_lock: called after each bundle's solve with `(frame index, bundle index in the
            frame, bundle count, 1 − fit IoU)`; it may raise to stop between two bundles (the
            frames finished before stay written).
        sweeps: Gauss-Seidel sweeps on the joint loss after the first fit (0: none).
        joint_steps: BFGS steps of one solve of all the frame's bundles at once on the joint
            loss after the sweeps (`fit.solving.joint_solve`; 0, the default: none).
    """
    frames = list(frames)
    if not frames:
        raise HairfitError("no frames to fit")
    if resume and out is None:
        raise HairfitError("--resume needs --out, the keyframe file to continue")
    settings = settings or HAIRSTYLE_SETTINGS
    if segment is None:
        segmenter = lambda image, k: _default_segment(image, face)  # noqa: E731
    elif callable(segment):
        segmenter = lambda image, k: segment(image) if face is None else segment(image, face=face)  # noqa: E731
    else:
        ready = list(segment)
        if len(ready) != len(frames):
            raise HairfitError(f"{len(ready)} segmentation(s) for {len(frames)} frame(s)")
        segmenter = lambda image, k: ready[k]  # noqa: E731

    tracks: dict[str, _Track] = {}
    camera = head = None
    start_at = 0
    resume_head = False
    if resume and Path(out).exists():  # type: ignore[arg-type]
        existing = load_keyframes(out)  # type: ignore[arg-type]
        camera, head = existing.camera, existing.head
        resume_head = True
        start_at = len(existing.frames)
        if start_at > len(frames):
            raise HairfitError(f"{out}: holds {start_at} frames, more than the {len(frames)} given")
        for b in existing.bundles:
            tracks[b.name] = _Track(b.name, b.kind, b.topology, (b.a, b.b, b.peak, b.exponent),
                                    list(b.keyframes))  # fmt: skip
    kf_file = (
        KeyframeFile(fps, camera, [tracks[n].bundle() for n in tracks], head) if camera else None
    )
    reports: list[HairstyleFrameReport] = []
    previous_parts: dict[str, np.ndarray] = {}
    if tracks and start_at:
        last = float(start_at - 1)
        alive = [t for t in tracks.values() if t.keyframes and t.keyframes[-1].frame == last]
        labels = _painted(alive, [t.keyframes[-1] for t in alive], camera)  # type: ignore[arg-type]
        previous_parts = {t.name: labels == i + 1 for i, t in enumerate(alive) if t.kind == "lock"}

    for k in range(start_at, len(frames)):
        t0 = time.perf_counter()
        image = frames[k]
        name = str(image) if isinstance(image, str | os.PathLike) else f"frame {k}"
        hs = segmenter(image, k)
        h, w = hs.size
        caps = [r for r in hs.regions if r.kind == "cap"]
        locks = [r for r in hs.regions if r.kind == "lock" and r.mask.sum() >= MIN_LOCK_PX]
        cap_depth = min((r.depth for r in caps), default=-1)
        if camera is None:
            from fit.solving.init import frame_camera

            head_px = head_ellipse_px(hs)
            camera = frame_camera((h, w), head_px.centre)
            head = head_in_world(head_px, camera)
        if tuple(camera.image_size) != (w, h):
            raise HairfitError(
                f"{name}: the frame is {w}x{h}, the file's camera {camera.image_size}"
            )

        matched = _match(previous_parts, locks)
        work: list[tuple[object, _Track | None, str]] = []
        for i, r in enumerate(locks):
            work.append((r, tracks.get(matched[i]) if i in matched else None, "lock"))
        if caps:
            for half, tname in zip(_cap_halves(max(caps, key=lambda r: int(r.mask.sum()))),
                                   CAP_HALVES, strict=True):  # fmt: skip
                if half is not None:
                    work.append((half, tracks.get(tname), tname))
        fitted: list[tuple[_Track, Keyframe]] = []
        new, seen = [], set()
        fit_iou: dict[str, float] = {}
        region_of: dict[str, object] = {}
        target_of: dict[str, object] = {}
        for j, (region, track, kind) in enumerate(work):
            cap = kind != "lock"
            q = 1 if cap else int(np.clip(region.children, 1, MAX_CHILDREN))
            target = region_target(region, hidden_by_nearer(region, hs.regions))
            topology, shape, keyframe, result = _fit_region(target, camera, settings, track, q)
            keyframe = Keyframe(float(k), *[getattr(keyframe, f) for f in
                                 ("control_points", "sub_axes", "u", "ratios", "beta", "child_offsets")])  # fmt: skip
            if track is None:
                n_locks = sum(1 for t in tracks.values() if t.kind == "lock")
                tname = kind if cap else f"lock_{n_locks + 1:02d}"
                while tname in tracks:
                    tname += "_"
                track = _Track(tname, "cap" if cap else "lock", topology, shape, [])
                tracks[tname] = track
                new.append(tname)
            track.depth = int(region.depth)
            track.side = "cap" if cap else ("back" if region.depth < cap_depth else "front")
            fitted.append((track, keyframe))
            seen.add(track.name)
            fit_iou[track.name] = result.iou
            region_of[track.name] = region
            target_of[track.name] = target
            if on_lock is not None:
                on_lock(k, j, len(work), 1.0 - float(result.iou))
        if sweeps > 0 and len(fitted) > 1:
            fitted = joint_sweeps(fitted, region_of, target_of, hs, camera, settings, sweeps,
                                  fit_iou)  # fmt: skip
        if joint_steps > 0 and len(fitted) > 1:
            from fit.solving.joint_solve import joint_solve

            fitted, ious, _ = joint_solve(fitted, region_of, target_of, np.asarray(hs.labels) > 0,
                                          camera, settings, joint_steps)  # fmt: skip
            fit_iou.update(ious)
        if k == 0 and head is not None and not resume_head:
            # The file's head takes in the fitted roots too (its centre, and so the camera,
            # stay): every root of the first frame can then sit on its surface.
            roots = np.asarray([camera.project(kf.control_points[:1])[0]
                                for t, kf in fitted if t.kind == "lock"]).reshape(-1, 2)  # fmt: skip
            head = head_in_world(head_ellipse_px(hs, roots=np.concatenate(
                [roots, [r.root for r in locks]]) if len(locks) else roots), camera)  # fmt: skip
        held = []
        for t in tracks.values():  # a bundle whose lock is not seen holds its last pose
            if t.name not in seen and t.keyframes:
                last = t.keyframes[-1]
                fitted.append((t, Keyframe(float(k), last.control_points, last.sub_axes, last.u,
                                           last.ratios, last.beta, last.child_offsets)))  # fmt: skip
                held.append(t.name)
        bundles = [t.bundle() for t, _ in fitted]
        placed = place_bundles(
            bundles, [kf for _, kf in fitted], [t.depth for t, _ in fitted],
            [t.side for t, _ in fitted], head, camera,
        )  # fmt: skip
        for (t, _), kf in zip(fitted, placed, strict=True):
            t.keyframes.append(kf)
        labels = _painted([t for t, _ in fitted], placed, camera)
        lock_rows = []
        for i, ((t, _), kf) in enumerate(zip(fitted, placed, strict=True)):
            if t.name not in region_of:
                continue
            region = region_of[t.name]
            row = {"name": t.name, "kind": t.kind, "label": int(region.label),
                   "iou": round(_iou(labels == i + 1, region.mask), 5),
                   "fit_iou": round(float(fit_iou[t.name]), 5)}  # fmt: skip
            if t.kind == "lock":
                p = plausibility(kf, head)  # type: ignore[arg-type]
                row.update(
                    {key: (round(v, 4) if isinstance(v, float) else v) for key, v in p.items()}
                )
            lock_rows.append(row)
        hair_iou = _iou(labels > 0, np.asarray(hs.labels) > 0)
        previous_parts = {
            t.name: labels == i + 1 for i, (t, _) in enumerate(fitted) if t.kind == "lock"
        }
        kf_file = KeyframeFile(fps, camera, [t.bundle() for t in tracks.values()], head)  # type: ignore[arg-type]
        if out is not None:
            save_keyframes(out, kf_file)
        report = HairstyleFrameReport(
            name, float(k), time.perf_counter() - t0, hair_iou, lock_rows, new, held
        )
        reports.append(report)
        if on_progress is not None:
            on_progress(report)
    return FitHairstyle(kf_file, reports)  # type: ignore[arg-type]


# ------------------------------------------------------------------ preview


PALETTE = (
    (0.90, 0.30, 0.25), (0.25, 0.55, 0.90), (0.35, 0.75, 0.35), (0.95, 0.70, 0.20),
    (0.65, 0.40, 0.85), (0.20, 0.75, 0.75), (0.95, 0.45, 0.70), (0.55, 0.45, 0.30),
    (0.50, 0.80, 0.95), (0.75, 0.75, 0.25), (0.95, 0.55, 0.40), (0.40, 0.40, 0.65),
)  # fmt: skip
"""One colour per bundle (the cap grey)."""


def lock_colour_sheet(
    keyframes: KeyframeFile, frame_rgb: np.ndarray, frame: float | None = None
) -> np.ndarray:
    """`(H, 3W, 3)` uint8: the drawing; the fit from the drawing's view with each bundle in
    its own colour (the head ellipsoid's outline in grey); the same orbited 90° about the
    head's vertical axis (the side view, where depth errors show)."""
    from fit.rendering.preview import keyframe_meshes
    from fit.rendering.toon import ToonRenderer, ToonStyle

    frame = keyframes.frames[-1] if frame is None else frame
    meshes = keyframe_meshes(keyframes, frame)
    colour_of = {}
    locks = 0
    for b in keyframes.bundles:
        if b.kind == "cap":
            colour_of[b.name] = (0.6, 0.6, 0.6)
        else:
            colour_of[b.name] = PALETTE[locks % len(PALETTE)]
            locks += 1
    for m, b in zip(meshes, keyframes.bundles, strict=True):
        m.colour = colour_of[b.name]
    camera = keyframes.camera
    w, h = camera.image_size
    pivot = np.asarray(keyframes.head.center if keyframes.head else (0.0, 0.0, 0.0))
    renderer = ToonRenderer(ToonStyle(outline_px=1.0))
    try:
        front = renderer.render(meshes, camera)[..., :3].copy()
        side_cam = camera.orbited(np.pi / 2, pivot)
        side = renderer.render(meshes, side_cam)[..., :3].copy()
    finally:
        renderer.release()
    drawing = cv2.resize(np.asarray(frame_rgb)[..., :3], (w, h), interpolation=cv2.INTER_AREA)
    if keyframes.head is not None:
        hd = keyframes.head
        for img, cam in ((front, camera), (side, side_cam)):
            ang = np.linspace(0, 2 * np.pi, 80)
            for plane in ((0, 1), (2, 1)):
                pts = np.tile(np.asarray(hd.center, np.float64), (len(ang), 1))
                pts[:, plane[0]] += hd.radii[plane[0]] * np.cos(ang)
                pts[:, plane[1]] += hd.radii[plane[1]] * np.sin(ang)
                px = np.round(cam.project(pts)).astype(np.int32).reshape(-1, 1, 2)
                cv2.polylines(img, [px], True, (150, 150, 150), 1, cv2.LINE_AA)
    return np.concatenate([drawing, front, side], axis=1)
