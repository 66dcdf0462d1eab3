"""The soft silhouette rasteriser against a naive reference, real OpenGL, and finite differences.

Set `HAIRFIT_DUMP_RASTER=DIR` to write the images of the OpenGL comparison there (PNG) for a
person to look at.
"""

import dataclasses
import os
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fit.io.keyframes import load_keyframes
from model import (
    OrthographicCamera,
    PerspectiveCamera,
    Pose,
    SilhouetteSettings,
    build_mesh,
    mesh_faces,
    pairs_needed,
    sigma_schedule,
    soft_silhouette,
    soft_silhouette_auto,
)
from tests.helpers import THESIS, iou, make_bundle, view_rotation

CONFIGS = sorted(p.stem for p in THESIS.glob("*.json"))


# ------------------------------------------------------------------ naive reference


def reference_silhouette(xy, faces, image_size, sigma, cutoff=1e-4, grow=0.0):
    """SoftRas written plainly: every pixel centre against every triangle, (H·W, F) arrays.

    `D = sigmoid(δ d²/σ)`, skipped (0) where `D < cutoff`; `A = 1 − Π (1 − D)`.
    `cutoff=0` gives the untruncated formula. `grow`: `x = s |s| / σ`, `s = δ d + grow`.
    """
    width, height = image_size
    cols, rows = jnp.meshgrid(jnp.arange(width) + 0.5, jnp.arange(height) + 0.5)
    p = jnp.stack([cols.ravel(), rows.ravel()], -1)

    def coverage_of(triangle):  # (3, 2) → (H·W,) values of D
        distances, crosses = [], []
        for k in range(3):
            a, b = triangle[k], triangle[(k + 1) % 3]
            e = b - a
            ee = jnp.dot(e, e)
            ok = ee > 0
            t = jnp.where(ok, jnp.clip((p - a) @ e / jnp.where(ok, ee, 1.0), 0.0, 1.0), 0.0)
            q = p - a - t[:, None] * e
            distances.append(jnp.sum(q * q, axis=1))
            crosses.append(e[0] * (p[:, 1] - a[1]) - e[1] * (p[:, 0] - a[0]))
        # Ties (equidistant edges; all three of a point-like triangle) go to the first
        # edge, as in the fast path: the image has a kink there, any side is a derivative.
        d2 = distances[0]
        for d in distances[1:]:
            d2 = jnp.where(d < d2, d, d2)
        c = jnp.stack(crosses)
        inside = jnp.all(c > 0, axis=0) | jnp.all(c < 0, axis=0)
        if grow:
            d = jnp.sqrt(jnp.maximum(d2, 1e-30))
            s = jnp.where(inside, d, -d) + grow
            return s * jnp.abs(s) / sigma
        return jnp.where(inside, d2, -d2) / sigma

    x = jax.vmap(coverage_of, out_axes=1)(xy[faces])  # (H·W, F)
    one_minus_d = jnp.where(jax.nn.sigmoid(x) >= cutoff, jax.nn.sigmoid(-x), 1.0)
    return (1.0 - jnp.prod(one_minus_d, axis=1)).reshape(height, width)


def random_mesh(seed, vertices=40, faces=60, size=(48, 40), spread=1.3, collinear=True):
    """Random triangles, some reaching past the image's edges, a few degenerate.

    `collinear` adds a triangle with one vertex on the opposite edge: its image has a kink
    there (two edges equally near), so gradient comparisons leave it out.
    """
    rng = np.random.default_rng(seed)
    centre = np.array(size) / 2
    xy = centre + (rng.uniform(-0.5, 0.5, (vertices, 2)) * np.array(size) * spread)
    idx = rng.integers(0, vertices, (faces, 3))
    idx[0] = [0, 0, 1]  # a repeated vertex: a segment
    idx[1] = [2, 2, 2]  # a point
    if collinear:
        xy[5] = (xy[3] + xy[4]) / 2
        idx[2] = [3, 4, 5]
    return xy, idx


