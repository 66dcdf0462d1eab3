"""How one frame is solved, and the result (architecture.md, "Data flow", fit/solve).

`Stage`, `LineArt`, `SolveSettings`, `FitResult`.

The shipped settings (`SolveSettings()`) fit a drawn frame at 256²; `thorough_settings`
(`hairfit fit --thorough`) trade time for accuracy at up to 512². Sizes are the frame's
longer side in pixels, `σ` the soft rasteriser's blur in px² (`model.SilhouetteSettings`).
"""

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
            `fit.extraction.lock.BOUNDARY_BIAS_PX`; 0 (the default) leaves it out, and
            `thorough_settings` puts it in for toon renders. The shipped settings leave it
            out because their other sub-pixel allowances were settled without it.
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
        when the line is drawn outside the shape (`fit.solving.init.first_guess`), and the
        extraction's boundary `bias` beyond that."""
        return (self.width if self.outside else 0.0) + 2 * self._bias


SOFT_EDGE_LAYERS = 4
"""How many of the mesh's triangles meet a tube's outline at the same distance (its front
and back faces, the neighbours along it), for `soft_edge_px`."""


OUTLINED_EDGE_LAYERS = 2
"""`soft_edge_px`'s layers where the target's edge is exact (`SolveSettings.outlined`):
fewer than `SOFT_EDGE_LAYERS`, because against an exact target the loss is least nearer the
mesh, and four layers' growth fits the bundles fat."""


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
"""A short 128² stage, then most of the steps at 256² with `σ` near the reported IoU's.

- The `(β, u)` starts are compared after the first 100 steps at 256² (`fit_frame`: every
  stage but the last solves every start), not at 128², whose outline is too blurry to tell
  the starts apart.
- `σ` stays under a pixel from the start: blurry stages bias a multi-layer mesh thin (the
  soft union `1 − Π(1 − D)` of a tube's front and back faces is wider than one layer), and
  each stage's target is grown by how much farther out than the last stage's its soft edge
  lies (`SolveSettings.soft_edge`).
- Many steps at 256² (most fits stop earlier by the tolerances): a child is a few pixels
  wide there, and `u`, `β` and the ratios move slowly once the outline fits.
"""


THOROUGH_MAX_SIZE = 512
"""The finest stage of `thorough_settings`: the frame's longer side up to this."""


THOROUGH_STARTS_MORE = ((0.75, 0.0), (0.75, -0.15))
"""`(Δβ, Δu)` starts that `thorough_settings` adds to the shipped five: `β` up to 43°."""
THOROUGH_SMOOTH = 2.0
"""`LossWeights.smooth` of `thorough_settings` (the shipped 0.5): the child offsets held
straighter, because at 512² the fits that missed `u` had bent them (with the other prior
terms) far more than fits from the true keyframes."""


THOROUGH_SIGMA = 0.1
"""`σ` (px²) of `thorough_settings`' stages at the frame's resolution: soft enough that
the loss sees the outlined target's edge between pixel centres (at 0.02 a pixel's `D`
changes only within ~0.2 px of its centre, so an edge along the grid could sit anywhere
between two centres at one loss). Only for a target whose edge is exact
(`SolveSettings.outlined`): against a mask's whole pixels it moves the fits farther."""


