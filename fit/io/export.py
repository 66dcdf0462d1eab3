"""Export keyframes: glTF 2.0 binary with the animation baked as morph targets, or OBJ.

- GLB (`export_glb`): per bundle one mesh whose base is the first baked frame and one
  morph target per baked frame (position and normal displacements); the animation drives
  the morph weights with one-hot vectors at `k / fps` and LINEAR interpolation, so an
  importer (Blender) plays exactly the in-betweens hairfit computes at the bake rate.
- OBJ (`export_obj`): one file per keyframe, `frame_000.obj`, …, every bundle as its own
  object, world coordinates (y up), with vertex normals.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pygltflib as gl

from fit.errors import HairfitError
from fit.io.atomic import atomic_write_bytes, atomic_write_text
from fit.io.keyframes import KeyframeFile
from fit.rendering.animation import BundleMesh, frame_range, meshes_at
from fit.rendering.toon import area_weighted_normals


def _normals(mesh: BundleMesh) -> np.ndarray:
    """Unit vertex normals for the file: glTF wants unit NORMALs, so a vertex with no
    non-degenerate face (a child collapsed at u = 1) gets +y instead of zero."""
    normals = area_weighted_normals(mesh.vertices, mesh.faces)
    normals[np.linalg.norm(normals, axis=1) == 0] = (0.0, 1.0, 0.0)
    return normals.astype(np.float32)


def export_obj(keyframes: KeyframeFile, out_dir: str | Path) -> list[Path]:
    """Write one OBJ per keyframe (all bundles in each) into `out_dir`; returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for index, frame in enumerate(keyframes.frames):
        lines = [f"# hairfit keyframe {index}, frame {frame:g} at {keyframes.fps:g} fps"]
        base = 1
        for mesh in meshes_at(keyframes, frame):
            lines.append(f"o {mesh.name}")
            lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices]
            lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in _normals(mesh)]
            lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in mesh.faces + base]
            base += len(mesh.vertices)
        path = out_dir / f"frame_{index:03d}.obj"
        atomic_write_text(path, "\n".join(lines) + "\n")
        paths.append(path)
    return paths


class _Buffer:
    """Accumulates binary chunks and their glTF buffer views and accessors."""

    def __init__(self, gltf: gl.GLTF2):
        self.gltf = gltf
        self.data = io.BytesIO()

    def add(self, array: np.ndarray, kind: str, target: int | None, with_bounds=False) -> int:
        array = np.ascontiguousarray(array)
        pad = (-self.data.tell()) % 4
        self.data.write(b"\0" * pad)
        offset = self.data.tell()
        self.data.write(array.tobytes())
        self.gltf.bufferViews.append(
            gl.BufferView(buffer=0, byteOffset=offset, byteLength=array.nbytes, target=target)
        )
        component = {np.float32: gl.FLOAT, np.uint32: gl.UNSIGNED_INT}[array.dtype.type]
        accessor = gl.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1,
            componentType=component,
            count=array.shape[0],
            type=kind,
        )
        if with_bounds:
            flat = array.reshape(array.shape[0], -1)
            accessor.min = flat.min(axis=0).tolist()
            accessor.max = flat.max(axis=0).tolist()
        self.gltf.accessors.append(accessor)
        return len(self.gltf.accessors) - 1


def export_glb(keyframes: KeyframeFile, path: str | Path, fps: float | None = None) -> Path:
    """Write a glTF 2.0 binary with the interpolated animation baked at `fps` (default: file's)."""
    path = Path(path)
    if path.suffix.lower() != ".glb":
        raise HairfitError(f"{path}: the glTF export writes a binary .glb file")
    frames = frame_range(keyframes, fps)
    bake_fps = fps or keyframes.fps
    baked = [meshes_at(keyframes, frame) for frame in frames]  # [frame][bundle]
    gltf = gl.GLTF2(asset=gl.Asset(generator="hairfit", version="2.0"))
    gltf.scene = 0
    gltf.scenes = [gl.Scene(nodes=list(range(len(keyframes.bundles))))]
    buffer = _Buffer(gltf)
    times = buffer.add(
        (np.arange(len(frames)) / bake_fps).astype(np.float32), gl.SCALAR, None, True
    )
    animation = gl.Animation(name="hairfit", samplers=[], channels=[])
    for b, bundle in enumerate(keyframes.bundles):
        base = baked[0][b]
        base_normals = _normals(base)
        prim = gl.Primitive(
            attributes=gl.Attributes(
                POSITION=buffer.add(
                    base.vertices.astype(np.float32), gl.VEC3, gl.ARRAY_BUFFER, True
                ),
                NORMAL=buffer.add(base_normals, gl.VEC3, gl.ARRAY_BUFFER),
            ),
            indices=buffer.add(
                base.faces.astype(np.uint32).reshape(-1), gl.SCALAR, gl.ELEMENT_ARRAY_BUFFER
            ),
            targets=[],
        )
        for frame_meshes in baked:
            mesh = frame_meshes[b]
            prim.targets.append(
                {
                    "POSITION": buffer.add(
                        (mesh.vertices - base.vertices).astype(np.float32), gl.VEC3, None, True
                    ),
                    "NORMAL": buffer.add(_normals(mesh) - base_normals, gl.VEC3, None),
                }
            )
        count = len(frames)
        gltf.meshes.append(
            gl.Mesh(name=bundle.name, primitives=[prim], weights=[1.0] + [0.0] * (count - 1))
        )
        gltf.nodes.append(gl.Node(name=bundle.name, mesh=b))
        weights = np.eye(count, dtype=np.float32).reshape(-1)
        output = buffer.add(weights, gl.SCALAR, None)
        animation.samplers.append(
            gl.AnimationSampler(input=times, output=output, interpolation="LINEAR")
        )
        animation.channels.append(
            gl.AnimationChannel(sampler=b, target=gl.AnimationChannelTarget(node=b, path="weights"))
        )
    gltf.animations = [animation]
    blob = buffer.data.getvalue()
    gltf.buffers = [gl.Buffer(byteLength=len(blob))]
    gltf.set_binary_blob(blob)
    return atomic_write_bytes(path, b"".join(gltf.save_to_bytes()))
