"""The keyframe file, `hairfit.keyframes/2` (`architecture.md`, "The keyframe file").

JSON, validated on load against `keyframes.schema.json` (JSON Schema, the contract other
tools read) and the checks a schema cannot state (ratios summing to 1, lists as long as
the topology says, sorted keyframes, unique names). An invalid file is refused with the
field's path and the reason; a file written by `save_keyframes` reads back to the same
values and writes out byte-identical. Version 1 files (no `kind`, no `head`) still load.

`Keyframe`, `Bundle` and `KeyframeFile` are the one record of each concept in `fit`: the
solver's results, the file, the preview and the export all use them. The model's `Pose`
and `Shape` are made from them at the model's boundary (`Keyframe.pose`, `Bundle.shape`).
"""

from __future__ import annotations

import functools
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import jsonschema
import jsonschema.exceptions
import numpy as np

from fit.errors import HairfitError
from fit.io.atomic import atomic_write_text
from model import Pose, Shape, Topology

FORMAT = "hairfit.keyframes/2"
"""The version this hairfit writes."""
READS = ("hairfit.keyframes/1", FORMAT)
"""The versions this hairfit reads."""
RATIO_SUM_TOLERANCE = 1e-6
KINDS = ("lock", "cap")
"""A bundle is a lock of hair, or the scalp cap behind the locks."""


@functools.cache
def schema() -> dict:
    """The keyframe file's JSON Schema (`fit/io/keyframes.schema.json`)."""
    text = resources.files("fit.io").joinpath("keyframes.schema.json").read_text("utf-8")
    return json.loads(text)


# ---------------------------------------------------------------- runtime records


@dataclass(frozen=True)
class Camera:
    """The keyframe file's camera; the preview, the export and the fit all view through it.

    Attributes:
        type: `"orthographic"` or `"perspective"`.
        image_size: `(W, H)` in pixels.
        matrix: `(3, 4)` float, homogeneous world point → pixel (see the module docstring).
    """

    type: str
    image_size: tuple[int, int]
    matrix: np.ndarray

    def __post_init__(self):
        if self.type not in ("orthographic", "perspective"):
            raise ValueError(
                f"camera type must be 'orthographic' or 'perspective', got {self.type!r}"
            )
        w, h = (int(v) for v in self.image_size)
        if w < 1 or h < 1:
            raise ValueError(f"camera image_size must be positive, got {self.image_size!r}")
        m = np.asarray(self.matrix, dtype=np.float64)
        if m.shape != (3, 4) or not np.all(np.isfinite(m)):
            raise ValueError(f"camera matrix must be a finite 3×4 array, got shape {m.shape}")
        object.__setattr__(self, "image_size", (w, h))
        object.__setattr__(self, "matrix", m)

    @classmethod
    def orthographic(
        cls, scale: float, origin_px: tuple[float, float], image_size: tuple[int, int]
    ) -> Camera:
        """Orthographic camera looking down −z: world `(x, y)` → pixel `origin + scale (x, −y)`."""
        ox, oy = origin_px
        matrix = np.array([[scale, 0, 0, ox], [0, -scale, 0, oy], [0, 0, -1, 0]], np.float64)
        return cls("orthographic", (int(image_size[0]), int(image_size[1])), matrix)

    @classmethod
    def from_any(cls, camera) -> Camera:
        """A `Camera` from anything with `.type`, `.image_size` and `.matrix`."""
        if isinstance(camera, cls):
            return camera
        return cls(camera.type, tuple(camera.image_size), np.asarray(camera.matrix))

    def scaled(self, factor: float) -> Camera:
        """The same view at `factor` times the resolution (pixel rows of the matrix scaled)."""
        m = self.matrix.copy()
        m[:2] *= factor  # for perspective too: px = row0·X / row2·X scales with row 0
        w, h = self.image_size
        return Camera(self.type, (max(1, round(w * factor)), max(1, round(h * factor))), m)

    def orbited(self, angle: float, pivot: Sequence[float]) -> Camera:
        """The camera turned by `angle` radians about the world's y axis through `pivot`.

        Turning the camera by `angle` is turning the world by `-angle` in front of it.
        """
        c, s = np.cos(-angle), np.sin(-angle)
        rotate = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])
        to_pivot = np.eye(4)
        to_pivot[:3, 3] = -np.asarray(pivot, dtype=np.float64)
        back = np.eye(4)
        back[:3, 3] = np.asarray(pivot, dtype=np.float64)
        return Camera(self.type, self.image_size, self.matrix @ back @ rotate @ to_pivot)

    def depths(self, points: np.ndarray) -> np.ndarray:
        """`matrix[2] · X` for world points `(n, 3)`: the depth (orthographic) or `w`
        (perspective)."""
        return points @ self.matrix[2, :3] + self.matrix[2, 3]

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates `(n, 2)` of world points `(n, 3)`."""
        h = points @ self.matrix[:, :3].T + self.matrix[:, 3]
        if self.type == "perspective":
            return h[:, :2] / h[:, 2:3]
        return h[:, :2]

    def axes(self) -> np.ndarray:
        """World directions `(3, 3)` of the image's right, up and towards-the-viewer axes."""
        m = self.matrix[:, :3]
        forward = m[2] / np.linalg.norm(m[2])
        right = m[0] - (m[0] @ forward) * forward
        right /= np.linalg.norm(right)
        down = m[1] - (m[1] @ forward) * forward - (m[1] @ right) * right
        down /= np.linalg.norm(down)
        return np.stack([right, -down, -forward])


