"""Scores of a segmented hair mass against lock-level truth (`hairstyle.md`; the segment bench and tests)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi
from scipy.optimize import linear_sum_assignment


def iou_matrix(truth: np.ndarray, pred: np.ndarray):
    """IoU between every truth label and every predicted label (0 excluded on both).

    Returns: (iou ``(T, P)``, truth ids ``(T,)``, pred ids ``(P,)``).
    """
    t_ids = np.unique(truth[truth > 0])
    p_ids = np.unique(pred[pred > 0])
    if len(t_ids) == 0 or len(p_ids) == 0:
        return np.zeros((len(t_ids), len(p_ids))), t_ids, p_ids
    tl = np.searchsorted(t_ids, truth)
    pl = np.searchsorted(p_ids, pred)
    both = (truth > 0) & (pred > 0)
    inter = np.zeros((len(t_ids), len(p_ids)))
    np.add.at(inter, (tl[both], pl[both]), 1)
    t_area = np.array([(truth == i).sum() for i in t_ids], float)
    p_area = np.array([(pred == i).sum() for i in p_ids], float)
    union = t_area[:, None] + p_area[None, :] - inter
    return inter / np.maximum(union, 1), t_ids, p_ids


def match(truth: np.ndarray, pred: np.ndarray) -> dict:
    """One-to-one matching of truth locks to predicted ones on IoU (Hungarian).

    Returns ``{truth_label: (pred_label, iou)}``; unmatched truth labels map to (0, 0.0).
    """
    iou, t_ids, p_ids = iou_matrix(truth, pred)
    out = {int(t): (0, 0.0) for t in t_ids}
    if iou.size:
        rows, cols = linear_sum_assignment(-iou)
        for r, c in zip(rows, cols, strict=True):
            if iou[r, c] > 0:
                out[int(t_ids[r])] = (int(p_ids[c]), float(iou[r, c]))
    return out


def touching_pairs(labels: np.ndarray, reach: int = 2) -> set[tuple[int, int]]:
    """Label pairs (a < b) whose regions come within `reach` px of each other."""
    pairs = set()
    ids = np.unique(labels[labels > 0])
    for a in ids:
        grown = ndi.binary_dilation(labels == a, iterations=reach)
        for b in np.unique(labels[grown]):
            if b > a:
                pairs.add((int(a), int(b)))
    return pairs


def score(
    truth_labels: np.ndarray,
    truth_regions: list[dict],
    pred_labels: np.ndarray,
    pred_regions: list[dict],
) -> dict:
    """Per-frame scores.

    Args:
        truth_labels, pred_labels: ``(H, W)`` label images (0 = not hair).
        truth_regions, pred_regions: dicts with ``label``, ``depth``, ``children`` (truth
            also ``tips_visible``, ``kind``), as the truth JSON / ``Hairstyle2D.to_json``.

    Returns: dict with ``lock_ious`` (per truth region, 0 where unmatched), ``median_iou``,
    ``hair_iou``, ``count_error``, ``depth_right``/``depth_pairs`` (touching truth pairs both
    matched), ``children_right``/``children_total`` (matched locks whose tips all show).
    """
    m = match(truth_labels, pred_labels)
    th, ph = truth_labels > 0, pred_labels > 0
    hair_iou = float((th & ph).sum() / max((th | ph).sum(), 1))
    ious = [v[1] for v in m.values()]
    tdepth = {r["label"]: r["depth"] for r in truth_regions}
    pdepth = {r["label"]: r["depth"] for r in pred_regions}
    pchild = {r["label"]: r["children"] for r in pred_regions}
    right = total = 0
    for a, b in touching_pairs(truth_labels):
        pa, pb = m.get(a, (0, 0))[0], m.get(b, (0, 0))[0]
        if pa == 0 or pb == 0 or a not in tdepth or b not in tdepth:
            continue
        total += 1
        right += int(np.sign(tdepth[a] - tdepth[b]) == np.sign(pdepth[pa] - pdepth[pb]))
    c_right = c_total = 0
    for r in truth_regions:
        if r.get("kind") == "cap" or not r.get("tips_visible", True):
            continue
        p = m.get(r["label"], (0, 0))[0]
        if p == 0:
            continue
        c_total += 1
        c_right += int(pchild[p] == r["children"])
    n_truth = len(np.unique(truth_labels[truth_labels > 0]))
    n_pred = len(np.unique(pred_labels[pred_labels > 0]))
    return {
        "lock_ious": ious,
        "median_iou": float(np.median(ious)) if ious else 0.0,
        "hair_iou": hair_iou,
        "count_truth": n_truth,
        "count_pred": n_pred,
        "count_error": n_pred - n_truth,
        "depth_right": right,
        "depth_pairs": total,
        "children_right": c_right,
        "children_total": c_total,
    }


def rasterise_locks(path) -> tuple[np.ndarray, list[dict], dict]:
    """Label image of a hand-labelled drawing (``data/real/<name>_locks.json``).

    The file gives ``size`` ``[H, W]``, ``image`` (path, relative to the file or absolute),
    optional ``face`` ``[x, y]`` and ``locks``: ``[{"name", "kind", "depth", "children",
    "polygons": [[[x, y], ...], ...], "mask": optional PNG}]``. Polygons are filled far
    to near (by ``depth``), so a nearer lock covers a farther one; a lock's ``mask`` (a painted
    PNG) adds to its polygons; the file's top-level ``clip`` (e.g. the painted hair mass)
    limits what every lock covers.

    Returns: (labels ``(H, W)`` uint8, regions as the truth JSON's, the file's other fields).
    """
    import json
    from pathlib import Path

    import cv2

    p = Path(path)
    meta = json.loads(p.read_text())
    h, w = meta["size"]
    labels = np.zeros((h, w), np.uint8)
    clip_all = None
    if meta.get("clip"):
        clip_all = cv2.imread(str(p.parent / meta["clip"]), cv2.IMREAD_GRAYSCALE) > 127
    locks = sorted(meta["locks"], key=lambda r: r["depth"])
    regions = []
    for i, lock in enumerate(locks, start=1):
        m = np.zeros((h, w), np.uint8)
        for poly in lock["polygons"]:
            pts = np.round(np.asarray(poly, float) * 16).astype(np.int32).reshape(-1, 1, 2)
            cv2.fillPoly(m, [pts], 1, lineType=cv2.LINE_8, shift=4)
        m = m.astype(bool)
        if lock.get("mask"):
            m |= cv2.imread(str(p.parent / lock["mask"]), cv2.IMREAD_GRAYSCALE) > 127
        if clip_all is not None:
            m &= clip_all
        labels[m] = i
        regions.append(
            {
                "label": i,
                "kind": lock.get("kind", "lock"),
                "depth": lock["depth"],
                "children": lock.get("children", 1),
                "tips_visible": lock.get("tips_visible", True),
                "name": lock.get("name", ""),
            }
        )
    present = set(np.unique(labels).tolist())
    regions = [r for r in regions if r["label"] in present]
    return labels, regions, meta
