"""`hairfit bench studio`: how long a slider move in the studio takes to re-render (issue 35's ≤ 100 ms).

One move = `Studio.edit`: the keyframe changed and saved atomically, the model's mesh
rebuilt (jitted), and the new vertices handed to the viewer (viser queues the update for
every page). The browser's own redraw is not in it (it draws on its GPU, or here
llvmpipe, at its frame rate).

Figures (median ms per move, after a first move compiles): `slider_ms` the whole move;
`mesh_ms` the mesh alone; `save_ms` the edit and the atomic save alone.
"""

from __future__ import annotations

import socket
import tempfile
from pathlib import Path

import numpy as np

from fit.bench.timing import median_seconds


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_studio() -> dict:
    from fit.bench.preview import _keyframe_file
    from fit.extras import require
    from fit.io.keyframes import save_keyframes
    from fit.solving.head import bundle_mesh

    require("viser", "studio", "hairfit bench studio")
    from fit.studio.app import Studio
    from fit.studio.session import StudioSession

    with tempfile.TemporaryDirectory() as folder:
        save_keyframes(Path(folder) / "hairstyle.json", _keyframe_file())
        studio = Studio(StudioSession(folder), port=_free_port())
        try:
            name = studio.selected
            assert name is not None
            values = iter(np.tile(np.linspace(0.2, 0.8, 25), 1000))
            studio.edit("u", next(values))  # compiles
            slider = median_seconds(lambda: studio.edit("u", next(values)), repeats=40)
            b, k = studio.session.bundle(name), studio.session.keyframe(name, 0.0)
            mesh = median_seconds(lambda: bundle_mesh(b, k), repeats=40)
            save = median_seconds(
                lambda: studio.session.set_parameter(name, 0.0, "u", next(values)), repeats=40
            )
            vertices = len(bundle_mesh(b, k)[0])
        finally:
            studio.stop()
    return {
        "slider_ms": 1e3 * slider,
        "mesh_ms": 1e3 * mesh,
        "save_ms": 1e3 * save,
        "vertices": vertices,
        "target_ms": 100.0,
    }