@dataclass(frozen=True)
class Keyframe:
    """One keyframe as stored (float64 NumPy, so a file round-trips exactly).

    Shapes: `control_points`, `sub_axes` `(c, 3)`; `ratios` `(q,)`; `child_offsets`
    `(q, c, 3)`; `frame`, `u`, `beta` floats. `pose()` gives the model's `Pose`.
    """

    frame: float
    control_points: np.ndarray
    sub_axes: np.ndarray
    u: float
    ratios: np.ndarray
    beta: float
    child_offsets: np.ndarray

    def pose(self) -> Pose:
        """The model's `Pose` (JAX's default float dtype)."""
        return Pose(
            np.asarray(self.control_points, np.float32),
            np.asarray(self.sub_axes, np.float32),
            np.float32(self.u),
            np.asarray(self.ratios, np.float32),
            np.float32(self.beta),
            np.asarray(self.child_offsets, np.float32),
        )

    def as_stored(self, frame: float | None = None) -> Keyframe:
        """This keyframe as a file holds it (at `frame`, else its own): `u` clipped to
        [0, 1] and the ratios summing to 1, where a solver's iterate stepped past them."""
        return Keyframe(
            float(self.frame if frame is None else frame), self.control_points, self.sub_axes,
            float(np.clip(self.u, 0.0, 1.0)), self.ratios / self.ratios.sum(), self.beta,
            self.child_offsets,
        )  # fmt: skip

    @classmethod
    def from_pose(cls, frame: float, pose: Pose) -> Keyframe:
        return cls(
            float(frame),
            np.asarray(pose.control_points, np.float64),
            np.asarray(pose.sub_axes, np.float64),
            float(pose.u),
            np.asarray(pose.ratios, np.float64),
            float(pose.beta),
            np.asarray(pose.child_offsets, np.float64),
        )


@dataclass(frozen=True, eq=False)  # hashed by identity: evaluation caches key on it
class Bundle:
    """One bundle of the file: topology, section `a, b`, taper `peak, exponent`, keyframes,
    and its `kind` (`"lock"` or `"cap"`)."""

    name: str
    topology: Topology
    a: float
    b: float
    peak: float
    exponent: float
    keyframes: list[Keyframe]
    kind: str = "lock"

    def shape(self) -> Shape:
        """The model's `Shape` (JAX's default float dtype)."""
        return Shape(
            np.float32(self.a), np.float32(self.b), np.float32(self.peak), np.float32(self.exponent)
        )


