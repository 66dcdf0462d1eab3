"""`hairfit bench hairstyle`: whole-hairstyle fits on the truth hairstyle frames (issue 34's figures).

Frames are the generator's (`data/hairstyles/`: `<name>.png|jpg`, `_labels.png`, `.json`)
at 384²; segmented by `fit.extraction.segment.segment_hairstyle` where it exists, else
the truth's own regions (`segmentation` says which). Scored as the issue's check does:
the fitted bundles' triangles filled far first through the file's camera
(`fit.solving.head.paint_far_first`), each bundle's visible part matched one to one to
the truth's locks (Hungarian on IoU; a truth lock left unmatched scores 0). Figures:

- `frame_seconds_median`, `frame_seconds_max`: one frame, segmentation included (one
  process: compiles after the first topology are cached);
- `lock_iou_median`, `hair_iou_median` (the union against the hair mass),
  `plausible_share` (root at 0.85–1.15 of the head's normalised radius, 3D control
  polygon ≤ 1.5× its drawn length), `inside_share` (a guide sample inside the head),
  `depth_order_share` over `depth_order_pairs` (truth-ordered pairs of touching locks
  whose bundles overlap: the nearer one shows on more of the overlap);
- `sequence_*`: a 6-frame "sequence" of one cel frame moved 2 px a frame (no drawn
  sequence with lock truth is shipped): seconds, lock IoU median, the share of
  (bundle, frame) pairs matched to the same truth lock as in frame 0;
- `seconds_per_lock_{n}`: the solve alone for `n` = 1, 3, 6, 9 locks of one generated
  cel frame (its truth regions), seconds per lock;
- `joint`: on `JOINT_FRAMES`, the shipped block-by-block fit (one Gauss-Seidel sweep)
  against one solve of all bundles at once (`fit.solving.joint_solve`, `JOINT_STEPS`
  iterations, from the first pass) and against both: lock and hair IoU medians, seconds
  per frame (each fit run twice, the second timed: compiles excluded);
- `peak_rss_mib`: the process's peak resident memory.
"""

from __future__ import annotations

import json
import resource
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

from fit.solving.hairstyle import (
    TruthHairstyle,
    _iou,
    fit_hairstyle,
    hairstyle_from_truth,
)
from fit.solving.head import bundle_mesh, paint_far_first, plausibility

FOLDER = Path(__file__).resolve().parents[2] / "data" / "hairstyles"
SINGLES = ("cel_000", "cel_001", "cel_002", "cel_003",
           "lineart_000", "lineart_001", "lineart_002", "lineart_alpha_000")  # fmt: skip


def _image_path(folder: Path, name: str) -> Path:
    for ext in (".png", ".jpg"):
        if (folder / f"{name}{ext}").exists():
            return folder / f"{name}{ext}"
    raise FileNotFoundError(folder / name)


def _segmenter(use_truth: bool):
    if not use_truth:
        try:
            from fit.extraction.segment import segment_hairstyle

            return segment_hairstyle, "segment_hairstyle"
        except ImportError:
            pass
    return None, "truth"


