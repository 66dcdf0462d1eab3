"""Headless moderngl toon renderer (architecture.md, "Data flow", fit/preview).

Cel shading, outline and coverage masks, behind `hairfit preview` ("The command line").

Input is generic — triangle meshes `(vertices (V, 3), faces (F, 3))` in world space and a
pixel camera (`architecture.md`, "The keyframe file": a 3×4 matrix from homogeneous world
points to pixels, orthographic or perspective) — so that the renderer does not depend on
the model. Output is NumPy: RGBA `uint8` images `(H, W, 4)` and boolean masks `(H, W)`,
row 0 at the top, pixel `(i, j)` covering `[j, j+1) × [i, i+1)`.

- Cel shading: two or three flat tones chosen by `n · l`, with the light given in camera
  coordinates (right, up, towards the viewer) so that it stays put when the camera orbits.
- Outline: an inverted hull — the back faces drawn again, pushed out along the projected
  vertex normal by a fixed width in pixels (screen space, so the width is the same near and
  far), in the outline colour. It draws the silhouette and the inner contours where one
  part of the lock passes in front of another.
- Antialiasing: multisampling (`msaa` samples, resolved before reading back).
- Coverage masks (`silhouette`): one sample per pixel at its centre, GL's rasterisation
  rules, no outline, no culling — the hard silhouette that `fit.scoring` compares.

The GL context comes from EGL (Mesa's llvmpipe on a CPU, the vendor's driver on a GPU); one
context, its framebuffers and vertex arrays are reused between calls, and vertex buffers are
updated in place, so an animation or a benchmark pays only for the draw and the read-back.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from fit.errors import HairfitError
from fit.io.keyframes import Camera

_INSTALL_HINT = (
    "install libEGL and Mesa's OpenGL drivers (Debian/Ubuntu: apt-get install libegl1 "
    "libgl1-mesa-dri), or run where a GPU driver provides EGL"
)


def clip_matrix(camera: Camera, depth_range: tuple[float, float]) -> np.ndarray:
    """The `(4, 4)` world → GL clip matrix that reproduces `camera`'s pixels.

    NDC `x = 2 px / W − 1` and `y = 2 py / H − 1` (image rows grow with NDC y, so that GL's
    bottom-up read-back comes out top row first — the renderer culls with clockwise front
    faces to match). Depth: `matrix[2] · X` over `depth_range = (near, far)` maps to
    `[−1, 1]`, linearly for orthographic cameras, as `1/w` for perspective ones (`near > 0`).

    Args:
        camera: the pixel camera; for perspective cameras `matrix[2] · X > 0` in front.
        depth_range: `(near, far)` in the units of `matrix[2] · X`, `near < far`.
    """
    w, h = camera.image_size
    m = camera.matrix
    e3 = np.array([0.0, 0.0, 0.0, 1.0])
    near, far = depth_range
    out = np.zeros((4, 4))
    if camera.type == "orthographic":
        out[0] = 2.0 / w * m[0] - e3
        out[1] = 2.0 / h * m[1] - e3
        out[2] = 2.0 / (far - near) * m[2] - (far + near) / (far - near) * e3
        out[3] = e3
    else:
        out[0] = 2.0 / w * m[0] - m[2]
        out[1] = 2.0 / h * m[1] - m[2]
        out[2] = (far + near) / (far - near) * m[2] - 2.0 * far * near / (far - near) * e3
        out[3] = m[2]
    return out


@dataclass(frozen=True)
class ToonStyle:
    """How a toon render looks.

    Attributes:
        colour: the lit tone, linear RGB in `[0, 1]`.
        tones: 2 or 3 flat tones.
        shades: brightness of the darker tones relative to `colour` (shadow first).
        thresholds: `n · l` above which the next brighter tone starts (one per step).
        light: light direction in camera coordinates (right, up, towards the viewer).
        outline_px: outline width in pixels at the output size (0: none).
        outline_colour: RGB in `[0, 1]`.
        background: RGBA in `[0, 1]`; alpha 0 gives a transparent image.
    """

    colour: tuple[float, float, float] = (0.80, 0.50, 0.30)
    tones: int = 3
    shades: tuple[float, ...] = (0.55, 0.78)
    thresholds: tuple[float, ...] = (0.15, 0.6)
    light: tuple[float, float, float] = (-0.45, 0.55, 0.7)
    outline_px: float = 2.0
    outline_colour: tuple[float, float, float] = (0.14, 0.08, 0.07)
    background: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def __post_init__(self):
        if self.tones not in (2, 3):
            raise ValueError(f"ToonStyle.tones must be 2 or 3, got {self.tones!r}")
        if len(self.shades) < self.tones - 1 or len(self.thresholds) < self.tones - 1:
            raise ValueError("ToonStyle needs one shade and one threshold per darker tone")
        if not self.outline_px >= 0:
            raise ValueError(f"ToonStyle.outline_px must be ≥ 0, got {self.outline_px!r}")


@dataclass
class Mesh:
    """One triangle mesh to draw.

    Attributes:
        vertices: `(V, 3)` float, world units.
        faces: `(F, 3)` int, outward counter-clockwise winding.
        normals: `(V, 3)` unit vertex normals, or None to compute area-weighted ones here.
        colour: RGB override of the style's colour for this mesh, or None.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    colour: tuple[float, float, float] | None = None