@dataclass(frozen=True)
class Head:
    """The head as an ellipsoid: `center` `(3,)` and semi-axes `radii` `(3,)`, world units."""

    center: tuple[float, float, float]
    radii: tuple[float, float, float]


@dataclass(frozen=True)
class KeyframeFile:
    """A whole file: frame rate, camera, bundles, and the head where a hairstyle has one."""

    fps: float
    camera: Camera
    bundles: list[Bundle] = field(default_factory=list)
    head: Head | None = None

    @property
    def frames(self) -> list[float]:
        """All keyframe times over all bundles, sorted, without repeats."""
        return sorted({k.frame for b in self.bundles for k in b.keyframes})


def _where(path) -> str:
    return ".".join(str(p) for p in path) or "(top level)"


def _non_finite(data, path=()):
    """The path of the first non-finite number in decoded JSON, or None."""
    if isinstance(data, float) and not math.isfinite(data):
        return path, data
    items = (
        data.items()
        if isinstance(data, dict)
        else enumerate(data)
        if isinstance(data, list)
        else ()
    )
    for key, value in items:
        found = _non_finite(value, (*path, key))
        if found:
            return found
    return None


def _schema_problem(data) -> str | None:
    found = _non_finite(data)
    if found:
        return f"{_where(found[0])}: must be a finite number, got {found[1]}"
    validator = jsonschema.Draft202012Validator(schema())
    errors = list(validator.iter_errors(data))
    if not errors:
        return None
    error = jsonschema.exceptions.best_match(errors)
    more = f" (and {len(errors) - 1} more problems)" if len(errors) > 1 else ""
    return f"{_where(error.absolute_path)}: {error.message}{more}"


def _bundle_problem(b: dict, i: int) -> str | None:
    c, q = b["topology"]["control_points"], b["topology"]["children"]
    frames = [k["frame"] for k in b["keyframes"]]
    if frames != sorted(frames):
        return f"bundles.{i}: keyframes must be sorted by frame, got frames {frames}"
    for j, k in enumerate(b["keyframes"]):
        where = f"bundles.{i}.keyframes.{j}"
        total = math.fsum(k["ratios"])
        if abs(total - 1.0) > RATIO_SUM_TOLERANCE:
            return f"{where}: ratios must sum to 1 (within {RATIO_SUM_TOLERANCE}), got {total!r}"
        if len(k["control_points"]) != c:
            return f"{where}.control_points: {len(k['control_points'])} points, topology.control_points is {c}"
        if len(k["sub_axes"]) != c:
            return f"{where}.sub_axes: {len(k['sub_axes'])} vectors, topology.control_points is {c}"
        if len(k["ratios"]) != q:
            return f"{where}.ratios: {len(k['ratios'])} ratios, topology.children is {q}"
        offsets = k["child_offsets"]
        if len(offsets) != q or any(len(o) != c for o in offsets):
            return f"{where}.child_offsets: must be {q} lists of {c} offsets (children × control_points)"
    return None


def problem(data: object) -> str | None:
    """Why decoded JSON is not a valid keyframe file (`"path: reason"`), or None."""
    found = _schema_problem(data)
    if found:
        return found
    names = [b["name"] for b in data["bundles"]]  # type: ignore[index]
    for i, b in enumerate(data["bundles"]):  # type: ignore[index]
        found = _bundle_problem(b, i)
        if found:
            return found
        if names.index(b["name"]) != i:
            return f"bundles.{i}.name: {b['name']!r} is the name of bundle {names.index(b['name'])} too; names must be unique"
    return None


def parse_keyframes(data: object, source: str = "<keyframes>") -> KeyframeFile:
    """Validate a decoded JSON object and turn it into a `KeyframeFile`."""
    if isinstance(data, dict) and "format" in data and data["format"] not in READS:
        raise HairfitError(
            f"{source}: unknown format version {data['format']!r} "
            f"(this hairfit reads {', '.join(READS)})"
        )
    found = problem(data)
    if found:
        raise HairfitError(f"{source}: invalid keyframe file: {found}")
    return _from_json(data)  # type: ignore[arg-type]


