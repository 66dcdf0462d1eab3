"""`hairfit preview`: keyframe files rendered as toon animations, silhouettes and overlay sheets.

`architecture.md` ("The command line"): the animation is the keyframes' parameter
interpolation (`fit.animation`) sampled at `fps`, drawn by the headless toon renderer of
`fit._toon` and written as a GIF, an MP4 (imageio's ffmpeg writer, H.264) or a folder of
PNGs; `turntable` orbits the camera once about the world's vertical axis. `silhouettes`
gives the hard coverage mask of each keyframe at the camera's image size (what
`hairfit score` compares with the drawing). `overlay_sheet` sets a drawn frame, the fit in
toon style and the fit's contour over the drawing side by side, as the thesis' fig 3.4
sets drawn and 3D frames side by side.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from fit.errors import HairfitError
from fit.extras import require
from fit.io.atomic import atomic_write_bytes
from fit.io.keyframes import Camera
from fit.rendering.toon import Mesh, ToonRenderer, ToonStyle, area_weighted_normals

MODES = ("toon", "silhouette", "overlay")
TURNTABLE_SECONDS = 2.0
"""A turntable of a shorter (or single-frame) animation still lasts this long."""
CONTOUR_COLOUR = (230, 0, 120)
"""RGB of the fit's contour drawn over a drawing in overlay sheets."""


def parse_background(text: str) -> tuple[float, float, float, float]:
    """`--background`: `transparent`, `white`, `black` or `#rrggbb` → RGBA in `[0, 1]`."""
    named = {"transparent": "#00000000", "white": "#ffffff", "black": "#000000"}
    value = named.get(text.strip().lower(), text.strip())
    digits = value[1:] if value.startswith("#") else ""
    if len(digits) not in (6, 8) or any(c not in "0123456789abcdefABCDEF" for c in digits):
        raise HairfitError(f"--background takes transparent, white, black or #rrggbb, got {text!r}")
    rgba = [int(digits[i : i + 2], 16) / 255.0 for i in range(0, len(digits), 2)]
    return tuple(rgba + [1.0] * (4 - len(rgba)))


def keyframe_meshes(keyframes, frame: float) -> list[Mesh]:
    """Every bundle of a `KeyframeFile` at (fractional) `frame`, as renderer meshes."""
    from fit.rendering.animation import meshes_at

    out = []
    for m in meshes_at(keyframes, frame):
        vertices = np.asarray(m.vertices, np.float32)
        out.append(Mesh(vertices, m.faces, area_weighted_normals(vertices, m.faces)))
    return out


def output_camera(keyframes, size: int | None) -> Camera:
    """The file's camera, scaled so that the image's longer side is `size` pixels (if given)."""
    camera = Camera.from_any(keyframes.camera)
    if size is None:
        return camera
    if size < 1:
        raise HairfitError(f"--size must be a positive number of pixels, got {size}")
    return camera.scaled(size / max(camera.image_size))


def animation_frames(keyframes, fps: float | None = None, turntable: bool = False) -> np.ndarray:
    """The file's frame numbers to render, sampled at `fps` (default: the file's fps).

    With `turntable`, the animation is held at its last frame until it lasts at least
    `TURNTABLE_SECONDS`, so that a single keyframe still gets a full orbit.
    """
    from fit.rendering.animation import frame_range

    if fps is not None and not fps > 0:
        raise HairfitError(f"--fps must be positive, got {fps}")
    frames = frame_range(keyframes, fps)
    if turntable:
        count = max(len(frames), round(TURNTABLE_SECONDS * (fps or keyframes.fps)))
        frames = np.concatenate([frames, np.full(count - len(frames), frames[-1])])
    return frames


