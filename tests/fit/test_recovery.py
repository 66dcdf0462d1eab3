"""Accuracy item 1's pipeline (issue 5) at 256²: bundles drawn by OpenGL from known
keyframes, extracted and fitted (`fit/bench/recovery.py`), with the shipped settings and one
bundle with the thorough ones. The line model and the extraction are checked here; the
bars themselves are met at 512² with the thorough settings (`test_accuracy_at_512.py`,
`hairfit bench recovery`), and where the shipped settings miss them at 256² a test holds them to
what was measured (at 128² a child is 1–3 px wide and the outline IoU says
little)."""

import math

import numpy as np
import pytest

from fit.bench.recovery import (
    IOU_BAR,
    Recovery,
    bench_configurations,
    beta_error_deg,
    beta_mirrored,
    extract_drawing,
    inside_difference,
    iou_of_truth,
    misses,
    random_configuration,
    ratio_error,
    recover,
    render,
    silhouette,
    summary,
    true_params,
)
from fit.extraction.lock import BOUNDARY_BIAS_PX
from fit.solving.settings import LineArt, SolveSettings, Stage, thorough_settings

CONFIGURATIONS = 8
"""Two per q in CI (the first 8 of the bench's 20: same seed); `hairfit bench fit` runs 20."""
SIZE = 256
SHIPPED_AT_256 = {"iou": 6, "u": 1, "ratios": 2, "beta": 3}
"""How many of CI's 8 bundles (6 split, 6 with `β` observable) meet each of item 1's bars
with the shipped settings at 256², at least: the fewest over three draws of the chaotic
fits (the starts' `β` as shipped and moved by ±1e-4 rad; `docs/experiments.md`). The bars
themselves are met at 512² with `--thorough` (`test_accuracy_at_512.py`)."""


@pytest.fixture(scope="module")
def renderer():
    from fit.rendering.toon import ToonRenderer

    renderer = ToonRenderer()
    yield renderer
    renderer.release()


@pytest.fixture(scope="module")
def recoveries(renderer):
    configs = bench_configurations(SIZE, CONFIGURATIONS)
    return [recover(c, renderer, SolveSettings()) for c in configs]


@pytest.fixture(scope="module")
def drawn(renderer):
    """CI's configurations and the extraction of their drawings, not fitted."""
    configs = bench_configurations(SIZE, CONFIGURATIONS)
    return [(c, extract_drawing(c, render(c, renderer))) for c in configs]


def test_the_fitted_bundle_is_the_drawn_one_not_the_drawing_grown_by_its_line(recoveries):
    """The fit's bare silhouette against the true one, on the exact near-hard silhouette
    (`fit.solving.silhouette.IOU_SIGMA`): median ≥ 0.96, min ≥ 0.90 (not the issue's bar:
    a floor). The extraction gives the toon's outline middle, a pixel outside the bundle;
    a fit that took that for the bare silhouette would come out too wide."""
    truth = [r.iou_truth for r in recoveries]
    assert np.median(truth) >= 0.96 and min(truth) >= 0.90, np.round(truth, 3)


def test_the_line_model_places_the_boundary_where_the_extraction_does(renderer, recoveries, drawn):
    """`fit.extraction.lock.BOUNDARY_BIAS_PX` (`LineArt.bias`, which `thorough_settings`
    models): CI's 8 keyframes, their silhouettes closed by the line model, against the
    extraction of their drawings (no fit) score a median IoU at least 0.008 higher with the
    bias than without (`Recovery.iou_of_truth`, as the recovery runs), and a higher min."""
    line = LineArt(renderer.style.outline_px, outside=True, bias=BOUNDARY_BIAS_PX)
    unbiased = [r.iou_of_truth for r in recoveries]
    biased = [iou_of_truth(config, target, line) for config, target in drawn]
    assert np.median(biased) >= np.median(unbiased) + 0.008, (
        np.round(biased, 4), np.round(unbiased, 4),
    )  # fmt: skip
    assert min(biased) > min(unbiased)