def thesis_mesh(name, size, camera="orthographic", dtype=np.float32):
    kf = load_keyframes(THESIS / f"{name}.json")
    bundle = kf.bundles[0]
    vertices = np.asarray(
        build_mesh(bundle.topology, bundle.shape(), bundle.keyframes[0].pose()), np.float64
    )
    cls = OrthographicCamera if camera == "orthographic" else PerspectiveCamera
    cam = cls.fit_to(vertices, (size, size), margin=0.25)
    m = np.asarray(cam.matrix, np.float64)
    h = vertices @ m[:, :3].T + m[:, 3]
    xy = h[:, :2] / h[:, 2:3] if camera == "perspective" else h[:, :2]
    return xy.astype(dtype), np.asarray(mesh_faces(bundle.topology))


def render(xy, faces, size, settings):
    """`soft_silhouette` (compiled by itself: `model._raster._compiled_silhouette`)."""
    return soft_silhouette(jnp.asarray(xy), jnp.asarray(faces), size, settings)


# ------------------------------------------------------------ fast path vs reference


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("sigma, tile", [(0.2, 8), (2.0, 16), (9.0, 5)])
def test_forward_matches_the_reference_on_random_meshes(seed, sigma, tile):
    xy, faces = random_mesh(seed)
    settings = SilhouetteSettings(sigma, tile=tile, capacity=4096)
    out = render(xy, faces, (48, 40), settings)
    assert int(out.overflow) == 0 and out.image.shape == (40, 48)
    ref = reference_silhouette(jnp.asarray(xy, jnp.float32), jnp.asarray(faces), (48, 40), sigma)
    np.testing.assert_allclose(out.image, ref, atol=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("sigma, tile, grow", [(0.2, 8, 0.7), (2.0, 5, 2.0)])
def test_grown_triangles_match_the_reference(seed, sigma, tile, grow):
    xy, faces = random_mesh(seed)
    settings = SilhouetteSettings(sigma, tile=tile, capacity=8192, grow=grow)
    out = render(xy, faces, (48, 40), settings)
    assert int(out.overflow) == 0
    ref = reference_silhouette(
        jnp.asarray(xy, jnp.float32), jnp.asarray(faces), (48, 40), sigma, grow=grow
    )
    np.testing.assert_allclose(out.image, ref, atol=1e-5)
    plain = render(xy, faces, (48, 40), dataclasses.replace(settings, grow=0.0))
    assert float(jnp.sum(out.image)) > float(jnp.sum(plain.image)) + 10  # it did grow


def test_grown_sharp_limit_is_the_dilated_triangle():
    """At a tiny σ a grown triangle covers the pixel centres within `grow` of it."""
    from matplotlib.path import Path as Polygon

    xy = np.array([[5.3, 6.1], [30.2, 9.7], [12.4, 28.8]])
    cols, rows = np.meshgrid(np.arange(40) + 0.5, np.arange(40) + 0.5)
    p = np.stack([cols.ravel(), rows.ravel()], 1)

    def to_edge(a, b):
        t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        return np.linalg.norm(p - a - t[:, None] * (b - a), axis=1)

    near = np.min([to_edge(xy[k], xy[(k + 1) % 3]) for k in range(3)], axis=0)
    inside = Polygon(xy).contains_points(p)
    for grow in (0.0, 0.9, 2.3):  # no pixel centre at exactly these distances
        out = render(xy, np.array([[0, 1, 2]]), (40, 40), SilhouetteSettings(0.01, grow=grow))
        expected = (inside | (near < grow)).reshape(40, 40)
        assert np.array_equal(np.asarray(out.image) > 0.5, expected), grow


@pytest.mark.parametrize("seed", [0, 3])
@pytest.mark.parametrize("sigma, tile, grow", [(0.5, 8, 0.0), (4.0, 7, 0.0), (1.0, 8, 1.5)])
def test_gradients_match_the_reference_on_random_meshes(x64, seed, sigma, tile, grow):
    xy, faces = random_mesh(seed, collinear=False)
    size = (48, 40)
    w = jnp.asarray(np.random.default_rng(seed + 10).normal(size=(40, 48)))
    settings = SilhouetteSettings(sigma, tile=tile, capacity=8192, grow=grow)

    def fast(v, s):
        return jnp.sum(
            w * soft_silhouette(v, faces, size, dataclasses.replace(settings, sigma=s)).image
        )

    def slow(v, s):
        return jnp.sum(w * reference_silhouette(v, jnp.asarray(faces), size, s, grow=grow))

    args = (jnp.asarray(xy), jnp.asarray(sigma))
    g_fast = jax.grad(fast, argnums=(0, 1))(*args)
    g_slow = jax.grad(slow, argnums=(0, 1))(*args)
    for a, b in zip(g_fast, g_slow, strict=True):
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, atol=1e-4 * float(jnp.max(jnp.abs(b))), rtol=1e-4)


