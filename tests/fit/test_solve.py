"""One frame with Optimistix (`fit/solve.py`): accuracy on drawn locks, both solvers."""

import dataclasses
import functools

import numpy as np
import pytest

from fit.solving.init import first_guess, frame_camera
from fit.solving.settings import SolveSettings
from fit.solving.solve import fit_guess
from tests.fit._fitdata import SMALL, SYNTHETIC, manifest, truth_target


@functools.cache
def _fit(index, settings=SMALL):
    """Shipped synthetic frame `index` fitted from its first guess (once per settings: the
    tests only read the results)."""
    entry = manifest(SYNTHETIC)[index]
    target = truth_target(SYNTHETIC, entry)
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam, children=entry["k"])
    return entry, guess, fit_guess(target, cam, guess, settings)


def test_unsplit_drawn_lock_bfgs():
    # Accuracy item 2 on an unsplit drawn lock (ground-truth mask as the target).
    entry, guess, result = _fit(0)
    assert result.iou >= 0.92, result
    assert np.isfinite(result.loss) and result.iterations > 0 and not result.fallback
    assert result.keyframe.u > 0.9
    assert np.all(np.isfinite(result.keyframe.control_points))


def test_levenberg_marquardt_improves_on_the_first_guess():
    # The sharp stage: with the first guess as wide as the drawing, the blurry σ = 0.5
    # stage lowers its own loss but not the near-hard IoU.
    lm = dataclasses.replace(SMALL, solver="lm", stages=SMALL.stages[1:2])
    entry, guess, result = _fit(
        0, dataclasses.replace(lm, stages=(dataclasses.replace(lm.stages[0], steps=0),))
    )
    entry, guess, fitted = _fit(
        0, dataclasses.replace(lm, stages=(dataclasses.replace(lm.stages[0], steps=8),))
    )
    assert fitted.iou > result.iou + 0.01
    assert fitted.iterations == 8 or not fitted.fallback


def test_split_drawn_lock():
    # lock_001 (q = 2): the first guess reads the width from the covered mask and the
    # ratios from the drawn children.
    entry, guess, result = _fit(1)
    assert result.iou >= 0.92, result.iou
    assert abs(result.keyframe.u - entry["u"]) <= 0.03


DRAWN_IN_CI = 8
"""The first 8 of the 24 shipped synthetic frames (every q, q = 1–3 at least twice): all 24
would take the suite minutes; `hairfit bench fit` fits the 24 with every start (`iou_min`)."""


@pytest.fixture(scope="module")
def drawn_fits():
    # Accuracy item 2 at full size: shipped synthetic frames (drawn in 2D, not by the
    # model), their ground-truth masks as the targets, the shipped stages from one start
    # (the (β, u) starts buy β and u, not outline).
    entries = manifest(SYNTHETIC)[:DRAWN_IN_CI]
    return [
        (entry, _fit(i, SolveSettings(starts=((0.0, 0.0),)))[2]) for i, entry in enumerate(entries)
    ]


def test_drawn_locks_every_frame_and_median(drawn_fits):
    ious = [result.iou for _, result in drawn_fits]
    low = [(e["file"], round(r.iou, 3)) for e, r in drawn_fits if r.iou < 0.92]
    assert {e["k"] for e, _ in drawn_fits} == {1, 2, 3, 4}
    assert len(ious) == DRAWN_IN_CI and not low, low
    assert float(np.median(ious)) >= 0.95, np.median(ious)
    assert not any(r.fallback and "diverged" in r.message for _, r in drawn_fits)


def test_children_auto_on_drawn_locks():
    # `--children auto`: the extraction's estimate and its neighbours, the best by the
    # penalised score. Frames of every q; the tests' small settings.
    from fit.extraction.frame import load_frame
    from fit.extraction.lock import extract_lock
    from fit.solving.sequence import choose_children

    entries = [e for e in manifest(SYNTHETIC)][:10]
    right = 0
    for entry in entries:
        target = extract_lock(load_frame(SYNTHETIC / entry["file"]), seed=tuple(entry["seed_xy"]))
        cam = frame_camera(target.image_size, target.root)
        q, _ = choose_children(
            target, cam, (target.children - 1, target.children, target.children + 1), SMALL
        )
        right += q == entry["k"]
    assert right >= 0.9 * len(entries), right