def test_the_extraction_puts_the_boundary_where_its_bias_says(renderer, drawn):
    """`fit.extraction.lock.BOUNDARY_BIAS_PX`, measured directly (`boundary_offset`: the
    keyframe's closed silhouette to a fraction of a pixel against the extracted mask, no
    fit): on CI's 8 drawings the median signed offset is within 0.05 px of the bias, and
    the boundary at most 0.30 px from the line's middle on average (whole pixels alone put
    about ¼ px there)."""
    from fit.bench.recovery import boundary_offset

    line = LineArt(renderer.style.outline_px, outside=True)
    offsets = [boundary_offset(config, target, line) for config, target in drawn]
    mean_abs, signed = np.median(offsets, axis=0)
    assert abs(signed - BOUNDARY_BIAS_PX) <= 0.05, np.round(offsets, 3)
    assert mean_abs <= 0.30, np.round(offsets, 3)


def test_the_outlined_region_is_the_keyframe_grown_by_its_line_to_a_tenth_of_a_pixel(
    renderer, drawn
):
    """`fit.extraction.target.Target.outlined_distance` (what `thorough_settings` fits):
    where the drawing's background begins, against the keyframe's mesh grown by the toon's
    line (`boundary_offset(outlined=True)`, no fit): on CI's 8 drawings the median signed
    offset within 0.04 px and the mean distance at most 0.15 px (the mask's edge, whole
    pixels, lies farther)."""
    from fit.bench.recovery import boundary_offset

    line = LineArt(renderer.style.outline_px, outside=True)
    offsets = [boundary_offset(config, target, line, outlined=True) for config, target in drawn]
    mean_abs, signed = np.median(offsets, axis=0)
    assert abs(signed) <= 0.04, np.round(offsets, 3)
    assert mean_abs <= 0.15, np.round(offsets, 3)


def test_an_unsplit_bundle_scores_the_bar_against_the_extraction_of_its_drawing(recoveries):
    """The line model (`fit.solving.settings.LineArt`) and the extraction agree where no
    gap is shut: each unsplit bundle's own keyframe, scored as a fit is, reaches the IoU
    bar. With children they need not: the line hides the start of the gaps."""
    unsplit = [round(r.iou_of_truth, 4) for r in recoveries if r.children == 1]
    assert len(unsplit) >= 2 and min(unsplit) >= IOU_BAR, unsplit


@pytest.mark.parametrize("k", [2, 14])  # three children each
def test_the_extraction_keeps_a_childs_tip_drawn_in_line_only_beside_a_sliver(renderer, k):
    """Where a child's tip is narrower than its outline it is drawn as one dark stroke, and
    here it runs beside the sliver of white that the children's outlines shut in at their
    fork (`fit.extraction.lock._claim_tip_strokes`): the tip is kept, every pixel of the
    true silhouette within 1.5 px of the extracted mask (counted as a region of its own,
    the sliver would leave the stroke between two regions and cut the tip short)."""
    from scipy import ndimage as ndi

    config = bench_configurations(SIZE, 15)[k]
    target = extract_drawing(config, render(config, renderer))
    outside = ndi.distance_transform_edt(~target.mask)[silhouette(config, renderer)]
    assert outside.max() <= 1.5, outside.max()


@pytest.fixture(scope="module")
def own_silhouette(renderer):
    """An unsplit bundle fitted to OpenGL's silhouette of its keyframe (`drawn=False`: no
    drawing, no extraction, no line)."""
    config = random_configuration(np.random.default_rng(2026), 1, SIZE)
    return recover(config, renderer, SolveSettings(), drawn=False)


def test_the_keyframes_own_silhouette_is_opengls(own_silhouette):
    """The reported IoU's silhouette (`union="nearest"`) of the true keyframe against
    OpenGL's: IoU ≥ 0.995 (SoftRas' product, ½ outside the outline, would score lower)."""
    assert own_silhouette.iou_of_truth >= 0.995


def test_a_keyframe_fitted_to_its_own_silhouette_comes_out_a_little_thin(own_silhouette):
    """The loss's soft silhouette (SoftRas' product) passes ½ ~0.15 px outside a tube's
    outline, so a fit to the keyframe's own silhouette comes out thin: IoU 0.984 measured,
    short of 0.99 (`docs/experiments.md`); this holds it there."""
    assert 0.975 <= own_silhouette.iou, own_silhouette.iou