def render_animation(
    keyframes,
    *,
    fps: float | None = None,
    size: int | None = None,
    turntable: bool = False,
    renderer: ToonRenderer | None = None,
    progress: bool = False,
) -> Iterator[np.ndarray]:
    """Yield the toon frames `(H, W, 4)` uint8 of the interpolated animation, one per frame."""
    from tqdm import tqdm

    renderer = renderer or ToonRenderer()
    camera = output_camera(keyframes, size)
    frames = animation_frames(keyframes, fps, turntable)
    pivot = None
    if turntable:
        first = np.concatenate([m.vertices for m in keyframe_meshes(keyframes, frames[0])])
        pivot = 0.5 * (first.min(0) + first.max(0))
    bar = tqdm(frames, desc="preview", unit="frame", disable=None if progress else True)
    for k, frame in enumerate(bar):
        view = camera
        if turntable:
            view = camera.orbited(2 * np.pi * k / len(frames), pivot)
        yield renderer.render(keyframe_meshes(keyframes, frame), view).copy()


def silhouettes(keyframes, renderer: ToonRenderer | None = None) -> list[np.ndarray]:
    """The hard coverage mask `(H, W)` bool of each keyframe, in order, at the camera's size."""
    renderer = renderer or ToonRenderer(msaa=1)
    return [
        renderer.silhouette(keyframe_meshes(keyframes, f), keyframes.camera)
        for f in keyframes.frames
    ]


