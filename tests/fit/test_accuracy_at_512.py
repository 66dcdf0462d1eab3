"""Accuracy item 1 (issue 5) at 512², where the bench meets every bar in each of its three
draws: bundles drawn by OpenGL, extracted and fitted with
`fit.solving.settings.thorough_settings` (`hairfit fit --thorough`), one of the bench's.
`hairfit bench recovery` fits all 20, three draws. At 256² the drawing itself is too coarse
for the IoU bar (the last test: a drawn keyframe scores below it against its own
extraction), and the shipped settings there miss the other bars too (`test_recovery.py`,
`NOT_YET`).

A file of its own, named to be collected first: the two pytest workers (`--dist loadfile`)
take files in order, so the longest (a 512² fit) starts first and the rest of the suite
fills the other worker."""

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
"""Four children with `β` observable, so every bar applies (the bench's 20 have the rest;
one bundle keeps the file's time in the suite bearable)."""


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
    """Why item 1 is checked at 512²: at 256² bundle 11 (four children under a 2 px line),
    drawn and extracted, scores its own keyframe below the IoU bar against its extraction,
    so no fit true to the keyframe reaches the bar there; at 512² it scores at least 0.01
    above it."""
    line = LineArt(renderer.style.outline_px, outside=True, bias=BOUNDARY_BIAS_PX)
    scores = {}
    for size in (256, SIZE):
        config = bench_configurations(size, 12)[11]
        scores[size] = iou_of_truth(config, extract_drawing(config, render(config, renderer)), line)
    assert scores[256] < IOU_BAR <= scores[SIZE] - 0.01, scores
