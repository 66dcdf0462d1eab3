"""All of a frame's bundles solved at once on the joint loss (`fit.solving.joint`).

The bundles' soft silhouettes `s_k` are composited nearest first in the segmentation's
depth order: the light reaching bundle `k` is `T_k = Π (1 − s_j)` over the nearer ones, its
visible part `s_k T_k` is scored against its region (each bundle's own per-pixel weights),
and the whole, `1 − Π (1 − s_j)`, against the hair (`JOINT_HAIR` over the hair's area);
each bundle keeps the priors of its own solve (`fit.solving.loss.prior_residuals`).
SciPy's L-BFGS-B moves every bundle's parameters together, at the last stage's size and
`σ`, from jitted pieces: each bundle's image and priors forward and backward (compiled once
per topology, reused by every bundle of it) and the composite's gradient in the images.
One jitted Optimistix solve over all bundles compiled in 13, 22 and 73 s for 1, 2 and 3
bundles (`docs/experiments.md`): too slow for a hairstyle. `fit_hairstyle(...,
joint_steps=N)` runs it after the block-by-block sweeps (`fit.solving.joint.joint_sweeps`);
`hairfit bench hairstyle` measures the two against each other.
"""

from __future__ import annotations

import functools

import cv2
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from scipy.optimize import minimize

from fit.io.keyframes import Keyframe
from fit.scoring import iou
from fit.solving.joint import JOINT_HAIR, cover
from fit.solving.loss import prior_residuals, render
from fit.solving.optimise import CAPACITY_MARGIN, _round_up, pairs_for
from fit.solving.silhouette import _decode
from fit.solving.stage_data import make_data


@functools.cache
def _bundle_fns(topology, weights, capacity: int):
    """Jitted per-topology `(image, prior)` of one bundle and its backward pass, reused by
    every bundle of that topology (one compile each, not one per set of bundles). The
    backward pass runs the forward again: handing the forward's pullback across `jit`
    instead measured twice as slow an evaluation (`docs/experiments.md`)."""

    def forward(p, data, sigma):
        image, _, vertices = render(topology, p, data, sigma, capacity)
        prior = prior_residuals(topology, weights, p, data, vertices)
        return image, 0.5 * jnp.sum(jnp.square(prior))

    def backward(p, data, sigma, image_cotangent):
        _, vjp = jax.vjp(lambda q: forward(q, data, sigma), p)
        return vjp((image_cotangent, jnp.float32(1.0)))[0]

    return jax.jit(forward), jax.jit(backward)


@functools.cache
def _composite_fn(order: tuple):
    """Jitted value and image gradients of the joint silhouette terms, nearest first."""

    def value(images, regions, weights, hair, hair_weight):
        light = jnp.ones_like(hair)
        total = jnp.float32(0.0)
        for k in order:
            total += jnp.sum(weights[k] * jnp.square(images[k] * light - regions[k]))
            light = light * (1.0 - images[k])
        return 0.5 * (total + hair_weight * jnp.sum(jnp.square(1.0 - light - hair)))

    return jax.jit(jax.value_and_grad(value))


def joint_objective(items, region_of, target_of, hair, camera, settings):
    """The joint loss of `items` (`(track, keyframe)`, as `joint_sweeps` takes them) as a
    function of all their parameters flattened: `(value_and_grad, x0, unravel, datas)`,
    `value_and_grad(x) → (float, float64 gradient)`. `region_of`, `target_of`: each
    bundle's region and target by name; `hair`: the frame's hair mass."""
    from fit.solving.sequence import _params_of_keyframe

    stage = settings.stages[-1]
    weights = settings.weights
    params, datas, regions, caps = [], [], [], []
    for t, kf in items:
        p = _params_of_keyframe(kf, t.bundle([kf]))
        d = make_data(target_of[t.name], camera, stage.size, p, weights, shape_free=False,
                      b_over_a=t.shape[1] / t.shape[0], line=settings.line)  # fmt: skip
        h, w = d.mask.shape
        region = np.asarray(region_of[t.name].mask, np.float32)
        regions.append(jnp.asarray(cv2.resize(region, (w, h), interpolation=cv2.INTER_AREA)))
        needed = pairs_for(t.topology, p, d, stage.sigma)
        params.append(p)
        datas.append(d)
        caps.append(_round_up(int(CAPACITY_MARGIN * needed)))
    hair_s = jnp.asarray(cv2.resize(np.asarray(hair, np.float32), (w, h),
                                    interpolation=cv2.INTER_AREA))  # fmt: skip
    hair_weight = jnp.float32(JOINT_HAIR / max(float(hair_s.sum()), 1.0))
    order = tuple(sorted(range(len(items)), key=lambda i: -items[i][0].depth))
    fns = [_bundle_fns(t.topology, weights, c) for (t, _), c in zip(items, caps, strict=True)]
    pixel_weights = [jnp.square(d.weight) for d in datas]
    composite = _composite_fn(order)
    sigma = jnp.float32(stage.sigma)
    x0, unravel = ravel_pytree(params)

    def value_and_grad(x):
        ps = unravel(jnp.asarray(x, jnp.float32))
        outs = [f(p, d, sigma) for (f, _), p, d in zip(fns, ps, datas, strict=True)]
        images = [o[0] for o in outs]
        value, d_images = composite(images, regions, pixel_weights, hair_s, hair_weight)
        value = float(value) + sum(float(o[1]) for o in outs)
        grads = [b(p, d, sigma, g) for (_, b), p, d, g in zip(fns, ps, datas, d_images,
                                                               strict=True)]  # fmt: skip
        grad = np.asarray(ravel_pytree(grads)[0], np.float64)
        if not (np.isfinite(value) and np.isfinite(grad).all()):
            return np.inf, np.zeros_like(grad)
        return value, grad

    return value_and_grad, x0, unravel, datas


def joint_solve(items, region_of, target_of, hair, camera, settings, steps: int):
    """Solve every bundle of `items` together (`joint_objective`) for up to `steps`
    L-BFGS-B iterations. Returns the items with their new keyframes, each bundle's IoU
    against its region, and the joint loss before and after."""
    value_and_grad, x0, unravel, datas = joint_objective(
        items, region_of, target_of, hair, camera, settings
    )
    params = unravel(x0)
    before = value_and_grad(x0)[0]
    res = minimize(value_and_grad, np.asarray(x0, np.float64), jac=True, method="L-BFGS-B",
                   options={"maxiter": int(steps)})  # fmt: skip
    after = float(res.fun)
    solved = unravel(jnp.asarray(res.x, jnp.float32)) if after < before else params
    after = min(after, before)
    out, ious = [], {}
    for (t, kf), p, d in zip(items, solved, datas, strict=True):
        _shape, pose = _decode(p, d)
        r = Keyframe.from_pose(kf.frame, pose).as_stored()
        out.append((t, r))
        ious[t.name] = iou(cover(t, r, camera), region_of[t.name].mask)
    return out, ious, (float(before), float(after))