def test_a_fit_from_the_truth_starts_at_the_keyframe(renderer):
    """`recover(start="truth")` (where the loss's minimum near the truth lies): with no
    steps the fit is the keyframe, scored exactly as the keyframe itself is."""
    config = random_configuration(np.random.default_rng(2026), 2, SIZE)
    with pytest.raises(ValueError, match="start"):
        recover(config, renderer, SolveSettings(), start="truths")
    r = recover(config, renderer, SolveSettings(stages=(Stage(SIZE, 0.02, 0),)), start="truth")
    assert r.iou == pytest.approx(r.iou_of_truth, abs=1e-12) and r.iou_of_truth > 0.9
    assert r.u_error < 1e-5 and r.ratio_error < 1e-5 and r.beta_error_deg < 1e-3
    assert np.isfinite(r.loss) and r.loss > 0
    # Its toon render is the drawing, but for the parameters' float round-off.
    assert r.inside_difference < 1.0, r.inside_difference


def test_the_recovery_models_the_bias_the_settings_give_unless_told(renderer, monkeypatch):
    """`recover` fits with the drawing's line (the toon's width, outside the shape) and the
    settings' `LineArt.bias` (`thorough_settings`' 0.1), or `line_bias` where given."""
    import fit.solving.solve as solve

    class Fitted(Exception):
        pass

    def fit_guess(target, camera, guess, settings):
        raise Fitted(settings.line)

    monkeypatch.setattr(solve, "fit_guess", fit_guess)
    config = bench_configurations(SIZE, 1)[0]
    cases = [
        (SolveSettings(), None, 0.0),
        (thorough_settings((512, 512)), None, BOUNDARY_BIAS_PX),
        (thorough_settings((512, 512)), 0.0, 0.0),
        (SolveSettings(), 0.05, 0.05),
    ]
    for settings, told, bias in cases:
        with pytest.raises(Fitted) as fitted:
            recover(config, renderer, settings, line_bias=told)
        assert fitted.value.args[0] == LineArt(renderer.style.outline_px, True, bias)


def test_the_inside_of_a_drawing_tells_a_bundle_from_its_mirror_image(renderer):
    """The bundle mirrored in depth (`β → −β`) has the same outline, which the fit's loss
    cannot tell apart; the drawing's inner lines (the nearer child's outline across the
    farther) and tones can (`inside_difference` above 5 against the mirror, 0 against
    itself)."""
    from fit.rendering.toon import Mesh
    from model import mesh_faces

    config = bench_configurations(SIZE, 2)[1]  # q 2, β −39°
    mirror = Mesh(config.vertices() * np.float32([1, 1, -1]), mesh_faces(config.topology)[:, ::-1])
    drawing, region = render(config, renderer), silhouette(config, renderer)
    assert np.array_equal(renderer.silhouette([mirror], config.camera), region)
    assert inside_difference(drawing, drawing, region) == 0.0
    mirrored = np.array(renderer.render([mirror], config.camera)[..., :3])
    assert inside_difference(drawing, mirrored, region) > 5.0


@pytest.mark.parametrize("k", [1, 3])  # q 2, β −39°; q 4, β −35°
def test_the_drawings_inner_lines_turn_a_fit_in_the_depth_mirror_round(renderer, k):
    """`fit.solving.depth.orient_in_depth`: the bundle and its mirror image in depth
    (`depth_mirror`) have the same outline; the drawing's inner lines keep the bundle as
    drawn and turn its mirror image back to it, and a target without a drawing (a mask as
    given) leaves either as it is."""
    from fit.extraction.target import target_from_mask
    from fit.solving.depth import depth_mirror, orient_in_depth
    from fit.solving.loss import LossWeights
    from fit.solving.silhouette import hard_silhouette
    from fit.solving.stage_data import make_data

    config = bench_configurations(SIZE, 4)[k]
    target = extract_drawing(config, render(config, renderer))
    assert np.count_nonzero(target.inner_lines) >= 10
    line = LineArt(renderer.style.outline_px, True)
    truth = true_params(config)
    data = make_data(
        target, config.camera, SIZE, truth, LossWeights(),
        b_over_a=float(config.shape.b) / float(config.shape.a), line=line,
    )  # fmt: skip
    mirror = depth_mirror(truth)
    outline = hard_silhouette(config.topology, truth, data)
    assert np.array_equal(hard_silhouette(config.topology, mirror, data), outline)

    kept, turned = orient_in_depth(config.topology, truth, target, data, line)
    assert kept is truth and not turned
    back, turned = orient_in_depth(config.topology, mirror, target, data, line)
    assert turned and float(back.beta) == pytest.approx(float(truth.beta))
    np.testing.assert_allclose(back.control_points, truth.control_points, atol=1e-6)

    bare = target_from_mask(target.mask, root=tuple(target.root))
    assert bare.inner_lines is None
    left, turned = orient_in_depth(config.topology, mirror, bare, data, line)
    assert left is mirror and not turned