def load_keyframes(path: str | os.PathLike) -> KeyframeFile:
    """Read and validate a keyframe file; any problem is a `HairfitError` naming the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise HairfitError(f"{path}: no such keyframe file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise HairfitError(f"{path}: cannot read keyframe file ({error})") from None
    try:
        data = json.loads(text, parse_constant=_refuse_constant)
    except json.JSONDecodeError as error:
        raise HairfitError(f"{path}: not valid JSON (line {error.lineno}: {error.msg})") from None
    except ValueError as error:
        raise HairfitError(f"{path}: invalid keyframe file: {error}") from None
    return parse_keyframes(data, str(path))


def _refuse_constant(name: str):
    raise ValueError(f"non-finite number {name} is not allowed")


def _array(x) -> np.ndarray:
    return np.asarray(x, np.float64)


def _from_json(m: dict) -> KeyframeFile:
    cam = m["camera"]
    camera = Camera(cam["type"], tuple(cam["image_size"]), _array(cam["matrix"]))
    bundles = []
    for b in m["bundles"]:
        t, taper = b["topology"], b["taper"]
        topology = Topology.for_taper(
            taper["peak"],
            taper["exponent"],
            sides=t["sides"],
            rings=t["rings"],
            child_rings=t["child_rings"],
            children=t["children"],
            control_points=t["control_points"],
        )
        keyframes = [
            Keyframe(
                float(k["frame"]),
                _array(k["control_points"]),
                _array(k["sub_axes"]),
                float(k["u"]),
                _array(k["ratios"]),
                float(k["beta"]),
                _array(k["child_offsets"]),
            )
            for k in b["keyframes"]
        ]
        section = b["section"]
        bundles.append(
            Bundle(
                b["name"],
                topology,
                float(section["a"]),
                float(section["b"]),
                float(taper["peak"]),
                float(taper["exponent"]),
                keyframes,
                b.get("kind", "lock"),
            )
        )
    head = m.get("head")
    if head is not None:
        x, y, z = (float(v) for v in head["center"])
        a, b, c = (float(v) for v in head["radii"])
        head = Head((x, y, z), (a, b, c))
    return KeyframeFile(float(m["fps"]), camera, bundles, head)


def _floats(x) -> list:
    return np.asarray(x, np.float64).tolist()


def to_json_object(kf: KeyframeFile) -> dict:
    """The JSON object of `kf` (the inverse of `parse_keyframes`)."""
    obj = {
        "format": FORMAT,
        "fps": kf.fps,
        "camera": {
            "type": kf.camera.type,
            "image_size": [int(v) for v in kf.camera.image_size],
            "matrix": _floats(kf.camera.matrix),
        },
    }
    if kf.head is not None:
        obj["head"] = {"center": _floats(kf.head.center), "radii": _floats(kf.head.radii)}
    obj["bundles"] = [
        {
            "name": b.name,
            "kind": b.kind,
            "topology": {
                "sides": b.topology.sides,
                "rings": b.topology.rings,
                "child_rings": b.topology.child_rings,
                "control_points": b.topology.control_points,
                "children": b.topology.children,
            },
            "section": {"a": float(b.a), "b": float(b.b)},
            "taper": {"peak": float(b.peak), "exponent": float(b.exponent)},
            "keyframes": [
                {
                    "frame": float(k.frame),
                    "control_points": _floats(k.control_points),
                    "sub_axes": _floats(k.sub_axes),
                    "u": float(k.u),
                    "ratios": _floats(k.ratios),
                    "beta": float(k.beta),
                    "child_offsets": _floats(k.child_offsets),
                }
                for k in b.keyframes
            ],
        }
        for b in kf.bundles
    ]
    return obj


def save_keyframes(path: str | os.PathLike, kf: KeyframeFile) -> Path:
    """Write `kf` atomically as a validated keyframe file."""
    obj = to_json_object(kf)
    found = problem(obj)
    if found:  # never write a file we would refuse to read
        raise ValueError(f"refusing to write an invalid keyframe file: {found}")
    return atomic_write_text(path, json.dumps(obj, indent=1) + "\n")