def pooled(gradient, xy, tol=1e-5):
    """Vertex gradients summed over vertices that coincide (within `tol` px).

    Where a mesh welds nothing but places vertices on top of each other (the junction at
    `u = 1`, the children's points), which copy a pixel's nearest edge belongs to is a
    rounding tie between equally valid answers; only the sum is well defined.
    """
    close = np.linalg.norm(xy[:, None] - xy[None], axis=-1) < tol
    label = np.argmax(close, axis=1)
    out = np.zeros_like(np.asarray(gradient))
    np.add.at(out, label, np.asarray(gradient))
    return out


@jax.jit
def _reference_image_and_grad(xy, faces, w):
    size = (w.shape[1], w.shape[0])
    image = reference_silhouette(xy, faces, size, 1.0)
    return image, jax.grad(lambda v: jnp.sum(w * reference_silhouette(v, faces, size, 1.0)))(xy)


@eqx.filter_jit
def _fast_image_and_grad(xy, faces, w, settings):
    size = (w.shape[1], w.shape[0])
    out = soft_silhouette(xy, faces, size, settings)
    grad = jax.grad(lambda v: jnp.sum(w * soft_silhouette(v, faces, size, settings).image))(xy)
    return out, grad


@pytest.mark.parametrize("name", CONFIGS)
def test_thesis_configurations_match_the_reference(x64, name):
    xy, faces = thesis_mesh(name, 40, dtype=np.float64)
    w = jnp.asarray(np.random.default_rng(0).normal(size=(40, 40)))
    settings = SilhouetteSettings(1.0, tile=8, capacity=8192)
    out, g_fast = _fast_image_and_grad(jnp.asarray(xy), jnp.asarray(faces), w, settings)
    ref, g_slow = _reference_image_and_grad(jnp.asarray(xy), jnp.asarray(faces), w)
    assert int(out.overflow) == 0
    np.testing.assert_allclose(out.image, ref, atol=1e-5)
    g_fast, g_slow = pooled(g_fast, xy), pooled(g_slow, xy)
    np.testing.assert_allclose(g_fast, g_slow, atol=1e-4 * float(np.max(np.abs(g_slow))), rtol=1e-4)


def test_the_cutoff_only_drops_what_it_promises():
    # Against the untruncated formula each skipped triangle changes A by < cutoff · (1 − A).
    xy, faces = random_mesh(4)
    out = render(xy, faces, (48, 40), SilhouetteSettings(3.0, tile=8, capacity=4096))
    full = reference_silhouette(
        jnp.asarray(xy, jnp.float32), jnp.asarray(faces), (48, 40), 3.0, 0.0
    )
    assert float(jnp.max(jnp.abs(out.image - full))) < len(faces) * 1e-4


def test_tiling_does_not_change_the_image():
    xy, faces = thesis_mesh("fig3_1c1_q3", 64)
    images = []
    for tile in (5, 32):
        settings = SilhouetteSettings(2.0, tile=tile)
        needed = int(pairs_needed(jnp.asarray(xy), jnp.asarray(faces), (64, 64), settings))
        settings = dataclasses.replace(settings, capacity=needed)
        images.append(render(xy, faces, (64, 64), settings).image)
    for image in images[1:]:
        np.testing.assert_allclose(image, images[0], atol=1e-6)


def test_non_square_images_and_partial_tiles():
    xy, faces = random_mesh(5, size=(37, 23))
    out = render(xy, faces, (37, 23), SilhouetteSettings(1.0, tile=16, capacity=4096))
    ref = reference_silhouette(jnp.asarray(xy, jnp.float32), jnp.asarray(faces), (37, 23), 1.0)
    assert out.image.shape == (23, 37)
    np.testing.assert_allclose(out.image, ref, atol=1e-5)


def test_pixel_convention():
    # Pixel (row 1, col 2) covers [2, 3) × [1, 2), centre (2.5, 1.5): a small triangle around
    # that centre (and no other) lights exactly that pixel when σ is small.
    xy = [[1.9, 0.9], [3.6, 0.9], [1.9, 2.6]]
    out = render(xy, [[0, 1, 2]], (5, 4), SilhouetteSettings(0.01, tile=4, capacity=64))
    expected = np.zeros((4, 5))
    expected[1, 2] = 1.0
    np.testing.assert_allclose(out.image, expected, atol=1e-5)


