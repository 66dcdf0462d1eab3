"""The solve's settings and result records: stages, line art, `SolveSettings`, `FitResult`."""

from __future__ import annotations

import dataclasses
import math

import jax

from fit.extraction.lock import BOUNDARY_BIAS_PX
from fit.io.keyframes import Keyframe
from fit.solving.loss import (
    FitParams,
    LossWeights,
)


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


