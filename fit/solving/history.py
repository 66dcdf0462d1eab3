"""Loss per BFGS iteration of a first stage (architecture.md, "Data flow", fit/solve).

For the demo's convergence plot: the solver stepped by hand.

`fit.solving.optimise` calls `optimistix.minimise`, which keeps no history. For the demo's plot and
for looking at convergence, this steps the same BFGS solver on the same loss one
iteration at a time (Optimistix's `init` / `step` interface) and records the loss after
each step. It costs one extra compile, so the fitter itself does not do it.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree

from fit.extraction.target import Target
from fit.io.keyframes import Camera
from fit.solving.init import first_guess
from fit.solving.loss import encode, residuals
from fit.solving.optimise import pairs_for
from fit.solving.settings import SolveSettings, stage_edge_px
from fit.solving.stage_data import make_data


def loss_history(
    target: Target, camera: Camera, children: int, settings: SolveSettings = SolveSettings()
) -> np.ndarray:
    """Loss after each BFGS iteration of the first stage, from the first guess: `(steps + 1,)`."""
    guess = first_guess(target, camera, children=children)
    params = encode(guess)
    stage = settings.stages[0]
    data = make_data(
        target, camera, stage.size, params, settings.weights, b_over_a=guess.b / guess.a,
        line=settings.line, edge=stage_edge_px(stage, settings),
    )  # fmt: skip
    capacity = 2 ** math.ceil(
        math.log2(max(1.6 * pairs_for(guess.topology, params, data, stage.sigma), 64))
    )
    y0, unravel = ravel_pytree(params)

    def fn(y, _):
        r, _needed = residuals(
            guess.topology, settings.weights, capacity, unravel(y), data, jnp.float32(stage.sigma)
        )
        return 0.5 * jnp.sum(r * r), None

    solver = optx.BFGS(rtol=settings.rtol, atol=settings.atol)
    f_struct = jax.ShapeDtypeStruct((), jnp.float32)
    state = solver.init(fn, y0, None, {}, f_struct, None, frozenset())

    @eqx.filter_jit
    def step(y, state):
        y, state, _ = solver.step(fn, y, None, {}, state, frozenset())
        done, _result = solver.terminate(fn, y, None, {}, state, frozenset())
        return y, state, fn(y, None)[0], done

    losses = [float(fn(y0, None)[0])]
    y = y0
    for _ in range(stage.steps):
        y, state, value, done = step(y, state)
        losses.append(float(value))
        if bool(done):
            break
    return np.asarray(losses)