def test_an_edge_shared_by_two_triangles_is_a_seam():
    # SoftRas' formula: a centre on an inner edge gets D = 1/2 from each side, A = 3/4.
    xy = [[2.0, 1.0], [3.0, 1.0], [3.0, 2.0], [2.0, 2.0]]
    out = render(xy, [[0, 1, 2], [0, 2, 3]], (5, 4), SilhouetteSettings(0.01, tile=4, capacity=64))
    assert float(out.image[1, 2]) == pytest.approx(0.75, abs=1e-6)


# ------------------------------------------------------------ union="nearest"


def hard_coverage(xy, faces, image_size):
    """(H, W) bool: pixel centres strictly inside any triangle (what OpenGL fills): the
    reference at a σ so small that every `D` is 0 or 1."""
    return np.asarray(reference_silhouette(jnp.asarray(xy), faces, image_size, 1e-9)) > 0.5


@pytest.fixture(scope="module")
def lock_mesh():
    """A three-child lock at 128² (thin children: a few pixels wide)."""
    return thesis_mesh("fig3_1c1_q3", 128)


@pytest.mark.parametrize("sigma", [0.02, 0.3])
def test_the_nearest_union_is_half_on_the_mesh_outline(lock_mesh, sigma):
    xy, faces = lock_mesh
    hard = hard_coverage(xy, faces, (128, 128))
    nearest = render(
        xy, faces, (128, 128), SilhouetteSettings(sigma, capacity=1 << 14, union="nearest")
    )
    product = render(xy, faces, (128, 128), SilhouetteSettings(sigma, capacity=1 << 14))
    assert iou(np.asarray(nearest.image) > 0.5, hard) > 0.998
    # SoftRas' product passes ½ outside the outline, where several faces meet it.
    assert (np.asarray(product.image) > 0.5).sum() > 1.02 * hard.sum()


def test_the_nearest_union_leaves_no_seam_inside(lock_mesh):
    from scipy import ndimage as ndi

    xy, faces = lock_mesh
    deep = ndi.binary_erosion(hard_coverage(xy, faces, (128, 128)), iterations=2)
    out = render(xy, faces, (128, 128), SilhouetteSettings(0.3, capacity=1 << 14, union="nearest"))
    assert deep.sum() > 200
    assert float(np.asarray(out.image)[deep].min()) > 0.99


# -------------------------------------------------------------- overflow and capacity


def test_overflow_is_reported_and_the_auto_helper_retries():
    xy, faces = thesis_mesh("fig3_1c1_q3", 64)
    small = SilhouetteSettings(4.0, tile=8, capacity=100)
    out = render(xy, faces, (64, 64), small)
    needed = int(pairs_needed(jnp.asarray(xy), jnp.asarray(faces), (64, 64), small))
    assert int(out.needed) == needed > 100 and int(out.overflow) == needed - 100

    calls = []

    def draw(settings):
        calls.append(settings.capacity)
        return render(xy, faces, (64, 64), settings)

    result, used = soft_silhouette_auto(draw, small)
    assert int(result.overflow) == 0 and used.capacity >= needed and len(calls) == 2
    exact = render(xy, faces, (64, 64), dataclasses.replace(small, capacity=needed))
    np.testing.assert_allclose(result.image, exact.image, atol=1e-6)
    with pytest.raises(ValueError, match="max_capacity"):
        soft_silhouette_auto(draw, small, max_capacity=needed - 1)


def test_sigma_is_dynamic_and_the_hot_path_traces_once():
    xy, faces = thesis_mesh("fig3_1b1_q2", 48)

    @eqx.filter_jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def image(v, settings):
        return soft_silhouette(v, faces, (48, 48), settings).image

    for sigma in sigma_schedule((48, 48), stages=4):
        image(jnp.asarray(xy), SilhouetteSettings(sigma, tile=8, capacity=8192))


