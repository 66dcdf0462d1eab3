"""`hairfit bench segment`: lock-level segmentation of drawn hairstyles (issue 33, `hairstyle.md`).

Frames: the shipped sample set (`data/hairstyles/`, made by `make_hairstyles.py`) and freshly
generated held-out seeds (never used for tuning), per style; and the real drawings with
hand-placed lock polygons (`data/real/*_locks.json`). Scores per frame from
`fit.extraction.segment_metrics.score`: per-lock IoU (matched one to one on IoU), hair-mass
IoU, depth order on touching pairs, count error, children on locks whose tips all show,
seconds per frame in-process.
"""

from __future__ import annotations

import importlib.util
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
HAIRSTYLES = ROOT / "data" / "hairstyles"
REAL = ROOT / "data" / "real"
STYLES = ("cel", "lineart", "lineart_alpha", "sketch")
# Held-out seeds: a range the generator's sample set and the tests do not use.
HELD_OUT_SEED = 90_000


def _generator():
    spec = importlib.util.spec_from_file_location(
        "make_hairstyles", HAIRSTYLES / "make_hairstyles.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _frames(quick: bool):
    """(style, name, image or path, truth labels, truth dict) for shipped and held-out frames."""
    for p in sorted(HAIRSTYLES.glob("*.json")):
        truth = json.loads(p.read_text())
        labels = cv2.imread(str(HAIRSTYLES / truth["labels"]), cv2.IMREAD_UNCHANGED)
        yield truth["style"], "shipped", HAIRSTYLES / truth["file"], labels, truth
    gen = _generator()
    per_style = 2 if quick else 6
    for k, style in enumerate(STYLES):
        for i in range(per_style):
            seed = HELD_OUT_SEED + 100 * k + i
            img, labels, truth = gen.make_frame(seed, style)
            if style == "cel" and i % 2 == 1:  # JPEG, as drawn frames often are
                ok, buf = cv2.imencode(
                    ".jpg",
                    cv2.cvtColor(img, cv2.COLOR_RGB2BGR),
                    [cv2.IMWRITE_JPEG_QUALITY, 80 + 5 * (i % 4)],
                )
                img = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            yield style, "held-out", img, labels, truth


def _summary(rows: list[dict]) -> dict:
    ious = [v for r in rows for v in r["lock_ious"]]
    hair = [r["hair_iou"] for r in rows]
    dr = sum(r["depth_right"] for r in rows)
    dp = sum(r["depth_pairs"] for r in rows)
    cr = sum(r["children_right"] for r in rows)
    ct = sum(r["children_total"] for r in rows)
    return {
        "frames": len(rows),
        "lock_iou_median": round(float(np.median(ious)), 3) if ious else 0.0,
        "frame_median_iou_median": round(float(np.median([r["median_iou"] for r in rows])), 3),
        "hair_iou_median": round(float(np.median(hair)), 3),
        "hair_iou_worst": round(float(np.min(hair)), 3),
        "depth_accuracy": round(dr / dp, 3) if dp else None,
        "depth_pairs": dp,
        "count_within_one": round(float(np.mean([abs(r["count_error"]) <= 1 for r in rows])), 3),
        "count_error_mean": round(float(np.mean([r["count_error"] for r in rows])), 2),
        "children_accuracy": round(cr / ct, 3) if ct else None,
        "children_locks": ct,
        "seconds_per_frame": round(float(np.mean([r["seconds"] for r in rows])), 2),
    }


def bench_real() -> dict:
    """Per-lock IoU on the real drawings with hand-placed lock polygons."""
    from fit.extraction.segment import segment_hairstyle
    from fit.extraction.segment_metrics import rasterise_locks, score

    out = {}
    for p in sorted(REAL.glob("*_locks.json")):
        labels, regions, meta = rasterise_locks(p)
        image = Path(meta["image"])
        if not image.is_absolute():
            image = (p.parent / image).resolve()
        t0 = time.perf_counter()
        hs = segment_hairstyle(image, face=meta.get("face"))
        dt = time.perf_counter() - t0
        sc = score(labels, regions, hs.labels, hs.to_json()["regions"])
        out[p.name.replace("_locks.json", "")] = {
            "locks": sc["count_truth"],
            "found": sc["count_pred"],
            "lock_ious": [round(v, 3) for v in sc["lock_ious"]],
            "median_iou": round(sc["median_iou"], 3),
            "hair_iou": round(sc["hair_iou"], 3),
            "depth": f"{sc['depth_right']}/{sc['depth_pairs']}",
            "seconds": round(dt, 2),
        }
    return out


# The independent check, rebuilt on frames of this generator: 4 cel, 4 line art, 4
# sketch at 384² with 4-9 locks and a face click, seeds from here on (never tuned on).
ACCEPTANCE_SEED = 95_000


def bench_acceptance() -> dict:
    """The issue's acceptance figures on 12 fresh frames (see `ACCEPTANCE_SEED`)."""
    from fit.extraction.segment import segment_hairstyle
    from fit.extraction.segment_metrics import score

    gen = _generator()
    rows = []
    for k, style in enumerate(("cel", "lineart", "sketch")):
        seed, got = ACCEPTANCE_SEED + 1000 * k, 0
        while got < 4:
            img, labels, truth = gen.make_frame(seed, style)
            seed += 1
            if not 4 <= len(truth["regions"]) <= 9:
                continue
            got += 1
            t0 = time.perf_counter()
            hs = segment_hairstyle(img, face=truth["face"])
            sc = score(labels, truth["regions"], hs.labels, hs.to_json()["regions"])
            sc["seconds"] = time.perf_counter() - t0
            rows.append(sc)
    ious = [v for r in rows for v in r["lock_ious"]]
    hair = [r["hair_iou"] for r in rows]
    dp = sum(r["depth_pairs"] for r in rows)
    ct = sum(r["children_total"] for r in rows)
    return {
        "count_within_one": f"{sum(abs(r['count_error']) <= 1 for r in rows)}/12 (bar 9/12)",
        "lock_iou_median": f"{np.median(ious):.3f} (bar 0.85)",
        "hair_iou_worst": f"{min(hair):.3f} (bar 0.90)",
        "hair_iou_median": f"{np.median(hair):.3f} (bar 0.94)",
        "depth_accuracy": f"{sum(r['depth_right'] for r in rows) / max(dp, 1):.3f} (bar 0.80)",
        "children_accuracy": f"{sum(r['children_right'] for r in rows) / max(ct, 1):.3f} (bar 0.70)",
        "seconds_per_frame_max": f"{max(r['seconds'] for r in rows):.2f} in-process",
    }


def bench_segment(quick: bool = False) -> dict:
    """Per-style tables (shipped and held-out frames apart, and together) and the real drawings."""
    from fit.extraction.segment import segment_hairstyle
    from fit.extraction.segment_metrics import score

    rows: dict = {}
    for style, split, image, labels, truth in _frames(quick):
        t0 = time.perf_counter()
        try:
            hs = segment_hairstyle(image, face=truth["face"])
            pred_labels, pred_regions = hs.labels, hs.to_json()["regions"]
        except Exception as error:  # a failure scores as nothing found
            print(f"{style} {truth['seed']}: {error}", file=sys.stderr)
            pred_labels, pred_regions = np.zeros_like(labels), []
        dt = time.perf_counter() - t0
        sc = score(labels, truth["regions"], pred_labels, pred_regions)
        sc["seconds"] = dt
        rows.setdefault((style, split), []).append(sc)
    table = {}
    for style in STYLES:
        for split in ("shipped", "held-out"):
            if (style, split) in rows:
                table[f"{style}/{split}"] = _summary(rows[(style, split)])
    all_rows = [r for v in rows.values() for r in v]
    table["all"] = _summary(all_rows)
    return {"styles": table, "real": bench_real(), "acceptance": bench_acceptance()}


def _print(result: dict) -> None:
    cols = [
        "frames",
        "lock_iou_median",
        "hair_iou_median",
        "hair_iou_worst",
        "depth_accuracy",
        "count_within_one",
        "count_error_mean",
        "children_accuracy",
        "seconds_per_frame",
    ]
    short = ["n", "lockIoU", "hairIoU", "hairMin", "depth", "cnt±1", "cntErr", "child", "s/fr"]
    print(f"{'style/split':24s} " + " ".join(f"{c:>8s}" for c in short))
    for name, row in result["styles"].items():
        print(f"{name:24s} " + " ".join(f"{str(row[c]):>8s}" for c in cols))
    for name, row in result["real"].items():
        print(f"real {name}: {row}")
    for name, value in result["acceptance"].items():
        print(f"acceptance {name}: {value}")


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    res = bench_segment(quick="--quick" in sys.argv)
    _print(res)
    if "--json" in sys.argv:
        print(json.dumps(res, indent=1))