def test_the_view_symmetries_are_allowed_for():
    assert beta_error_deg(-0.3, 0.3) == pytest.approx(0.0, abs=1e-9)
    assert beta_error_deg(math.pi - 0.3, 0.3) == pytest.approx(0.0, abs=1e-9)
    assert beta_error_deg(0.0, math.radians(25)) == pytest.approx(25.0)
    assert ratio_error(np.array([0.2, 0.8]), np.array([0.8, 0.2])) == 0.0
    assert ratio_error(np.array([0.3, 0.7]), np.array([0.2, 0.8])) == pytest.approx(0.1)


def test_a_fit_in_the_depth_mirror_is_told_from_one_of_the_bundle_itself():
    """`β` and `β + π` (ratios reversed) are the drawn bundle; `−β` and `π − β` its mirror
    image in depth, which the outline cannot tell (`Recovery.mirrored`, in each split row)."""
    t = math.radians(35)
    assert not beta_mirrored(math.radians(33), t) and not beta_mirrored(math.pi + t + 0.02, t)
    assert beta_mirrored(-math.radians(33), t) and beta_mirrored(math.pi - t + 0.02, t)
    assert made_recovery(4, beta_truth_deg=-35.4, beta_fitted_deg=34.5).mirrored
    assert not made_recovery(4, beta_truth_deg=-35.4, beta_fitted_deg=-34.5).mirrored


def test_at_256_the_shipped_settings_meet_each_bar_on_as_many_bundles_as_measured(recoveries):
    """Item 1's bars with the shipped settings at 256² on CI's 8 (every `q` drawn): each met
    on at least `SHIPPED_AT_256` bundles, and the worst outline close to the bar."""
    assert {r.children for r in recoveries} == {1, 2, 3, 4}
    split = [r for r in recoveries if r.children > 1]
    observable = [r for r in split if r.beta_observable]
    assert len(split) == 6 and len(observable) == 6
    off = misses(recoveries)
    met = {
        "iou": len(recoveries) - len(off["iou"]),
        "u": len(split) - len(off["u"]),
        "ratios": len(split) - len(off["ratios"]),
        "beta": len(observable) - len(off["beta"]),
    }
    assert all(met[k] >= SHIPPED_AT_256[k] for k in met), (met, off)
    assert min(r.iou for r in recoveries) >= 0.955, off["iou"]


def made_recovery(children: int, **kw) -> Recovery:
    """A recovery made by hand: the fields not given near the truth (`u` 0.5)."""
    fields = dict(
        iou=0.98, iou_truth=0.98, u_truth=0.5, u_fitted=0.5, ratio_error=0.01,
        beta_truth_deg=20.0, beta_fitted_deg=22.0, beta_error_deg=2.0,
        beta_observable=children > 1, seconds=1.0, loss=1e-3, iou_of_truth=0.97,
        inside_difference=0.0,
    )  # fmt: skip
    return Recovery(children=children, **(fields | kw))


def test_the_bench_reports_the_inside_of_split_bundles_only():
    """`hairfit bench fit`'s recovery figures: the inside over the split bundles (an unsplit
    one has no inner lines to tell)."""
    from fit.bench.fitting import _errors

    runs = [
        made_recovery(q, inside_difference=d) for q, d in [(1, 20.0), (2, 8.0), (3, 4.0), (4, 2.0)]
    ]
    figures = _errors(runs)
    assert figures["inside_difference_median"] == 4.0
    assert figures["inside_difference_max"] == 8.0


