"""Stages: values computed into one buffer behind a fusion barrier (architecture.md, "Performance").

Used by `model/_mesh.py`.

XLA:CPU runs a jitted function as a graph of small kernels (fusions). Once more than 8 of
them are ready at the same time, its executor hands some to other threads, and for kernels
of a few hundred floats each hand-off costs several times the kernel: the mesh spent most of
its time waiting on other threads. A stage's outputs share one buffer, so whatever reads any
of them waits for the stage as a whole, and the graph stays a narrow chain of a few kernels
(`hairfit bench model`). The barrier also keeps XLA from re-evaluating a stage's values
(trigonometry, powers, norms) inside every element of every later kernel, which is what made
the batched mesh slow.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def materialise(*arrays):
    """`arrays` computed into one buffer (one stage); views of it, in order, back."""
    flat = jax.lax.optimization_barrier(jnp.concatenate([jnp.ravel(a) for a in arrays]))
    views, start = [], 0
    for a in arrays:
        views.append(flat[start : start + a.size].reshape(a.shape))
        start += a.size
    return views