def test_a_lock_in_a_large_frame_is_fitted_in_a_window_around_it():
    # lock_001 pasted into a 768² frame at the same pixel size, off-centre: the stages fit
    # a square around the lock, so the fit matches the one of the 256² frame.
    from fit.extraction.target import target_from_mask
    from fit.io.masks import read_mask
    from fit.solving.stage_data import lock_window

    entry = manifest(SYNTHETIC)[1]
    small = read_mask(SYNTHETIC / entry["mask"])
    large = np.zeros((768, 768), bool)
    large[400:656, 60:316] = small
    target = target_from_mask(large)
    x0, y0, side = lock_window(target)
    ys, xs = np.nonzero(large)
    assert x0 <= xs.min() and xs.max() < x0 + side and y0 <= ys.min() and ys.max() < y0 + side
    assert side < 300
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam, children=2)
    result = fit_guess(target, cam, guess, SMALL)
    _, _, at_256 = _fit(1)
    assert result.iou >= 0.92 and result.iou >= at_256.iou - 0.03, (result.iou, at_256.iou)
    assert abs(result.keyframe.u - at_256.keyframe.u) <= 0.05


def test_line_art_widths():
    from fit.solving.settings import LineArt

    assert (LineArt().grow, LineArt().shut) == (0.0, 0.0)
    assert (LineArt(2.0).grow, LineArt(2.0).shut) == (1.0, 1.0)  # centred on the edge
    assert (LineArt(2.0, outside=True).grow, LineArt(2.0, outside=True).shut) == (2.0, 1.0)
    assert (LineArt(2.0).hidden_gap, LineArt(2.0, outside=True).hidden_gap) == (0.0, 2.0)
    # The extraction's boundary `bias` beyond the line's middle (off by default): the mesh is
    # grown by as much more, the closing unchanged, and each gap looks narrower by it each side.
    biased = LineArt(2.0, outside=True, bias=0.1)
    assert biased.grow == pytest.approx(2.1) and biased.shut == 1.0
    assert biased.hidden_gap == pytest.approx(2.2)
    assert LineArt(bias=0.1).grow == 0.0  # no line modelled, nothing to bias
    with pytest.raises(ValueError, match="width"):
        LineArt(-1.0)
    with pytest.raises(ValueError, match="bias"):
        LineArt(2.0, bias=-0.1)


def test_the_line_shuts_gaps_narrower_than_itself_in_the_target():
    """Two prongs 2 px apart: a 3 px line shuts the gap, and the mesh is grown per stage."""
    from fit.extraction.target import target_from_mask
    from fit.solving.loss import LossWeights, encode
    from fit.solving.settings import LineArt
    from fit.solving.stage_data import make_data

    mask = np.zeros((64, 64), bool)
    mask[8:20, 20:44] = True  # the trunk
    mask[20:56, 20:31] = True  # two prongs, columns 31 and 32 between them empty
    mask[20:56, 33:44] = True
    target = target_from_mask(mask, root=(32.0, 8.0))
    cam = frame_camera(target.image_size, target.root)
    params = encode(first_guess(target, cam, children=2))
    plain = make_data(target, cam, 64, params, LossWeights())
    lined = make_data(target, cam, 64, params, LossWeights(), line=LineArt(3.0))
    assert plain.grow == 0.0 and lined.grow == 1.5
    gap = np.asarray(plain.mask)[30:50, 31:33]
    assert gap.max() == 0.0 and np.asarray(lined.mask)[30:50, 31:33].min() == 1.0
    grown = np.asarray(lined.mask).sum() - np.asarray(plain.mask).sum()
    # 1.5 px round the outer outline (~145 px), and the gap's 72 px: ~290 (thresholding
    # the distance at pixel centres grew it by whole pixels: ~215)
    assert 270 < grown < 310, grown
    half = make_data(target, cam, 32, params, LossWeights(), line=LineArt(3.0, outside=True))
    assert half.grow == pytest.approx(1.5)  # 3 px at the frame's size, at half the size