def over_background(rgba: np.ndarray, background: Sequence[float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    """RGB `(H, W, 3)` uint8 of an RGBA image composited over an opaque colour in `[0, 1]`."""
    alpha = rgba[..., 3:4].astype(np.float32) / 255.0
    bg = np.asarray(background[:3], np.float32) * 255.0
    return np.round(rgba[..., :3] * alpha + bg * (1.0 - alpha)).astype(np.uint8)


def draw_contour(
    rgb: np.ndarray, mask: np.ndarray, colour=CONTOUR_COLOUR, width: int = 2
) -> np.ndarray:
    """A copy of `rgb` `(H, W, 3)` with the outline of `mask` `(H, W)` drawn on it (antialiased)."""
    out = np.ascontiguousarray(rgb, dtype=np.uint8).copy()
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, tuple(int(c) for c in colour), width, cv2.LINE_AA)
    return out


def overlay_sheet(
    drawn: np.ndarray, toon: np.ndarray, mask: np.ndarray, gap: int = 4
) -> np.ndarray:
    """One sheet: the drawn frame | the fit in toon style | the fit's contour over the drawing.

    Args:
        drawn: `(H, W, 3)` uint8 RGB drawing.
        toon: `(H, W, 4)` or `(H, W, 3)` uint8 render of the fit at the same size.
        mask: `(H, W)` bool hard silhouette of the fit.
        gap: pixels of light grey between the panels.

    Returns:
        `(H, 3 W + 2 gap, 3)` uint8.
    """
    h, w = mask.shape
    if drawn.shape[:2] != (h, w) or toon.shape[:2] != (h, w):
        raise ValueError(
            f"overlay panels must share one size, got {drawn.shape[:2]}, {toon.shape[:2]}, {(h, w)}"
        )
    toon_rgb = over_background(toon) if toon.shape[-1] == 4 else toon
    width = 1 if min(h, w) < 512 else 2
    panels = [drawn, toon_rgb, draw_contour(drawn, mask, width=width)]
    spacer = np.full((h, gap, 3), 220, np.uint8)
    return np.concatenate([panels[0], spacer, panels[1], spacer, panels[2]], axis=1)


# -- files -----------------------------------------------------------------------------------


def png_bytes(image: np.ndarray) -> bytes:
    """PNG encoding of a uint8 image (grey, RGB or RGBA), or of a bool mask as 0/255."""
    import imageio.v3 as iio

    if image.dtype == bool:
        image = image.astype(np.uint8) * 255
    return iio.imwrite("<bytes>", image, extension=".png")


def _even(rgb: np.ndarray) -> np.ndarray:
    # H.264 with 4:2:0 chroma needs even sides: pad by repeating the last row/column.
    h, w = rgb.shape[:2]
    return np.pad(rgb, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


@dataclass(frozen=True)
class Written:
    """What `write_animation` wrote: the path, its kind (`gif`, `mp4`, `png`) and frame count."""

    path: str
    kind: str
    frames: int


def output_kind(out: str | os.PathLike) -> str:
    """`gif`, `mp4` or `png` (a folder of PNGs) from the `--out` path."""
    p = Path(out)
    suffix = p.suffix.lower()
    if p.is_dir() or suffix == "":
        return "png"
    if suffix in (".gif", ".mp4"):
        return suffix[1:]
    raise HairfitError(f"{out}: --out must end in .gif or .mp4, or name a folder for PNG frames")


def write_animation(
    frames: Iterator[np.ndarray],
    out: str | os.PathLike,
    fps: float,
    background: Sequence[float] = (1.0, 1.0, 1.0),
) -> Written:
    """Write RGBA frames as a GIF, an MP4 or a folder of PNGs (chosen by `output_kind(out)`).

    GIF and MP4 have no (usable) alpha: transparent pixels are composited over
    `background`. PNG frames keep their alpha and are named `frame_0000.png`, … Every file
    is written atomically (the MP4 through a temporary file in the same folder).
    """
    import imageio.v2 as iio2
    import imageio.v3 as iio

    kind = output_kind(out)
    out = Path(out)
    count = 0
    if kind == "png":
        for count, frame in enumerate(frames, start=1):
            atomic_write_bytes(out / f"frame_{count - 1:04d}.png", png_bytes(frame))
    elif kind == "gif":
        rgb = [over_background(f, background) for f in frames]
        count = len(rgb)
        if count == 0:
            raise HairfitError(f"{out}: no frames to write")
        data = iio.imwrite(
            "<bytes>", np.stack(rgb), extension=".gif", duration=1000.0 / fps, loop=0
        )
        atomic_write_bytes(out, data)
    else:
        require("imageio_ffmpeg", "video", f"{out}: writing MP4")
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp.mp4")
        # JAX warns about os.fork() on any subprocess start; imageio starts ffmpeg with a
        # fork + exec (no Python runs in the child), which is safe.
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
            try:
                writer = iio2.get_writer(
                    tmp,
                    format="FFMPEG",
                    mode="I",
                    fps=fps,
                    codec="libx264",
                    pixelformat="yuv420p",
                    macro_block_size=1,
                    quality=8,
                    ffmpeg_log_level="error",
                )
                try:
                    for frame in frames:
                        writer.append_data(_even(over_background(frame, background)))
                        count += 1
                finally:
                    writer.close()
                if count == 0:
                    raise HairfitError(f"{out}: no frames to write")
                os.replace(tmp, out)
            finally:
                tmp.unlink(missing_ok=True)
    return Written(str(out), kind, count)


def load_drawn(path: str | os.PathLike, size: tuple[int, int]) -> np.ndarray:
    """A drawn frame as `(H, W, 3)` uint8 RGB, refused unless it is `size = (W, H)`."""
    from fit.extraction.frame import load_frame

    rgb = load_frame(path).rgb
    h, w = rgb.shape[:2]
    if (w, h) != tuple(size):
        raise HairfitError(
            f"{path}: the frame is {w}x{h} pixels but the keyframe file's camera renders "
            f"{size[0]}x{size[1]}"
        )
    return rgb


def preview(
    keyframes_path: str | os.PathLike,
    *,
    frames: Sequence[str] | None = None,
    out: str | os.PathLike | None = None,
    fps: float | None = None,
    size: int | None = None,
    mode: str = "toon",
    turntable: bool = False,
    style: ToonStyle | None = None,
    progress: bool = False,
) -> dict:
    """What `hairfit preview` does; returns a summary (`out`, `kind`, `frames`, `size`, `mode`).

    - `toon`: the interpolated animation at `fps` into `out` (default `<stem>.gif`).
    - `silhouette`: one 0/255 PNG per keyframe, `silhouette_000.png`, … at the camera's
      image size, into the folder `out` (default `<stem>_silhouette`).
    - `overlay`: with one drawn frame per keyframe (`frames`, in keyframe order), one sheet
      per keyframe, `overlay_000.png`, … into the folder `out` (default `<stem>_overlay`).
    Defaults are in the current folder, named after the keyframe file.
    """
    from fit.io.keyframes import load_keyframes

    if mode not in MODES:
        raise HairfitError(f"--mode must be one of {', '.join(MODES)}, got {mode!r}")
    if frames and mode != "overlay":
        raise HairfitError("--frames is for --mode overlay (the drawn frames beside the fit)")
    if mode != "toon":
        for name, value in (("--size", size), ("--fps", fps), ("--turntable", turntable or None)):
            if value is not None:
                raise HairfitError(
                    f"{name} is for --mode toon; {mode} renders at the camera's size"
                )
    keyframes = load_keyframes(keyframes_path)
    if not keyframes.bundles:
        raise HairfitError(f"{keyframes_path}: the keyframe file has no bundles to render")
    stem = Path(keyframes_path).stem
    style = style or ToonStyle()

    if mode == "toon":
        out = Path(out) if out is not None else Path(f"{stem}.gif")
        output_kind(out)  # refuse a bad --out before rendering anything
        renderer = ToonRenderer(style)
        camera = output_camera(keyframes, size)
        rendered = render_animation(
            keyframes, fps=fps, size=size, turntable=turntable, renderer=renderer, progress=progress
        )
        # GIF and MP4 frames have no alpha: a transparent background becomes white there.
        opaque = style.background[:3] if style.background[3] >= 1.0 else (1.0, 1.0, 1.0)
        written = write_animation(rendered, out, fps or keyframes.fps, opaque)
        return {
            "mode": mode,
            "out": written.path,
            "kind": written.kind,
            "frames": written.frames,
            "size": list(camera.image_size),
        }

    camera = Camera.from_any(keyframes.camera)
    keys = keyframes.frames
    if mode == "silhouette":
        out = Path(out) if out is not None else Path(f"{stem}_silhouette")
        if out.suffix:
            raise HairfitError(f"{out}: --mode silhouette writes a folder of PNGs; name a folder")
        masks = silhouettes(keyframes)
        for k, mask in enumerate(masks):
            atomic_write_bytes(out / f"silhouette_{k:03d}.png", png_bytes(mask))
        return {
            "mode": mode,
            "out": str(out),
            "kind": "png",
            "frames": len(masks),
            "size": list(camera.image_size),
        }

    if not frames:
        raise HairfitError(
            "--mode overlay needs the drawn frames: --frames FRAME... (one per keyframe)"
        )
    if len(frames) != len(keys):
        raise HairfitError(
            f"{keyframes_path}: {len(keys)} keyframes but {len(frames)} drawn frames given "
            "with --frames (one per keyframe, in order)"
        )
    out = Path(out) if out is not None else Path(f"{stem}_overlay")
    if out.suffix:
        raise HairfitError(f"{out}: --mode overlay writes a folder of PNG sheets; name a folder")
    drawn = [load_drawn(p, camera.image_size) for p in frames]
    renderer = ToonRenderer(style)
    for k, (frame, rgb) in enumerate(zip(keys, drawn, strict=True)):
        meshes = keyframe_meshes(keyframes, frame)
        sheet = overlay_sheet(
            rgb, renderer.render(meshes, camera), renderer.silhouette(meshes, camera)
        )
        atomic_write_bytes(out / f"overlay_{k:03d}.png", png_bytes(sheet))
    return {
        "mode": mode,
        "out": str(out),
        "kind": "png",
        "frames": len(keys),
        "size": [3 * camera.image_size[0] + 8, camera.image_size[1]],
    }


__all__ = [
    "animation_frames",
    "draw_contour",
    "keyframe_meshes",
    "output_camera",
    "over_background",
    "overlay_sheet",
    "png_bytes",
    "preview",
    "render_animation",
    "silhouettes",
    "write_animation",
]
