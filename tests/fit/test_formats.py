"""The keyframe file: validation with the field's path and reason, exact round trip."""

import copy
import json

import numpy as np
import pytest

from fit.errors import HairfitError
from fit.io.keyframes import load_keyframes, parse_keyframes, save_keyframes, to_json_object
from tests.helpers import THESIS


def valid() -> dict:
    return json.loads((THESIS / "fig3_1c2_q3_ratio.json").read_text())


def test_every_thesis_configuration_loads():
    files = sorted(THESIS.glob("*.json"))
    assert len(files) == 8
    for path in files:
        kf = load_keyframes(path)
        assert kf.camera.image_size == (256, 256) and kf.bundles[0].keyframes


def test_round_trip_is_exact(tmp_path):
    data = valid()
    data["bundles"][0]["keyframes"][0]["u"] = 0.123456789012345678
    data["bundles"][0]["keyframes"][0]["beta"] = 1e-17
    kf = parse_keyframes(data)
    out = save_keyframes(tmp_path / "a.json", kf)
    again = load_keyframes(out)
    assert to_json_object(again) == to_json_object(kf)
    assert json.loads(out.read_text())["bundles"][0]["keyframes"][0]["u"] == 0.123456789012345678
    out2 = save_keyframes(tmp_path / "b.json", again)
    assert out.read_bytes() == out2.read_bytes()


def test_several_bundles_with_their_own_topology(tmp_path):
    data = valid()
    other = copy.deepcopy(valid()["bundles"][0])
    other["name"] = "second"
    other["topology"].update(children=1, sides=12)
    for k in other["keyframes"]:
        k["ratios"] = [1.0]
        k["child_offsets"] = [k["child_offsets"][0]]
    data["bundles"].append(other)
    kf = parse_keyframes(data)
    assert [b.topology.children for b in kf.bundles] == [3, 1]
    assert kf.bundles[1].topology.sides == 12


def set_path(data, path, value):
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


K = ["bundles", 0, "keyframes", 0]
T = ["bundles", 0, "topology"]


@pytest.mark.parametrize(
    "path,value,where,reason",
    [
        (K + ["u"], 1.5, "bundles.0.keyframes.0.u", "greater than the maximum of 1"),
        (K + ["u"], -0.1, "bundles.0.keyframes.0.u", "less than the minimum of 0"),
        (K + ["ratios"], [0.6, 0.6, -0.2], "bundles.0.keyframes.0.ratios.2", "minimum of 0"),
        (K + ["ratios"], [0.5, 0.3, 0.3], "bundles.0.keyframes.0", "ratios must sum to 1"),
        (T + ["sides"], 7, "bundles.0.topology.sides", "not a multiple of 2"),
        (T + ["sides"], 2, "bundles.0.topology.sides", "less than the minimum of 4"),
        (
            T + ["control_points"],
            3,
            "bundles.0.topology.control_points",
            "less than the minimum of 4",
        ),
        (T + ["children"], 0, "bundles.0.topology.children", "less than the minimum of 1"),
        (T + ["children"], 2, "bundles.0", "ratios: 3 ratios, topology.children is 2"),
        (K + ["control_points"], [[0, 0, 0]] * 5, "bundles.0", "control_points: 5 points"),
        (
            K + ["child_offsets"],
            [[[0, 0, 0]] * 4] * 2,
            "bundles.0",
            "child_offsets: must be 3 lists",
        ),
        (K + ["beta"], float("inf"), "bundles.0.keyframes.0.beta", "finite number"),
        (["fps"], 0, "fps", "less than or equal to the minimum of 0"),
        (
            ["camera", "type"],
            "fisheye",
            "camera.type",
            "is not one of ['orthographic', 'perspective']",
        ),
    ],
)
def test_invalid_files_refused_with_path_and_reason(path, value, where, reason):
    data = set_path(valid(), path, value)
    with pytest.raises(HairfitError) as error:
        parse_keyframes(data, "k.json")
    message = str(error.value)
    assert message.startswith("k.json: invalid keyframe file: ")
    assert where in message and reason in message


def test_unknown_version_refused():
    data = valid()
    data["format"] = "hairfit.keyframes/3"
    with pytest.raises(HairfitError, match="unknown format version 'hairfit.keyframes/3'"):
        parse_keyframes(data, "k.json")


def test_nan_in_file_refused(tmp_path):
    text = (THESIS / "fig3_1a_base.json").read_text().replace('"beta": 0.0', '"beta": NaN')
    (tmp_path / "nan.json").write_text(text)
    with pytest.raises(HairfitError, match=r"nan.json: .*non-finite number NaN"):
        load_keyframes(tmp_path / "nan.json")


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(HairfitError, match="no such keyframe file"):
        load_keyframes(tmp_path / "absent.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(HairfitError, match=r"bad.json: not valid JSON \(line 1"):
        load_keyframes(tmp_path / "bad.json")


def test_unsorted_keyframes_refused():
    data = valid()
    first = data["bundles"][0]["keyframes"][0]
    data["bundles"][0]["keyframes"] = [dict(first, frame=5), dict(first, frame=2)]
    with pytest.raises(HairfitError, match="sorted by frame"):
        parse_keyframes(data, "k.json")


def test_camera_projection_follows_the_matrix():
    kf = load_keyframes(THESIS / "fig3_1a_base.json")
    px = kf.camera.project(np.array([[0.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.5, 0.0, 3.0]]))
    np.testing.assert_allclose(px, [[128, 48], [128, 208], [208, 48]])


def test_version_1_files_load_as_locks_and_save_as_version_2(tmp_path):
    data = valid()
    assert data["format"] == "hairfit.keyframes/1" and "kind" not in data["bundles"][0]
    kf = parse_keyframes(data)
    assert kf.bundles[0].kind == "lock" and kf.head is None
    saved = json.loads(save_keyframes(tmp_path / "v2.json", kf).read_text())
    assert saved["format"] == "hairfit.keyframes/2" and saved["bundles"][0]["kind"] == "lock"
    assert "head" not in saved


def test_head_and_kinds_round_trip(tmp_path):
    data = valid()
    data["format"] = "hairfit.keyframes/2"
    data["bundles"][0]["kind"] = "lock"
    data["head"] = {"center": [0.0, 0.5, -0.25], "radii": [0.6, 0.7, 0.65]}
    cap = copy.deepcopy(data["bundles"][0])
    cap.update(name="cap", kind="cap")
    data["bundles"].append(cap)
    kf = parse_keyframes(data)
    assert [b.kind for b in kf.bundles] == ["lock", "cap"]
    assert kf.head.radii == (0.6, 0.7, 0.65)
    assert to_json_object(load_keyframes(save_keyframes(tmp_path / "h.json", kf))) == data


@pytest.mark.parametrize(
    "change,reason",
    [
        (lambda d: d["bundles"][0].update(kind="fringe"), "bundles.0.kind: 'fringe' is not one of"),
        (lambda d: d.update(head={"center": [0, 0, 0], "radii": [1, 0, 1]}), "head.radii.1"),
        (lambda d: d["bundles"].append(copy.deepcopy(d["bundles"][0])), "names must be unique"),
    ],
)
def test_bad_kinds_heads_and_names_refused(change, reason):
    data = valid()
    change(data)
    with pytest.raises(HairfitError, match=reason.replace("(", r"\(")):
        parse_keyframes(data, "k.json")
