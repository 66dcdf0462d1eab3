"""The studio's work on disk: frames, face click, segmentation edits, keyframes (architecture.md, "The studio").

Everything the page changes goes through a `StudioSession`, which keeps it in two files
beside each other under the folder the studio was started in: the keyframe file (written
atomically after every fitted frame and every hand edit) and `<name>.studio.json` (the
frames, the face click and the segmentation edits, replayed on a fresh segmentation when
the studio is opened again). No path outside that folder is read or written.
"""

from __future__ import annotations

import dataclasses
import io
import json
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fit.errors import HairfitError
from fit.io.atomic import atomic_write_bytes, atomic_write_json
from fit.io.keyframes import Keyframe, KeyframeFile, load_keyframes, save_keyframes

STATE_FORMAT = "hairfit.studio/1"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".webp", ".bmp", ".tif", ".tiff")
MAX_UPLOAD_BYTES = 64 << 20


class Cancelled(Exception):
    """Raised inside a fit when the page pressed cancel."""


def _ratios_with(ratios: np.ndarray, j: int, value: float) -> np.ndarray:
    """`ratios` with child `j` set to `value`, the others scaled to keep the sum 1."""
    r = np.asarray(ratios, np.float64).copy()
    q = len(r)
    if not 0 <= j < q:
        raise HairfitError(f"child {j + 1} does not exist (the bundle has {q})")
    if q == 1:
        return np.ones(1)
    value = float(np.clip(value, 0.02, 0.98))
    rest = r.sum() - r[j]
    r = r * ((1.0 - value) / rest) if rest > 0 else np.full(q, (1.0 - value) / (q - 1))
    r[j] = value
    return r / r.sum()