def test_the_grown_target_keeps_its_area_to_a_fraction_of_a_pixel():
    """A disc grown by half a line: coverage by the signed distance gives the grown disc's
    area; thresholding it at pixel centres would grow the disc by over a pixel (fits a
    fraction of a pixel too wide on a diagonal lock)."""
    from fit.extraction.target import target_from_mask
    from fit.solving.loss import LossWeights, encode
    from fit.solving.settings import LineArt
    from fit.solving.stage_data import make_data

    yy, xx = np.mgrid[:96, :96] + 0.5
    mask = (xx - 48.3) ** 2 + (yy - 47.6) ** 2 < 20.0**2
    target = target_from_mask(mask, root=(48.0, 28.0))
    cam = frame_camera(target.image_size, target.root)
    params = encode(first_guess(target, cam, children=1))
    lined = make_data(target, cam, 96, params, LossWeights(), line=LineArt(2.0))
    area = float(np.asarray(lined.mask).sum())
    assert area == pytest.approx(np.pi * 21.0**2, rel=0.01), (area, np.pi * 21.0**2)


def test_the_closed_silhouette_of_a_lock_without_gaps_is_the_mesh_grown_by_the_rest():
    """Grown by a whole line and shrunk by half of it, a lock with no gap narrower than the
    line is the mesh grown by half a line (here rendered 4× finer and sharp, then averaged
    down), on its diagonal edges too: shrinking on the frame's own pixels would leave a
    diagonal edge's staircase up to half a pixel out."""
    import cv2
    import jax.numpy as jnp

    from fit.scoring import iou
    from fit.solving.loss import LossWeights, encode
    from fit.solving.optimise import _projected
    from fit.solving.settings import LineArt
    from fit.solving.silhouette import hard_silhouette
    from fit.solving.stage_data import make_data
    from model import SilhouetteSettings, mesh_faces, soft_silhouette

    entry = manifest(SYNTHETIC)[0]  # unsplit
    target = truth_target(SYNTHETIC, entry)
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam, children=entry["k"])
    params = encode(guess)
    h, w = target.image_size
    data = make_data(target, cam, max(h, w), params, LossWeights(), line=LineArt(2.0, True))
    closed = hard_silhouette(guess.topology, params, data, shut=1.0)

    xy = 4 * _projected(guess.topology, params, data)
    sharp = SilhouetteSettings(1e-3, capacity=1 << 16, grow=4.0)
    fine = soft_silhouette(xy, jnp.asarray(mesh_faces(guess.topology)), (4 * w, 4 * h), sharp)
    grown = cv2.resize(np.asarray(fine.image, np.float32), (w, h), interpolation=cv2.INTER_AREA)
    assert iou(closed, grown > 0.5) >= 0.99, iou(closed, grown > 0.5)

    # The same closing to a fraction of a pixel (`closed_coverage`): the area the 4× finer
    # render covers, and whole pixels where the rounded one is deep in or out.
    from scipy import ndimage as ndi

    from fit.solving.silhouette import closed_coverage

    share = closed_coverage(guess.topology, params, data, shut=1.0)
    assert share.sum() == pytest.approx(grown.sum(), rel=0.005), (share.sum(), grown.sum())
    edge = (share > 0.05) & (share < 0.95)
    assert edge.sum() > 0.5 * len(target.contour), edge.sum()
    deep = ndi.distance_transform_edt(~edge) > 1.5
    assert np.array_equal((share > 0.5)[deep], closed[deep])


