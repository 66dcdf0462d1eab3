"""The keyframe file, `hairfit.keyframes/1` (`architecture.md`, "The keyframe file").

JSON, validated on load with pydantic: an invalid file is refused with the field's path
and the reason; a file written by `save_keyframes` reads back to the same values and
writes out byte-identical. Field names and meanings are a contract other tools read.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from fit.errors import HairfitError
from fit.io.atomic import atomic_write_text
from model import Pose, Shape, Topology

FORMAT = "hairfit.keyframes/1"
RATIO_SUM_TOLERANCE = 1e-6

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class CameraModel(_Strict):
    type: Literal["orthographic", "perspective"]
    image_size: Annotated[
        list[Annotated[int, Field(ge=1, le=8192)]], Field(min_length=2, max_length=2)
    ]
    matrix: Annotated[
        list[Annotated[list[float], Field(min_length=4, max_length=4)]],
        Field(min_length=3, max_length=3),
    ]


class TopologyModel(_Strict):
    sides: int = Field(ge=4, description="vertices per ring, even")
    rings: int = Field(ge=1)
    child_rings: int = Field(ge=1)
    control_points: int = Field(ge=4)
    children: int = Field(ge=1)

    @model_validator(mode="after")
    def _even_sides(self):
        if self.sides % 2:
            raise ValueError(f"sides must be even, got {self.sides}")
        return self


class SectionModel(_Strict):
    a: float = Field(gt=0)
    b: float = Field(gt=0)


class TaperModel(_Strict):
    peak: float = Field(ge=0, le=1)
    exponent: float = Field(ge=0)


class KeyframeModel(_Strict):
    frame: float
    control_points: list[Vec3]
    sub_axes: list[Vec3]
    u: float = Field(ge=0, le=1)
    ratios: list[Annotated[float, Field(gt=0)]] = Field(min_length=1)
    beta: float
    child_offsets: list[list[Vec3]]

    @model_validator(mode="after")
    def _ratios_sum_to_one(self):
        total = math.fsum(self.ratios)
        if abs(total - 1.0) > RATIO_SUM_TOLERANCE:
            raise ValueError(f"ratios must sum to 1 (within {RATIO_SUM_TOLERANCE}), got {total!r}")
        return self


class BundleModel(_Strict):
    name: str
    topology: TopologyModel
    section: SectionModel
    taper: TaperModel
    keyframes: list[KeyframeModel] = Field(min_length=1)

    @model_validator(mode="after")
    def _lengths_match_topology(self):
        c, q = self.topology.control_points, self.topology.children
        frames = [k.frame for k in self.keyframes]
        if frames != sorted(frames):
            raise ValueError(f"keyframes must be sorted by frame, got frames {frames}")
        for i, k in enumerate(self.keyframes):
            where = f"keyframes.{i}"
            if len(k.control_points) != c:
                raise ValueError(
                    f"{where}.control_points: {len(k.control_points)} points, topology.control_points is {c}"
                )
            if len(k.sub_axes) != c:
                raise ValueError(
                    f"{where}.sub_axes: {len(k.sub_axes)} vectors, topology.control_points is {c}"
                )
            if len(k.ratios) != q:
                raise ValueError(
                    f"{where}.ratios: {len(k.ratios)} ratios, topology.children is {q}"
                )
            if len(k.child_offsets) != q or any(len(o) != c for o in k.child_offsets):
                raise ValueError(
                    f"{where}.child_offsets: must be {q} lists of {c} offsets (children × control_points)"
                )
        return self


class KeyframeFileModel(_Strict):
    format: Literal["hairfit.keyframes/1"]
    fps: float = Field(gt=0)
    camera: CameraModel
    bundles: list[BundleModel] = Field(min_length=1)


# ---------------------------------------------------------------- runtime records


@dataclass(frozen=True)
class Camera:
    """The file's camera: `type`, `image_size` (width, height) and the 3×4 pixel `matrix`."""

    type: str
    image_size: tuple[int, int]
    matrix: np.ndarray  # (3, 4) float64

    @classmethod
    def orthographic(
        cls, scale: float, origin_px: tuple[float, float], image_size: tuple[int, int]
    ) -> Camera:
        """Orthographic camera looking down −z: world `(x, y)` → pixel `origin + scale (x, −y)`."""
        ox, oy = origin_px
        matrix = np.array([[scale, 0, 0, ox], [0, -scale, 0, oy], [0, 0, -1, 0]], np.float64)
        return cls("orthographic", (int(image_size[0]), int(image_size[1])), matrix)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixels `(N, 2)` of world points `(N, 3)` (NumPy; the model has a JAX twin)."""
        homogeneous = np.concatenate([points, np.ones((len(points), 1))], axis=1) @ self.matrix.T
        if self.type == "perspective":
            return homogeneous[:, :2] / homogeneous[:, 2:3]
        return homogeneous[:, :2]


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
class BundleTrack:
    """One bundle of the file: topology, section `a, b`, taper `peak, exponent`, keyframes."""

    name: str
    topology: Topology
    a: float
    b: float
    peak: float
    exponent: float
    keyframes: list[Keyframe]

    def shape(self) -> Shape:
        """The model's `Shape` (JAX's default float dtype)."""
        return Shape(
            np.float32(self.a), np.float32(self.b), np.float32(self.peak), np.float32(self.exponent)
        )


@dataclass(frozen=True)
class KeyframeFile:
    fps: float
    camera: Camera
    bundles: list[BundleTrack] = field(default_factory=list)

    @property
    def frames(self) -> list[float]:
        """All keyframe times over all bundles, sorted, without repeats."""
        return sorted({k.frame for b in self.bundles for k in b.keyframes})


def _parse_error(path: str, error: ValidationError) -> HairfitError:
    first = error.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "(top level)"
    message = first["msg"].removeprefix("Value error, ")
    more = f" (and {error.error_count() - 1} more problems)" if error.error_count() > 1 else ""
    return HairfitError(f"{path}: invalid keyframe file: {where}: {message}{more}")


def parse_keyframes(data: object, source: str = "<keyframes>") -> KeyframeFile:
    """Validate a decoded JSON object and turn it into a `KeyframeFile`."""
    if isinstance(data, dict) and "format" in data and data["format"] != FORMAT:
        raise HairfitError(
            f"{source}: unknown format version {data['format']!r} (this hairfit reads {FORMAT})"
        )
    try:
        checked = KeyframeFileModel.model_validate(data)
    except ValidationError as error:
        raise _parse_error(source, error) from None
    return _from_model(checked)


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


def _from_model(m: KeyframeFileModel) -> KeyframeFile:
    camera = Camera(
        m.camera.type, tuple(m.camera.image_size), np.asarray(m.camera.matrix, np.float64)
    )
    bundles = []
    for b in m.bundles:
        topology = Topology.for_taper(
            b.taper.peak,
            b.taper.exponent,
            sides=b.topology.sides,
            rings=b.topology.rings,
            child_rings=b.topology.child_rings,
            children=b.topology.children,
            control_points=b.topology.control_points,
        )
        keyframes = [
            Keyframe(
                k.frame,
                np.asarray(k.control_points, np.float64),
                np.asarray(k.sub_axes, np.float64),
                k.u,
                np.asarray(k.ratios, np.float64),
                k.beta,
                np.asarray(k.child_offsets, np.float64),
            )
            for k in b.keyframes
        ]
        bundles.append(
            BundleTrack(
                b.name,
                topology,
                b.section.a,
                b.section.b,
                b.taper.peak,
                b.taper.exponent,
                keyframes,
            )
        )
    return KeyframeFile(m.fps, camera, bundles)


def _floats(x) -> list:
    return np.asarray(x, np.float64).tolist()


def to_json_object(kf: KeyframeFile) -> dict:
    """The JSON object of `kf` (the inverse of `parse_keyframes`)."""
    return {
        "format": FORMAT,
        "fps": kf.fps,
        "camera": {
            "type": kf.camera.type,
            "image_size": [int(v) for v in kf.camera.image_size],
            "matrix": _floats(kf.camera.matrix),
        },
        "bundles": [
            {
                "name": b.name,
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
        ],
    }


def save_keyframes(path: str | os.PathLike, kf: KeyframeFile) -> Path:
    """Write `kf` atomically as a validated keyframe file."""
    obj = to_json_object(kf)
    KeyframeFileModel.model_validate(obj)  # never write a file we would refuse to read
    return atomic_write_text(path, json.dumps(obj, indent=1) + "\n")
