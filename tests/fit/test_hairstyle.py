"""Whole hairstyles (`fit/solving/hairstyle.py`, `head.py`): bundles per lock on a head,
depth order, a sequence that keeps names, resume; on the generator's truth segmentation."""

import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from fit.io.export import export_obj
from fit.io.keyframes import load_keyframes
from fit.solving.hairstyle import fit_hairstyle, hairstyle_from_truth, lock_colour_sheet
from fit.solving.head import CRUMPLE, ROOT_RANGE, plausibility
from fit.solving.settings import SolveSettings, Stage

DATA = Path(__file__).parent / "data" / "hairstyle"
SIZE = 160
TINY = SolveSettings(stages=(Stage(64, 0.5, 8), Stage(128, 0.1, 15)), starts=((0.0, 0.0),))
SHIFT = (3, 2)  # the second frame: the drawing moved right 3 px, down 2 px
LOCK_IOU_MEDIAN = (
    0.55  # measured 0.67 and 0.62 (frames 0, 1: cel_001 at 160 px, TINY, truth regions)
)
HAIR_IOU = 0.68  # measured 0.75 and 0.78


def sample(name: str, shift=(0, 0)):
    """A truth sample at `SIZE`: (RGB image, its segmentation record), moved by `shift`."""
    rgb = cv2.cvtColor(cv2.imread(str(DATA / f"{name}.png")), cv2.COLOR_BGR2RGB)
    labels = cv2.imread(str(DATA / f"{name}_labels.png"), cv2.IMREAD_UNCHANGED)
    truth = json.loads((DATA / f"{name}.json").read_text())
    dx, dy = shift
    if shift != (0, 0):
        rgb = np.roll(rgb, (dy, dx), axis=(0, 1))
        labels = np.roll(labels, (dy, dx), axis=(0, 1))
        for r in truth["regions"]:
            r["root"] = [r["root"][0] + dx, r["root"][1] + dy]
            r["tips"] = [[x + dx, y + dy] for x, y in r["tips"]]
    rgb = cv2.resize(rgb, (SIZE, SIZE), interpolation=cv2.INTER_AREA)
    return rgb, hairstyle_from_truth(labels, truth, size=SIZE)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    out = tmp_path_factory.mktemp("hairstyle") / "kf.json"
    frames = [sample("cel_001"), sample("cel_001", SHIFT)]
    result = fit_hairstyle([f[0] for f in frames], segment=[f[1] for f in frames],
                           settings=TINY, out=out)  # fmt: skip
    return result, frames, out


def test_one_bundle_per_lock_a_cap_and_a_head(fitted):
    result, frames, out = fitted
    kf = load_keyframes(out)
    locks = [r for r in frames[0][1].regions if r.kind == "lock"]
    kinds = [b.kind for b in kf.bundles]
    assert kinds.count("lock") == len(locks) and kinds.count("cap") in (1, 2)  # cap halves
    names = [b.name for b in kf.bundles]
    assert len(set(names)) == len(names)
    assert kf.head is not None and all(r > 0 for r in kf.head.radii)
    assert all(len(b.keyframes) == 2 for b in kf.bundles)
    assert result.as_json()["frames"][0]["locks"]


def test_roots_on_the_head_and_guides_not_crumpled(fitted):
    result, _, _ = fitted
    kf = result.keyframes
    for b in kf.bundles:
        if b.kind != "lock":
            continue
        for k in b.keyframes:
            p = plausibility(k, kf.head)
            assert ROOT_RANGE[0] <= p["root_radius"] <= ROOT_RANGE[1], (b.name, p)
            assert p["length_ratio"] <= CRUMPLE, (b.name, p)


def test_visible_parts_match_the_regions(fitted):
    result, _, _ = fitted
    for report in result.reports:
        ious = [row["iou"] for row in report.locks if row["kind"] == "lock"]
        assert np.median(ious) >= LOCK_IOU_MEDIAN, report.locks
        assert report.hair_iou >= HAIR_IOU