def test_the_starts_solved_in_turn_are_the_starts_solved_batched():
    """`SolveSettings.batch`: a stage's starts one after another (on the CPU the faster,
    and there the default) or in one `vmap` are the same solve, to round-off over a few
    steps."""
    import jax

    from fit.solving.loss import encode
    from fit.solving.optimise import solve_stage
    from fit.solving.settings import Stage
    from fit.solving.solve import starts_of
    from fit.solving.stage_data import make_data

    with pytest.raises(ValueError, match="batch"):
        SolveSettings(batch="both")
    with pytest.raises(ValueError, match="stages"):
        SolveSettings(stages=())
    # The default: one after another on the CPU, batched on an accelerator.
    assert SolveSettings().batch == "auto"
    assert SolveSettings().batched == (jax.default_backend() != "cpu")
    assert SolveSettings(batch="vmap").batched and not SolveSettings(batch="loop").batched
    entry = manifest(SYNTHETIC)[1]
    target = truth_target(SYNTHETIC, entry)
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam, children=entry["k"])
    starts = starts_of(encode(guess), SolveSettings())[:3]
    data = make_data(target, cam, 64, starts[0], SMALL.weights, b_over_a=guess.b / guess.a)
    solved = {}
    for batch in ("vmap", "loop"):
        settings = dataclasses.replace(SMALL, batch=batch)
        solved[batch], _ = solve_stage(guess.topology, starts, data, Stage(64, 0.3, 5), settings)
    batched, in_turn = solved["vmap"], solved["loop"]
    assert len(in_turn.params) == 3 and list(in_turn.steps) == list(batched.steps) == [5] * 3
    np.testing.assert_allclose(in_turn.loss, batched.loss, rtol=1e-4)
    for a, b in zip(in_turn.params, batched.params, strict=True):
        np.testing.assert_allclose(a.control_points, b.control_points, rtol=1e-3, atol=1e-4)
        np.testing.assert_allclose([a.u_logit, a.beta], [b.u_logit, b.beta], atol=1e-4)
    # Different starts went different ways (the test would pass on one start copied).
    assert len({(round(float(p.beta), 3), round(float(p.u_logit), 3)) for p in in_turn.params}) == 3


