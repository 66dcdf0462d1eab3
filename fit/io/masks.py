"""Mask images in and out: the one mask loader and writer (`architecture.md`, the CLI's masks)."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
from PIL import Image

from fit.extraction.frame import load_frame
from fit.io.atomic import atomic_write_bytes


def save_mask(path: str | os.PathLike, mask: np.ndarray) -> Path:
    """Write a ``(H, W)`` bool mask as an 8-bit PNG (0 / 255), atomically."""
    buf = io.BytesIO()
    Image.fromarray(np.asarray(mask, bool).astype(np.uint8) * 255).save(buf, format="PNG")
    return atomic_write_bytes(path, buf.getvalue())


def read_mask(mask: str | os.PathLike | np.ndarray) -> np.ndarray:
    """A painted mask (a file `load_frame` reads, or an array) as ``(H, W)`` bool.

    The lock is light (grey ≥ 128). In an image with transparency the lock is what is
    opaque: where the opaque pixels are both light and dark, only the light ones (a white
    lock on opaque black that also has transparent parts), else all of them (a lock drawn
    by alpha alone, in any colour).
    """
    if isinstance(mask, np.ndarray) and mask.ndim == 2 and mask.dtype == bool:
        return mask
    frame = load_frame(mask)
    light = frame.rgb.astype(np.uint16).sum(axis=-1) >= 3 * 128
    opaque = ~frame.background
    if not frame.background.any():
        return light
    if light[opaque].any() and not light[opaque].all():
        return light & opaque
    return opaque
