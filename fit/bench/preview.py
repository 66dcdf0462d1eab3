"""`hairfit bench preview`: frames per second of the interactive loop the thesis timed (table 3.1).

One frame = build the bundle's mesh with the jitted model function (vertices and normals)
after changing its split parameters, draw it at 512² in the toon style with its outline,
and read the pixels back into memory. The thesis reports 650 FPS for shape generation plus
rendering of one bundle while `q, f_j, u, β` were edited (GeForce GTX 260, 2010).

Figures:
- `fps_512`: frames per second without antialiasing (the median frame time's inverse);
- `fps_512_msaa4`: the same with 4× multisampling (resolved before the read-back);
- `mesh_ms`: the jitted mesh build alone (ms per frame, from the parameters to NumPy);
- `clear_read_ms`: clearing and reading back an empty 512² frame (the floor of the loop).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from fit.bench.timing import median_seconds

SIZE = 512


def _keyframe_file():
    """Fig 3.1 (c-2) as `data/make_thesis_configs.py` writes it (built here, so an installed
    hairfit benchmarks without the repository's data folder)."""
    from fit.io.keyframes import Bundle, Camera, Keyframe, KeyframeFile
    from model import Topology

    guide = np.array([[0.0, 0.0, 0.0], [0.06, -0.33, 0.0], [0.12, -0.66, 0.04], [0.04, -1.0, 0.08]])
    sub_axes = np.tile([0.0, 0.0, 1.0], (4, 1))
    ratios = np.array([0.6, 0.2, 0.2])
    keyframe = Keyframe(0.0, guide, sub_axes, 0.5, ratios, 0.0, np.zeros((3, 4, 3)))
    topology = Topology.for_taper(0.0, 0.6, children=3)
    bundle = Bundle("lock", topology, 0.12, 0.06, 0.0, 0.6, [keyframe])
    return KeyframeFile(24.0, Camera.orthographic(160.0, (128.0, 48.0), (256, 256)), [bundle])


def bench_preview() -> dict:
    from fit.io.keyframes import Camera
    from fit.rendering.toon import Mesh, ToonRenderer
    from model import build_mesh, mesh_faces, vertex_normals

    keyframes = _keyframe_file()
    bundle = keyframes.bundles[0]
    topology = bundle.topology
    shape = bundle.shape()
    pose = bundle.keyframes[0].pose()
    faces = mesh_faces(topology)
    camera = Camera.from_any(keyframes.camera)
    camera = camera.scaled(SIZE / max(camera.image_size))

    @jax.jit
    def mesh(u, beta):
        edited = eqx.tree_at(lambda p: (p.u, p.beta), pose, (u, beta))
        vertices = build_mesh(topology, shape, edited)
        # One array, so that one device-to-host copy brings both back.
        return jnp.concatenate([vertices, vertex_normals(vertices, faces)], axis=1)

    # A sweep of the split, as while a person drags u and turns β (thesis table 3.1).
    steps = 64
    us = np.linspace(0.3, 0.9, steps, dtype=np.float32)
    betas = np.linspace(0.0, np.pi, steps, dtype=np.float32)
    counter = [0]

    def build():
        k = counter[0] % steps
        counter[0] += 1
        both = np.asarray(mesh(us[k], betas[k]))
        return Mesh(both[:, :3], faces, both[:, 3:])

    figures = {}
    for key, msaa in (("fps_512", 1), ("fps_512_msaa4", 4)):
        renderer = ToonRenderer(msaa=msaa)

        def frame(renderer=renderer):
            renderer.render([build()], camera)

        frame()  # compile the mesh function, create the buffers and framebuffers
        figures[key] = 1.0 / median_seconds(frame, repeats=200, min_seconds=1.0)
        if msaa == 1:
            figures["mesh_ms"] = 1e3 * median_seconds(build, repeats=200, min_seconds=0.5)
            target = renderer._target(camera.image_size, 1, 4)

            def clear_read(renderer=renderer, target=target):
                target.fbo.use()
                renderer.ctx.clear(1.0, 1.0, 1.0, 1.0, depth=1.0)
                target.fbo.read_into(target.colour, components=4)

            figures["clear_read_ms"] = 1e3 * median_seconds(clear_read, repeats=200)
        renderer.release()
    return figures