def score_against_truth(keyframes, truth: TruthHairstyle, frame: float) -> dict:
    """Per-lock visible IoU (matched one to one), hair IoU, plausibility at `frame`."""
    from scipy.optimize import linear_sum_assignment

    bundles = [b for b in keyframes.bundles if any(k.frame == frame for k in b.keyframes)]
    kfs = [next(k for k in b.keyframes if k.frame == frame) for b in bundles]
    labels, _ = paint_far_first([bundle_mesh(b, k) for b, k in zip(bundles, kfs, strict=True)],
                                keyframes.camera)  # fmt: skip
    locks = [r for r in truth.regions if r.kind == "lock"]
    cost = np.zeros((len(locks), len(bundles)))
    for i, r in enumerate(locks):
        for j, b in enumerate(bundles):
            cost[i, j] = -_iou(labels == j + 1, r.mask) if b.kind == "lock" else 0.0
    rows, cols = linear_sum_assignment(cost)
    ious = np.zeros(len(locks))
    match = {}
    for i, j in zip(rows, cols, strict=True):
        ious[i] = -cost[i, j]
        match[bundles[j].name] = locks[i].label
    # Depth order: for each pair the truth orders whose bundles both cover ≥ 15 px alone,
    # whether the nearer one shows on more of those pixels than the farther one.
    alone = {b.name: paint_far_first([bundle_mesh(b, k)], keyframes.camera)[0] > 0
             for b, k in zip(bundles, kfs, strict=True)}  # fmt: skip
    index = {b.name: j + 1 for j, b in enumerate(bundles)}
    bundle_of = {label: name for name, label in match.items()}
    order = []
    for near, far in truth.nearer:
        if near in bundle_of and far in bundle_of:
            a, b = bundle_of[near], bundle_of[far]
            both = alone[a] & alone[b]
            if both.sum() >= 15:
                order.append(
                    bool((labels[both] == index[a]).sum() > (labels[both] == index[b]).sum())
                )
    plaus = [plausibility(k, keyframes.head) for b, k in zip(bundles, kfs, strict=True)
             if b.kind == "lock"]  # fmt: skip
    return {
        "lock_ious": ious.tolist(),
        "hair_iou": _iou(labels > 0, np.asarray(truth.labels) > 0),
        "plausible": [p["ok"] for p in plaus],
        "inside": [p["inside"] for p in plaus],
        "match": match,
        "order": order,
    }


def bench_hairstyle(
    folder: str | Path | None = None, size: int = 384, use_truth: bool = False,
    sequence: bool = True, scaling: bool = True, joint: bool = True,
) -> dict:  # fmt: skip
    """The figures of the module docstring."""
    folder = Path(folder) if folder else FOLDER
    segment, used = _segmenter(use_truth)
    out: dict = {"segmentation": used, "size": size}
    seconds, lock_ious, hair, plaus, inside, order = [], [], [], [], [], []
    per_frame = {}
    for name in SINGLES:
        truth = hairstyle_from_truth(folder / f"{name}_labels.png", folder / f"{name}.json", size)
        face = json.loads((folder / f"{name}.json").read_text()).get("face")
        rgb = cv2.cvtColor(cv2.imread(str(_image_path(folder, name)), cv2.IMREAD_COLOR),
                           cv2.COLOR_BGR2RGB)  # fmt: skip
        if rgb.shape[0] != size:
            rgb = cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA)
        t0 = time.perf_counter()
        if segment is not None:
            result = fit_hairstyle([_image_path(folder, name)], face=tuple(face) if face else None,
                                   segment=segment)  # fmt: skip
        else:
            result = fit_hairstyle([rgb], segment=[truth])
        seconds.append(time.perf_counter() - t0)
        s = score_against_truth(result.keyframes, truth, 0.0)
        lock_ious += s["lock_ious"]
        hair.append(s["hair_iou"])
        plaus += s["plausible"]
        inside += s["inside"]
        order += s["order"]
        per_frame[name] = {"seconds": round(seconds[-1], 2), "hair_iou": round(s["hair_iou"], 4),
                           "lock_ious": [round(v, 3) for v in s["lock_ious"]]}  # fmt: skip
    out.update(
        frame_seconds_median=statistics.median(seconds),
        frame_seconds_max=max(seconds),
        lock_iou_median=float(np.median(lock_ious)),
        hair_iou_median=float(np.median(hair)),
        plausible_share=float(np.mean(plaus)),
        inside_share=float(np.mean(inside)),
        depth_order_share=float(np.mean(order)) if order else float("nan"),
        depth_order_pairs=len(order),
        frames=per_frame,
    )
    if sequence:
        out.update(_sequence(folder, size, segment))
    if scaling:
        out.update(_scaling(size))
    if joint:
        out["joint"] = _joint(folder, size, segment)
    out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def _shifted(folder: Path, name: str, size: int, dx: int, dy: int):
    rgb = cv2.cvtColor(cv2.imread(str(_image_path(folder, name))), cv2.COLOR_BGR2RGB)
    labels = cv2.imread(str(folder / f"{name}_labels.png"), cv2.IMREAD_UNCHANGED)
    truth = json.loads((folder / f"{name}.json").read_text())
    rgb = np.roll(rgb, (dy, dx), axis=(0, 1))
    labels = np.roll(labels, (dy, dx), axis=(0, 1))
    for r in truth["regions"]:
        r["root"] = [r["root"][0] + dx, r["root"][1] + dy]
        r["tips"] = [[x + dx, y + dy] for x, y in r["tips"]]
    return rgb, hairstyle_from_truth(labels, truth, size)