def test_sigma_schedule_goes_from_blurry_to_sharp():
    schedule = sigma_schedule((256, 256), stages=5)
    assert len(schedule) == 5 and schedule[-1] == pytest.approx(0.25)
    assert all(a > b for a, b in zip(schedule, schedule[1:], strict=False))
    assert sigma_schedule((64, 64), stages=1, end=0.5) == (0.5,)
    with pytest.raises(ValueError, match="stages"):
        sigma_schedule((64, 64), stages=0)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: SilhouetteSettings(0.0), "sigma"),
        (lambda: SilhouetteSettings(1.0, tile=0), "tile"),
        (lambda: SilhouetteSettings(1.0, capacity=2.5), "capacity"),
        (lambda: SilhouetteSettings(1.0, cutoff=0.7), "cutoff"),
        (lambda: SilhouetteSettings(1.0, grow=-1.0), "grow"),
        (lambda: SilhouetteSettings(1.0, union="max"), "union"),
        (
            lambda: soft_silhouette(
                jnp.zeros((3, 3)), jnp.zeros((1, 3), int), (8, 8), SilhouetteSettings(1.0)
            ),
            "xy",
        ),
        (
            lambda: soft_silhouette(
                jnp.zeros((3, 2)), jnp.zeros((1, 2), int), (8, 8), SilhouetteSettings(1.0)
            ),
            "faces",
        ),
    ],
)
def test_bad_settings_and_inputs_are_refused(make, message):
    with pytest.raises(ValueError, match=message):
        make()


# ------------------------------------------------------------------- vmap and jit