def area_weighted_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit vertex normals `(V, 3)`, the sums of the adjacent faces' area vectors."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    n_face = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = np.zeros_like(v)
    for k in range(3):
        for axis in range(3):
            out[:, axis] += np.bincount(f[:, k], n_face[:, axis], minlength=len(v))
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, norm, out=np.zeros_like(out), where=norm > 0)


_VERTEX_TOON = """
#version 330
uniform mat4 clip;
in vec3 in_position;
in vec3 in_normal;
out vec3 v_normal;
void main() {
    gl_Position = clip * vec4(in_position, 1.0);
    v_normal = in_normal;
}
"""

_FRAGMENT_TOON = """
#version 330
uniform vec3 light;
uniform vec3 tone0;
uniform vec3 tone1;
uniform vec3 tone2;
uniform vec2 thresholds;
in vec3 v_normal;
out vec4 colour;
void main() {
    vec3 n = normalize(v_normal);
    if (!gl_FrontFacing) n = -n;
    float lit = dot(n, light);
    vec3 c = lit > thresholds.y ? tone2 : (lit > thresholds.x ? tone1 : tone0);
    colour = vec4(c, 1.0);
}
"""

# The inverted hull: each vertex pushed out by `width_px` pixels along the screen-space
# direction of its normal (the derivative of its NDC position along the normal, exact for
# perspective too), and slightly back in depth so it never covers the surface it outlines.
_VERTEX_HULL = """
#version 330
uniform mat4 clip;
uniform vec2 ndc_per_px;
uniform float width_px;
uniform float depth_bias;
in vec3 in_position;
in vec3 in_normal;
void main() {
    vec4 p = clip * vec4(in_position, 1.0);
    vec4 dn = clip * vec4(in_normal, 0.0);
    vec2 d = (dn.xy * p.w - p.xy * dn.w) / ndc_per_px;
    float len = length(d);
    vec2 offset = len > 1e-12 ? d / len : vec2(0.0);
    p.xy += offset * width_px * ndc_per_px * p.w;
    p.z += depth_bias * p.w;
    gl_Position = p;
}
"""

_FRAGMENT_FLAT = """
#version 330
uniform vec4 flat_colour;
out vec4 colour;
void main() { colour = flat_colour; }
"""


def create_context():
    """A standalone headless GL 3.3 context through EGL, or one clear `HairfitError`."""
    try:
        import moderngl
    except ImportError as error:
        raise HairfitError(
            f"preview: the moderngl package is missing ({error}); pip install moderngl"
        ) from None
    try:
        return moderngl.create_standalone_context(require=330, backend="egl")
    except Exception as error:  # glcontext raises plain Exceptions for a missing libEGL
        raise HairfitError(
            f"preview: no OpenGL 3.3 context through EGL ({error}); {_INSTALL_HINT}"
        ) from None


