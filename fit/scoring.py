"""How close a 3D bundle comes to a drawing (architecture.md, fit/score; `hairfit score`).

Silhouette-against-mask scores.

All functions take two boolean masks of the same `(H, W)` size — the fit's hard silhouette
(`pred`) and the drawn reference's mask (`ref`) — and return plain floats in pixels or as
fractions. Pixel `(i, j)` is the square `[j, j+1) × [i, i+1)`; distances are measured
between pixel centres.

- `iou`: intersection over union of the two regions.
- `boundary_f`: the boundary F-measure of the DAVIS benchmark (Perazzi et al., "A Benchmark
  Dataset and Evaluation Methodology for Video Object Segmentation", CVPR 2016, §4; the
  `f_measure` of the DAVIS 2017 evaluation code): each mask's boundary map is the set of
  pixels whose value differs from their right, lower or lower-right neighbour
  (`seg2bmap`), a boundary pixel counts as matched when the other boundary has a pixel
  within a disc of radius `tolerance_px` (a dilation by `skimage.morphology.disk`), and
  `F = 2PR / (P + R)` from the matched fractions of the prediction (precision) and of
  the reference (recall). DAVIS sets the tolerance relative to the image diagonal; here it
  is a fixed 2 px, so that scores do not change with the frame size.
- `chamfer_px`, `hausdorff95_px`: distances between the two contours, where a contour is
  the set of a mask's pixels with a 4-neighbour outside the mask (pixels beyond the image
  edge count as outside). For every contour pixel of one mask, the Euclidean distance to
  the nearest contour pixel of the other (an exact distance transform). The symmetric
  chamfer distance is the mean of the two directed means; the 95th-percentile Hausdorff
  distance is the larger of the two directed 95th percentiles (linear interpolation, as
  `numpy.percentile`), the robust form of `max(directed max)`.

Edge cases: two empty masks score perfectly (IoU 1, F 1, distances 0); when exactly one
contour is empty, the distances are the image diagonal — the largest the image allows — so
that per-frame values and their mean stay finite numbers in JSON.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np
from skimage.morphology import disk

from fit.errors import HairfitError
from fit.io.masks import read_mask

BOUNDARY_TOLERANCE_PX = 2.0
"""The boundary F-score's matching radius, in pixels (`hairfit score` reports F at 2 px)."""


@dataclass(frozen=True)
class FrameScore:
    """The scores of one silhouette against one reference mask.

    Attributes:
        iou: intersection over union, in `[0, 1]`.
        boundary_f: DAVIS boundary F-measure at `BOUNDARY_TOLERANCE_PX`, in `[0, 1]`.
        boundary_precision: fraction of the silhouette's boundary near the reference's.
        boundary_recall: fraction of the reference's boundary near the silhouette's.
        chamfer_px: symmetric chamfer distance between the contours, pixels.
        hausdorff95_px: 95th-percentile Hausdorff distance between the contours, pixels.
    """

    iou: float
    boundary_f: float
    boundary_precision: float
    boundary_recall: float
    chamfer_px: float
    hausdorff95_px: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _check_pair(pred: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred)
    ref = np.asarray(ref)
    for name, mask in (("pred", pred), ("ref", ref)):
        if mask.ndim != 2:
            raise ValueError(f'Parameter "{name}" must be a 2D mask, got shape {mask.shape}')
    if pred.shape != ref.shape:
        raise ValueError(
            f'Parameters "pred" and "ref" must have the same size, got {pred.shape} and {ref.shape}'
        )
    return pred.astype(bool), ref.astype(bool)


def iou(pred: np.ndarray, ref: np.ndarray) -> float:
    """Intersection over union of two `(H, W)` masks; 1.0 when both are empty."""
    pred, ref = _check_pair(pred, ref)
    union = np.count_nonzero(pred | ref)
    if union == 0:
        return 1.0
    return float(np.count_nonzero(pred & ref) / union)


