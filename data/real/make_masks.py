"""Paint the ground-truth masks of the real drawings from the recipes in manifest.json.

Independent of `fit.extraction` (no ink model, no gap closing, no watershed): the lock is
the connected patch under the seed of its exact flat colours (or of white, for line art
only), and each line pixel next to it goes to whichever side is nearer, so the lock owns
half of its outline. ``cut`` polygons (x, y vertices) mark pixels that are never the lock,
for outlines that do not close. Writes ``*_mask.png`` and ``overlays.png`` (to look at).

    python data/real/make_masks.py
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from PIL import Image
from scipy import ndimage as ndi

HERE = Path(__file__).resolve().parent


def paint(rgb: np.ndarray, alpha: np.ndarray | None, entry: dict) -> np.ndarray:
    truth = entry["truth"]
    if truth["kind"] == "colours":
        inside = np.zeros(rgb.shape[:2], bool)
        for c in truth["colours"]:
            inside |= np.abs(rgb.astype(int) - c).max(axis=2) <= truth["tolerance"]
    else:
        inside = rgb.min(axis=2) >= truth["min_grey"]
    if alpha is not None:
        inside &= alpha >= 128
    for poly in truth.get("cut", []):
        cut = np.zeros(rgb.shape[:2], np.uint8)
        cv2.fillPoly(cut, [np.round(np.asarray(poly)).astype(np.int32)], 1)
        inside &= cut == 0
    n, comp = cv2.connectedComponents(inside.astype(np.uint8), connectivity=4)
    x, y = entry["seed_xy"]
    lock = comp == comp[int(y), int(x)]
    # Other light or flat regions: anything that is not line art and not the lock.
    line = rgb.astype(int).sum(axis=2) < 3 * 150
    other = ~lock & ~line
    d_lock = ndi.distance_transform_edt(~lock)
    d_other = ndi.distance_transform_edt(~other)
    mask = lock | (line & (d_lock < d_other))
    n, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    mask = comp == comp[int(y), int(x)]
    return ndi.binary_fill_holes(mask)


def main() -> None:
    manifest = json.loads((HERE / "manifest.json").read_text())
    tiles = []
    for entry in manifest["frames"]:
        im = Image.open(HERE / entry["file"])
        alpha = np.asarray(im.convert("RGBA"))[..., 3] if "A" in im.mode else None
        rgb = np.asarray(im.convert("RGB"))
        if alpha is not None:
            a = alpha[..., None] / 255.0
            rgb = np.round(rgb * a + 255 * (1 - a)).astype(np.uint8)
        mask = paint(rgb, alpha, entry)
        Image.fromarray(mask.astype(np.uint8) * 255).save(HERE / entry["mask"], optimize=True)
        over = rgb.astype(np.float32)
        over[mask] = 0.5 * over[mask] + 0.5 * np.array([0, 200, 255])
        cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        over = np.ascontiguousarray(over.astype(np.uint8))
        cv2.drawContours(over, cs, -1, (255, 0, 0), 1)
        tiles.append(cv2.resize(over, (480, 480), interpolation=cv2.INTER_AREA))
    Image.fromarray(np.concatenate(tiles, axis=1)).save(HERE / "overlays.png", optimize=True)


if __name__ == "__main__":
    main()
