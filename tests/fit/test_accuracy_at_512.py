"""Accuracy item 1 (issue 5) at 512², where the bench meets every bar in each of its three
draws: bundles drawn by OpenGL, extracted and fitted with `fit.solve.thorough_settings`
(`hairfit fit --thorough`), one of the bench's. `hairfit bench recovery` fits all 20,
three draws. At 256² the drawing itself is too coarse for the IoU bar (the last test: a
drawn keyframe scores below it against its own extraction), and the shipped settings there
miss the other bars too (`test_recovery.py`, `NOT_YET`).

A file of its own, named to be collected first: the two pytest workers (`--dist loadfile`)
take files in order, so the longest (a 512² fit, ~2 min alone) starts first and the rest of
the suite fills the other worker."""

import pytest

from fit.bench.recovery import (
    IOU_BAR,
    bench_configurations,
    extract_drawing,
    iou_of_truth,
    misses,
    recover,
    render,
)
from fit.extraction.lock import BOUNDARY_BIAS_PX
from fit.solving.settings import LineArt, thorough_settings

SIZE = 512
BUNDLES = (7,)
"""Four children with `β` observable, so every bar applies (the bench's 20 have the rest:
with bundle 1 (two children) too, the file took 256 s alone and 471 s in the suite beside
the other worker, a sixth of the suite's summed time). In the bench's three draws bundle 7
came within 0.013 of `u`, 0.021 of the ratios, 1.3° of `β`, at IoU 0.986 (with the mask
fitted instead of the outlined region, `fit.solve.SolveSettings.outlined`: 0.011, 0.032,
1.3°, ≥ 0.989)."""


@pytest.fixture(scope="module")
def renderer():
    from fit.rendering.toon import ToonRenderer

    renderer = ToonRenderer()
    yield renderer
    renderer.release()


@pytest.fixture(scope="module")
def recoveries(renderer):
    configs = bench_configurations(SIZE, max(BUNDLES) + 1)
    settings = thorough_settings((SIZE, SIZE))
    return {k: recover(configs[k], renderer, settings) for k in BUNDLES}


def test_the_bundles_are_split_with_their_split_axis_observable(recoveries):
    assert [r.children for r in recoveries.values()] == [4]
    assert all(r.beta_observable for r in recoveries.values())


def test_recovered_outlines_match_the_drawings(recoveries):
    assert not misses(recoveries)["iou"]


def test_recovered_split_position(recoveries):
    assert not misses(recoveries)["u"]


def test_recovered_ratios(recoveries):
    assert not misses(recoveries)["ratios"]


def test_recovered_split_axis_where_observable(recoveries):
    assert not misses(recoveries)["beta"]


def test_at_256_a_drawn_keyframe_itself_misses_the_iou_bar_and_at_512_it_does_not(renderer):
    """Why item 1 is checked at 512²: at 256² bundle 11 (four children under a 2 px line)
    drawn and extracted scores IoU 0.958 against its extraction as
    its own fit (0.964 with the boundary bias modelled), so no fit true to the keyframe
    reaches the bar there; at 512² it scores 0.981 (0.986), and the bench's 20 drawn
    keyframes 0.980-0.995 (0.986-0.997), against 0.958-0.992 (0.964-0.994) at 256²."""
    line = LineArt(renderer.style.outline_px, outside=True, bias=BOUNDARY_BIAS_PX)
    scores = {}
    for size in (256, SIZE):
        config = bench_configurations(size, 12)[11]
        scores[size] = iou_of_truth(config, extract_drawing(config, render(config, renderer)), line)
    assert scores[256] < IOU_BAR <= scores[SIZE] - 0.01, scores