def boundary_map(mask: np.ndarray) -> np.ndarray:
    """DAVIS' `seg2bmap` at the mask's own size: pixels that differ from a right/lower neighbour.

    Args:
        mask: `(H, W)` boolean.

    Returns:
        `(H, W)` boolean boundary map, one pixel wide. As in DAVIS, it lies just outside the
        region on its top and left sides and just inside on its bottom and right sides.
    """
    seg = np.asarray(mask, dtype=bool)
    e = np.zeros_like(seg)
    s = np.zeros_like(seg)
    se = np.zeros_like(seg)
    e[:, :-1] = seg[:, 1:]
    s[:-1, :] = seg[1:, :]
    se[:-1, :-1] = seg[1:, 1:]
    b = (seg ^ e) | (seg ^ s) | (seg ^ se)
    b[-1, :] = seg[-1, :] ^ e[-1, :]
    b[:, -1] = seg[:, -1] ^ s[:, -1]
    b[-1, -1] = False
    return b


def boundary_scores(
    pred: np.ndarray, ref: np.ndarray, tolerance_px: float = BOUNDARY_TOLERANCE_PX
) -> tuple[float, float, float]:
    """DAVIS boundary `(F, precision, recall)` of `pred` against `ref` within `tolerance_px`.

    Follows the DAVIS 2017 evaluation's `f_measure` (see the module docstring), including
    its conventions for empty boundaries: none on either side is a perfect score; none in
    the prediction only gives precision 1, recall 0; none in the reference only gives
    precision 0, recall 1.
    """
    pred, ref = _check_pair(pred, ref)
    if not tolerance_px >= 0:
        raise ValueError(f'Parameter "tolerance_px" must be ≥ 0, got {tolerance_px!r}')
    radius = int(math.ceil(tolerance_px))
    fg_b = boundary_map(pred)
    gt_b = boundary_map(ref)
    footprint = disk(radius).astype(np.uint8)
    fg_dil = cv2.dilate(fg_b.astype(np.uint8), footprint).astype(bool)
    gt_dil = cv2.dilate(gt_b.astype(np.uint8), footprint).astype(bool)
    n_fg = int(np.count_nonzero(fg_b))
    n_gt = int(np.count_nonzero(gt_b))
    if n_fg == 0 and n_gt == 0:
        precision, recall = 1.0, 1.0
    elif n_fg == 0:
        precision, recall = 1.0, 0.0
    elif n_gt == 0:
        precision, recall = 0.0, 1.0
    else:
        precision = np.count_nonzero(fg_b & gt_dil) / n_fg
        recall = np.count_nonzero(gt_b & fg_dil) / n_gt
    f = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    return float(f), float(precision), float(recall)