def thorough_settings(image_size: tuple[int, int], **kw) -> SolveSettings:
    """Settings that trade time for accuracy (`hairfit fit --thorough`): two more stages
    at the frame's own resolution (up to `THOROUGH_MAX_SIZE`), every `(β, u)` start solved
    to the end, the least final loss kept (`SolveSettings.starts_through`), two more starts
    (`THOROUGH_STARTS_MORE`); and for toon renders (a line drawn outside the shape, or none
    given, as `fit.bench.recovery`'s) those stages at a softer `σ` (`THOROUGH_SIGMA`)
    fitting the drawing's outlined region (`SolveSettings.outlined`: where its background
    begins, to a fraction of a pixel), the child offsets held straighter
    (`THOROUGH_SMOOTH`) and the extraction's boundary bias modelled (`LineArt.bias` =
    `fit.extraction.lock.BOUNDARY_BIAS_PX`).

    Drawn frames (a centred line, or told there is none: `LineArt(0)`) get the stages and
    starts only, fitting the mask at the shipped `σ`, and up to 256² the shipped settings:
    there the stages and starts alone fit as the shipped settings do, and the toon renders'
    three parts each fit a drawn sequence looser (a drawn line's width varies along it).
    What each part gave is in docs/experiments.md.

    Args:
        image_size: ``(H, W)`` of the frame.
        kw: other `SolveSettings` fields (a `line` given keeps its width and placement).
    """
    side = min(max(image_size), THOROUGH_MAX_SIZE)
    line = kw.pop("line", None)
    toon = line is None or (line.width > 0 and line.outside)
    if side <= DEFAULT_STAGES[-1].size and not toon:
        # Drawn frames up to 256²: the thorough parts were measured closer only on toon
        # renders (a line outside the shape, the outlined region calibrated on them), and
        # fitted drawn frames looser: the shipped settings stay.
        return SolveSettings(line=line, **kw)
    # A drawn frame: no outlined region (its line's width varies, and σ = 0.1 on a mask's
    # whole pixels moves the fits farther, `THOROUGH_SIGMA`), the line's own bias and the
    # shipped smoothness.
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
            the guess. Mostly away from the guess's `β = 0`: a front view draws `β` and
            `−β` alike, so the loss is even in `β` and its slope is 0 at `β = 0`, where a
            fit that starts there stays.
        line: the drawing's line art (`LineArt`; by default not modelled).
        rtol, atol: the solvers' Cauchy termination tolerances. Tight: at σ near a pixel
            the loss has plateaus where a looser test stops a fit early.
        soft_edge: grow each stage's target by how much farther out than the last
            stage's its soft silhouette passes ½ (`stage_edge_px`), so that a blurry
            stage's loss has its minimum where the last stage's has; without it the
            blurry 128² stage thins the fits and leads them away. The last stage's target
            is not grown (that fits the bundles fat against the mask).
        starts_through: how many stages every `(β, u)` start is solved through before the
            one of least loss goes on alone (None: all but the last; as many as there
            are, or more: every start solved to the end, the least final loss kept). At
            512² that finds the truth's basin more often (`thorough_settings`).
        batch: how the starts of a stage are solved: `"vmap"` batched in one solve,
            `"loop"` one after another (each stopping at its own tolerance), `"auto"`
            (default) the loop on the CPU (where a batch's rasteriser temporaries outgrow
            the cache) and `vmap` on an accelerator (where a batch should cost little more
            than one). The two are the same solve but round differently, and the fits are
            chaotic in the round-off, so their results differ.
        inner_steps: steps of one more stage at the last stage's size and `σ` after the
            solve, with the drawing's inner lines in the loss (`LossWeights.inner`,
            `fit.solving.loss.inner_line_residuals`), from the solve's result turned as the
            inner lines say (`fit.solving.depth.orient_in_depth`); 0 (the default), or
            `weights.inner` 0, leaves it out. Not part of any shipped settings: it gave no
            clear gain.
        outlined: where a line is modelled, fit the drawing's outlined region
            (`fit.extraction.target.Target.outlined_distance`: where its background
            begins, to a fraction of a pixel) instead of the mask (whole pixels), and grow
            every stage's target by its whole soft edge (`stage_edge_px`), the last one's
            too: with the target's edge exact, the soft silhouette's own ½ lying outside
            the mesh's is all that is left between them. Part of `thorough_settings` (with
            `THOROUGH_SIGMA`); not of the shipped settings, which are held to the mask's
            IoU at 256².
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
            lines match the drawing's (`fit.solving.depth.orient_in_depth`).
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