def _sequence(folder: Path, size: int, segment, name: str = "cel_000", n: int = 6) -> dict:
    frames = [_shifted(folder, name, size, 2 * k, k) for k in range(n)]
    t0 = time.perf_counter()
    result = fit_hairstyle([f[0] for f in frames], segment=segment or [f[1] for f in frames])
    secs = time.perf_counter() - t0
    ious, same, pairs = [], 0, 0
    first = None
    for k, (_, truth) in enumerate(frames):
        s = score_against_truth(result.keyframes, truth, float(k))
        ious += s["lock_ious"]
        if first is None:
            first = s["match"]
        for b, label in s["match"].items():
            if b in first:
                pairs += 1
                same += first[b] == label
    return {
        "sequence_seconds_6": secs,
        "sequence_lock_iou_median": float(np.median(ious)),
        "sequence_same_lock_share": same / max(pairs, 1),
    }


SCALING_SEED = 99_000
"""Where the search for a generated cel frame with 9 locks starts (`_scaling`)."""


def _scaling(size: int) -> dict:
    """Seconds per lock for 1, 3, 6, 9 locks of one generated cel frame (truth regions),
    after one fit of all 9 has compiled their topologies: the first seed from
    `SCALING_SEED` whose frame has 9 locks or more."""
    from fit.bench.segment import _generator

    gen, seed = _generator(), SCALING_SEED
    while True:
        _img, labels, truth_json = gen.make_frame(seed, "cel")
        if sum(r["kind"] == "lock" for r in truth_json["regions"]) >= 9:
            break
        seed += 1
    truth = hairstyle_from_truth(labels, truth_json, size)
    locks = [r for r in truth.regions if r.kind == "lock"]
    rgb = np.zeros((size, size, 3), np.uint8)
    out: dict = {"scaling_frame": f"cel seed {seed}"}
    fit_hairstyle(
        [rgb], segment=[TruthHairstyle(truth.labels, locks[:9], truth.size, [], truth.face)]
    )
    for n in (1, 3, 6, 9):  # compiled above: the solve alone
        sub = TruthHairstyle(truth.labels, locks[:n], truth.size, [], truth.face)
        t0 = time.perf_counter()
        fit_hairstyle([rgb], segment=[sub])
        out[f"seconds_per_lock_{n}"] = (time.perf_counter() - t0) / n
    return out


JOINT_FRAMES = ("cel_000", "lineart_000")
JOINT_STEPS = 60


def _joint(folder: Path, size: int, segment) -> dict:
    """The block-by-block fit against the joint solve (`bench_hairstyle`'s `joint`)."""
    configs = {"block": (1, 0), "joint": (0, JOINT_STEPS), "block_then_joint": (1, JOINT_STEPS)}
    rows: dict = {c: {"lock_ious": [], "hair": [], "seconds": []} for c in configs}
    for name in JOINT_FRAMES:
        truth = hairstyle_from_truth(folder / f"{name}_labels.png", folder / f"{name}.json", size)
        face = json.loads((folder / f"{name}.json").read_text()).get("face")
        for config, (sweeps, steps) in configs.items():
            for _ in range(2):  # the first compiles
                t0 = time.perf_counter()
                result = fit_hairstyle(
                    [_image_path(folder, name)], face=tuple(face) if face else None,
                    segment=segment or [truth], sweeps=sweeps, joint_steps=steps,
                )  # fmt: skip
                secs = time.perf_counter() - t0
            s = score_against_truth(result.keyframes, truth, 0.0)
            rows[config]["lock_ious"] += s["lock_ious"]
            rows[config]["hair"].append(s["hair_iou"])
            rows[config]["seconds"].append(secs)
    return {
        "frames": list(JOINT_FRAMES),
        "steps": JOINT_STEPS,
        **{
            c: {
                "lock_iou_median": round(float(np.median(r["lock_ious"])), 4),
                "hair_iou_median": round(float(np.median(r["hair"])), 4),
                "seconds_median": round(statistics.median(r["seconds"]), 2),
            }
            for c, r in rows.items()
        },
    }
