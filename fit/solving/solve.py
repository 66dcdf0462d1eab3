"""One frame fitted: first guess → keyframe (architecture.md, "Data flow", fit/solve).

The keyframe matches the drawn lock.

- *Coarse to fine*: `SolveSettings.stages`, a small soft silhouette first, then sharper and
  larger (`fit.solving.settings.DEFAULT_STAGES`); each stage is one solve
  (`fit.solving.optimise.solve_stage`) from the last stage's result.
- *Multi-start*: every stage but the last (or `SolveSettings.starts_through` of them)
  solves a few `(β, u)` starts (`starts_of`), one after another on the CPU or at once with
  `vmap` (`SolveSettings.batch`); a warm start and its alternatives (a sequence frame's own
  first guess beside it) are told apart after the first stage. The start of least loss goes
  on.
- *Fallback*: a stage that diverges keeps its best iterate, a non-finite one its start, and
  the result says so (`FitResult.fallback`): a fit never writes NaN ("Failure policy").
- After the stages the result is turned in depth as the drawing's inner lines say
  (`fit.solving.depth.orient_in_depth`), optionally polished with the inner lines in the
  loss (`SolveSettings.inner_steps`), and scored by the IoU of its hard silhouette.
"""

from __future__ import annotations

import math
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from fit.extraction.target import Target
from fit.io.keyframes import Camera, Keyframe
from fit.scoring import iou
from fit.solving.depth import orient_in_depth
from fit.solving.init import FirstGuess
from fit.solving.loss import (
    FitParams,
    encode,
)
from fit.solving.optimise import Batch, solve_stage
from fit.solving.settings import FitResult, SolveSettings, Stage, stage_edge_px
from fit.solving.silhouette import _decode, hard_silhouette
from fit.solving.stage_data import WINDOW_ABOVE, make_data
from model import (
    Topology,
)


def starts_of(params: FitParams, settings: SolveSettings) -> list[FitParams]:
    """The multi-start: `params` with `β` and `u` moved by each of `settings.starts`."""
    from fit.solving.init import U_RANGE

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

    Args:
        previous: the previous frame's fit, for the smoothness prior of a sequence.
        shape_free: whether the section and taper are fitted (else held at `start`'s).
        b_over_a: the section's `b / a`, held.
        multistart: solve `settings.starts` around `start` (only for a split bundle).
        alternatives: other starts solved beside `start` through the first stage (the one
            of least loss kept), e.g. this frame's own first guess beside a warm start.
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
    # that, the whole frame, at its own resolution (a window there costs IoU).
    crop = max(target.image_size) > WINDOW_ABOVE * max(s.size for s in settings.stages)
    # The (β, u) starts go on through every stage but the last (told apart only at 256²),
    # or through as many as `starts_through` says; a warm start and its alternatives are
    # told apart after the first stage (choosing later costs a sequence time).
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
    fit_iou = iou(hard_silhouette(topology, params, full, settings.line.shut), target.mask)
    shape, pose = _decode(params, full)
    keyframe = Keyframe.from_pose(0.0, pose)
    return FitResult(
        params=params,
        keyframe=keyframe,
        a=float(shape.a),
        b=float(shape.b),
        peak=float(shape.peak),
        exponent=float(shape.exponent),
        iou=fit_iou,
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
    """Fit one frame from a first guess (`fit.solving.init.first_guess`)."""
    return fit_frame(
        target, camera, guess.topology, encode(guess), settings, b_over_a=guess.b / guess.a
    )
