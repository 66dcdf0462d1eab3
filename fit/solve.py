"""One frame with Optimistix: the first guess → a keyframe matching the drawn lock.

Coarse to fine (`Stage`s): a blurry, small soft silhouette first, then sharper and larger.
Every stage is one jitted solve per (topology, resolution, capacity, solver, batch), reused
across frames and stages (`σ`, the steps and the target are dynamic): stages of one size
share their capacity so that they share one compile. Two solvers:

- `"bfgs"`: `optimistix.BFGS` on the scalar loss `½ Σ r²` (reverse-mode gradient: the
  rasteriser's exact VJP times the mesh's Jacobian, `fit.loss.vertices`);
- `"lm"`: `optimistix.LevenbergMarquardt` on the residual vector. The rasteriser has only a
  reverse-mode derivative (`custom_vjp`) and a reverse-mode Jacobian would take one pass
  per pixel, so the residual function carries a `custom_jvp` whose tangent is a central
  finite-difference Jacobian (one batched forward render per parameter) times the
  tangent: linear in the tangent, which is all Gauss–Newton-type solvers need.

Both are wrapped in Optimistix's best-so-far solvers, so a solve that diverges returns
its best iterate; a non-finite result falls back to the stage's start and says so.
Multi-start: every stage but the last solves a few `(β, u)` starts, one after another on
the CPU or at once with `vmap` (`SolveSettings.batch`), the first stage a warm start and its
alternatives (a sequence frame's own first guess beside it); the one of least loss goes on.

The soft rasteriser needs a fixed capacity of (tile, triangle) pairs inside `jit`: it is
sized generously from the starts (`CAPACITY_MARGIN` × the pairs they need, rounded up to a
power of two), and after each stage the pairs the result needs are checked; a stage that
overflowed is solved again with more.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree
from scipy import ndimage as ndi
from skimage.morphology import skeletonize

from fit.extract import BOUNDARY_BIAS_PX, INNER_MARGIN_PX, Target, mask_iou
from fit.formats import Camera, Keyframe
from fit.init import FirstGuess, order_tips, pixels_to_world
from fit.loss import (
    FitData,
    FitParams,
    LossWeights,
    child_rings,
    decode,
    encode,
    loss,
    outline_points,
    project_xy,
    render,
    residuals,
)
from model import (
    SilhouetteSettings,
    Topology,
    build_mesh,
    guide_frames,
    mesh_faces,
    mesh_parts,
    pairs_needed,
    soft_silhouette,
)

CAPACITY_MARGIN = 1.6
WINDOW_ABOVE = 1.5
"""Frames whose longer side is above this × the largest stage size are fitted in a
`lock_window` (each stage `size × size`); others whole."""
IOU_SIGMA = 0.02
"""`σ` (px²) of the near-hard silhouette that the reported IoU is measured on (threshold ½).
Rendered with `union="nearest"`, whose ½-level is the mesh's outline at any `σ`: the same
pixels as OpenGL's silhouette of the keyframe (`hairfit score`, the preview). SoftRas'
product put it ~0.18 px outside (IoU 0.947–0.98 against OpenGL's silhouette of the same
mesh on bundles with children a few pixels wide; `model.SilhouetteSettings.union`)."""
CLOSING_SUPERSAMPLE = 3
"""How many times finer each way the grid is on which `closed_silhouette` shrinks the grown
mesh back (the line art's closing), at most: the finer grid stays within
`CLOSING_MAX_SAMPLES` (a 1080p frame 3× finer would be 19 M samples to render). Odd: a
pixel's share of an odd grid is never exactly ½; on an even one an edge through the
pixel's centre ties."""
CLOSING_MAX_SAMPLES = 1 << 22


@dataclasses.dataclass(frozen=True)
class LineArt:
    """The drawing's outline, as the fit models it (widths in the frame's pixels).

    A line of `width` pixels shuts every gap between parts of the lock narrower than
    itself: where children part, the drawing shows them joined until the gap is wider than
    the line, and a fit of the bare silhouette puts the split late. So the fit compares the
    mesh grown by `grow` (`SilhouetteSettings.grow`) with the target grown by `shut`, which
    is comparing the mesh's silhouette *closed* by `shut` (grown, then shrunk back) with the
    target: a closing is unchanged by the growing that follows it.

    Attributes:
        width: the line's width; 0: not modelled (the bare silhouette against the mask).
        outside: the line lies outside the shape it outlines (a toon render's inverted
            hull: the extraction, taking the line's middle, gives the shape grown by half a
            line); False: centred on the shape's edge, as hand-drawn line art is read.
        bias: how far outside the line's middle the extraction puts the boundary, where a
            line is modelled: the mesh is grown by as much more. The extraction's is
            `fit.extract.BOUNDARY_BIAS_PX` (0.1 px); 0 (the default) leaves it out, and
            `thorough_settings` puts it in. Modelled, the fits match the drawings' outlines
            closer, and from their true keyframes at 512² `fit.recovery`'s three- and
            four-child bundles put the split 0.002 late on average instead of 0.010 (up to
            0.020 instead of 0.028). It is one part of `thorough_settings` (whose docstring
            has what each part gave). At 256² with the shipped settings it did
            not bring the fits from the first guess closer (three draws of the 20; `u`
            within 0.03 of 15 split, ratios within 0.05, `β` within 10° of 13): `u` on 4,
            6, 4 (8, 6, 7 without), ratios on 6 each (6, 7, 6), `β` on 8, 7, 6 (8 each),
            IoU min 0.963-0.967 (0.952-0.964); there it stays out, as the rest of the
            shipped fit's sub-pixel allowances were settled without it.
    """

    width: float = 0.0
    outside: bool = False
    bias: float = 0.0

    def __post_init__(self):
        if not 0.0 <= self.width < math.inf:
            raise ValueError(f"LineArt.width must be ≥ 0 and finite, got {self.width!r}")
        if not 0.0 <= self.bias < math.inf:
            raise ValueError(f"LineArt.bias must be ≥ 0 and finite, got {self.bias!r}")

    @property
    def shut(self) -> float:
        """Radius of the closing: half a line."""
        return 0.5 * self.width

    @property
    def _bias(self) -> float:
        return self.bias if self.width > 0 else 0.0

    @property
    def grow(self) -> float:
        """How far the target's boundary lies outside the mesh's, plus the closing's radius."""
        return (self.width if self.outside else self.shut) + self._bias

    @property
    def hidden_gap(self) -> float:
        """How much narrower a gap between two parts looks in the target than it is: the
        line's middle, taken for the boundary, lies half a line inside the gap each side
        when the line is drawn outside the shape (`fit.init.first_guess`), and the
        extraction's boundary `bias` beyond that."""
        return (self.width if self.outside else 0.0) + 2 * self._bias


SOFT_EDGE_LAYERS = 4
"""How many of the mesh's triangles meet a tube's outline at the same distance (its front
and back faces, the neighbours along it), for `soft_edge_px`."""


OUTLINED_EDGE_LAYERS = 2
"""`soft_edge_px`'s layers where the target's edge is exact (`SolveSettings.outlined`).
Against the keyframe's own mesh grown by the line as the target (exact, to a fraction of
a pixel), the loss was least with the target grown by 0.24-0.33 px at σ = 0.1 (bundles
1, 3, 10 and 12 of `fit.recovery` at 512², the mesh's growth swept; two layers give 0.30,
`SOFT_EDGE_LAYERS`' four 0.41) and 0.09-0.12 px at σ = 0.02 (0.13; 0.18). With four,
fitted from their true keyframes, the fits came out 0.16-0.19 px fat (bundle 1) and the
IoU of the 15 split down to 0.966 (0.981 with two)."""


def soft_edge_px(sigma: float, layers: int = SOFT_EDGE_LAYERS) -> float:
    """How far outside a tube's outline SoftRas' product (`model.SilhouetteSettings.union`)
    passes ½ at blur `sigma` (px²): where each of the `layers` triangles there has
    `D = 1 − 2^{−1/layers}`.
    0.18 px at σ = 0.02, 0.71 px at σ = 0.3."""
    d = 1.0 - 2.0 ** (-1.0 / layers)
    return math.sqrt(sigma * math.log((1.0 - d) / d))


@dataclasses.dataclass(frozen=True)
class Stage:
    """One coarse-to-fine stage: the longer image side in pixels, `σ` in px², max steps."""

    size: int
    sigma: float
    steps: int


DEFAULT_STAGES = (Stage(128, 0.3, 60), Stage(256, 0.02, 100), Stage(256, 0.02, 700))
"""A short 128² stage, then most of the steps at 256² with `σ` near the reported IoU's; the
starts are compared after the first 100 steps at 256² (`fit_frame`: every stage but the
last solves every start). On the synthetic frames a child is 3–8 px wide at 256², and the
fit is bound by resolution and steps there (20 steps at 256²: IoU median 0.93; 200 at
σ = 0.08: 0.96; 250 at σ = 0.02: 0.976, same frames). Blurry stages bias a multi-layer
mesh thin (the soft union `1 − Π(1 − D)` of a tube's front and back faces is wider than
one layer), so `σ` stays under a pixel from the start, and each stage's target is grown
by how much farther out than the last stage's its soft edge lies
(`SolveSettings.soft_edge`). Up to 800 steps at 256² (most fits stop at 300–700 by the
tolerances): `u`, `β` and the ratios move slowly once the outline fits (250 steps left
`β` 24° off, median, on bundles drawn from known keyframes; 800, 8°).
Choosing the start at 128² picked by an outline too blurry to tell the starts apart: on
the 20 bundles of `fit.recovery` (four starts), choosing after 150 steps at 256² instead
gave IoU median 0.972 → 0.975 (≥ 0.97 on 16 of 20, from 13), `|Δu|` median 0.052 →
0.031, `β` on the observable median 17.8° → 13.7°. After 100 steps (five starts, the
same 20): IoU min 0.954, median 0.977, `|Δu|` max 0.11, `β` median 3.1°, at 4.7 s a cold
drawn frame (`hairfit bench fit`; 5.7 s after 150 steps). Each of these is one draw: the
fits are chaotic in the float round-off, and the starts moved by 1e-4 rad put `β`'s median
error anywhere from 3° to 11° (`SolveSettings.batch`)."""


THOROUGH_MAX_SIZE = 512
"""The finest stage of `thorough_settings`: the frame's longer side up to this."""


THOROUGH_STARTS_MORE = ((0.75, 0.0), (0.75, -0.15))
"""`(Δβ, Δu)` starts that `thorough_settings` adds to the shipped five: `β` up to 43°."""
THOROUGH_SMOOTH = 2.0
"""`LossWeights.smooth` of `thorough_settings` (the shipped 0.5). At 0.5 the 512² fits that
missed `u` carried 2.7-3.4 times the prior terms of the fits from the truth (bundles 6 and
19 of `fit.recovery`; smoothness, depth and ratio floor together, not split further); at 2
`u` came within 0.03 on 15, 15, 14 of the 15 split over three draws, from 13, 10, 11
(`thorough_settings`). Bundle 3, whose ratios stay off, at 2, 3 and 4: 0.047, 0.044, 0.046
(one draw each)."""


THOROUGH_SIGMA = 0.1
"""`σ` (px²) of `thorough_settings`' stages at the frame's resolution: soft enough that
the loss sees the outlined target's edge between pixel centres (at 0.02 a pixel's `D`
changes only within ~0.2 px of its centre, so an edge along the grid could sit anywhere
between two centres at one loss). Fitted from the true keyframes of `fit.recovery`'s 15
split bundles at 512² (a first version of the outlined target, the edge at four layers;
the last two stages at this `σ`): `u` within 0.030 (mean 0.014) at σ = 0.02, 0.035
(0.013) at 0.05, 0.020 (0.010) at 0.1; the ratios within 0.020, 0.043, 0.022. Against an
exact target (the keyframe's closed silhouette to a fraction of a pixel; bundles 2, 3,
10), 0.1 with the whole soft edge brought `u` from 0.012-0.024 off (0.02, the edge as
shipped) to within 0.008 and two of the three bundles' ratios within 0.004, while against
the same silhouette in whole pixels it moved the ratios farther (0.069 on bundle 3 against
0.035): the softer `σ` is for a target whose edge is exact."""


def thorough_settings(image_size: tuple[int, int], **kw) -> SolveSettings:
    """Settings that trade time for accuracy (`hairfit fit --thorough`): two more stages
    at the frame's own resolution (up to `THOROUGH_MAX_SIZE`), every `(β, u)` start solved
    to the end, the least final loss kept (`SolveSettings.starts_through`), two more starts
    (`THOROUGH_STARTS_MORE`); and for toon renders (a line drawn outside the shape, or none
    given, as `fit.recovery`'s) those stages at a softer `σ` (`THOROUGH_SIGMA`) fitting the
    drawing's outlined region (`SolveSettings.outlined`: where its background begins, to a
    fraction of a pixel), the child offsets held straighter (`THOROUGH_SMOOTH`) and the
    extraction's boundary bias modelled (`LineArt.bias` = `fit.extract.BOUNDARY_BIAS_PX`).
    `kw`: other `SolveSettings` fields (a `line` given keeps its width and placement).
    Drawn frames (a centred line, or told there is none: `LineArt(0)`) get the stages and
    starts only, fitting the mask at the shipped `σ`, and up to 256² the shipped settings:
    there the stages and starts alone fit as shipped, and the toon renders' three parts
    each fitted the shipped drawn sequence looser (below).

    On `fit.recovery`'s 20 bundles drawn at 512² (three draws, the starts' `β` moved by 0,
    ±1e-4 rad, 10-12 min each: `hairfit bench recovery`'s fits) every bar is met in every
    draw: outline IoU ≥ 0.97 on all 20 (min 0.981 each, median 0.987); of the 15 split,
    `|Δu|` within 0.03 on all 15 (max 0.021, 0.020, 0.017), the ratios within 0.05 on all
    15 (max 0.039, 0.045, 0.045: bundles 5, 10, 2; bundle 3, four children, 0.032, 0.032,
    0.029), `β` within 10° on all 13 observable (max 3.8°, 3.9°, 3.6°); a split bundle's
    fit median 35-47 s, compiles included. Fitted from their true keyframes (one start)
    the 15 split end within 0.018 of `u` (mean 0.0076) and 0.034 of the ratios (mean
    0.0086), IoU min 0.981.

    Before the outlined region (the mask fitted, the last two stages at σ = 0.02 with their
    soft edge left as it is): IoU min 0.9847-0.9858, `|Δu|` max 0.028-0.029 (bundle 10),
    `β` max 2.8-4.0°, the ratios within 0.05 on 15, 14, 14 (bundle 3 0.047, 0.050, 0.051
    off, and 0.038 from its true keyframe at a higher loss: the loss's own minimum lay
    there; from the truth the 15 split came within 0.018 of `u`, mean 0.0084, and 0.038 of
    the ratios, mean 0.0158); a split fit median 40 s. What each part gave then,
    three draws each: the two stages at 512² and every start solved through (the shipped
    five starts, smoothness 0.5, no bias): `u` on 11, 10, 9 of 15, ratios on 14 each, `β`
    on 13 each, IoU min 0.984-0.985; the bias added: `u` on 13, 10, 11, ratios on 14, 13,
    13, `β` on 13, 12, 13 (on bundles 3 and 11 the loss was lower off the truth than at
    it); the smoothness at 2 as well: `u` on 15, 15, 14, ratios on 15, 14, 13, `β` on 13,
    13, 12, every miss but bundle 3's ratios bundle 1's (two children, `β` −39°) in the
    −1e-4 draw, in a worse basin (`u` 0.14 off, `β` 32°, loss 0.00195 against 0.00104 from
    the truth). In the first three stages `β` and `u` barely move from their starts, so the
    start nearest the truth decides; both added starts reach its basin there. The shipped
    settings on the same drawings (one draw): IoU min 0.971, `β` on 6, ratios on 9, `u` on
    10.

    At 256² on toon renders (a child 3-8 px wide under a 2 px line; `fit.recovery --thorough
    [--shift=±1e-4]`, three draws) they bring `β` within 10° on all 13 observable in each
    draw (max 8.7°, 6.1°, 8.6°; median 1.5-2.0°), the ratios within 0.05 on 13, 10, 13 of
    the 15 split (max 0.15-0.25), `u` within 0.03 on 8, 9, 9 (median 0.018-0.025, max
    0.063-0.070), the IoU to 0.97 on 12, 12, 11 of the 15 split and all 5 unsplit (min
    0.956-0.958, median 0.980; bundles 2, 6 and 11 below in each, 11's own keyframe
    scoring 0.964 against the extraction); a split fit median 22-30 s. The shipped
    settings there (three draws each, `tests/fit/test_recovery.py`' `NOT_YET` and
    `LineArt.bias`): `β` on 6-8 (max 21-35°), the ratios on 6-7 (max 0.22-0.25), `u` on
    6-8 (max 0.11-0.23), the IoU on 12-13 of the 15 split (min 0.952-0.964), ~5 s a fit.
    Before the outlined region the thorough stages and starts were no closer at 256²
    (`u` on 4, ratios on 5, `β` on 9, IoU min 0.963), the bias alone farther
    (`LineArt.bias`), and the smoothness at 2 alone too (one draw: `u` on 3, ratios on 6,
    `β` on 7). Fitted from the true keyframes (one draw) the 15 split end within 0.03 of
    `u` on 13 (shipped 9) and 0.05 of the ratios on 14 (13): the loss's minimum lies
    nearer the truth, and the fits from the guess miss it in other basins. The last two
    stages at twice the frame's resolution (the target resampled linearly; tried, not
    kept): from the truth `u` came closer on bundles 2 and 7 (0.066 → 0.008, 0.059 →
    0.003), from the guess mixed (the first 14 bundles, one draw: `u` on 7 of 10 against
    5, `β` on 7 of 8 against 8, the ratios and IoU alike) at 47-134 s a split fit.
    """
    side = min(max(image_size), THOROUGH_MAX_SIZE)
    line = kw.pop("line", None)
    toon = line is None or (line.width > 0 and line.outside)
    if side <= DEFAULT_STAGES[-1].size and not toon:
        # Measured closer at 256² only on toon renders (a line outside the shape, the
        # outlined region calibrated on them). On the shipped 256² sequence (8 frames)
        # these settings fitted every frame looser: against its true masks mean IoU 0.948
        # (min 0.922) without a line and 0.944 (0.917) with a 2 px centred one, against
        # 0.957 (0.936) and 0.960 (0.941) shipped. There the shipped settings stay. Part by
        # part (the 2 px line, one part changed at a time; ±0.004 between draws): the
        # stages and starts alone fit as shipped (0.959) at 1.5× the time; the outlined
        # region costs 0.006-0.008 (a drawn line's width varies along it, ±35% here, and
        # the region's edge with it), the 0.1 px bias 0.003, the smoothness at 2 0.007:
        # the three parts calibrated on toon renders.
        return SolveSettings(line=line, **kw)
    # A drawn frame: no outlined region (its line's width varies, and σ = 0.1 on a mask's
    # whole pixels moved the fits farther, `THOROUGH_SIGMA`), the line's own bias and
    # the shipped smoothness. On the real drawings (`data/real`, no line, at 512) IoU
    # against the painted masks 0.900, 0.866, 0.905, 0.940 (mean 0.903); with the toon
    # parts (the mask at σ 0.02 still) 0.896, 0.831, 0.908, 0.942 (0.894); shipped 0.900,
    # 0.822, 0.898, 0.944 (0.891). The second view's gain is mostly `--children auto`
    # choosing 7 children there, not 8. Unmeasured with a centred line above 256².
    sigma = THOROUGH_SIGMA if toon else DEFAULT_STAGES[-1].sigma
    stages = (
        DEFAULT_STAGES[0],
        DEFAULT_STAGES[1],
        Stage(side, sigma, DEFAULT_STAGES[1].steps),
        Stage(side, sigma, DEFAULT_STAGES[-1].steps),
    )
    defaults = dict(starts=SolveSettings.starts + THOROUGH_STARTS_MORE)
    if toon:
        line = dataclasses.replace(line or LineArt(), bias=BOUNDARY_BIAS_PX)
        defaults["weights"] = LossWeights(smooth=THOROUGH_SMOOTH)
    return SolveSettings(
        stages=stages, starts_through=len(stages), line=line, outlined=toon, **(defaults | kw)
    )


def stage_edge_px(stage: Stage, settings: SolveSettings) -> float:
    """How much farther out (stage px) `stage`'s soft silhouette passes ½ than the last
    stage's: the growth of its target with `settings.soft_edge` (else 0), so that every
    stage's loss has its minimum where the last stage's has."""
    if not settings.soft_edge:
        return 0.0
    if settings.outlined:  # a target to a fraction of a pixel: each stage's whole edge
        return soft_edge_px(stage.sigma, OUTLINED_EDGE_LAYERS)
    return soft_edge_px(stage.sigma) - soft_edge_px(settings.stages[-1].sigma)


@dataclasses.dataclass(frozen=True)
class SolveSettings:
    """How one frame is solved.

    Attributes:
        stages: the coarse-to-fine stages.
        solver: `"bfgs"` or `"lm"`.
        weights: the loss weights.
        starts: `(Δβ, Δu)` offsets of the multi-start (every stage but the last), added to
            the guess.
            Mostly away from the guess's `β = 0`: a front view draws `β` and `−β` alike,
            so the loss is even in `β` and its slope is 0 at `β = 0`, where a fit that
            starts there stays. With the starts chosen at 256², the two of four at 0 (and
            two at 0.4) won on a loss still falling from the others: `β` error on the 13
            observable of `fit.recovery`'s 20 median 13.7°; with these five, 3.1° (max
            33°, a bundle whose outline holds `β` no better than that).
        line: the drawing's line art (`LineArt`; by default not modelled).
        rtol, atol: the solvers' Cauchy termination tolerances. Tight: at σ near a pixel
            the loss has plateaus where a looser test (1e-4, 1e-5) stopped one drawn frame
            early at IoU 0.927 (0.957 run to the end; the other 23 ran every step anyway).
        soft_edge: grow each stage's target by how much farther out than the last
            stage's its soft silhouette passes ½ (`stage_edge_px`), so that a blurry
            stage's loss has its minimum where the last stage's has. Without it the 128²
            stage (σ = 0.3: ½ at 0.71 px out, against 0.18 px at σ = 0.02) thinned the
            fits and led them away: fitted to OpenGL's silhouette from the true keyframes
            of five bundles of `fit.recovery`, a four-child bundle went from IoU 0.99 to
            0.83 in that stage and ended `|Δu|` 0.19 off. On the 15 split drawn bundles,
            three draws each (the starts' `β` moved by 0, ±1e-4 rad), with it against
            without: `u` within 0.03 on 8, 6, 7 against 7, 2, 4 (median 0.029–0.034
            against 0.030–0.080; the worst of the six, 0.23, is with it); the ratios
            within 0.05 on 6, 7, 6 against 5, 6, 5; `β` within 10° on 8, 8, 8 of 13
            against 8, 6, 8. Growing the last stage's target too (by its whole 0.18 px)
            made the outlines closer and the bundles fat (against their true silhouettes
            median 0.960, from 0.975); the growth that fits a drawn keyframe best there
            is −0.1 to 0.1 px (the extraction puts a toon drawing's boundary ~0.1 px out).
        starts_through: how many stages every `(β, u)` start is solved through before the
            one of least loss goes on alone (None: all but the last; as many as there
            are, or more: every start solved to the end, the least final loss kept). At
            512² that finds the truth's basin far more often; at 256² it does not
            (`thorough_settings`).
        batch: how the starts of a stage are solved: `"vmap"` batched in one solve,
            `"loop"` one after another (each stopping at its own tolerance), `"auto"`
            (default) the loop on the CPU and `vmap` on an accelerator (where a batch
            costs little more than one; not measured here: no GPU was lent). On this
            2-core CPU 100 steps at 256² from five starts took 10 times as long as from
            one start batched, 5 times one after another; whole frames 0.56-0.65 times
            `vmap`'s (`hairfit bench fit`'s `multistart`; batched, the rasteriser's
            temporaries, five × capacity × 64 pixels, outgrow the cache). The two are the
            same solve but round differently, and the fits are chaotic in that: on the 15
            split bundles of `fit.recovery`, with the starts' `β` as here and moved by
            ±1e-4 rad, `β` came within 10° on 11, 7 and 6 of the 13 observable batched
            and 8, 6 and 8 one after another (`u` within 0.03 on 5, 6, 6 and 7, 2, 4).
        inner_steps: steps of one more stage at the last stage's size and `σ` after the
            solve, with the drawing's inner lines in the loss (`LossWeights.inner`,
            `fit.loss.inner_line_residuals`), from the solve's result turned as the inner
            lines say (`orient_in_depth`); 0 (the default), or `weights.inner` 0, leaves
            it out. Not part of any shipped settings. On `fit.recovery`'s bundle 3 at 512²
            (`thorough_settings` as they were before `outlined`, four children, `β` −35°,
            its ratios then the one bar missed)
            300 steps at `inner` 2 brought the ratio error from 0.047, 0.050, 0.051 to
            0.046, 0.048, 0.049 over three draws (0.034 from its true keyframe), at IoU
            0.984-0.985 against 0.990, ~40 s more a fit. On all 20 (`python -m
            fit.recovery --size 512 --thorough --inner 2 [--shift=±1e-4]`) two of the three
            draws met every bar, but the third missed `u` on bundle 5 (0.035 off, 0.009
            in the other two) and the margins narrowed: ratios up to 0.049 (bundle 2; all
            but bundle 3's ≤ 0.047 without), `β` up to 7.2° (bundle 5; ≤ 4.0° without),
            IoU down to 0.980 (0.985); a split fit's median 33-47 s (31-39 s). One miss
            in three draws against two (bundle 3's ratios, by 0.0004 and 0.0012), but a
            larger one, with the rest nearer their bars: not a clear gain, so it stays
            out. The outline, which the true keyframe matches worse than the fit does
            (bundle 3: loss 0.0031 against 0.0018), pulls the other way (`python -m
            fit.recovery --inner`).
        outlined: where a line is modelled, fit the drawing's outlined region
            (`fit.extract.Target.outlined_distance`: where its background begins, to a
            fraction of a pixel) instead of the mask (whole pixels), and grow every
            stage's target by its whole soft edge (`stage_edge_px`), the last one's too:
            with the target's edge exact, the soft silhouette's own ½ lying outside the
            mesh's is all that is left between them. Part of `thorough_settings` (with
            `THOROUGH_SIGMA`), whose docstring has what it gave; not of the shipped
            settings, which are not measured with it (at 256² the mask's IoU is the bar
            the tests hold them to).
    """

    stages: tuple[Stage, ...] = DEFAULT_STAGES
    solver: str = "bfgs"
    weights: LossWeights = LossWeights()
    starts: tuple[tuple[float, float], ...] = (
        (0.0, 0.0),
        (0.25, 0.0),
        (0.25, -0.15),
        (0.55, 0.0),
        (0.55, -0.15),
    )
    line: LineArt = LineArt()
    rtol: float = 1e-5
    atol: float = 1e-6
    batch: str = "auto"
    soft_edge: bool = True
    starts_through: int | None = None
    inner_steps: int = 0
    outlined: bool = False

    def __post_init__(self):
        if self.solver not in ("bfgs", "lm"):
            raise ValueError(f"solver must be 'bfgs' or 'lm', got {self.solver!r}")
        if self.batch not in ("auto", "vmap", "loop"):
            raise ValueError(f"batch must be 'auto', 'vmap' or 'loop', got {self.batch!r}")
        if not self.stages:
            raise ValueError("stages must not be empty")
        if self.inner_steps < 0:
            raise ValueError(f"inner_steps must be ≥ 0, got {self.inner_steps!r}")
        if self.starts_through is not None and self.starts_through < 1:
            raise ValueError(f"starts_through must be ≥ 1, got {self.starts_through!r}")

    @property
    def batched(self) -> bool:
        """Whether a stage's starts are solved in one `vmap` (`batch`)."""
        if self.batch == "auto":
            return jax.default_backend() != "cpu"
        return self.batch == "vmap"


@dataclasses.dataclass(frozen=True)
class FitResult:
    """One fitted frame.

    Attributes:
        params: the solver's `FitParams`.
        keyframe: the fitted pose as a `Keyframe` (frame number set by the caller).
        a, b, peak, exponent: section and taper of the fit.
        iou: IoU of the near-hard silhouette against the target mask at full size.
        loss: the final stage's loss.
        iterations: solver steps over all stages (the kept start's).
        seconds: wall time of the fit.
        fallback: a stage diverged or did not finish and its best iterate (or start) was kept.
        message: what happened, for the user.
        mirrored: the solve's result was turned to its mirror image in depth, whose inner
            lines match the drawing's (`orient_in_depth`).
    """

    params: FitParams
    keyframe: Keyframe
    a: float
    b: float
    peak: float
    exponent: float
    iou: float
    loss: float
    iterations: int
    seconds: float
    fallback: bool
    message: str
    mirrored: bool = False


# ------------------------------------------------------------------------------- data


def stage_size(image_size: tuple[int, int], size: int) -> tuple[int, int]:
    """`(h, w)` of a stage whose longer side is `size` (never above the frame's size)."""
    h, w = image_size
    f = min(1.0, size / max(h, w))
    return max(8, round(h * f)), max(8, round(w * f))


@jax.jit
def _guide_end(control_points, beta):
    c = control_points.shape[0]
    sub = jnp.tile(jnp.asarray([0.0, 0.0, 1.0], control_points.dtype), (c, 1))
    centre, e_x, _, e_z = guide_frames(control_points, sub, jnp.ones((1,), control_points.dtype))
    return centre[0], jnp.cos(beta) * e_x[0] + jnp.sin(beta) * e_z[0]


def guide_end(params: FitParams):
    """World end point and split direction at `t = 1` of the parameters' guide."""
    end, split_dir = _guide_end(params.control_points, params.beta)
    return np.asarray(end), np.asarray(split_dir)


def lock_window(target: Target, margin: float = 0.15) -> tuple[int, int, int]:
    """`(x0, y0, side)`: the square of the frame (pixels) the stages fit, around the lock.

    The lock's bounding box grown by `margin` of its longer side (and 4 px) each way; it
    may reach past the frame's edge (padded). Fitting this square rather than the whole
    frame gives a lock the same pixels whatever the frame's size or the lock's place in
    it, and every stage the same array shape (one compile for any frame).
    """
    ys, xs = np.nonzero(target.mask)
    if len(xs) == 0:
        h, w = target.image_size
        return 0, 0, max(h, w)
    x_lo, x_hi, y_lo, y_hi = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    side = max(x_hi - x_lo, y_hi - y_lo)
    side = int(math.ceil(side * (1 + 2 * margin) + 8))
    x0 = int(round((x_lo + x_hi - side) / 2))
    y0 = int(round((y_lo + y_hi - side) / 2))
    return x0, y0, side


def _crop(image: np.ndarray, x0: int, y0: int, side: int, mode: str) -> np.ndarray:
    h, w = image.shape
    pad = max(0, -x0, -y0, x0 + side - w, y0 + side - h)
    if pad:
        image = np.pad(image, pad, mode=mode)
        x0, y0 = x0 + pad, y0 + pad
    return image[y0 : y0 + side, x0 : x0 + side]


def make_data(
    target: Target,
    camera: Camera,
    size: int,
    params: FitParams,
    weights: LossWeights,
    *,
    previous: FitParams | None = None,
    shape0: tuple[float, float] | None = None,
    shape_free: bool = True,
    b_over_a: float = 0.5,
    window: bool = False,
    line: LineArt = LineArt(),
    edge: float = 0.0,
    topology: Topology | None = None,
    inner: bool = False,
    outlined: bool = False,
) -> FitData:
    """The `FitData` of `target` at a stage of side `size`.

    `window`: the `lock_window` square resized to `size × size` (the stages); else the
    whole frame with its longer side `size` (the reported IoU, at the frame's size).
    `line`: the target grown by `line.shut` and the mesh to be grown by `line.grow`.
    `edge`: stage pixels by which the target is grown more (`SolveSettings.soft_edge`).
    `topology`: the mesh's, to size the inner-line fields (without one the inner-line term
    is left out); `inner`: fill them from the drawing's inner lines and where `params`
    would draw its children's outlines inside the lock (`inner_line_weight`), where
    `weights.inner` is set and the drawing shows `INNER_LINES_MIN_PX` inner-line pixels.
    `outlined`: match the drawing's outlined region (`Target.outlined_distance`) instead of
    the mask, where a line is modelled and the target has one (`SolveSettings.outlined`).
    """
    h, w = target.image_size
    if window:
        x0, y0, side = lock_window(target)
        hr, wr = size, size
    else:
        hr, wr = stage_size((h, w), size)
    # `edge` in the frame's pixels: per stage pixel, the window's side or the frame's width
    # over the stage's (a frame smaller than `size` is fitted at its own size).
    grow = line.shut + edge * (side if window else w) / wr
    mask, dist = target.mask, target.distance.astype(np.float32)
    if outlined and line.width > 0 and target.outlined_distance is not None:
        # The region is the mesh grown by `line.grow` less the bias. Taken for the mask's
        # edge, which the closing grows by `line.shut` below, it is moved in by as much,
        # and out by the bias, which the mesh is grown by (as the mask's edge lies out).
        dist = target.outlined_distance.astype(np.float32) + np.float32(line.shut - line._bias)
    if grow != 0:
        dist = dist - np.float32(grow)  # the signed distance to the grown boundary
        mask = np.clip(0.5 - dist, 0.0, 1.0)  # coverage: the grown edge to a fraction of a pixel
    mask = mask.astype(np.float32)
    matrix = np.asarray(camera.matrix, np.float64).copy()
    if window:
        mask = _crop(mask, x0, y0, side, "constant")
        dist = _crop(dist, x0, y0, side, "edge")
        matrix[0, 3] -= x0  # orthographic: pixel = M[:2] · (X, 1), so a shift of origin
        matrix[1, 3] -= y0
        h = w = side
    mask = cv2.resize(mask, (wr, hr), interpolation=cv2.INTER_AREA)
    dist = cv2.resize(dist, (wr, hr), interpolation=cv2.INTER_AREA) * (wr / w)
    r0 = 0.05 * min(hr, wr)
    area = max(float(mask.sum()), 1.0)
    weight = np.sqrt(1.0 + weights.boundary * np.abs(dist) / r0) / np.sqrt(area)
    matrix[0] *= wr / w
    matrix[1] *= hr / h
    q = params.ratio_logits.shape[0]
    root = pixels_to_world(camera, np.asarray(target.root)[None])[0, :2]
    tips_px = np.asarray(target.tips).reshape(-1, 2)
    if len(tips_px) >= 1 and (q == 1 or len(tips_px) >= 2):
        end, split_dir = guide_end(params)
        tips = order_tips(target, camera, end, split_dir, q)[:, :2]
        tip_weight = 1.0 if len(tips_px) == q else 0.3
    else:
        tips, tip_weight = np.zeros((q, 2)), 0.0
    if shape0 is None:
        shape0 = (float(params.log_a), float(params.log_exponent))
    f32 = functools.partial(jnp.asarray, dtype=jnp.float32)
    lines = target.inner_lines
    inner = inner and weights.inner > 0 and topology is not None and lines is not None
    inner = inner and np.count_nonzero(lines) >= INNER_LINES_MIN_PX

    def at_stage(distance):  # a distance map of the frame (px) at this stage (stage px)
        framed = _crop(distance, x0, y0, side, "edge") if window else distance
        return cv2.resize(framed, (wr, hr), interpolation=cv2.INTER_AREA) * (wr / w)

    far = at_stage(_distance_to_lines(lines)) if inner else np.zeros((hr, wr), np.float32)
    if topology is None:
        inner_weight = np.zeros((0,))
    else:
        inner_weight = np.zeros((q, child_rings(topology).shape[1], 2))
    offset = (0.5 * (line.width if line.width > 0 else INNER_LINE_PX) + INNER_LINE_OUT_PX) * wr / w
    data = FitData(
        mask=f32(mask),
        weight=f32(weight),
        matrix=f32(matrix),
        root=f32(root),
        tips=f32(tips),
        tip_weight=f32(tip_weight),
        previous=previous if previous is not None else params,
        temporal_weight=f32(1.0 if previous is not None else 0.0),
        shape0=f32(shape0),
        shape_free=f32(1.0 if shape_free else 0.0),
        b_over_a=f32(b_over_a),
        inner_distance=f32(far),
        inner_weight=f32(inner_weight),
        inner_offset=f32(offset),
        grow=float(line.grow * wr / w),
    )
    if inner:
        margin = (INNER_MARGIN_PX + 1.0) * wr / w
        depth_px = at_stage(target.distance.astype(np.float32))
        weight = inner_line_weight(topology, params, data, depth_px, margin, area)
        data = eqx.tree_at(lambda d: d.inner_weight, data, f32(weight))
    return data


INNER_LINE_OUT_PX = 0.4
"""How much farther out than half the line's width the middle of a drawn inner line lies
from the edge of the part it outlines (`FitData.inner_offset`): on `fit.recovery`'s
bundle 3 at 512², from its true keyframe, the skeleton of the extraction's inner lines lay
median 1.4 px out of the children's edges, for a 2 px line."""


def _distance_to_lines(lines: np.ndarray) -> np.ndarray:
    """`(H, W)` float32: pixels from each pixel to the middle (skeleton) of `lines`."""
    middle = skeletonize(lines)
    return ndi.distance_transform_edt(~middle).astype(np.float32)


def inner_line_weight(
    topology: Topology, params: FitParams, data: FitData, depth_px, margin: float, area: float
) -> np.ndarray:
    """`(q, R, 2)`: each child outline point's weight in the inner-line term
    (`fit.loss.inner_line_residuals`), for `params` at `data`'s resolution.

    A point counts where its line's middle (`data.inner_offset` out) lies more than
    `margin` px inside the lock (`depth_px`: the target's signed distance at this
    resolution; the extraction keeps ink that deep, `Target.inner_lines`) and is covered
    by neither the trunk, its own child nor a nearer one (`inner_lines_drawn`'s order);
    weighted by `√(its share of the child's length) / √area`, so that a line 1 px off
    along a length `L` costs what the outline 1 px off along `L` does."""
    xy, trunk, covered, depth = _parts_covered(topology, params, data)
    points, normals = (np.asarray(a, np.float64) for a in outline_points(topology, xy))
    middle = points + normals * float(data.inner_offset)
    h, w = data.mask.shape
    col = np.clip(np.floor(middle[..., 0]).astype(int), 0, w - 1)
    row = np.clip(np.floor(middle[..., 1]).astype(int), 0, h - 1)
    shown = (depth_px[row, col] < -margin) & ~trunk[row, col]
    children = range(topology.children)
    for j in children:
        for i in children:
            if i == j or depth[i] < depth[j]:  # its own child, or a nearer one
                shown[j] &= ~covered[i][0][row[j], col[j]]
    step = np.linalg.norm(np.diff(points, axis=1), axis=-1)  # (q, R − 1, 2)
    pad = np.zeros_like(step[:, :1])
    share = 0.5 * (np.concatenate([pad, step], 1) + np.concatenate([step, pad], 1))
    return shown * np.sqrt(share / max(area, 1.0))


def _round_up(n: int) -> int:
    return 1 << max(10, int(math.ceil(math.log2(max(n, 1)))))


@functools.cache
def _vertices_fn(topology: Topology):
    """Jitted world vertices of one parameter set (one compile per topology: batches loop)."""
    return jax.jit(lambda params, data: build_mesh(topology, *decode(params, data)))


def _unstack(params: FitParams) -> list[FitParams]:
    if not params.u_logit.shape:
        return [params]
    return [jax.tree.map(lambda x, k=k: x[k], params) for k in range(params.u_logit.shape[0])]


@functools.partial(jax.jit, static_argnames=("size", "grow"))
def _pairs(xy, faces, size, sigma, grow=0.0):
    return pairs_needed(xy, faces, size, SilhouetteSettings(sigma, grow=grow))


def pairs_for(topology: Topology, params: FitParams, data: FitData, sigma: float) -> int:
    """The (tile, triangle) pairs the soft silhouette of `params` needs (batched: the max).

    Jitted: run eagerly, the mesh's hundreds of small operations each compiled on first
    use cost seconds per topology.
    """
    h, w = data.mask.shape
    faces = jnp.asarray(mesh_faces(topology))
    needed = 0
    for p in _unstack(params):
        xy = _projected(topology, p, data)
        needed = max(needed, int(_pairs(xy, faces, (w, h), jnp.float32(sigma), data.grow)))
    return needed


def _projected(topology: Topology, params: FitParams, data: FitData):
    """Pixel `(x, y)` of the mesh's vertices at `data`'s resolution (one parameter set)."""
    return project_xy(data.matrix, _vertices_fn(topology)(params, data))


# ---------------------------------------------------------------------------- solvers


def _fd_residuals(res_flat, h: float):
    """`res_flat` with a `custom_jvp` whose tangent is a central-difference Jacobian · v."""

    @jax.custom_jvp
    def f(y):
        return res_flat(y)

    @f.defjvp
    def f_jvp(primals, tangents):
        (y,), (v,) = primals, tangents
        r0 = res_flat(y)
        steps = jnp.eye(y.shape[0], dtype=y.dtype) * h
        cols = jax.lax.map(
            lambda e: (res_flat(y + e) - res_flat(y - e)) / (2 * h), steps, batch_size=8
        )
        return r0, cols.T @ v

    return f


class _CapState(eqx.Module):
    inner: object
    steps: jax.Array


class _StepCap(optx.AbstractIterativeSolver):
    """Stops the wrapped solver after `cap` steps, a traced value: Optimistix's `max_steps`
    is static, and stages that differ only in their steps then share one compile."""

    solver: eqx.AbstractVar[optx.AbstractIterativeSolver]
    cap: eqx.AbstractVar[jax.Array]

    @property
    def rtol(self):
        return self.solver.rtol

    @property
    def atol(self):
        return self.solver.atol

    @property
    def norm(self):
        return self.solver.norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        inner = self.solver.init(fn, y, args, options, f_struct, aux_struct, tags)
        return _CapState(inner, jnp.zeros((), jnp.int32))

    def step(self, fn, y, args, options, state, tags):
        y, inner, aux = self.solver.step(fn, y, args, options, state.inner, tags)
        return y, _CapState(inner, state.steps + 1), aux

    def terminate(self, fn, y, args, options, state, tags):
        done, result = self.solver.terminate(fn, y, args, options, state.inner, tags)
        return done | (state.steps >= self.cap), result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return self.solver.postprocess(fn, y, aux, args, options, state.inner, tags, result)


class _CappedMinimiser(_StepCap, optx.AbstractMinimiser):
    solver: optx.AbstractMinimiser
    cap: jax.Array


class _CappedLeastSquares(_StepCap, optx.AbstractLeastSquaresSolver):
    solver: optx.AbstractLeastSquaresSolver
    cap: jax.Array


@functools.cache
def _solve_fn(
    topology: Topology,
    weights: LossWeights,
    capacity: int,
    solver: str,
    rtol: float,
    atol: float,
    batched: bool,
):
    """The jitted solve of a stage, `(starts, data, σ, steps) → …`; its steps are dynamic."""

    def one(params0: FitParams, data: FitData, sigma, steps):
        y0, unravel = ravel_pytree(params0)

        def res_flat(y):
            return residuals(topology, weights, capacity, unravel(y), data, sigma)[0]

        if solver == "bfgs":

            def fn(y, _):
                r = res_flat(y)
                return 0.5 * jnp.sum(r * r)

            sol = optx.minimise(
                fn,
                optx.BestSoFarMinimiser(_CappedMinimiser(optx.BFGS(rtol=rtol, atol=atol), steps)),
                y0,
                max_steps=None,
                throw=False,
            )
        else:
            fd = _fd_residuals(res_flat, 1e-3)
            sol = optx.least_squares(
                lambda y, _: fd(y),
                optx.BestSoFarLeastSquares(
                    _CappedLeastSquares(optx.LevenbergMarquardt(rtol=rtol, atol=atol), steps)
                ),
                y0,
                max_steps=None,
                throw=False,
                options={"jac": "fwd"},
            )
        # The best-so-far solvers return the best iterate and its loss (Optimistix sums
        # the squares of a least-squares residual without the ½). Not evaluating the loss
        # again here keeps two more copies of the forward pass out of the compile; a
        # non-finite loss (no finite evaluation, or no step) is dealt with outside.
        y = sol.value
        value = sol.state.best_loss * (1.0 if solver == "bfgs" else 0.5)
        finite = jnp.all(jnp.isfinite(y))
        y = jnp.where(finite, y, y0)
        # Running out of steps is not a failure: the best iterate so far is kept.
        ok = (sol.result == optx.RESULTS.successful) | (sol.stats["num_steps"] >= steps)
        return unravel(y), value, sol.stats["num_steps"], ok & finite, finite

    if batched:
        one = jax.vmap(one, in_axes=(0, None, None, None))
    return jax.jit(one)


def _stack(params: list[FitParams]) -> FitParams:
    return jax.tree.map(lambda *xs: jnp.stack(xs), *params)


@dataclasses.dataclass
class Batch:
    """Starts solved together (`solve_stage`): each one's loss after the last stage,
    steps (`solve_stage`: of that stage; `fit_frame`: over all stages so far) and flags."""

    params: list[FitParams]
    loss: np.ndarray
    steps: np.ndarray
    ok: np.ndarray
    finite: np.ndarray

    @classmethod
    def unsolved(cls, params: list[FitParams]) -> Batch:
        n = len(params)
        return cls(params, np.zeros(n), np.zeros(n, int), np.ones(n, bool), np.ones(n, bool))

    @property
    def kept(self) -> int:
        """Index of the start of least loss (the first, before any stage)."""
        return int(np.argmin(self.loss))

    def best(self) -> Batch:
        k = self.kept
        return Batch(
            [self.params[k]], self.loss[k : k + 1], self.steps[k : k + 1], self.ok[k : k + 1],
            self.finite[k : k + 1],
        )  # fmt: skip


def solve_stage(
    topology: Topology,
    starts: list[FitParams],
    data: FitData,
    stage: Stage,
    settings: SolveSettings,
    capacity: int | None = None,
) -> tuple[Batch, int]:
    """Solve one stage from each of `starts` (several: batched with `vmap`, or one after
    another, as `SolveSettings.batch` says).

    `capacity`: the rasteriser's pairs to compile for (None: sized from the starts); it is
    raised, and the stage solved again, when the result needs more. Returns the solved
    batch (steps of this stage) and the capacity used, to reuse at the next stage of the
    same size: one compile serves every stage of a size (`σ` and the steps are dynamic).
    """
    many = len(starts) > 1
    batched = many and settings.batched
    stacked = _stack(starts) if many else starts[0]
    needed = pairs_for(topology, stacked, data, stage.sigma)
    if capacity is None or needed > capacity:
        capacity = _round_up(int(CAPACITY_MARGIN * needed))
    sigma, cap = jnp.float32(stage.sigma), jnp.int32(stage.steps)
    for _ in range(4):
        fn = _solve_fn(
            topology,
            settings.weights,
            capacity,
            settings.solver,
            settings.rtol,
            settings.atol,
            batched,
        )
        if batched or not many:
            out, value, steps, ok, finite = fn(stacked, data, sigma, cap)
        else:  # one after another, each stopping at its own tolerance
            out, value, steps, ok, finite = (
                _stack(list(x))
                for x in zip(*(fn(p, data, sigma, cap) for p in starts), strict=True)
            )
        needed = pairs_for(topology, out, data, stage.sigma)
        if needed <= capacity:
            break
        capacity = _round_up(int(CAPACITY_MARGIN * needed))  # overflowed: solve again
    n = len(starts)
    params = _unstack(out)
    value, steps, ok, finite = (np.asarray(x).reshape(n).copy() for x in (value, steps, ok, finite))
    for k in np.flatnonzero(~np.isfinite(value)):
        f = _loss_fn(topology, settings.weights, capacity)
        value[k] = float(f(params[k], data, sigma))
        if not np.isfinite(value[k]):  # diverged everywhere it went: back to the start
            params[k], finite[k], ok[k] = starts[k], False, False
            value[k] = float(f(starts[k], data, sigma))
    return Batch(params, value, steps, ok, finite), capacity


@functools.cache
def _loss_fn(topology: Topology, weights: LossWeights, capacity: int):
    return jax.jit(functools.partial(loss, topology, weights, capacity))


# -------------------------------------------------------------------------- one frame


def hard_silhouette(
    topology: Topology, params: FitParams, data: FitData, shut: float = 0.0
) -> np.ndarray:
    """`(H, W)` bool: the near-hard silhouette (`IOU_SIGMA`) at `data`'s size, > ½.

    Grown by `data.grow` and shrunk back by `shut` pixels: with `LineArt.shut`, the mesh
    as the drawing's line art would show it (gaps narrower than the line shut;
    `closed_silhouette`). Shrinking the frame's own pixels by a pixel leaves a diagonal
    edge's staircase up to half a pixel out (a tilted lock drawn from a known keyframe and
    fitted: IoU 0.963 with that and the target grown by whole pixels, 0.990 with a finer
    grid and the target grown by coverage).
    """
    render = _sampler(topology, params, data)
    if shut <= 0:
        return render(1, data.grow)
    return closed_silhouette(render, data.mask.shape, data.grow, shut)


def closed_coverage(
    topology: Topology, params: FitParams, data: FitData, shut: float, samples: int = 5
) -> np.ndarray:
    """`(H, W)` float: each pixel's share of `samples`² points inside `hard_silhouette`'s
    shape (grown by `data.grow`, shrunk back by `shut` pixels), its edge to a fraction of
    a pixel where `hard_silhouette` rounds it to whole pixels (`fit.recovery.boundary_offset`)."""
    render = _sampler(topology, params, data)
    k = samples
    closed = render(k, data.grow)
    if shut > 0:
        inside = ndi.distance_transform_edt(np.pad(closed, 1))[1:-1, 1:-1]
        closed = (inside - 0.5 > shut * k) | render(k, data.grow - shut)
    h, w = data.mask.shape
    return cv2.resize(closed.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)


def _sampler(topology: Topology, params: FitParams, data: FitData):
    """`render(k, grow)`: the near-hard silhouette grown by `grow` pixels of `data`'s size,
    sampled at the pixel centres of a grid `k` times finer, bool."""
    xy = _projected(topology, params, data)
    h, w = data.mask.shape
    faces = jnp.asarray(mesh_faces(topology))

    def render(k: int, grow: float) -> np.ndarray:
        fine, size, fine_grow = xy * k, (w * k, h * k), grow * k
        capacity = _round_up(int(_pairs(fine, faces, size, jnp.float32(IOU_SIGMA), fine_grow)))
        return np.asarray(_hard_fn(capacity, size, fine_grow)(fine, faces)) > 0.5

    return render


def closed_silhouette(
    render: Callable[[int, float], np.ndarray], shape: tuple[int, int], grow: float, shut: float
) -> np.ndarray:
    """The shape grown by `grow` and shrunk back by `shut` frame pixels, at the frame's size.

    `render(k, g)`: the shape grown by `g` frame pixels, sampled at the pixel centres of a
    grid `k` × finer. The closing holds the shape grown by `grow − shut`, which is
    rendered exactly; the shrunk finer grid adds to it only where the growth shut a gap.
    The finer grid alone (4× then) left the closing ~0.1 px thin, IoU median 0.975
    against OpenGL's silhouette closed at 8× (`fit.recovery`'s 20 keyframes); with the
    exact part, 0.995.
    """
    k = closing_supersample(shape)
    inside = ndi.distance_transform_edt(np.pad(render(k, grow), 1))[1:-1, 1:-1]
    shrunk = (inside - 0.5 > shut * k).astype(np.float32)  # the nearest sample out is farther
    covered = cv2.resize(shrunk, (shape[1], shape[0]), interpolation=cv2.INTER_AREA) > 0.5
    return render(1, grow - shut) | covered


def closing_supersample(shape: tuple[int, int]) -> int:
    """How many times finer `closed_silhouette` shrinks a frame of `shape`: odd, at most
    `CLOSING_SUPERSAMPLE`."""
    h, w = shape
    k = max(1, min(CLOSING_SUPERSAMPLE, math.isqrt(CLOSING_MAX_SAMPLES // (h * w))))
    return k if k % 2 else k - 1


@functools.cache
def _hard_fn(capacity: int, size: tuple[int, int], grow: float = 0.0):
    def fn(xy, faces):
        settings = SilhouetteSettings(IOU_SIGMA, capacity=capacity, grow=grow, union="nearest")
        return soft_silhouette(xy, faces, size, settings).image

    return jax.jit(fn)


_decode = jax.jit(decode)


# ----------------------------------------------------------------------- depth order

INNER_LINES_MIN_PX = 10
"""Fewer inner-line pixels than this in the drawing leave the depth order as solved."""
INNER_LINE_PX = 2.0
"""The width of a child's outline where the drawing's line is not modelled (`LineArt`)."""
MIRROR_GAIN = 0.8
"""The mirror image is kept where its inner lines miss the drawing's on at most this share
of the pixels that the solved bundle's miss. Measured on the recovery bench's 15 split
bundles (`fit.recovery`): at 512² (`thorough_settings`) the seven fits that ended mirrored
(`|β| ≥ 20°`) scored 0.33–0.59 and were turned, the rest 0.85–1.83; at 256² (shipped
settings) 0.60 for the one turned and 0.81–1.36 for the rest (0.83 and 0.89 among those
as drawn): where a fit's ratios are off (0.08–0.22) its inner lines match the drawing's in
neither order, and four such stay mirrored (a fifth has `β` 2.8° from 0). Measured with
the rasteriser's renders of the parts; with OpenCV's (`_covered`) the shares of 512²
bundles 7, 6, 14 and 2 moved by at most 0.04 (to 0.58, 0.86, 0.35, 1.08)."""


def depth_mirror(params: FitParams) -> FitParams:
    """The bundle mirrored in depth (`z → −z`, `β → −β`): in a view along `z`, the same
    outline (vertex for vertex), the other child in front where two cross."""
    flip = jnp.asarray([1.0, 1.0, -1.0], params.control_points.dtype)
    return eqx.tree_at(
        lambda p: (p.control_points, p.offsets, p.beta),
        params,
        (params.control_points * flip, params.offsets * flip, -params.beta),
    )


INNER_LINES_SUPERSAMPLE = 4
"""How many times finer than the frame `inner_lines_drawn` fills the mesh's parts: their
coverage then matches the rasteriser's near-hard silhouette to about 1% of the pixels (on
the boundary: OpenCV fills every pixel an edge touches; 7% at the frame's own size)."""


def _covered(
    triangles: np.ndarray, shape: tuple[int, int], grows: tuple[float, ...] = (0.0,)
) -> list[np.ndarray]:
    """`(H, W)` bool for each of `grows`: the pixels more than half covered by the
    `(n, 3, 2)` pixel-space triangles grown by that many pixels, sampled
    `INNER_LINES_SUPERSAMPLE` times finer (one fill for all of them).

    OpenCV's fill, not the rasteriser: the depth order is read once per frame from a few
    renders of parts of the mesh, and the rasteriser would compile once per part's face
    count and capacity for a few milliseconds' work."""
    k = INNER_LINES_SUPERSAMPLE
    h, w = shape
    covered = [np.zeros(shape, bool) for _ in grows]
    if len(triangles) == 0:
        return covered
    # Only the box around the part (and its growth) is filled at the fine grid.
    margin = max(grows) + 1
    lo = np.floor(triangles.reshape(-1, 2).min(axis=0) - margin).astype(int)
    hi = np.ceil(triangles.reshape(-1, 2).max(axis=0) + margin).astype(int)
    (x0, y0), (x1, y1) = np.maximum(lo, 0), np.minimum(hi, (w, h))
    if x1 <= x0 or y1 <= y0:
        return covered
    fine = np.zeros(((y1 - y0) * k, (x1 - x0) * k), np.uint8)
    # OpenCV puts pixel centres at integers (the rasteriser at +0.5); 4 bits of sub-pixel.
    fixed = np.round(((triangles - (x0, y0)) * k - 0.5) * 16).astype(np.int32)
    for triangle in fixed:
        cv2.fillConvexPoly(fine, triangle, 1, lineType=cv2.LINE_8, shift=4)
    outside = ndi.distance_transform_edt(fine == 0) if max(grows) > 0 else None
    for image, grow in zip(covered, grows, strict=True):
        grown = fine if grow <= 0 else (outside <= grow * k).astype(np.uint8)
        box = cv2.resize(grown.astype(np.float32), (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
        image[y0:y1, x0:x1] = box > 0.5
    return covered


def _parts_covered(
    topology: Topology, params: FitParams, data: FitData, grows: tuple[float, ...] = (0.0,)
):
    """The mesh's parts at `data`'s size: its vertices' pixel `(x, y)`, the trunk's coverage,
    each child's coverage grown by each of `grows` (`_covered`), and each child's mean
    depth (the camera's `matrix[2] · X`: smaller is nearer, `architecture.md`)."""
    vertices = np.asarray(_vertices_fn(topology)(params, data))
    xy = np.asarray(project_xy(data.matrix, vertices), np.float64)
    depth_of = vertices @ np.asarray(data.matrix)[2, :3]
    vertex_part, face_part = mesh_parts(topology)
    triangles = xy[np.asarray(mesh_faces(topology))]
    shape = data.mask.shape
    (trunk,) = _covered(triangles[face_part == -1], shape)
    children = range(topology.children)
    covered = [_covered(triangles[face_part == j], shape, grows) for j in children]
    depth = [float(depth_of[vertex_part == j].mean()) for j in children]
    return xy, trunk, covered, depth


def inner_lines_drawn(
    topology: Topology, params: FitParams, data: FitData, width: float
) -> tuple[np.ndarray, np.ndarray]:
    """`(H, W)` bool each, at `data`'s size: where a drawing of the bundle shows each
    child's outline (`width` px outside it) not hidden by the trunk or a nearer child —
    as solved, and mirrored in depth (`depth_mirror`: the same pixels, the order reversed)."""
    _, trunk, covered, depth = _parts_covered(topology, params, data, (0.0, width))
    children = range(topology.children)
    bare = [inside for inside, _ in covered]
    outline = [grown & ~inside & ~trunk for inside, grown in covered]

    def drawn(order: float) -> np.ndarray:  # +1: as solved; −1: the order reversed
        lines = np.zeros(data.mask.shape, bool)
        for j in children:
            nearer = [bare[i] for i in children if order * (depth[j] - depth[i]) > 0]
            lines |= outline[j] & ~np.logical_or.reduce(nearer, initial=False)
        return lines

    return drawn(1.0), drawn(-1.0)


def orient_in_depth(
    topology: Topology, params: FitParams, target: Target, data: FitData, line: LineArt
) -> tuple[FitParams, bool]:
    """`params` or its mirror image in depth (`depth_mirror`), whichever's inner lines match
    the drawing's (`Target.inner_lines`) — and whether it was the mirror.

    A view along `z` draws a bundle and its mirror image with the same outline, so the
    solve, which fits the outline, ends in either (its starts turn `β` one way): where two
    children cross, only the drawing's inner line, the nearer child's outline, tells which
    is in front. `data`: the target's at the frame's size. The solved bundle is kept where
    the view is not along `z`, there is one child, the drawing shows fewer than
    `INNER_LINES_MIN_PX` inner-line pixels, or the mirror's do not match them clearly
    better (`MIRROR_GAIN`).
    """
    drawn = target.inner_lines
    matrix = np.asarray(data.matrix)
    along_z = np.allclose(matrix[:2, 2], 0.0)  # z moves no pixel: it is depth alone
    if topology.children < 2 or not along_z or drawn is None:
        return params, False
    if np.count_nonzero(drawn) < INNER_LINES_MIN_PX or drawn.shape != data.mask.shape:
        return params, False
    inside = target.distance < -INNER_MARGIN_PX
    width = line.width if line.width > 0 else INNER_LINE_PX
    solved, mirrored = inner_lines_drawn(topology, params, data, width)
    misses = [np.count_nonzero((lines & inside) ^ drawn) for lines in (solved, mirrored)]
    if misses[1] < MIRROR_GAIN * misses[0]:
        return depth_mirror(params), True
    return params, False


def starts_of(params: FitParams, settings: SolveSettings) -> list[FitParams]:
    """The multi-start: `params` with `β` and `u` moved by each of `settings.starts`."""
    from fit.init import U_RANGE

    lo, hi = U_RANGE
    u = lo + (hi - lo) * float(jax.nn.sigmoid(params.u_logit))
    out = []
    for d_beta, d_u in settings.starts:
        uu = float(np.clip((u + d_u - lo) / (hi - lo), 0.02, 0.985))
        out.append(
            eqx.tree_at(
                lambda p: (p.beta, p.u_logit),
                params,
                (params.beta + d_beta, jnp.float32(math.log(uu / (1 - uu)))),
            )
        )
    return out


def fit_frame(
    target: Target,
    camera: Camera,
    topology: Topology,
    start: FitParams,
    settings: SolveSettings = SolveSettings(),
    *,
    previous: FitParams | None = None,
    shape_free: bool = True,
    b_over_a: float = 0.5,
    multistart: bool = True,
    alternatives: list[FitParams] | None = None,
) -> FitResult:
    """Fit one frame from `start` (a first guess's `encode`, or the previous frame's fit).

    `alternatives`: other starts solved beside `start` through the first stage (batched,
    the one of least loss kept), e.g. this frame's own first guess beside a warm start.
    """
    t0 = time.perf_counter()
    shape0 = (float(start.log_a), float(start.log_exponent))
    many = multistart and len(settings.starts) > 1 and topology.children > 1
    batch = Batch.unsolved(
        (starts_of(start, settings) if many else [start]) + list(alternatives or [])
    )
    capacity: dict[int, int] = {}
    fallback, notes = False, []
    # A frame well above the stages' size is fitted in a window around the lock (a lock
    # that fills a fifth of a 1080p frame would be ~50 px at 256² of the frame); up to
    # that, the whole frame, at its own resolution (measured: on the 256² synthetic frames
    # the window, at ~270 px → 256, cost 0.006-0.016 IoU).
    crop = max(target.image_size) > WINDOW_ABOVE * max(s.size for s in settings.stages)
    # The (β, u) starts go on through every stage but the last (told apart only at 256²),
    # or through as many as `starts_through` says; a warm start and its alternatives are
    # told apart after the first stage (a sequence frame's: the 24-frame sequence took
    # 72 s choosing later, 47 s choosing there).
    through = settings.starts_through or max(1, len(settings.stages) - 1)
    batched_stages = min(through, len(settings.stages)) if many else 1
    for k, stage in enumerate(settings.stages):
        if len(batch.params) > 1 and k == batched_stages:
            batch = batch.best()
        data = make_data(
            target,
            camera,
            stage.size,
            batch.params[batch.kept],
            settings.weights,
            previous=previous,
            shape0=shape0,
            shape_free=shape_free,
            b_over_a=b_over_a,
            window=crop,
            line=settings.line,
            edge=stage_edge_px(stage, settings),
            topology=topology,
            outlined=settings.outlined,
        )
        solved, capacity[stage.size] = solve_stage(
            topology, batch.params, data, stage, settings, capacity.get(stage.size)
        )
        solved.steps += batch.steps
        batch = solved
        if not batch.finite[batch.kept]:
            fallback = True
            notes.append(f"stage {k + 1} diverged: kept its start")
        elif not batch.ok[batch.kept]:
            fallback = True
            notes.append(f"stage {k + 1} stopped early: kept its best iterate")
    kept = batch.kept
    params, value, iterations = batch.params[kept], float(batch.loss[kept]), int(batch.steps[kept])
    full = make_data(
        target,
        camera,
        max(target.image_size),
        params,
        settings.weights,
        shape0=shape0,
        shape_free=shape_free,
        b_over_a=b_over_a,
        line=settings.line,
    )
    params, mirrored = orient_in_depth(topology, params, target, full, settings.line)
    if settings.inner_steps and settings.weights.inner > 0 and topology.children > 1:
        last = settings.stages[-1]
        data = make_data(
            target, camera, last.size, params, settings.weights, previous=previous,
            shape0=shape0, shape_free=shape_free, b_over_a=b_over_a, window=crop,
            line=settings.line, edge=stage_edge_px(last, settings), topology=topology,
            inner=True, outlined=settings.outlined,
        )  # fmt: skip
        if np.any(np.asarray(data.inner_weight) > 0):
            polish = Stage(last.size, last.sigma, settings.inner_steps)
            solved, _ = solve_stage(
                topology, [params], data, polish, settings, capacity.get(last.size)
            )
            if solved.finite[0]:
                params, value = solved.params[0], float(solved.loss[0])
                iterations += int(solved.steps[0])
            else:
                fallback = True
                notes.append("the inner-line stage diverged: kept the solve's result")
    iou = mask_iou(hard_silhouette(topology, params, full, settings.line.shut), target.mask)
    shape, pose = _decode(params, full)
    keyframe = Keyframe.from_pose(0.0, pose)
    return FitResult(
        params=params,
        keyframe=keyframe,
        a=float(shape.a),
        b=float(shape.b),
        peak=float(shape.peak),
        exponent=float(shape.exponent),
        iou=iou,
        loss=value,
        iterations=iterations,
        seconds=time.perf_counter() - t0,
        fallback=fallback,
        message="; ".join(notes) if notes else "converged",
        mirrored=mirrored,
    )


def fit_guess(
    target: Target, camera: Camera, guess: FirstGuess, settings: SolveSettings = SolveSettings()
) -> FitResult:
    """Fit one frame from a first guess (`fit.init.first_guess`)."""
    return fit_frame(
        target, camera, guess.topology, encode(guess), settings, b_over_a=guess.b / guess.a
    )


__all__ = [
    "LineArt",
    "DEFAULT_STAGES",
    "FitResult",
    "SolveSettings",
    "Stage",
    "closed_coverage",
    "fit_frame",
    "fit_guess",
    "hard_silhouette",
    "make_data",
    "orient_in_depth",
    "solve_stage",
    "thorough_settings",
    "loss",
    "render",
]
