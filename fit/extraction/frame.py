"""Drawn frames decoded: file or array → RGB on white (architecture.md, "Data flow", fit/extract).

Images are NumPy arrays, row-major ``(H, W, 3)`` RGB ``uint8``; masks are ``(H, W)`` bool.
Bad input (missing, unreadable, too small or too large) is refused with one message naming
the file, and the size is checked from the header before decoding ("Failure policy").
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from fit.errors import HairfitError

MAX_SIDE = 8192
"""Frames with more than ``MAX_SIDE ** 2`` pixels are refused before they are decoded."""
MIN_SIDE = 8
"""Frames narrower or shorter than this are refused (nothing to take a lock from)."""

# PIL's own decompression-bomb guard, at the same cap (it raises above twice the value).
Image.MAX_IMAGE_PIXELS = MAX_SIDE * MAX_SIDE


@dataclass(frozen=True, eq=False)
class Frame:
    """A decoded drawn frame.

    Attributes:
        rgb: ``(H, W, 3)`` uint8, transparent pixels composited onto white.
        background: ``(H, W)`` bool, pixels the file marks transparent (alpha < 50%), or
            all False for a file without alpha.
        path: where it was read from (for messages), or None.
    """

    rgb: np.ndarray
    background: np.ndarray
    path: str | None = None


# --------------------------------------------------------------------------------------------
# Loading


def load_frame(image: str | os.PathLike | np.ndarray | Frame) -> Frame:
    """A drawn frame from a file (PNG, JPEG, WebP, ...; RGB, RGBA, grey or palette) or an
    ``(H, W)``, ``(H, W, 3)`` or ``(H, W, 4)`` uint8 array (RGBA composited onto white).

    The size is read from the header and checked before any pixel is decoded, so a
    decompression bomb is refused cheaply. EXIF orientation is applied.

    Raises:
        HairfitError: missing or unreadable file, not an image, an image smaller than
            ``MIN_SIDE`` or with more than ``MAX_SIDE ** 2`` pixels; the message names the file.
    """
    if isinstance(image, Frame):
        return image
    if not isinstance(image, str | os.PathLike):
        return _frame_of_array(image)
    p = Path(image)
    if not p.exists():
        raise HairfitError(f"{p}: no such file")
    if p.is_dir():
        raise HairfitError(f"{p}: is a folder, not an image")
    if p.stat().st_size == 0:
        raise HairfitError(f"{p}: empty file, not an image")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(p) as im:
                w, h = im.size
                if w * h > MAX_SIDE * MAX_SIDE:
                    raise HairfitError(
                        f"{p}: {w}x{h} pixels is over the {MAX_SIDE}x{MAX_SIDE} limit; "
                        "downscale the frame first"
                    )
                if w < MIN_SIDE or h < MIN_SIDE:
                    raise HairfitError(
                        f"{p}: {w}x{h} pixels is too small to hold a lock "
                        f"(at least {MIN_SIDE}x{MIN_SIDE})"
                    )
                im = ImageOps.exif_transpose(im)
                im.load()
                rgb, alpha = _to_rgb_alpha(im)
    except HairfitError:
        raise
    except (UnidentifiedImageError, Image.DecompressionBombError) as error:
        raise HairfitError(f"{p}: not an image this tool can read ({error})") from None
    except (OSError, SyntaxError, ValueError) as error:
        raise HairfitError(f"{p}: unreadable image ({error})") from None
    return _composited(rgb, alpha, str(p))


def _composited(rgb: np.ndarray, alpha: np.ndarray | None, path: str | None) -> Frame:
    if alpha is None:
        return Frame(
            rgb=np.ascontiguousarray(rgb), background=np.zeros(rgb.shape[:2], bool), path=path
        )
    a = alpha.astype(np.float32)[..., None] / 255.0
    rgb = np.round(rgb.astype(np.float32) * a + 255.0 * (1.0 - a)).astype(np.uint8)
    return Frame(rgb=rgb, background=alpha < 128, path=path)


def _to_rgb_alpha(im: Image.Image) -> tuple[np.ndarray, np.ndarray | None]:
    if im.mode in ("I;16", "I;16B", "I;16L", "I"):
        grey = np.asarray(im, dtype=np.float64)
        top = 65535.0 if grey.max() > 255 else 255.0
        grey = np.clip(np.round(grey / top * 255.0), 0, 255).astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=2), None
    has_alpha = im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info)
    if has_alpha:
        rgba = np.asarray(im.convert("RGBA"))
        return np.ascontiguousarray(rgba[..., :3]), np.ascontiguousarray(rgba[..., 3])
    return np.ascontiguousarray(np.asarray(im.convert("RGB"))), None


def _frame_of_array(image) -> Frame:
    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        raise ValueError(f"image must be a uint8 array, got dtype {arr.dtype}")
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise ValueError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got {arr.shape}")
    if min(arr.shape[:2]) < MIN_SIDE:
        raise HairfitError(f"frame: {arr.shape[1]}x{arr.shape[0]} pixels is too small")
    alpha = arr[..., 3] if arr.shape[2] == 4 else None
    return _composited(arr[..., :3], alpha, None)


def parse_color(color: tuple[int, int, int] | str) -> tuple[int, int, int]:
    """``"#rrggbb"``, ``"r,g,b"`` or a 3-tuple -> ``(r, g, b)`` ints in 0..255."""
    if isinstance(color, str):
        text = color.strip()
        try:
            if text.startswith("#") and len(text) == 7:
                return tuple(int(text[i : i + 2], 16) for i in (1, 3, 5))  # type: ignore[return-value]
            parts = [int(v) for v in text.split(",")]
        except ValueError:
            parts = []
        if len(parts) != 3 or not all(0 <= v <= 255 for v in parts):
            raise HairfitError(f"--color takes #rrggbb or R,G,B (0-255), got {color!r}")
        return tuple(parts)  # type: ignore[return-value]
    rgb = tuple(int(v) for v in color)
    if len(rgb) != 3 or not all(0 <= v <= 255 for v in rgb):
        raise ValueError(f"color must be three values in 0..255, got {color!r}")
    return rgb  # type: ignore[return-value]