class StudioSession:
    """The frames, edits and keyframes of one studio, kept under `root`.

    Args:
        root: the folder the studio reads and writes in (nothing outside it).
        frames: drawn frames (paths, relative to `root` or inside it), in sequence order.
        out: the keyframe file, relative to `root` (default `hairstyle.json`).
    """

    def __init__(self, root, frames=(), out="hairstyle.json"):
        self.root = Path(root).resolve()
        self.out = self.inside(out)
        self.state_path = self.out.with_name(self.out.stem + ".studio.json")
        self.frames: list[Path] = []
        self.face: tuple[float, float] | None = None
        self.edits: dict[int, list[dict]] = {}
        self.keyframes: KeyframeFile | None = None
        self.lock_of_label: dict[int, dict[int, str]] = {}
        self._images: dict[Path, np.ndarray] = {}
        self._segmented: dict[int, object] = {}
        self.lock = threading.RLock()
        self._resume()
        for f in frames:
            self.add_frame(f)
        if self.out.exists():
            self.keyframes = load_keyframes(self.out)

    # ------------------------------------------------------------------ paths

    def inside(self, path) -> Path:
        """`path` (relative to the root, or absolute) resolved, refused outside the root."""
        p = Path(path)
        p = (p if p.is_absolute() else self.root / p).resolve()
        if p != self.root and self.root not in p.parents:
            raise HairfitError(f"{path}: outside the studio's folder {self.root} (refused)")
        return p

    def relative(self, path: Path) -> str:
        return str(path.relative_to(self.root))

    # ------------------------------------------------------------------ state file

    def _resume(self) -> None:
        if not self.state_path.exists():
            return
        try:
            state = json.loads(self.state_path.read_text())
            if state.get("format") != STATE_FORMAT:
                raise ValueError(f"format {state.get('format')!r}, expected {STATE_FORMAT!r}")
            frames = [self.inside(f) for f in state["frames"]]
            face = state.get("face")
            edits = {int(k): list(v) for k, v in state.get("edits", {}).items()}
        except (ValueError, KeyError, TypeError, OSError) as e:
            raise HairfitError(f"{self.state_path}: not a studio state file ({e})") from None
        self.frames = [f for f in frames if f.exists()]
        self.face = None if face is None else (float(face[0]), float(face[1]))
        self.edits = edits

    def save_state(self) -> None:
        atomic_write_json(
            self.state_path,
            {
                "format": STATE_FORMAT,
                "frames": [self.relative(f) for f in self.frames],
                "face": None if self.face is None else list(self.face),
                "edits": {str(k): v for k, v in sorted(self.edits.items()) if v},
                "keyframes": self.relative(self.out),
            },
        )

    # ------------------------------------------------------------------ frames

    def add_frame(self, path) -> int:
        """Add a frame (checked readable now); returns its index."""
        p = self.inside(path)
        with self.lock:
            if p in self.frames:
                return self.frames.index(p)
            self.image_of(p)
            self.frames.append(p)
            self.save_state()
            return len(self.frames) - 1

    def upload(self, name: str, content: bytes) -> int:
        """Save an uploaded frame under `uploads/` (refused unless it decodes as an image)."""
        from fit.extraction.frame import load_frame

        safe = Path(name).name
        if not safe or Path(safe).suffix.lower() not in IMAGE_SUFFIXES:
            raise HairfitError(
                f"upload {name!r}: not a frame (expected one of {', '.join(IMAGE_SUFFIXES)})"
            )
        if len(content) > MAX_UPLOAD_BYTES:
            raise HairfitError(f"upload {name!r}: {len(content)} bytes, over the 64 MiB limit")
        try:
            from PIL import Image

            with Image.open(io.BytesIO(content)) as im:
                im.verify()
        except Exception as e:
            why = str(e).split(" <")[0].split(" (")[0] or type(e).__name__
            raise HairfitError(f"upload {name!r}: not a readable image ({why})") from None
        path = self.inside(Path("uploads") / safe)
        atomic_write_bytes(path, content)
        try:
            load_frame(path)
        except HairfitError:
            path.unlink(missing_ok=True)
            raise
        return self.add_frame(path)

    def image_of(self, path: Path) -> np.ndarray:
        """The frame as RGB on white (decoded once)."""
        from fit.extraction.frame import load_frame

        if path not in self._images:
            self._images[path] = load_frame(path).rgb
        return self._images[path]

    def image(self, k: int) -> np.ndarray:
        return self.image_of(self.frame_path(k))

    def frame_path(self, k: int) -> Path:
        if not 0 <= k < len(self.frames):
            raise HairfitError(f"there is no frame {k} (the studio has {len(self.frames)})")
        return self.frames[k]

    # ------------------------------------------------------------------ segmentation

    def set_face(self, x: float, y: float, k: int = 0):
        """Set the face click (on frame `k`'s pixels) and segment frame `k` with it."""
        from fit.extraction.segment import segment_hairstyle

        with self.lock:
            hs = segment_hairstyle(self.frame_path(k), face=(float(x), float(y)))
            self.face = (float(x), float(y))
            self._segmented = {}
            self.save_state()
        return self._edited(k, hs)

    def segmentation(self, k: int):
        """Frame `k` segmented with the face click, the saved edits applied. From the file,
        as `hairfit segment` does: its transparency tells a figure's surroundings from
        paper, and its name goes into the messages."""
        from fit.extraction.segment import segment_hairstyle

        with self.lock:
            if k not in self._segmented:
                self._segmented[k] = self._edited(
                    k, segment_hairstyle(self.frame_path(k), self.face)
                )
            return self._segmented[k]

    def _edited(self, k, hs):
        from fit.extraction.edit import apply_edits

        hs = apply_edits(hs, self.edits.get(k, []))
        self._segmented[k] = hs
        return hs

    def edit(self, k: int, edit: dict):
        """Apply one segmentation edit to frame `k` (checked first), keep it, return the result."""
        from fit.extraction.edit import apply_edit

        with self.lock:
            hs = apply_edit(self.segmentation(k), edit)
            self.edits.setdefault(k, []).append(dict(edit))
            self._segmented[k] = hs
            self.save_state()
            return hs

    def undo_edit(self, k: int):
        with self.lock:
            if not self.edits.get(k):
                raise HairfitError(f"frame {k} has no edit to undo")
            self.edits[k].pop()
            self._segmented.pop(k, None)
            self.save_state()
            return self.segmentation(k)

    # ------------------------------------------------------------------ fitting

    def fit(
        self,
        first: int,
        last: int,
        *,
        settings=None,
        cancel: threading.Event | None = None,
        on_lock: Callable[[int, int, int, float], None] | None = None,
        on_frame: Callable | None = None,
    ):
        """Fit frames `first..last` (inclusive), keeping the keyframes before `first`.

        Frames from `first` on are refitted (their keyframes dropped first); the tracking
        carries on from frame `first − 1`. `cancel` set stops between two bundles: the
        frames already finished stay in the file.
        """
        from fit.solving.hairstyle import fit_hairstyle

        if not self.frames:
            raise HairfitError("no frames: add a drawn frame first")
        last = min(int(last), len(self.frames) - 1)
        have = len(self.keyframes.frames) if self.keyframes else 0
        first = max(0, min(int(first), have))
        self._truncate(first)
        # fit_hairstyle resumes after the frames kept: only those after are segmented.
        segments = [None] * first + [self.segmentation(k) for k in range(first, last + 1)]

        def lock_done(k, j, n, loss):
            if on_lock is not None:
                on_lock(k, j, n, loss)
            if cancel is not None and cancel.is_set():
                raise Cancelled

        def frame_done(report):
            self.keyframes = load_keyframes(self.out)
            self.lock_of_label[int(report.keyframe)] = {
                int(row["label"]): row["name"] for row in report.locks
            }
            if on_frame is not None:
                on_frame(report)

        try:
            result = fit_hairstyle(
                [self.frame_path(k) for k in range(last + 1)],
                face=self.face,
                segment=segments,
                settings=settings,
                out=self.out,
                resume=True,
                on_progress=frame_done,
                on_lock=lock_done,
            )
        except Cancelled:
            self.keyframes = load_keyframes(self.out) if self.out.exists() else None
            return None
        self.keyframes = result.keyframes
        return result

    def _truncate(self, first: int) -> None:
        """Drop the keyframes at frames ≥ `first` (and bundles left with none)."""
        kf = self.keyframes
        if kf is None:
            return
        if first == 0:
            self.out.unlink(missing_ok=True)
            self.keyframes = None
            return
        bundles = []
        for b in kf.bundles:
            kept = [k for k in b.keyframes if k.frame < first]
            if kept:
                bundles.append(dataclasses.replace(b, keyframes=kept))
        self.keyframes = dataclasses.replace(kf, bundles=bundles)
        save_keyframes(self.out, self.keyframes)

    # ------------------------------------------------------------------ hand edits

    def keyframe(self, name: str, frame: float) -> Keyframe:
        b = self.bundle(name)
        for k in b.keyframes:
            if k.frame == float(frame):
                return k
        raise HairfitError(f"bundle {name!r} has no keyframe at frame {frame:g}: fit it first")

    def bundle(self, name: str):
        if self.keyframes is None:
            raise HairfitError("nothing fitted yet: press fit first")
        for b in self.keyframes.bundles:
            if b.name == name:
                return b
        raise HairfitError(f"there is no bundle {name!r}")

    def set_parameter(self, name: str, frame: float, parameter: str, value, index: int = 0):
        """Edit one of the thesis' parameters of bundle `name`'s keyframe at `frame`:
        `"u"`, `"beta"`, `"ratio"` (child `index`, the others rescaled to sum 1) or
        `"control_point"` (point `index`, `value` an `(x, y, z)`). Saved atomically.
        Returns the new keyframe."""
        with self.lock:
            b = self.bundle(name)
            old = self.keyframe(name, frame)
            if parameter == "u":
                new = dataclasses.replace(old, u=float(np.clip(value, 0.0, 1.0)))
            elif parameter == "beta":
                new = dataclasses.replace(old, beta=float(np.clip(value, -np.pi, np.pi)))
            elif parameter == "ratio":
                new = dataclasses.replace(old, ratios=_ratios_with(old.ratios, int(index), value))
            elif parameter == "control_point":
                cp = np.asarray(old.control_points, np.float64).copy()
                if not 0 <= int(index) < len(cp):
                    raise HairfitError(f"control point {index} does not exist ({len(cp)})")
                xyz = np.asarray(value, np.float64).reshape(3)
                if not np.all(np.isfinite(xyz)):
                    raise HairfitError(f"control point {index}: not finite {value!r}")
                cp[int(index)] = xyz
                new = dataclasses.replace(old, control_points=cp)
            else:
                raise HairfitError(
                    f"unknown parameter {parameter!r} (u, beta, ratio, control_point)"
                )
            kfs = [new if k is old else k for k in b.keyframes]
            nb = dataclasses.replace(b, keyframes=kfs)
            kf = self.keyframes
            assert kf is not None
            self.keyframes = dataclasses.replace(
                kf, bundles=[nb if x is b else x for x in kf.bundles]
            )
            save_keyframes(self.out, self.keyframes)
            return nb, new

    # ------------------------------------------------------------------ export

    def export(self, kind: str, frame: int = 0) -> list[Path]:
        """Write `export/` files: `"json"` (the keyframes), `"glb"`, `"obj"` (one per
        keyframe, zipped too), `"sheet"` (the overlay sheet of `frame`) or `"turntable"`
        (a GIF of the animation turning round the head)."""
        from fit.io.export import export_glb, export_obj

        if self.keyframes is None:
            raise HairfitError("nothing fitted yet: press fit first")
        folder = self.inside("export")
        stem = self.out.stem
        if kind == "json":
            return [save_keyframes(folder / f"{stem}.json", self.keyframes)]
        if kind == "glb":
            return [Path(export_glb(self.keyframes, folder / f"{stem}.glb"))]
        if kind == "obj":
            import zipfile

            files = list(export_obj(self.keyframes, folder / f"{stem}_obj"))
            buf = io.BytesIO()
            with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
                for f in files:
                    z.write(f, f.name)
            return [atomic_write_bytes(folder / f"{stem}_obj.zip", buf.getvalue()), *files]
        if kind == "sheet":
            from fit.rendering.preview import png_bytes
            from fit.solving.hairstyle import lock_colour_sheet

            frames = self.keyframes.frames
            at = min(frames, key=lambda f: abs(f - frame))
            sheet = lock_colour_sheet(self.keyframes, self.image(int(at)), at)
            return [
                atomic_write_bytes(folder / f"{stem}_sheet_{int(at):03d}.png", png_bytes(sheet))
            ]
        if kind == "turntable":
            from fit.api import preview

            gif = folder / f"{stem}_turntable.gif"
            preview(self.out, out=gif, turntable=True, size=320)
            return [gif]
        raise HairfitError(f"unknown export {kind!r} (json, glb, obj, sheet or turntable)")
