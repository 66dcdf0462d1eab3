"""The thesis' configurations (fig 3.1 a–c-2, fig 3.2) build and look like their golden
images: hard silhouettes at 96², front and side. Set HAIRFIT_DUMP_GOLDEN=1 to write the
actual images next to the golden ones (`*_actual.png`) for a person to look at, and
HAIRFIT_UPDATE_GOLDEN=1 to replace the golden ones after such a look."""

import math
import os
from pathlib import Path

import cv2
import jax
import numpy as np
import pytest

from fit.io.keyframes import load_keyframes
from model import build_mesh, mesh_faces
from tests.helpers import THESIS, hard_mask, iou, view_rotation

GOLDEN = Path(__file__).parent / "golden"
CONFIGS = sorted(p.stem for p in THESIS.glob("*.json"))


def render(name: str) -> np.ndarray:
    kf = load_keyframes(THESIS / f"{name}.json")
    bundle = kf.bundles[0]
    vertices = jax.jit(build_mesh, static_argnums=0)(
        bundle.topology, bundle.shape(), bundle.keyframes[0].pose()
    )
    faces = mesh_faces(bundle.topology)
    views = [
        hard_mask(vertices, faces, view_rotation(yaw), size=96, scale=80.0, origin=(48.0, 8.0))
        for yaw in (0.0, math.pi / 2)
    ]
    return np.concatenate(views, axis=1)


@pytest.mark.parametrize("name", CONFIGS)
def test_configuration_matches_golden_image(name):
    actual = render(name)
    golden_path = GOLDEN / f"{name}.png"
    if os.environ.get("HAIRFIT_UPDATE_GOLDEN"):
        cv2.imwrite(str(golden_path), actual.astype(np.uint8) * 255)
    if os.environ.get("HAIRFIT_DUMP_GOLDEN"):
        cv2.imwrite(str(GOLDEN / f"{name}_actual.png"), actual.astype(np.uint8) * 255)
    golden = cv2.imread(str(golden_path), cv2.IMREAD_GRAYSCALE) > 127
    assert actual.sum() > 500  # a lock, not an empty frame
    assert iou(actual, golden) > 0.995


def test_configurations_differ_as_the_figures_do():
    """Splits show as gaps between children in the front view; β = 90° puts them behind
    each other (front like the base shape), and the side view then shows the gap."""
    base, q2, beta90 = render("fig3_1a_base"), render("fig3_1b1_q2"), render("fig3_2_beta90")
    front = slice(0, 96)
    assert iou(base[:, front], q2[:, front]) < 0.97
    assert iou(base[:, front], beta90[:, front]) > iou(base[:, front], q2[:, front])
    side = slice(96, 192)
    assert iou(base[:, side], beta90[:, side]) < iou(base[:, side], q2[:, side])
