"""Cameras: world points to continuous pixel coordinates (architecture.md, "The keyframe file").

The camera is the keyframe file's 3×4 `matrix` acting on homogeneous world points
`X = (x, y, z, 1)`:

- orthographic: pixel `(px, py) = (matrix[0]·X, matrix[1]·X)`, depth `matrix[2]·X`;
- perspective: `px = matrix[0]·X / matrix[2]·X`, `py = matrix[1]·X / matrix[2]·X`, depth
  `matrix[2]·X` (positive in front of the camera).

Pixel coordinates are continuous, origin at the image's top-left corner, y down: the pixel
in row `i`, column `j` covers `[j, j+1) × [i, i+1)`, so its centre is `(j + 0.5, i + 0.5)`.
World space is right-handed and y up, so a camera that keeps "up" up has `−s` in the
matrix's second row. `image_size` is `(width, height)`, as in the file's `"image_size"`.
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from model._types import Points3

CameraKind = Literal["orthographic", "perspective"]

# Keeps the perspective division finite for a point on the camera plane (depth 0); such a
# point has no meaningful pixel, but its gradient must not be NaN (style.md rule 4).
_MIN_DEPTH = 1e-12


def _check_image_size(image_size) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (width, height), got {image_size!r}") from None
    if width < 1 or height < 1 or tuple(image_size) != (width, height):
        raise ValueError(f"image_size must be two positive integers, got {image_size!r}")
    return width, height


def _check_matrix(matrix) -> Float[Array, "3 4"]:
    matrix = jnp.asarray(matrix)
    if matrix.shape != (3, 4):
        raise ValueError(f"camera matrix must have shape (3, 4), got {matrix.shape}")
    if not jnp.issubdtype(matrix.dtype, jnp.floating):
        matrix = matrix.astype(float)
    return matrix


def _bounds(points) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds of `points` (N, 3) or of a bbox given as `(lo, hi)` (2, 3)."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
        raise ValueError(f"points must have shape (N, 3) with N ≥ 1, got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite to frame them")
    return pts.min(axis=0), pts.max(axis=0)


def _check_margin(margin: float) -> float:
    margin = float(margin)
    if not 0.0 <= margin < 0.5:
        raise ValueError(f"margin must be in [0, 0.5), got {margin!r}")
    return margin


class AbstractCamera(eqx.Module):
    """A camera: the 3×4 matrix of the keyframe file and the image it renders to.

    Attributes:
        matrix: `Float[Array, "3 4"]`, homogeneous world point → (pixel, depth).
        image_size: `(width, height)` in pixels; static.
    """

    matrix: Float[Array, "3 4"] = eqx.field(converter=_check_matrix)
    image_size: tuple[int, int] = eqx.field(static=True, converter=_check_image_size)
    kind: ClassVar[CameraKind]

    def project(self, points: Points3) -> tuple[Float[Array, "*batch 2"], Float[Array, "*batch"]]:
        """Pixel coordinates `(px, py)` and depth of world `points` (…, 3)."""
        raise NotImplementedError

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]


def _homogeneous(matrix, points) -> Float[Array, "*batch 3"]:
    points = jnp.asarray(points)
    if points.shape[-1:] != (3,):
        raise ValueError(f"points must have shape (..., 3), got {points.shape}")
    return points @ matrix[:, :3].T + matrix[:, 3]


class OrthographicCamera(AbstractCamera):
    """Parallel projection: `(px, py, depth) = matrix · (x, y, z, 1)`."""

    kind: ClassVar[CameraKind] = "orthographic"

    def project(self, points: Points3) -> tuple[Float[Array, "*batch 2"], Float[Array, "*batch"]]:
        h = _homogeneous(self.matrix, points)
        return h[..., :2], h[..., 2]

    @classmethod
    def fit_to(
        cls, points: ArrayLike, image_size: tuple[int, int], margin: float = 0.25
    ) -> OrthographicCamera:
        """A front view (looking down −z, y up) framing `points` (N, 3) or a bbox `(lo, hi)`.

        The points' x–y extent is scaled uniformly to span the frame less `margin` (a
        fraction of the width and of the height) on every side: `margin = 0.25` makes the
        points fill about the middle half of the frame. Depth is `−z`, so nearer is smaller.
        Not differentiable (framing happens once, outside a fit).
        """
        width, height = _check_image_size(image_size)
        margin = _check_margin(margin)
        lo, hi = _bounds(points)
        centre = (lo + hi) / 2
        extent = np.maximum(hi - lo, 1e-12)
        s = min((1 - 2 * margin) * width / extent[0], (1 - 2 * margin) * height / extent[1])
        matrix = np.array(
            [
                [s, 0.0, 0.0, width / 2 - s * centre[0]],
                [0.0, -s, 0.0, height / 2 + s * centre[1]],
                [0.0, 0.0, -1.0, 0.0],
            ]
        )
        return cls(jnp.asarray(matrix, dtype=float), (width, height))


class PerspectiveCamera(AbstractCamera):
    """Pinhole projection: `(px, py) = (matrix[0]·X, matrix[1]·X) / matrix[2]·X`.

    Points must lie in front of the camera (`depth > 0`); there is no near-plane clipping.
    """

    kind: ClassVar[CameraKind] = "perspective"

    def project(self, points: Points3) -> tuple[Float[Array, "*batch 2"], Float[Array, "*batch"]]:
        h = _homogeneous(self.matrix, points)
        depth = h[..., 2]
        # Sign-keeping clamp away from 0: only points on the camera plane are affected.
        safe = jnp.where(jnp.abs(depth) > _MIN_DEPTH, depth, _MIN_DEPTH)
        return h[..., :2] / safe[..., None], depth

    @classmethod
    def fit_to(
        cls,
        points: ArrayLike,
        image_size: tuple[int, int],
        margin: float = 0.25,
        fov_degrees: float = 30.0,
    ) -> PerspectiveCamera:
        """A front view (on the +z side looking down −z, y up) framing `points` or a bbox.

        `fov_degrees` is the vertical field of view. The camera stands back until the
        bounding sphere of the points fits inside the frame less `margin` on every side, so
        the points fill somewhat less than an orthographic `fit_to` with the same margin.
        """
        width, height = _check_image_size(image_size)
        margin = _check_margin(margin)
        if not 0.0 < float(fov_degrees) < 180.0:
            raise ValueError(f"fov_degrees must be in (0, 180), got {fov_degrees!r}")
        lo, hi = _bounds(points)
        centre = (lo + hi) / 2
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-12)
        f = (height / 2) / math.tan(math.radians(float(fov_degrees)) / 2)
        # The sphere's image has radius ≈ f·r/√(D² − r²): make it fit the smaller
        # half-side.
        half = (1 - 2 * margin) * min(width, height) / 2
        distance = radius * math.sqrt(1 + (f / half) ** 2)
        cx, cy = width / 2, height / 2
        dz = distance + centre[2]  # depth = dz − z
        matrix = np.array(
            [
                [f, 0.0, -cx, -f * centre[0] + cx * dz],
                [0.0, -f, -cy, f * centre[1] + cy * dz],
                [0.0, 0.0, -1.0, dz],
            ]
        )
        return cls(jnp.asarray(matrix, dtype=float), (width, height))


Camera = OrthographicCamera | PerspectiveCamera

_KINDS: dict[str, type[OrthographicCamera] | type[PerspectiveCamera]] = {
    "orthographic": OrthographicCamera,
    "perspective": PerspectiveCamera,
}


def from_matrix(kind: str, matrix: ArrayLike, image_size: tuple[int, int]) -> Camera:
    """The camera of a keyframe file's `"camera"` entry: `type`, `matrix`, `image_size`."""
    if kind not in _KINDS:
        raise ValueError(f"camera kind must be one of {', '.join(_KINDS)}, got {kind!r}")
    return _KINDS[kind](matrix, image_size)


def project(camera: AbstractCamera, points: Points3):
    """Pixel coordinates (…, 2) and depth (…) of world `points` (…, 3) seen by `camera`."""
    return camera.project(points)


__all__ = [
    "AbstractCamera",
    "Camera",
    "CameraKind",
    "OrthographicCamera",
    "PerspectiveCamera",
    "from_matrix",
    "project",
]
