"""One stage solved with Optimistix (architecture.md, "Data flow", fit/solve).

From one start or several at once.

Every stage is one jitted solve per (topology, resolution, capacity, solver, batch), reused
across frames and stages (`σ`, the steps and the target are dynamic; `_StepCap` makes the
step limit a traced value): stages of one size share their capacity so that they share one
compile. Two solvers (`SolveSettings.solver`):

- `"bfgs"`: `optimistix.BFGS` on the scalar loss `½ Σ r²` (reverse-mode gradient: the
  rasteriser's exact VJP times the mesh's Jacobian, `fit.solving.loss.vertices`);
- `"lm"`: `optimistix.LevenbergMarquardt` on the residual vector. The rasteriser has only a
  reverse-mode derivative (`custom_vjp`) and a reverse-mode Jacobian would take one pass
  per pixel, so the residual function carries a `custom_jvp` whose tangent is a central
  finite-difference Jacobian (one batched forward render per parameter) times the
  tangent (`_fd_residuals`): linear in the tangent, which is all Gauss–Newton-type solvers
  need.

Both are wrapped in Optimistix's best-so-far solvers, so a solve that diverges returns its
best iterate; a non-finite result falls back to the stage's start (`solve_stage`).

The soft rasteriser needs a fixed capacity of (tile, triangle) pairs inside `jit`: it is
sized generously from the starts (`CAPACITY_MARGIN` × the pairs they need, rounded up to a
power of two), and after each stage the pairs the result needs are checked; a stage that
overflowed is solved again with more.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree

from fit.solving.loss import (
    FitData,
    FitParams,
    LossWeights,
    decode,
    loss,
    project_xy,
    residuals,
)
from fit.solving.settings import SolveSettings, Stage
from model import (
    SilhouetteSettings,
    Topology,
    build_mesh,
    mesh_faces,
    pairs_needed,
)

CAPACITY_MARGIN = 1.6
"""Capacity compiled for, as a multiple of the pairs the starts need: room for the mesh to
grow during the stage without overflowing (and being solved again)."""


def _round_up(n: int) -> int:
    """The next power of two at or above `n`, at least 1024 (fewer distinct compiles)."""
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
