"""Write the thesis' figure configurations as keyframe files into `data/thesis/`.

Fig 3.1: (a) base shape; (b-1) q = 2, u = 0.5; (b-2) f = (0.8, 0.2); (c-1) q = 3, u = 0.5;
(c-2) f = (0.6, 0.2, 0.2). Fig 3.2: the split of (b-1) with β = 0, π/4, π/2.
One gently curved lock hanging from the origin, flattened section (a = 0.12, b = 0.06),
thick root tapering to a pointed tip (m = 0, v = 0.6), seen by an orthographic camera
that puts it in the middle half of a 256² frame. Run: `python data/make_thesis_configs.py`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fit.io.keyframes import Bundle, Camera, Keyframe, KeyframeFile, save_keyframes
from model import Topology

HERE = Path(__file__).resolve().parent / "thesis"
GUIDE = np.array([[0.0, 0.0, 0.0], [0.06, -0.33, 0.0], [0.12, -0.66, 0.04], [0.04, -1.0, 0.08]])
SUB_AXES = np.tile([0.0, 0.0, 1.0], (4, 1))

CONFIGS = {
    "fig3_1a_base": dict(q=1, u=1.0, ratios=[1.0], beta=0.0),
    "fig3_1b1_q2": dict(q=2, u=0.5, ratios=[0.5, 0.5], beta=0.0),
    "fig3_1b2_q2_ratio": dict(q=2, u=0.5, ratios=[0.8, 0.2], beta=0.0),
    "fig3_1c1_q3": dict(q=3, u=0.5, ratios=[0.4, 0.3, 0.3], beta=0.0),
    "fig3_1c2_q3_ratio": dict(q=3, u=0.5, ratios=[0.6, 0.2, 0.2], beta=0.0),
    "fig3_2_beta0": dict(q=2, u=0.5, ratios=[0.5, 0.5], beta=0.0),
    "fig3_2_beta45": dict(q=2, u=0.5, ratios=[0.5, 0.5], beta=math.pi / 4),
    "fig3_2_beta90": dict(q=2, u=0.5, ratios=[0.5, 0.5], beta=math.pi / 2),
}


def camera(size: int = 256) -> Camera:
    # The lock spans y ∈ [−1, 0]: scale 160 px per unit centres it vertically.
    return Camera.orthographic(
        scale=0.625 * size, origin_px=(0.5 * size, 0.1875 * size), image_size=(size, size)
    )


def config_file(q: int, u: float, ratios: list[float], beta: float) -> KeyframeFile:
    topology = Topology.for_taper(0.0, 0.6, children=q)
    keyframe = Keyframe(0.0, GUIDE, SUB_AXES, u, np.asarray(ratios), beta, np.zeros((q, 4, 3)))
    bundle = Bundle("lock", topology, 0.12, 0.06, 0.0, 0.6, [keyframe])
    return KeyframeFile(24.0, camera(), [bundle])


def main() -> None:
    HERE.mkdir(exist_ok=True)
    for name, params in CONFIGS.items():
        save_keyframes(HERE / f"{name}.json", config_file(**params))
        print(f"wrote {HERE / name}.json")


if __name__ == "__main__":
    main()