def test_the_summary_counts_each_bar_over_its_own_bundles():
    """`python -m fit.bench.recovery`'s counts and the bundles off each bar (`misses`, which the
    accuracy tests assert on): the IoU over all, `u` and the ratios over the split, `β` over
    the split where it is observable."""

    def run(children, iou, du, ratio, beta, observable):
        return made_recovery(
            children, iou=iou, u_fitted=0.5 + du, ratio_error=ratio, beta_error_deg=beta,
            beta_observable=observable,
        )  # fmt: skip

    runs = [
        run(1, 0.99, 0.1, 0.0, 30.0, True),  # unsplit: counted for the IoU only
        run(2, 0.96, 0.02, 0.06, 12.0, True),
        run(3, 0.98, -0.04, 0.01, 3.0, True),
        run(4, 0.975, 0.01, 0.05, 30.0, False),
    ]
    assert summary(runs) == {
        "bundles": 4, "iou_at_bar": 3, "iou_min": 0.96, "split": 3, "u_at_bar": 2,
        "ratios_at_bar": 2, "beta_observable": 2, "beta_at_bar": 1,
    }  # fmt: skip
    assert misses(runs) == {
        "iou": {1: 0.96},
        "u": {2: -0.04},
        "ratios": {1: 0.06},
        "beta": {1: 12.0},
    }
    assert misses({7: runs[2], 9: runs[3]}) == {
        "iou": {},
        "u": {7: -0.04},
        "ratios": {},
        "beta": {},
    }


def test_the_recovery_bench_fits_every_draw_thoroughly_with_its_starts_moved(monkeypatch):
    """`hairfit bench recovery`: each draw fits every bundle at the bench's size with
    `thorough_settings`, the starts' β moved by the draw's shift, and reports each bar's
    count per draw (the fits are stood in for: one with a `u` off where a draw moved β)."""
    import fit.bench.accuracy as bench
    from fit.solving.settings import thorough_settings

    shipped = thorough_settings((512, 512))
    fitted = []

    def recover(config, renderer, settings):
        shift = settings.starts[0][0] - shipped.starts[0][0]
        fitted.append((config.camera.image_size, settings.stages, settings.starts_through, shift))
        q = config.topology.children
        off = shift != 0.0 and q == 4  # the moved draws miss u on the four-child bundles
        return made_recovery(q, u_fitted=0.5 + (0.05 if off else 0.01), seconds=float(q))

    monkeypatch.setattr(bench, "recover", recover)
    figures = bench.bench_recovery(size=512, bundles=8, shifts=(0.0, 1e-4, -1e-4))
    assert len(fitted) == 24
    assert {(size, stages, through) for size, stages, through, _ in fitted} == {
        ((512, 512), shipped.stages, len(shipped.stages))
    }
    assert [round(shift, 6) for *_, shift in fitted[::8]] == [0.0, 1e-4, -1e-4]
    assert figures["bundles"] == 8 and figures["split"] == 6 and figures["draws"] == 3
    assert figures["u_at_bar"] == [6, 4, 4]
    assert figures["u_error_max"] == [0.01, 0.05, 0.05]
    assert figures["iou_at_bar"] == [8, 8, 8] and figures["seconds_median"] == [3.0] * 3


def test_the_recovery_command_fits_the_bundles_named_from_where_it_is_told(monkeypatch, capsys):
    """`python -m fit.bench.recovery --only 3 1 --start truth --outline-only`: those two
    bundles, in that order, each fitted from its keyframe to its own silhouette, one row
    each (with the loss, to compare starts), then the summary over them; `--inner` adds the
    inner-line stage; a bundle past `--bundles` is refused by name (the fits are stood in
    for)."""
    import json

    import fit.bench.recovery as recovery

    asked = []

    def recover(config, renderer, settings, drawn=True, start="guess", line_bias=None):
        asked.append((config.topology.children, drawn, start, line_bias))
        return made_recovery(config.topology.children, loss=2.5e-3)

    monkeypatch.setattr(recovery, "recover", recover)
    recovery.main(["--bundles", "4", "--only", "3", "1", "--start", "truth", "--outline-only"])
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert asked == [(4, False, "truth", None), (2, False, "truth", None)]
    assert [row.get("bundle") for row in rows[:2]] == [3, 1]
    assert rows[0]["loss"] == 2.5e-3 and rows[0]["mirrored"] is False
    assert rows[2]["summary"]["bundles"] == 2 and rows[2]["summary"]["split"] == 2

    told = []
    monkeypatch.setattr(
        recovery,
        "recover",
        lambda config, renderer, settings, **kw: (
            told.append(settings) or made_recovery(config.topology.children)
        ),
    )
    recovery.main(["--bundles", "4", "--only", "3", "--inner", "2", "--inner-steps", "50"])
    recovery.main(["--bundles", "4", "--only", "3"])
    assert (told[0].weights.inner, told[0].inner_steps) == (2.0, 50)
    assert (told[1].weights.inner, told[1].inner_steps) == (0.0, 0)
    capsys.readouterr()

    with pytest.raises(SystemExit) as refused:
        recovery.main(["--bundles", "4", "--only", "4"])
    assert refused.value.code == 2
    assert "--only 4: there are bundles 0 to 3" in capsys.readouterr().err