def test_vmap_over_bundles_and_frames():
    xy, faces = thesis_mesh("fig3_1c1_q3", 48)
    rng = np.random.default_rng(0)
    batch = jnp.asarray(xy[None] + rng.normal(scale=2.0, size=(3, *xy.shape)), jnp.float32)
    settings = SilhouetteSettings(1.0, tile=8, capacity=8192)
    f = jax.jit(jax.vmap(lambda v: soft_silhouette(v, faces, (48, 48), settings)))
    out = f(batch)
    assert out.image.shape == (3, 48, 48) and out.overflow.shape == (3,)
    for i in range(3):
        np.testing.assert_allclose(
            out.image[i], render(batch[i], faces, (48, 48), settings).image, atol=1e-6
        )
    # Gradients under vmap (a fit's batched multi-start): each bundle's, in x and σ, as if
    # alone; with σ shared and with a σ per bundle.
    weights = jnp.asarray(rng.normal(size=(48, 48)), jnp.float32)

    def weighted(v, sigma):
        s = SilhouetteSettings(sigma, tile=8, capacity=8192)
        return jnp.sum(weights * soft_silhouette(v, faces, (48, 48), s).image)

    one = jax.jit(jax.value_and_grad(weighted, argnums=(0, 1)))
    sigmas = jnp.asarray([0.5, 1.0, 2.0], jnp.float32)
    for in_axes, sigma in (((0, None), jnp.float32(1.0)), ((0, 0), sigmas)):
        value, (g_xy, g_sigma) = jax.jit(jax.vmap(one, in_axes))(batch, sigma)
        for i in range(3):
            v_i, (gx_i, gs_i) = one(batch[i], sigma if sigma.shape == () else sigma[i])
            np.testing.assert_allclose(value[i], v_i, rtol=1e-6)
            np.testing.assert_allclose(g_xy[i], gx_i, rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(g_sigma[i], gs_i, rtol=1e-5)
    # Frames of one bundle: poses interpolated, vmapped through the mesh as well.
    topology, shape, pose = make_bundle(q=2)
    poses = jax.tree.map(
        lambda *p: jnp.stack(p), pose, eqx.tree_at(lambda p: p.u, pose, jnp.asarray(0.8))
    )
    camera = OrthographicCamera.fit_to(np.asarray(build_mesh(topology, shape, pose)), (32, 32))
    mesh_faces_ = mesh_faces(topology)

    def frame(p):
        xy_, _ = camera.project(build_mesh(topology, shape, p))
        return soft_silhouette(xy_, mesh_faces_, (32, 32), settings).image

    frames = jax.jit(jax.vmap(frame))(poses)
    one = jax.jit(frame)(jax.tree.map(lambda a: a[1], poses))
    np.testing.assert_allclose(frames[1], one, atol=1e-6)
    grads = jax.jit(jax.grad(lambda ps: jnp.sum(jax.vmap(frame)(ps))))(poses)
    assert all(np.all(np.isfinite(g)) for g in jax.tree.leaves(grads))


# ------------------------------------------------------------ finite differences (x64)


def oblique_camera(points, size, yaw=0.5, pitch=0.35):
    rotation = view_rotation(yaw, pitch)
    front = OrthographicCamera.fit_to(points @ rotation.T, size)
    m = np.asarray(front.matrix, np.float64)
    return OrthographicCamera(np.concatenate([m[:, :3] @ rotation, m[:, 3:]], axis=1), size)


def _pose_leaves(pose):
    return {
        "u": pose.u,
        "ratios": pose.ratios,
        "beta": pose.beta,
        "control_points": pose.control_points,
    }


def _with_leaves(pose, leaves):
    return Pose(
        leaves["control_points"],
        pose.sub_axes,
        leaves["u"],
        leaves["ratios"],
        leaves["beta"],
        pose.child_offsets,
    )


def test_gradients_match_finite_differences_through_the_mesh(x64):
    ratios, u, beta = (0.45, 0.3, 0.25), 0.5, 0.3
    # A tiny cut-off so that the image is smooth to the finite differences' resolution (the
    # default cut-off makes A jump by < 1e-4 where a pixel crosses a triangle's radius).
    # Uneven ratios: with even ones the children's root slices cut the section exactly at
    # its corners, where the mesh itself has a kink in the ratios.
    topology, shape, pose = make_bundle(
        q=len(ratios),
        u=u,
        ratios=ratios,
        beta=beta,
        sides=6,
        rings=6,
        child_rings=6,
        dtype=jnp.float64,
    )
    faces = mesh_faces(topology)
    size = (40, 40)
    # An oblique view: seen exactly edge-on (the root cap in a front view) a flat triangle's
    # image is not differentiable in its tilt, and finite differences would see that kink.
    camera = oblique_camera(np.asarray(build_mesh(topology, shape, pose)), size)
    settings = SilhouetteSettings(2.0, tile=8, capacity=16384, cutoff=1e-13)
    w = jnp.asarray(np.random.default_rng(1).normal(size=(40, 40)))

    def loss(leaves):
        xy, _ = camera.project(build_mesh(topology, shape, _with_leaves(pose, leaves)))
        out = soft_silhouette(xy, faces, size, settings)
        return jnp.sum(w * out.image)

    leaves = _pose_leaves(pose)
    grads = jax.jit(jax.grad(loss))(leaves)
    loss = jax.jit(loss)
    rng = np.random.default_rng(2)
    for name, value in leaves.items():
        direction = jnp.asarray(rng.normal(size=np.shape(value)))
        if name == "ratios":
            direction = direction - jnp.mean(direction)  # stay on the simplex
        h = 1e-6

        def shifted(s, name=name, direction=direction):
            return loss({**leaves, name: leaves[name] + s * direction})

        fd = (shifted(h) - shifted(-h)) / (2 * h)
        analytic = jnp.sum(grads[name] * direction)
        assert np.isfinite(analytic)
        np.testing.assert_allclose(
            analytic, fd, rtol=1e-4, atol=1e-6 * float(jnp.abs(fd) + 1), err_msg=name
        )


def test_gradients_wrt_vertices_match_finite_differences(x64):
    xy, faces = random_mesh(7, vertices=20, faces=25, size=(32, 32), collinear=False)
    size = (32, 32)
    settings = SilhouetteSettings(1.5, tile=8, capacity=4096, cutoff=1e-13)
    w = jnp.asarray(np.random.default_rng(3).normal(size=(32, 32)))

    def loss(v):
        return jnp.sum(w * soft_silhouette(v, faces, size, settings).image)

    v0 = jnp.asarray(xy)
    g = jax.grad(loss)(v0)
    direction = jnp.asarray(np.random.default_rng(4).normal(size=xy.shape))
    h = 1e-6
    fd = (loss(v0 + h * direction) - loss(v0 - h * direction)) / (2 * h)
    np.testing.assert_allclose(jnp.sum(g * direction), fd, rtol=1e-5)


def test_gradients_are_finite_at_tips_and_degenerate_triangles(x64):
    # Zero width at the tips (w(1) = 0) with a tip cap: the caps and last rings are zero-area.
    topology, shape, pose = make_bundle(q=3, dtype=jnp.float64)
    capped = dataclasses.replace(topology, tip_cap=True)
    size = (32, 32)
    settings = SilhouetteSettings(0.5, tile=8, capacity=16384)
    camera = OrthographicCamera.fit_to(np.asarray(build_mesh(topology, shape, pose)), size)
    for topo in (capped,):  # the apex tips (uncapped) are in every thesis configuration
        faces = mesh_faces(topo)

        def loss(leaves, topo=topo, faces=faces):
            xy, _ = camera.project(build_mesh(topo, shape, _with_leaves(pose, leaves)))
            return jnp.sum(soft_silhouette(xy, faces, size, settings).image)

        grads = jax.jit(jax.grad(loss))(_pose_leaves(pose))
        assert all(np.all(np.isfinite(g)) for g in jax.tree.leaves(grads))
    # Degenerate triangles with pixel centres exactly on them, on their vertices and edges.
    xy = jnp.asarray(
        [[4.5, 4.5], [4.5, 4.5], [4.5, 4.5], [2.5, 2.5], [6.5, 6.5], [4.5, 4.5], [8.5, 2.5]]
    )
    faces = jnp.asarray([[0, 1, 2], [3, 4, 5], [3, 6, 4]])
    g = jax.jit(jax.grad(lambda v: jnp.sum(soft_silhouette(v, faces, (12, 12), settings).image)))(
        xy
    )
    assert np.all(np.isfinite(g))


# --------------------------------------------------------- σ → 0 against real OpenGL


@pytest.fixture(scope="module")
def gl():
    moderngl = pytest.importorskip("moderngl")
    try:
        ctx = moderngl.create_standalone_context(backend="egl")
    except Exception as error:  # no EGL on this machine: nothing to compare with
        pytest.skip(f"no headless EGL context: {error}")
    program = ctx.program(
        vertex_shader="#version 330\nin vec2 pos; void main() { gl_Position = vec4(pos, 0.0, 1.0); }",
        fragment_shader="#version 330\nout float cover; void main() { cover = 1.0; }",
    )
    yield ctx, program
    ctx.release()


def gl_coverage(gl, xy, faces, size, supersample=4):
    """Hard coverage fraction per pixel: OpenGL at `supersample`² samples per pixel."""
    ctx, program = gl
    width, height = size
    ndc = np.stack([2 * xy[:, 0] / width - 1, 1 - 2 * xy[:, 1] / height], axis=1)
    vbo = ctx.buffer(ndc[np.asarray(faces).ravel()].astype("f4").tobytes())
    vao = ctx.vertex_array(program, [(vbo, "2f", "pos")])
    fbo = ctx.simple_framebuffer(
        (width * supersample, height * supersample), components=1, dtype="f1"
    )
    fbo.use()
    fbo.clear(0.0)
    vao.render()
    raw = np.frombuffer(fbo.read(components=1, alignment=1), np.uint8)
    samples = np.flipud(raw.reshape(height * supersample, width * supersample)) / 255.0
    for obj in (fbo, vao, vbo):
        obj.release()
    return samples.reshape(height, supersample, width, supersample).mean(axis=(1, 3))


@pytest.mark.parametrize("camera", ["orthographic", "perspective"])
@pytest.mark.parametrize("name", CONFIGS)
def test_sharp_limit_is_the_opengl_silhouette(gl, name, camera):
    size = (256, 256)
    xy, faces = thesis_mesh(name, 256, camera)
    hard = gl_coverage(gl, xy.astype(np.float64), faces, size) >= 0.5
    scores = []
    for sigma in (1.0, 0.1, 0.01):
        settings = SilhouetteSettings(sigma, tile=16, capacity=16384)
        out = render(xy, faces, size, settings)
        assert int(out.overflow) == 0
        scores.append(iou(np.asarray(out.image) >= 0.5, hard))
    if os.environ.get("HAIRFIT_DUMP_RASTER"):
        from PIL import Image

        folder = Path(os.environ["HAIRFIT_DUMP_RASTER"])
        folder.mkdir(parents=True, exist_ok=True)
        both = np.concatenate([np.asarray(out.image), hard.astype(float)], axis=1)
        Image.fromarray((255 * both).astype(np.uint8)).save(folder / f"{name}_{camera}.png")
    assert scores[-1] >= 0.99, scores
    assert scores[0] <= scores[-1] + 1e-3, scores  # converges as σ → 0