def _obj_meshes(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """An OBJ's objects: name → (vertices, faces), read independently of hairfit."""
    objects, verts, name = {}, [], None
    for line in path.read_text().splitlines():
        if line.startswith("o "):
            name = line[2:].strip()
            objects[name] = []
        elif line.startswith("v "):
            verts.append([float(v) for v in line.split()[1:4]])
        elif line.startswith("f "):
            objects[name].append([int(p.split("/")[0]) - 1 for p in line.split()[1:4]])
    verts = np.asarray(verts)
    return {n: (verts, np.asarray(f)) for n, f in objects.items()}


def _far_first(meshes, camera):
    w, h = camera.image_size
    tris = []
    for n, (v, f) in enumerate(meshes.values()):
        px = v @ camera.matrix[:2, :3].T + camera.matrix[:2, 3]
        depth = v @ camera.matrix[2, :3] + camera.matrix[2, 3]
        for face in f:
            tris.append((depth[face].mean(), n + 1, px[face]))
    tris.sort(key=lambda t: -t[0])
    labels = np.zeros((h, w), np.int32)
    for _, n, p in tris:
        cv2.fillConvexPoly(labels, np.round(p * 16 - 8).astype(np.int32), n, cv2.LINE_8, 4)
    return labels


def test_depth_order_through_the_exported_obj(fitted, tmp_path):
    result, frames, _ = fitted
    kf = result.keyframes
    obj = export_obj(kf, tmp_path)[0]
    meshes = _obj_meshes(obj)
    names = list(meshes)
    shown = _far_first(meshes, kf.camera)
    alone = {n: _far_first({n: meshes[n]}, kf.camera) > 0 for n in names}
    label_of = {row["name"]: row["label"] for row in result.reports[0].locks}
    bundle_of = {v: k for k, v in label_of.items()}
    checked = 0
    for near, far in frames[0][1].nearer:
        if near not in bundle_of or far not in bundle_of:
            continue
        a, b = bundle_of[near], bundle_of[far]
        both = alone[a] & alone[b]
        if both.sum() < 15:
            continue
        won = (shown[both] == names.index(a) + 1).mean()
        lost = (shown[both] == names.index(b) + 1).mean()
        assert won > lost, (a, b, won, lost)
        checked += 1
    assert checked >= 1


def test_a_sequence_keeps_names_and_resume_does_not_refit(fitted):
    result, frames, out = fitted
    first, second = result.reports
    assert second.new == [] and second.held == []
    assert {r["name"]: r["label"] for r in first.locks} == {
        r["name"]: r["label"] for r in second.locks
    }
    before = out.read_bytes()
    t0 = time.perf_counter()
    again = fit_hairstyle([f[0] for f in frames], segment=[f[1] for f in frames],
                          settings=TINY, out=out, resume=True)  # fmt: skip
    assert again.reports == [] and time.perf_counter() - t0 < 10
    assert out.read_bytes() == before
    assert [b.name for b in again.keyframes.bundles] == [b.name for b in result.keyframes.bundles]


def test_lock_colour_sheet(fitted):
    result, frames, _ = fitted
    sheet = lock_colour_sheet(result.keyframes, frames[1][0])
    assert sheet.shape == (SIZE, 3 * SIZE, 3)
    front, side = sheet[:, SIZE : 2 * SIZE], sheet[:, 2 * SIZE :]
    assert (front.min(axis=2) < 200).sum() > 200 and (side.min(axis=2) < 200).sum() > 50


def test_a_far_lock_is_free_under_a_nearer_one_and_fitted_to_both_pieces():
    from fit.solving.hairstyle import TruthRegion
    from fit.solving.init import first_guess, frame_camera
    from fit.solving.joint import hidden_by_nearer, region_target
    from fit.solving.loss import LossWeights, encode
    from fit.solving.stage_data import make_data

    size = 160
    near = np.zeros((size, size), bool)
    near[70:90, 30:130] = True
    far = np.zeros((size, size), bool)
    far[20:140, 70:90] = True
    far &= ~near  # two pieces, above and below the nearer band
    regions = [TruthRegion(1, "lock", far, 0, 1, (80.0, 20.5), [(80.0, 139.5)]),
               TruthRegion(2, "lock", near, 1, 1, (30.5, 80.0), [(129.5, 80.0)])]  # fmt: skip
    hidden = hidden_by_nearer(regions[0], regions)
    assert hidden[70:90, 30:130].all() and not hidden[near.shape[0] - 1].any()
    assert not hidden_by_nearer(regions[1], regions).any()  # nothing is nearer than it

    target = region_target(regions[0], hidden)
    assert np.array_equal(target.mask, far)  # both pieces, not the larger alone
    rows = np.nonzero(target.skeleton)[0]
    assert rows.min() < 40 and rows.max() > 120  # the guide runs on through the band
    assert not (target.hidden & far).any()

    camera = frame_camera((size, size), (80.0, 80.0))
    guess = first_guess(target, camera)
    data = make_data(target, camera, size, encode(guess), LossWeights())
    weight = np.asarray(data.weight)
    assert weight[80, 50] == 0.0 and weight[80, 80] == 0.0  # under the band: free
    assert weight[80, 10] > 0.0 and weight[30, 80] > 0.0  # paper and the lock: counted
    plain = make_data(region_target(regions[0]), camera, size, encode(guess), LossWeights())
    assert np.asarray(plain.weight)[80, 50] > 0.0  # without the hidden mask it counts


def test_the_joint_target_of_a_bundle_with_the_others_held():
    from fit.solving.hairstyle import TruthRegion
    from fit.solving.joint import joint_target, region_target

    size = 40
    far, near = np.zeros((size, size), bool), np.zeros((size, size), bool)
    far[5:35, 5:20] = True
    near[5:35, 20:30] = True
    hair = far | near
    s_far = far.copy()
    s_far[5:35, 20:25] = True  # runs on under the near bundle
    s_far[36:39, 5:20] = True  # and overshoots its region off the hair
    s_near = near.copy()
    s_near[5:35, 17:20] = True  # overshoots onto the far region
    covers, order, regions = [s_far, s_near], [0, 1], [far, near]
    base = [region_target(TruthRegion(i + 1, "lock", r, order[i], 1, (12.0, 5.5), []))
            for i, r in enumerate(regions)]  # fmt: skip

    t_far = joint_target(0, covers, order, regions, hair, base[0])
    assert t_far.hidden[s_near].all()  # under the near bundle: free
    assert np.array_equal(t_far.mask & ~s_near, far & ~s_near)

    t_near = joint_target(1, covers, order, regions, hair, base[1])
    assert t_near.mask[near].all()
    assert not t_near.mask[5:35, 17:20].any()  # hiding the far one's region: wrong
    assert not t_near.hidden[5:35, 17:20].any()
    assert t_near.hidden[36:39, 5:20].all()  # hiding its overshoot is as good as not


def test_one_joint_solve_lowers_the_joint_loss_of_the_first_fit(monkeypatch):
    # `fit_hairstyle(joint_steps=N)`: every bundle solved at once on the joint loss. It
    # lowers the loss it starts from, its gradient is the loss's (a central difference
    # along a random direction), and every bundle comes back scored against its region.
    import fit.solving.joint_solve as js

    seen = {}
    objective, solve = js.joint_objective, js.joint_solve

    def objective_spy(*args):
        seen["objective"] = objective(*args)
        return seen["objective"]

    def solve_spy(*args):
        out = solve(*args)
        seen["ious"], seen["losses"] = out[1], out[2]
        return out

    monkeypatch.setattr(js, "joint_objective", objective_spy)
    monkeypatch.setattr(js, "joint_solve", solve_spy)
    rgb, hs = sample("cel_001")
    fit_hairstyle([rgb], segment=[hs], settings=TINY, sweeps=0, joint_steps=10)
    before, after = seen["losses"]
    assert after < before, seen["losses"]
    assert len(seen["ious"]) == len(hs.regions) + 1  # the cap is two halves
    assert all(0.0 <= v <= 1.0 for v in seen["ious"].values())
    value_and_grad, x0, _, _ = seen["objective"]
    x = np.asarray(x0, np.float64)
    direction = np.random.default_rng(0).normal(size=x.shape)
    direction /= np.linalg.norm(direction)
    slope = float(value_and_grad(x)[1] @ direction)
    eps = 1e-3
    central = (value_and_grad(x + eps * direction)[0] - value_and_grad(x - eps * direction)[0]) / (
        2 * eps
    )
    assert abs(central - slope) <= 0.05 * abs(slope) + 1e-6, (central, slope)


def test_a_batch_cut_is_a_whole_hairstyle_and_resumes_at_its_first_unreported_frame(
    fitted, tmp_path
):
    """`hairfit batch` on a cut without a lock named: the hairstyle fit, its report and
    sheet; stopped between frame 1's keyframes and its report, the rerun fits frame 1 only."""
    from fit.batch import cut_fingerprint, run_batch

    _, frames, _ = fitted
    cut = tmp_path / "cuts" / "hair"
    cut.mkdir(parents=True)
    for k, (rgb, _) in enumerate(frames):
        cv2.imwrite(str(cut / f"f{k}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    face = json.loads((DATA / "cel_001.json").read_text())["face"]
    (cut / "cut.json").write_text(json.dumps({"face": [v * SIZE / 384 for v in face]}))
    out = tmp_path / "out"
    (row,) = run_batch(tmp_path / "cuts", out, workers=0, settings=TINY)["cuts"]
    assert (row["status"], row["reason"], row["fitted"]) == ("ok", "", 2)
    assert 0.3 < row["iou_worst"] <= row["iou_median"] <= 1.0
    kf = load_keyframes(out / "hair" / "keyframes.json")
    assert kf.frames == [0.0, 1.0] and kf.head is not None
    assert {b.kind for b in kf.bundles} == {"lock", "cap"}  # at 160 px it finds fewer locks
    rows = json.loads((out / "hair" / "frames.json").read_text())
    assert [len(r["locks"]) > 0 for r in rows] == [True, True]
    sheet = cv2.imread(str(out / "hair" / "sheet.png"))
    assert sheet.shape[0] == 2 * (SIZE + 4) and sheet.shape[1] == 3 * SIZE

    (out / "hair" / "frames.json").write_text(json.dumps(rows[:1]))
    status = {"status": "running", "fingerprint": cut_fingerprint(cut)}
    (out / "hair" / "status.json").write_text(json.dumps(status))
    (again,) = run_batch(tmp_path / "cuts", out, workers=0, settings=TINY)["cuts"]
    assert (again["status"], again["fitted"]) == ("ok", 1)
    after = json.loads((out / "hair" / "frames.json").read_text())
    assert after[0] == rows[0] and after[1]["frame"] == rows[1]["frame"]
    assert load_keyframes(out / "hair" / "keyframes.json").frames == [0.0, 1.0]
    (skipped,) = run_batch(tmp_path / "cuts", out, workers=0, settings=TINY)["cuts"]
    assert (skipped["status"], skipped["fitted"]) == ("skipped", 0)