@dataclass
class _Slot:
    """GL buffers of one mesh position in the draw list, reused while its sizes stay."""

    n_vertices: int
    faces: np.ndarray
    positions: object
    normals: object
    indices: object
    vao_toon: object
    vao_hull: object
    vao_flat: object


@dataclass
class _Target:
    fbo: object
    resolve: object | None
    colour: np.ndarray = field(repr=False)


class ToonRenderer:
    """Cel-shaded, outlined renders and hard coverage masks of triangle meshes (headless GL).

    Args:
        style: the look (`ToonStyle`).
        msaa: samples per pixel for `render` (1: none; llvmpipe offers up to 4).

    Example:
        >>> r = ToonRenderer()  # doctest: +SKIP
        >>> rgba = r.render([Mesh(v, f)], camera)  # (H, W, 4) uint8  # doctest: +SKIP
    """

    def __init__(self, style: ToonStyle | None = None, msaa: int = 4):
        self.style = style or ToonStyle()
        self.msaa = int(msaa)
        self.ctx = create_context()
        if self.msaa > 1 and self.msaa > self.ctx.max_samples:
            raise HairfitError(
                f"preview: {self.msaa}× antialiasing asked for, this GL offers at most "
                f"{self.ctx.max_samples}×"
            )
        self._toon = self.ctx.program(vertex_shader=_VERTEX_TOON, fragment_shader=_FRAGMENT_TOON)
        self._hull = self.ctx.program(vertex_shader=_VERTEX_HULL, fragment_shader=_FRAGMENT_FLAT)
        self._flat = self.ctx.program(vertex_shader=_VERTEX_TOON, fragment_shader=_FRAGMENT_FLAT)
        self._slots: list[_Slot] = []
        self._targets: dict[tuple, _Target] = {}

    def release(self) -> None:
        """Free the GL context (the renderer cannot be used afterwards)."""
        self.ctx.release()

    # -- buffers ---------------------------------------------------------------------------

    def _slot(self, index: int, mesh: Mesh) -> _Slot:
        vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
        faces = np.asarray(mesh.faces)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise ValueError(f"mesh {index}: vertices must be (V, 3), got {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"mesh {index}: faces must be (F, 3), got {faces.shape}")
        slot = self._slots[index] if index < len(self._slots) else None
        same_faces = slot is not None and (slot.faces is faces or np.array_equal(slot.faces, faces))
        checked = same_faces and slot.n_vertices == len(vertices)
        if not checked and faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise ValueError(f"mesh {index}: faces index vertices outside 0..{len(vertices) - 1}")
        normals = mesh.normals
        if normals is None:
            normals = area_weighted_normals(vertices, faces)
        normals = np.ascontiguousarray(normals, dtype=np.float32)
        if slot is not None and slot.n_vertices == len(vertices):
            slot.positions.write(vertices)
            slot.normals.write(normals)
            if not same_faces:
                slot.indices.orphan(faces.size * 4)
                slot.indices.write(np.ascontiguousarray(faces, dtype=np.int32))
                slot.faces = faces
                for vao in (slot.vao_toon, slot.vao_hull, slot.vao_flat):
                    vao.vertices = faces.size
            return slot
        if slot is not None:
            for obj in (slot.vao_toon, slot.vao_hull, slot.vao_flat):
                obj.release()
            for obj in (slot.positions, slot.normals, slot.indices):
                obj.release()
        ctx = self.ctx
        positions = ctx.buffer(vertices, dynamic=True)
        normal_buffer = ctx.buffer(normals, dynamic=True)
        indices = ctx.buffer(np.ascontiguousarray(faces, dtype=np.int32), dynamic=True)
        content = [(positions, "3f", "in_position"), (normal_buffer, "3f", "in_normal")]
        slot = _Slot(
            n_vertices=len(vertices),
            faces=faces,
            positions=positions,
            normals=normal_buffer,
            indices=indices,
            vao_toon=ctx.vertex_array(self._toon, content, indices, index_element_size=4),
            vao_hull=ctx.vertex_array(self._hull, content, indices, index_element_size=4),
            vao_flat=ctx.vertex_array(self._flat, content[:1], indices, index_element_size=4),
        )
        if index < len(self._slots):
            self._slots[index] = slot
        else:
            self._slots.append(slot)
        return slot

    def _target(self, size: tuple[int, int], samples: int, components: int) -> _Target:
        key = (size, samples, components)
        target = self._targets.get(key)
        if target is None:
            ctx = self.ctx
            w, h = size
            if samples > 1:
                fbo = ctx.framebuffer(
                    ctx.renderbuffer(size, components, samples=samples),
                    ctx.depth_renderbuffer(size, samples=samples),
                )
                resolve = ctx.framebuffer(ctx.renderbuffer(size, components))
            else:
                fbo = ctx.framebuffer(
                    ctx.renderbuffer(size, components), ctx.depth_renderbuffer(size)
                )
                resolve = None
            buffer = np.empty((h, w, components) if components > 1 else (h, w), np.uint8)
            target = _Target(fbo, resolve, buffer)
            self._targets[key] = target
        return target

    @staticmethod
    def _depth_range(meshes: Sequence[Mesh], camera: Camera) -> tuple[float, float]:
        d = np.concatenate(
            [camera.depths(np.asarray(m.vertices, dtype=np.float64)) for m in meshes]
        )
        if not np.all(np.isfinite(d)):
            raise ValueError("mesh vertices must be finite (got NaN or infinity)")
        lo, hi = float(d.min()), float(d.max())
        span = max(hi - lo, 1e-6 * max(abs(lo), abs(hi), 1.0))
        if camera.type == "perspective":
            if hi <= 0:
                raise ValueError("every vertex is behind the perspective camera")
            near = max(lo - 0.05 * span, 1e-4 * hi)
            return near, hi + 0.05 * span
        return lo - 0.05 * span, hi + 0.05 * span

    def _prepare(self, meshes, camera):
        camera = Camera.from_any(camera)
        meshes = [m if isinstance(m, Mesh) else Mesh(*m) for m in meshes]
        if not meshes:
            raise ValueError("nothing to render: no meshes")
        if camera.type == "perspective":
            d = np.concatenate([camera.depths(np.asarray(m.vertices, np.float64)) for m in meshes])
            if np.median(d) < 0:  # P and −P give the same pixels; GL needs w > 0 in front
                camera = Camera(camera.type, camera.image_size, -camera.matrix)
        clip = clip_matrix(camera, self._depth_range(meshes, camera))
        return meshes, camera, clip.T.astype("f4").tobytes()

    # -- drawing ---------------------------------------------------------------------------

    def render(self, meshes: Sequence[Mesh], camera, *, msaa: int | None = None) -> np.ndarray:
        """The toon image of `meshes` seen by `camera`, at the camera's image size.

        Args:
            meshes: `Mesh` records (or `(vertices, faces[, normals])` tuples).
            camera: a `Camera` or anything with `.type`, `.image_size`, `.matrix`.
            msaa: samples per pixel for this call (default: the renderer's).

        Returns:
            `(H, W, 4)` uint8 RGBA, top row first; straight (not premultiplied) alpha. The
            array is the renderer's own buffer, overwritten by the next call: copy it to keep it.
        """
        with self.ctx:  # this renderer's context current, whatever another one did since
            return self._render(meshes, camera, msaa=msaa)

    def silhouette(self, meshes: Sequence[Mesh], camera) -> np.ndarray:
        """The hard coverage mask of `meshes`: pixels whose centre a triangle covers.

        Returns:
            `(H, W)` bool at the camera's image size, top row first (a new array).
        """
        with self.ctx:
            return self._silhouette(meshes, camera)

    def _render(self, meshes: Sequence[Mesh], camera, *, msaa: int | None = None) -> np.ndarray:
        meshes, camera, clip = self._prepare(meshes, camera)
        style = self.style
        ctx = self.ctx
        samples = self.msaa if msaa is None else int(msaa)
        target = self._target(camera.image_size, samples, 4)
        target.fbo.use()
        ctx.viewport = (0, 0, *camera.image_size)
        ctx.clear(*style.background, depth=1.0)
        ctx.enable(ctx.DEPTH_TEST | ctx.CULL_FACE)
        ctx.front_face = "cw"  # see clip_matrix: the image's y is NDC's y
        light = camera.axes().T @ np.asarray(style.light, np.float64)
        light /= np.linalg.norm(light)
        base = np.asarray(style.colour, np.float64)
        self._toon["clip"].write(clip)
        self._toon["light"].value = tuple(light)
        self._toon["thresholds"].value = (
            (style.thresholds[0], style.thresholds[1])
            if style.tones == 3
            else (style.thresholds[0], 2.0)
        )
        w, h = camera.image_size
        self._hull["clip"].write(clip)
        self._hull["ndc_per_px"].value = (2.0 / w, 2.0 / h)
        self._hull["width_px"].value = float(style.outline_px)
        self._hull["depth_bias"].value = 2e-3
        self._hull["flat_colour"].value = (*style.outline_colour, 1.0)
        for index, mesh in enumerate(meshes):
            slot = self._slot(index, mesh)
            colour = np.asarray(mesh.colour if mesh.colour is not None else base, np.float64)
            shade = list(style.shades[: style.tones - 1]) + [1.0]
            tones = [colour * s for s in shade]
            if style.tones == 2:
                tones = [tones[0], tones[1], tones[1]]
            self._toon["tone0"].value = tuple(tones[0])
            self._toon["tone1"].value = tuple(tones[1])
            self._toon["tone2"].value = tuple(tones[2])
            ctx.cull_face = "back"
            slot.vao_toon.render()
            if style.outline_px > 0:
                ctx.cull_face = "front"
                slot.vao_hull.render()
        ctx.disable(ctx.DEPTH_TEST | ctx.CULL_FACE)
        source = target.fbo
        if target.resolve is not None:
            ctx.copy_framebuffer(target.resolve, target.fbo)
            source = target.resolve
        source.read_into(target.colour, components=4)
        if style.background[3] < 1.0:
            _unpremultiply(target.colour, style.background)
        return target.colour

    def _silhouette(self, meshes: Sequence[Mesh], camera) -> np.ndarray:
        meshes, camera, clip = self._prepare(meshes, camera)
        ctx = self.ctx
        target = self._target(camera.image_size, 1, 1)
        target.fbo.use()
        ctx.viewport = (0, 0, *camera.image_size)
        ctx.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.disable(ctx.DEPTH_TEST | ctx.CULL_FACE)
        self._flat["clip"].write(clip)
        self._flat["flat_colour"].value = (1.0, 1.0, 1.0, 1.0)
        for index, mesh in enumerate(meshes):
            self._slot(index, mesh).vao_flat.render()
        target.fbo.read_into(target.colour, components=1)
        return target.colour > 127


def _unpremultiply(rgba: np.ndarray, background: Sequence[float]) -> None:
    """Turn the blend of partly covered pixels over a transparent background into straight alpha."""
    alpha = rgba[..., 3:4].astype(np.float32)
    bg = np.asarray(background[:3], np.float32) * 255.0 * (1.0 - alpha / 255.0)
    partial = (alpha > 0) & (alpha < 255)
    rgb = rgba[..., :3].astype(np.float32)
    fixed = np.clip((rgb - bg) * 255.0 / np.maximum(alpha, 1.0), 0, 255)
    rgba[..., :3] = np.where(partial, fixed, rgb).astype(np.uint8)