def test_thorough_settings_fit_at_the_frames_resolution_and_solve_every_start_through():
    from fit.solving.settings import DEFAULT_STAGES, THOROUGH_MAX_SIZE, thorough_settings

    for side, finest in ((200, 200), (256, 256), (300, 300), (512, 512), (1080, THOROUGH_MAX_SIZE)):
        settings = thorough_settings((side, side // 2), solver="lm")
        assert [s.size for s in settings.stages[-2:]] == [finest, finest]
        assert settings != SolveSettings(solver="lm")
        assert settings.stages[:2] == DEFAULT_STAGES[:2]
        assert settings.starts_through == len(settings.stages) and settings.solver == "lm"
    with pytest.raises(ValueError, match="starts_through"):
        SolveSettings(starts_through=0)


def test_thorough_settings_give_drawn_frames_the_stages_and_starts_only():
    """Up to 256² only a line outside the shape (toon renders) gets the thorough settings:
    the shipped sequence, with no line or a centred one, was fitted looser by them. Above,
    a drawn frame (no line or a centred one) gets their stages and starts, fitting the mask
    at the shipped σ with its own line and the shipped smoothness: the outlined region,
    the bias and the straighter offsets, tuned on toon renders, each fitted it looser."""
    from fit.solving.loss import LossWeights
    from fit.solving.settings import DEFAULT_STAGES, THOROUGH_SIGMA, LineArt, thorough_settings

    for line in (LineArt(), LineArt(2.0)):
        assert thorough_settings((256, 256), line=line) == SolveSettings(line=line)
        drawn = thorough_settings((512, 512), line=line)
        assert not drawn.outlined and drawn.line == line and drawn.weights == LossWeights()
        assert [s.sigma for s in drawn.stages[-2:]] == [DEFAULT_STAGES[-1].sigma] * 2
        assert [s.size for s in drawn.stages[-2:]] == [512, 512]
        assert drawn.starts_through == len(drawn.stages)
        assert len(drawn.starts) > len(SolveSettings.starts)
    toon = thorough_settings((256, 256), line=LineArt(2.0, outside=True))
    assert toon.outlined and [s.sigma for s in toon.stages[-2:]] == [THOROUGH_SIGMA] * 2


def test_thorough_settings_add_starts_hold_the_offsets_straighter_and_model_the_bias():
    """The shipped starts and two more, `LossWeights.smooth` raised, the
    extraction's boundary bias in the line model, and the outlined region fitted at a
    softer `σ`; a line given keeps its width and placement, and a field given overrides
    the thorough default."""
    from fit.extraction.lock import BOUNDARY_BIAS_PX
    from fit.solving.loss import LossWeights
    from fit.solving.settings import (
        THOROUGH_SIGMA,
        THOROUGH_SMOOTH,
        THOROUGH_STARTS_MORE,
        LineArt,
        thorough_settings,
    )

    settings = thorough_settings((512, 512), line=LineArt(2.0, outside=True))
    assert settings.outlined and not SolveSettings().outlined
    assert [s.sigma for s in settings.stages[-2:]] == [THOROUGH_SIGMA] * 2
    assert settings.starts == SolveSettings.starts + THOROUGH_STARTS_MORE
    assert len(set(settings.starts)) == len(settings.starts)
    assert settings.weights == LossWeights(smooth=THOROUGH_SMOOTH) != LossWeights()
    assert settings.line == LineArt(2.0, outside=True, bias=BOUNDARY_BIAS_PX)
    assert thorough_settings((512, 512)).line == LineArt(bias=BOUNDARY_BIAS_PX)
    assert thorough_settings((512, 512)).line.grow == 0.0  # no line: no bias either
    mine = LossWeights(smooth=0.25)
    assert thorough_settings((512, 512), weights=mine, starts=((0.0, 0.0),)).weights == mine
    assert thorough_settings((512, 512), starts=((0.0, 0.0),)).starts == ((0.0, 0.0),)


def test_starts_through_is_how_many_stages_every_start_is_solved_through(monkeypatch):
    """The shipped fit solves every start through all stages but the last, then the one of
    least loss alone; `starts_through` = all of them solves each to the end."""
    import fit.solving.solve as solve
    from fit.solving.settings import Stage

    entry = manifest(SYNTHETIC)[1]
    target = truth_target(SYNTHETIC, entry)
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam, children=entry["k"])
    assert guess.topology.children > 1  # else there is no multi-start
    solved = []
    real = solve.solve_stage

    def counting(topology, starts, *args, **kw):
        solved.append(len(starts))
        return real(topology, starts, *args, **kw)

    monkeypatch.setattr(solve, "solve_stage", counting)
    stages = (Stage(64, 0.3, 3), Stage(64, 0.3, 3), Stage(64, 0.02, 3))
    tiny = SolveSettings(stages=stages, starts=((0.25, 0.0), (0.55, -0.15)), batch="loop")
    counts = {}
    for through in (None, 1, 3, 9):
        solved.clear()
        result = fit_guess(target, cam, guess, dataclasses.replace(tiny, starts_through=through))
        counts[through] = list(solved)
        assert np.isfinite(result.loss)
    assert counts == {None: [2, 2, 1], 1: [2, 1, 1], 3: [2, 2, 2], 9: [2, 2, 2]}


def test_stages_that_differ_in_steps_only_share_one_compile():
    """A stage's steps are dynamic (`fit.solving.optimise._StepCap`): the solve stops after
    exactly that many (it does not converge in so few), and one compile serves every count."""
    from fit.solving.loss import encode
    from fit.solving.optimise import _solve_fn, solve_stage
    from fit.solving.settings import Stage
    from fit.solving.stage_data import make_data

    entry = manifest(SYNTHETIC)[0]
    target = truth_target(SYNTHETIC, entry)
    cam = frame_camera(target.image_size, target.root)
    guess = first_guess(target, cam, children=entry["k"])
    start = encode(guess)
    data = make_data(target, cam, 64, start, SMALL.weights, b_over_a=guess.b / guess.a)
    solved, capacity = solve_stage(guess.topology, [start], data, Stage(64, 0.3, 3), SMALL)
    fn = _solve_fn(guess.topology, SMALL.weights, capacity, "bfgs", SMALL.rtol, SMALL.atol, False)
    compiled, losses = fn._cache_size(), []
    for steps in (0, 3, 20):
        more, _ = solve_stage(guess.topology, [start], data, Stage(64, 0.3, steps), SMALL, capacity)
        assert list(more.steps) == [steps] and bool(more.ok[0])
        losses.append(float(more.loss[0]))
    assert fn._cache_size() == compiled
    assert losses[1] == float(solved.loss[0])  # the same three steps
    assert losses[2] < losses[0], losses  # (the first steps here are line-search trials)


def test_a_blurry_stage_grows_its_target_by_how_much_farther_out_its_soft_edge_lies():
    """SoftRas' product passes ½ outside a tube's outline
    (`fit.solving.settings.soft_edge_px`), the farther the blurrier, so a blurry stage
    thins the fit. With `SolveSettings.soft_edge` each stage's target is grown by how much
    farther out its edge lies than the last stage's (`stage_edge_px`), so that its minimum
    is the last stage's; the last stage is left as it is."""
    import dataclasses

    from fit.extraction.target import target_from_mask
    from fit.solving.loss import encode, render
    from fit.solving.optimise import pairs_for
    from fit.solving.settings import soft_edge_px, stage_edge_px
    from fit.solving.silhouette import hard_silhouette
    from fit.solving.stage_data import make_data

    assert soft_edge_px(0.02) == pytest.approx(0.1825, abs=1e-3)
    assert soft_edge_px(0.3) == pytest.approx(0.7067, abs=1e-3)
    shipped = SolveSettings()
    assert shipped.soft_edge
    assert stage_edge_px(shipped.stages[0], shipped) == pytest.approx(0.7067 - 0.1825, abs=1e-3)
    assert stage_edge_px(shipped.stages[-1], shipped) == 0.0
    off = dataclasses.replace(shipped, soft_edge=False)
    assert stage_edge_px(shipped.stages[0], off) == 0.0

    entry = manifest(SYNTHETIC)[1]
    drawn = truth_target(SYNTHETIC, entry)
    cam = frame_camera(drawn.image_size, drawn.root)
    guess = first_guess(drawn, cam, children=entry["k"])
    params = encode(guess)
    h, w = drawn.image_size
    full = make_data(drawn, cam, max(h, w), params, SMALL.weights)
    own = hard_silhouette(guess.topology, params, full)  # the pixels OpenGL would fill
    target = target_from_mask(own, root=tuple(drawn.root))
    size, sigma = max(h, w) // 2, 0.3
    misfit = {}
    for edge in (0.0, soft_edge_px(sigma)):
        data = make_data(target, cam, size, params, SMALL.weights, edge=edge)
        capacity = 2 * pairs_for(guess.topology, params, data, sigma)
        soft = np.asarray(render(guess.topology, params, data, sigma, capacity)[0])
        misfit[edge] = float(((soft - np.asarray(data.mask)) ** 2).sum())
    assert misfit[soft_edge_px(sigma)] < 0.5 * misfit[0.0], misfit
    # A stage above the frame's size fits it at its own size: the growth is in its pixels.
    at_own = make_data(target, cam, max(h, w), params, SMALL.weights, edge=0.5)
    above = make_data(target, cam, 4 * max(h, w), params, SMALL.weights, edge=0.5)
    assert np.array_equal(np.asarray(above.mask), np.asarray(at_own.mask))


def test_an_outlined_fit_matches_the_outlined_region_grown_by_each_stages_whole_edge():
    """`SolveSettings.outlined`: where a line is modelled the loss's target is the
    drawing's outlined region (`Target.outlined_distance`) grown by the line's bias and the
    stage's whole soft edge (the last stage's too, at `OUTLINED_EDGE_LAYERS`), matched by
    the mesh grown by the line; without a line, without the region, or not asked for, the
    mask grown as before."""
    from fit.solving.loss import encode
    from fit.solving.settings import (
        OUTLINED_EDGE_LAYERS,
        LineArt,
        Stage,
        soft_edge_px,
        stage_edge_px,
    )
    from fit.solving.stage_data import make_data

    entry = manifest(SYNTHETIC)[1]
    plain = truth_target(SYNTHETIC, entry)
    assert plain.outlined_distance is None  # a mask as given: no drawing seen
    # Any region will do: the mask's own distance moved out by 0.7 px, as a drawing's.
    outlined_distance = plain.distance - np.float32(0.7)
    target = dataclasses.replace(plain, outlined_distance=outlined_distance)
    cam = frame_camera(target.image_size, target.root)
    params = encode(first_guess(target, cam, children=entry["k"]))
    h, w = target.image_size
    line, edge = LineArt(2.0, outside=True, bias=0.1), 0.25

    def coverage(target, line, outlined):
        data = make_data(
            target, cam, max(h, w), params, SMALL.weights, line=line, edge=edge,
            outlined=outlined,
        )  # fmt: skip
        assert data.grow == pytest.approx(line.grow)  # the mesh grown as before
        return np.asarray(data.mask)

    expected = np.clip(0.5 - (outlined_distance - 0.1 - edge), 0.0, 1.0)
    np.testing.assert_allclose(coverage(target, line, True), expected, atol=1e-6)
    from_mask = np.clip(0.5 - (plain.distance - line.shut - edge), 0.0, 1.0)
    np.testing.assert_allclose(coverage(target, line, False), from_mask, atol=1e-6)
    np.testing.assert_allclose(coverage(plain, line, True), from_mask, atol=1e-6)
    bare = np.clip(0.5 - (plain.distance - edge), 0.0, 1.0)
    np.testing.assert_allclose(coverage(target, LineArt(), True), bare, atol=1e-6)

    stages = (Stage(128, 0.3, 1), Stage(512, 0.1, 1))
    settings = SolveSettings(stages=stages, outlined=True)
    for stage in stages:
        whole = soft_edge_px(stage.sigma, OUTLINED_EDGE_LAYERS)
        assert stage_edge_px(stage, settings) == pytest.approx(whole) and whole > 0.1
    assert stage_edge_px(stages[-1], dataclasses.replace(settings, outlined=False)) == 0.0


def test_the_line_arts_closing_is_neither_thinned_nor_open_at_a_narrow_gap():
    """`closed_silhouette` (the reported IoU's, with a line) against exact closings: a disk
    grown by a line and shrunk by half of it is the disk grown by half a line, to 0.03 px
    of boundary on average over disks of random radius and sub-pixel centre (the finer
    grid alone would leave it thin). Two disks 1.2 px apart, grown by 1 px and
    shrunk by 0.5, are joined across the gap, which the disks grown by the difference
    leave open (the finer grid's part); grown by 0.5 px (less than half the gap), not."""
    from fit.solving.silhouette import closed_silhouette, closing_supersample

    assert all(closing_supersample((s, s)) % 2 == 1 for s in (64, 256, 700, 1080, 4000))
    rng = np.random.default_rng(7)
    size = 48

    def disks(centres, r):
        def render(k, grow):
            px = (np.arange(size * k) + 0.5) / k
            d2 = [(px[None, :] - cx) ** 2 + (px[:, None] - cy) ** 2 for cx, cy in centres]
            return np.min(d2, axis=0) < (r + grow) ** 2

        return render

    errors = []
    for _ in range(24):
        centre, r = rng.uniform(20, 28, 2), rng.uniform(6, 16)
        closed = closed_silhouette(disks([centre], r), (size, size), 2.0, 1.0)
        exact = disks([centre], r + 1.0)(1, 0.0)
        errors.append((int(closed.sum()) - int(exact.sum())) / (2 * np.pi * (r + 1.0)))
    assert abs(np.mean(errors)) < 0.03, errors

    r, gap = 8.0, 1.2
    middle = 24.5  # pixel (24, 24)'s centre
    pair = disks([(middle - r - gap / 2, middle), (middle + r + gap / 2, middle)], r)
    assert not pair(1, 0.5)[24, 24]
    assert closed_silhouette(pair, (size, size), 1.0, 0.5)[24, 24]
    assert not closed_silhouette(pair, (size, size), 0.5, 0.25)[24, 24]
