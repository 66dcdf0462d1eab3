"""`hairfit bench raster`: the soft silhouette's cost (architecture.md, "Performance").

Against a dense reference (issue 3).

Mesh: the thesis configuration c-1 (`data/thesis/fig3_1c1_q3.json`: children 3, sides 8,
rings 16, child rings 16), framed by an orthographic camera to fill about half the frame.
Times are medians after compiling, of `jit`ted functions that take the vertices' pixel
coordinates: forward is the image, forward+backward the gradient of a weighted sum of it.
The dense reference is the textbook soft rasteriser (every pixel against every triangle,
the same formula, autodiff for the gradient), timed in the same run at 128².
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from fit.bench.timing import median_seconds

CONFIG = Path(__file__).resolve().parents[2] / "data" / "thesis" / "fig3_1c1_q3.json"
SIGMA = 1.0  # px²: the sharp end of a fit, where most iterations are spent
SIGMA_BLURRY = 16.0  # px²: an early stage, reported alongside


def c1_mesh(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (V, 2) and faces (F, 3) of configuration c-1 at `size`², filling
    half the frame."""
    from fit.io.keyframes import load_keyframes
    from model import OrthographicCamera, build_mesh, mesh_faces

    kf = load_keyframes(CONFIG)
    bundle = kf.bundles[0]
    vertices = build_mesh(bundle.topology, bundle.shape(), bundle.keyframes[0].pose())
    camera = OrthographicCamera.fit_to(np.asarray(vertices), (size, size), margin=0.25)
    xy, _ = camera.project(vertices)
    return np.asarray(xy), np.asarray(mesh_faces(bundle.topology))


def dense_soft_silhouette(xy, faces, image_size, sigma, cutoff=1e-4):
    """Every pixel against every triangle: `(H·W, F)` arrays, autodiff for gradients."""
    width, height = image_size
    j, i = jnp.meshgrid(jnp.arange(width) + 0.5, jnp.arange(height) + 0.5)
    p = jnp.stack([j.ravel(), i.ravel()], -1)[:, None, :]
    tri = xy[faces]
    a, b = tri, jnp.roll(tri, -1, axis=1)
    e = b - a
    ee = jnp.sum(e * e, -1)
    ok = ee > 1e-20
    d2 = jnp.inf
    signs = []
    for k in range(3):
        ap = p - a[None, :, k]
        t = jnp.clip(jnp.sum(ap * e[None, :, k], -1) / jnp.where(ok[:, k], ee[:, k], 1.0), 0, 1)
        t = jnp.where(ok[:, k], t, 0.0)
        q = ap - t[..., None] * e[None, :, k]
        d2 = jnp.minimum(d2, jnp.sum(q * q, -1))
        signs.append(e[None, :, k, 0] * ap[..., 1] - e[None, :, k, 1] * ap[..., 0])
    s = jnp.stack(signs)
    inside = jnp.all(s > 0, 0) | jnp.all(s < 0, 0)
    x = jnp.where(inside, d2, -d2) / sigma
    keep = jax.nn.sigmoid(x) >= cutoff
    transmittance = jnp.prod(jnp.where(keep, jax.nn.sigmoid(-x), 1.0), axis=1)
    return (1.0 - transmittance).reshape(height, width)


def _timed(fn, *args) -> float:
    jax.block_until_ready(fn(*args))
    return 1e3 * median_seconds(lambda: jax.block_until_ready(fn(*args)), repeats=20)


def _functions(faces, size, settings, weights):
    """Jitted forward (the image) and forward+backward (a weighted sum and its gradient)."""
    from model import soft_silhouette

    def image(v):
        return soft_silhouette(v, faces, (size, size), settings).image

    def loss(v):
        return jnp.sum(weights * image(v))

    return jax.jit(image), jax.jit(jax.value_and_grad(loss))


def _dense_functions(faces, size, sigma, weights):
    def image(v):
        return dense_soft_silhouette(v, faces, (size, size), sigma)

    def loss(v):
        return jnp.sum(weights * image(v))

    return jax.jit(image), jax.jit(jax.value_and_grad(loss))


def bench_raster() -> dict:
    """The figures of `hairfit bench raster` (issue 3), as a flat dict."""
    from model import SilhouetteSettings, pairs_needed
    from model._raster import _round_capacity

    figures: dict = {"sigma_px2": SIGMA, "tile_px": SilhouetteSettings(SIGMA).tile}
    for size in (128, 256):
        xy, faces = c1_mesh(size)
        xy = jnp.asarray(xy, jnp.float32)
        faces = jnp.asarray(faces)
        figures["triangles"] = int(faces.shape[0])
        weights = jnp.asarray(np.random.default_rng(0).normal(size=(size, size)), jnp.float32)
        for sigma, suffix in ((SIGMA, ""), (SIGMA_BLURRY, f"_sigma{SIGMA_BLURRY:g}")):
            needed = int(pairs_needed(xy, faces, (size, size), SilhouetteSettings(sigma)))
            settings = SilhouetteSettings(sigma, capacity=_round_capacity(needed))
            forward, forward_backward = _functions(faces, size, settings, weights)
            figures[f"forward_ms_{size}{suffix}"] = _timed(forward, xy)
            figures[f"forward_backward_ms_{size}{suffix}"] = _timed(forward_backward, xy)
            figures[f"pairs_{size}{suffix}"] = needed
            if size == 128 and not suffix:
                dense_forward, dense_forward_backward = _dense_functions(
                    faces, size, sigma, weights
                )
                dense_ms = _timed(dense_forward_backward, xy)
                figures["dense_forward_backward_ms_128"] = dense_ms
                figures["speedup_vs_dense_128"] = dense_ms / figures["forward_backward_ms_128"]
                diff = jnp.max(jnp.abs(forward(xy) - dense_forward(xy)))
                figures["max_abs_diff_vs_dense_128"] = float(diff)
    return figures
