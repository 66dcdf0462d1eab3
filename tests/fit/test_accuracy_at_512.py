"""Accuracy item 1 (issue 5) at 512², where the bench meets every bar in each of its three
draws: bundles drawn by OpenGL, extracted and fitted with `fit.solve.thorough_settings`
(`hairfit fit --thorough`), one of the bench's. `hairfit bench recovery` fits all 20,
three draws; at 256² with the shipped settings the bars are not met (`test_recovery.py`,
`NOT_YET`).

A file of its own, named to be collected first: the two pytest workers (`--dist loadfile`)
take files in order, so the longest (a 512² fit, ~2 min alone) starts first and the rest of
the suite fills the other worker."""

import pytest

from fit.recovery import bench_configurations, misses, recover
from fit.solve import thorough_settings

SIZE = 512
BUNDLES = (7,)
"""Four children with `β` observable, so every bar applies (the bench's 20 have the rest:
with bundle 1 (two children) too, the file took 256 s alone and 471 s in the suite beside
the other worker, a sixth of the suite's summed time). In the bench's three draws bundle 7
came within 0.013 of `u`, 0.021 of the ratios, 1.3° of `β`, at IoU 0.986 (with the mask
fitted instead of the outlined region, `fit.solve.SolveSettings.outlined`: 0.011, 0.032,
1.3°, ≥ 0.989)."""


@pytest.fixture(scope="module")
def recoveries():
    from fit._toon import ToonRenderer

    renderer = ToonRenderer()
    try:
        configs = bench_configurations(SIZE, max(BUNDLES) + 1)
        settings = thorough_settings((SIZE, SIZE))
        return {k: recover(configs[k], renderer, settings) for k in BUNDLES}
    finally:
        renderer.release()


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