def _inner_cost(config, params, data):
    """½ Σ r² of the inner-line residuals of `params` (`data` at the frame's size)."""
    from fit.solving.loss import inner_line_residuals, project_xy
    from fit.solving.optimise import _vertices_fn

    xy = project_xy(data.matrix, _vertices_fn(config.topology)(params, data))
    r = np.asarray(inner_line_residuals(config.topology, xy, data))
    return 0.5 * float(np.sum(r * r))


@pytest.mark.parametrize("k", [3, 14])  # q 4, β −35°; q 3
def test_the_drawings_inner_lines_tell_the_true_ratios_from_ones_moved(renderer, k):
    """`fit.solving.loss.inner_line_residuals`: where the bundle would draw a child's outline
    inside the lock, the drawing has its inner line (the true keyframe's outline points lie
    within a pixel of the lines' middles); with the ratios moved the points miss them."""
    import equinox as eqx
    import jax.numpy as jnp

    from fit.solving.loss import LossWeights
    from fit.solving.stage_data import make_data

    size = 512  # at 256² the lines' middles are 1–2 px off even at the truth
    config = bench_configurations(size, k + 1)[k]
    target = extract_drawing(config, render(config, renderer))
    line = LineArt(renderer.style.outline_px, True)
    truth = true_params(config)
    weights = LossWeights(inner=1.0)
    b_over_a = float(config.shape.b) / float(config.shape.a)

    def data_of(params, **kw):
        return make_data(
            target, config.camera, size, params, weights, b_over_a=b_over_a, line=line, **kw
        )

    data = data_of(truth, topology=config.topology, inner=True)
    shown = np.asarray(data.inner_weight) > 0
    assert shown.sum() >= 4
    at_truth = _inner_cost(config, truth, data)

    q = config.topology.children
    moved_ratios = np.asarray(config.pose.ratios) + 0.1 * np.where(np.arange(q) < q / 2, 1, -1)
    moved = eqx.tree_at(lambda p: p.ratio_logits, truth, jnp.log(jnp.float32(moved_ratios)))
    assert _inner_cost(config, moved, data) > 2 * at_truth

    # Without a topology, or not asked for, the term has no points to weigh.
    assert data_of(truth).inner_weight.size == 0
    assert not np.asarray(data_of(truth, topology=config.topology).inner_weight).any()


def test_the_inner_line_stage_brings_the_outline_points_onto_the_drawn_lines(renderer):
    """`SolveSettings.inner_steps`: after the solve, one more stage with the inner lines in
    the loss; from a keyframe with its ratios moved, its steps lower the inner-line cost."""
    import dataclasses

    import equinox as eqx
    import jax.numpy as jnp

    from fit.solving.loss import LossWeights
    from fit.solving.solve import fit_frame
    from fit.solving.stage_data import make_data

    size, k = 512, 3
    config = bench_configurations(size, k + 1)[k]
    target = extract_drawing(config, render(config, renderer))
    line = LineArt(renderer.style.outline_px, True)
    truth = true_params(config)
    moved_ratios = np.asarray(config.pose.ratios) + 0.05 * np.float32([1, -1, -1, 1])
    moved = eqx.tree_at(lambda p: p.ratio_logits, truth, jnp.log(jnp.float32(moved_ratios)))
    b_over_a = float(config.shape.b) / float(config.shape.a)
    settings = SolveSettings(
        stages=(Stage(size, 0.02, 2),), line=line, weights=LossWeights(inner=2.0)
    )

    def fitted(inner_steps):
        told = dataclasses.replace(settings, inner_steps=inner_steps)
        return fit_frame(
            target, config.camera, config.topology, moved, told, b_over_a=b_over_a,
            multistart=False,
        )  # fmt: skip

    without, with_inner = fitted(0), fitted(20)
    assert with_inner.iterations > without.iterations
    data = make_data(
        target, config.camera, size, without.params, settings.weights, b_over_a=b_over_a,
        line=line, topology=config.topology, inner=True,
    )  # fmt: skip
    assert _inner_cost(config, with_inner.params, data) < 0.8 * _inner_cost(
        config, without.params, data
    )
