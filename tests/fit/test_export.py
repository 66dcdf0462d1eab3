"""OBJ and GLB export, read back with real readers (trimesh, pygltflib)."""

import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh

from fit.cli import main
from fit.errors import HairfitError
from fit.io.export import export_glb, export_obj
from fit.io.keyframes import load_keyframes, parse_keyframes
from fit.rendering.animation import frame_range, meshes_at
from tests.helpers import THESIS


def two_keyframes(children=2):
    """fig 3.1 b-1 animated: unsplit at frame 0, split at frame 12 (24 fps)."""
    data = json.loads((THESIS / "fig3_1b1_q2.json").read_text())
    first = data["bundles"][0]["keyframes"][0]
    data["bundles"][0]["keyframes"] = [
        dict(first, frame=0, u=1.0),
        dict(first, frame=12, u=0.4, beta=0.5),
    ]
    return parse_keyframes(data)


def test_obj_per_keyframe_in_world_coordinates(tmp_path):
    kf = two_keyframes()
    paths = export_obj(kf, tmp_path)
    assert [p.name for p in paths] == ["frame_000.obj", "frame_001.obj"]
    for path, frame in zip(paths, kf.frames, strict=True):
        mesh = trimesh.load(path, force="mesh", process=False)
        expected = meshes_at(kf, frame)[0]
        assert mesh.vertices.shape == expected.vertices.shape
        np.testing.assert_allclose(mesh.vertices, expected.vertices, atol=1e-5)
        np.testing.assert_array_equal(mesh.faces, expected.faces)


def test_obj_holds_every_bundle(tmp_path):
    data = json.loads((THESIS / "fig3_1a_base.json").read_text())
    second = json.loads(json.dumps(data["bundles"][0]))
    second["name"] = "second"
    data["bundles"].append(second)
    export_obj(parse_keyframes(data), tmp_path)
    text = (tmp_path / "frame_000.obj").read_text()
    assert "o lock" in text and "o second" in text


def test_glb_bakes_the_interpolation_as_morph_targets(tmp_path):
    kf = two_keyframes()
    path = export_glb(kf, tmp_path / "anim.glb", fps=24)
    gltf = pygltflib.GLTF2.load(str(path))
    frames = frame_range(kf, 24)
    assert len(frames) == 13
    prim = gltf.meshes[0].primitives[0]
    assert len(prim.targets) == 13 and prim.attributes.NORMAL is not None
    sampler = gltf.animations[0].samplers[0]
    assert sampler.interpolation == "LINEAR"
    times = gltf.accessors[sampler.input]
    assert times.count == 13 and math.isclose(times.max[0], 12 / 24)
    assert gltf.accessors[sampler.output].count == 13 * 13  # one-hot weights per key

    # The base plus the target of baked frame k reproduces hairfit's in-between at k.
    blob = gltf.binary_blob()

    def read(index):
        accessor = gltf.accessors[index]
        view = gltf.bufferViews[accessor.bufferView]
        data = np.frombuffer(blob[view.byteOffset : view.byteOffset + view.byteLength], np.float32)
        return data.reshape(accessor.count, -1)

    base = read(prim.attributes.POSITION)
    for k in (0, 5, 12):
        baked = base + read(prim.targets[k]["POSITION"])
        np.testing.assert_allclose(baked, meshes_at(kf, frames[k])[0].vertices, atol=1e-5)


def test_glb_loads_in_trimesh(tmp_path):
    path = export_glb(load_keyframes(THESIS / "fig3_1c1_q3.json"), tmp_path / "c1.glb")
    scene = trimesh.load(path)
    (geometry,) = scene.geometry.values()
    assert len(geometry.faces) == 1008


def test_glb_at_another_rate_keeps_the_duration(tmp_path):
    path = export_glb(two_keyframes(), tmp_path / "anim.glb", fps=12)
    gltf = pygltflib.GLTF2.load(str(path))
    times = gltf.accessors[gltf.animations[0].samplers[0].input]
    assert times.count == 7 and math.isclose(times.max[0], 0.5)


def test_glb_needs_the_glb_suffix(tmp_path):
    with pytest.raises(HairfitError, match="binary .glb"):
        export_glb(two_keyframes(), tmp_path / "anim.gltf")


def test_cli_export(tmp_path, capsys):
    assert (
        main(
            [
                "export",
                str(THESIS / "fig3_1b2_q2_ratio.json"),
                "--out",
                str(tmp_path / "o"),
                "--format",
                "obj",
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["files"][0].endswith("frame_000.obj")
    assert main(["export", str(tmp_path / "none.json"), "--out", str(tmp_path / "x.glb")]) == 2
    assert "none.json: no such keyframe file" in capsys.readouterr().err
    assert (
        main(
            [
                "export",
                str(THESIS / "fig3_1a_base.json"),
                "--out",
                str(tmp_path / "x"),
                "--format",
                "fbx",
            ]
        )
        == 2
    )
    assert "--format must be glb or obj" in capsys.readouterr().err


def hairstyle_file():
    """Two locks and a cap, two keyframes each (a hairstyle's file, format 2)."""
    data = json.loads((THESIS / "fig3_1b1_q2.json").read_text())
    lock = data["bundles"][0]
    first = lock["keyframes"][0]
    lock["keyframes"] = [dict(first, frame=0, u=1.0), dict(first, frame=12, u=0.4, beta=0.5)]
    data["format"] = "hairfit.keyframes/2"
    data["head"] = {"center": [0.0, -0.3, -0.4], "radii": [0.5, 0.6, 0.5]}
    bundles = []
    for name, kind, dx in (("lock_01", "lock", -0.2), ("lock_02", "lock", 0.2), ("cap", "cap", 0)):
        b = json.loads(json.dumps(lock))
        b.update(name=name, kind=kind)
        for k in b["keyframes"]:
            k["control_points"] = [[x + dx, y, z] for x, y, z in k["control_points"]]
        bundles.append(b)
    data["bundles"] = bundles
    return parse_keyframes(data)


def test_a_hairstyle_exports_one_obj_group_and_one_gltf_node_per_bundle(tmp_path):
    kf = hairstyle_file()
    (obj,) = export_obj(kf, tmp_path / "obj")[:1]
    groups = [line[2:] for line in obj.read_text().splitlines() if line.startswith("o ")]
    assert groups == ["lock_01", "lock_02", "cap"]
    gltf = pygltflib.GLTF2().load(str(export_glb(kf, tmp_path / "h.glb")))
    assert sorted(n.name for n in gltf.nodes) == ["cap", "lock_01", "lock_02"]


VALIDATOR = Path(__file__).with_name("gltf_validate.mjs")


def _validator_ready() -> bool:
    if shutil.which("node") is None or shutil.which("npm") is None:
        return False
    root = subprocess.run(["npm", "root", "-g"], capture_output=True, text=True).stdout.strip()
    return (Path(root) / "gltf-validator").is_dir()


@pytest.mark.skipif(not _validator_ready(), reason="no node with gltf-validator (npm -g)")
def test_the_khronos_validator_passes_a_hairstyle_glb(tmp_path):
    path = export_glb(hairstyle_file(), tmp_path / "h.glb")
    run = subprocess.run(["node", str(VALIDATOR), str(path)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]