def contour(mask: np.ndarray) -> np.ndarray:
    """The mask's pixels with a 4-neighbour outside it (the image edge counts as outside).

    Returns:
        `(H, W)` boolean.
    """
    m = np.asarray(mask, dtype=np.uint8)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    inner = cv2.erode(m, cross, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return (m > 0) & (inner == 0)


def _distances_to(points_mask: np.ndarray, target_mask: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance from each `points_mask` pixel to the nearest `target_mask` pixel."""
    # distanceTransform measures the distance to the nearest zero pixel.
    field = cv2.distanceTransform(
        (~target_mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    )
    return field[points_mask].astype(np.float64)


def contour_distances(pred: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """Symmetric chamfer and 95th-percentile Hausdorff distance between the contours, pixels.

    See the module docstring for the definitions and the empty-mask convention.
    """
    pred, ref = _check_pair(pred, ref)
    cp, cr = contour(pred), contour(ref)
    has_p, has_r = bool(cp.any()), bool(cr.any())
    if not has_p and not has_r:
        return 0.0, 0.0
    if not (has_p and has_r):
        diagonal = math.hypot(*pred.shape)
        return diagonal, diagonal
    d_pr = _distances_to(cp, cr)
    d_rp = _distances_to(cr, cp)
    chamfer = 0.5 * (d_pr.mean() + d_rp.mean())
    hausdorff95 = max(np.percentile(d_pr, 95), np.percentile(d_rp, 95))
    return float(chamfer), float(hausdorff95)


def score_masks(
    pred: np.ndarray, ref: np.ndarray, tolerance_px: float = BOUNDARY_TOLERANCE_PX
) -> FrameScore:
    """All scores of silhouette `pred` against reference `ref` (both `(H, W)` masks).

    Example:
        >>> a = np.zeros((8, 8), bool); a[2:6, 2:6] = True
        >>> score_masks(a, a).iou
        1.0
    """
    f, precision, recall = boundary_scores(pred, ref, tolerance_px)
    chamfer, hausdorff95 = contour_distances(pred, ref)
    return FrameScore(
        iou=float(iou(pred, ref)),
        boundary_f=f,
        boundary_precision=precision,
        boundary_recall=recall,
        chamfer_px=chamfer,
        hausdorff95_px=hausdorff95,
    )


def mean_scores(scores: list[FrameScore]) -> dict[str, float]:
    """The per-field mean of several frames' scores (the `mean` of `hairfit score --json`)."""
    if not scores:
        raise ValueError('Parameter "scores" must hold at least one frame\'s scores')
    fields = scores[0].as_dict().keys()
    return {k: float(np.mean([s.as_dict()[k] for s in scores])) for k in fields}


# -- keyframe files against drawn frames (`hairfit score`) ------------------------------------


def score_keyframe_file(
    keyframes_path,
    frames: list[str],
    masks: list[str] | None = None,
    seed: tuple[float, float] | None = None,
    renderer=None,
) -> dict:
    """Score each keyframe's hard silhouette against its drawn frame's mask.

    Args:
        keyframes_path: the keyframe file, or a loaded `KeyframeFile`; its keyframes
            (sorted by frame number, over all bundles) pair with `frames` in order.
        frames: the drawn frames, one per keyframe.
        masks: the reference masks, one per frame; or None to extract them with `seed`.
        seed: `(x, y)` pixel inside the lock in every frame
            (`fit.extraction.lock.extract_lock`).
        renderer: a `fit.rendering.toon.ToonRenderer` to reuse (default: a new one).

    Returns:
        `{"frames": [{"frame", "keyframe", <FrameScore fields>}, ...], "mean": {...}}`.
    """
    from fit.io.keyframes import KeyframeFile, load_keyframes
    from fit.rendering.preview import silhouettes

    if (masks is None) == (seed is None):
        raise HairfitError("score needs the reference masks: give --masks MASK... or --seed X,Y")
    keyframes = (
        keyframes_path
        if isinstance(keyframes_path, KeyframeFile)
        else load_keyframes(keyframes_path)
    )
    keys = keyframes.frames
    if not frames:
        raise HairfitError("score needs the drawn frames: --frames FRAME... (one per keyframe)")
    if len(frames) != len(keys):
        raise HairfitError(
            f"{keyframes_path}: {len(keys)} keyframes but {len(frames)} drawn frames given "
            "with --frames (one per keyframe, in order)"
        )
    if masks is not None and len(masks) != len(frames):
        raise HairfitError(f"{len(frames)} frames but {len(masks)} masks; give one mask per frame")
    w, h = keyframes.camera.image_size
    references = []
    for k, frame_path in enumerate(frames):
        if masks is not None:
            from fit.extraction.frame import load_frame

            frame_size = load_frame(frame_path).rgb.shape[:2]
            ref = read_mask(masks[k])
            if ref.shape != frame_size:
                raise HairfitError(
                    f"{masks[k]}: the mask is {ref.shape[1]}x{ref.shape[0]} pixels but its "
                    f"frame {frame_path} is {frame_size[1]}x{frame_size[0]}"
                )
            source = masks[k]
        else:
            from fit.extraction.frame import load_frame
            from fit.extraction.lock import extract_lock

            ref = extract_lock(load_frame(frame_path), seed=seed).mask
            source = frame_path
        if ref.shape != (h, w):
            raise HairfitError(
                f"{source}: {ref.shape[1]}x{ref.shape[0]} pixels, but the keyframe file's "
                f"camera renders {w}x{h}"
            )
        references.append(ref)
    if renderer is None:
        from fit.rendering.toon import ToonRenderer

        renderer = ToonRenderer(msaa=1)
    predicted = silhouettes(keyframes, renderer)
    scores = [score_masks(p, r) for p, r in zip(predicted, references, strict=True)]
    rows = [
        {"frame": str(path), "keyframe": float(key), **s.as_dict()}
        for path, key, s in zip(frames, keys, scores, strict=True)
    ]
    return {"frames": rows, "mean": mean_scores(scores)}
