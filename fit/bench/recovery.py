"""Recovery: fit targets drawn by OpenGL from known keyframes, and compare the parameters.

Issue 5's accuracy item 1. A random bundle (`random_configuration`) is drawn by the toon
renderer (flat tones and an outline, as the preview draws it: not the soft rasteriser's own
output), taken out of the picture by the extraction as a user's drawing would be, fitted
from its first guess, and the fit compared with the keyframe it was drawn from.

What a single front view can tell (the comparisons allow for it):

- the view looks along `z`, so the bundle and its mirror image in depth have the same
  outline: `β` and `−β` are the same drawing;
- `β + π` with the ratios reversed is the same bundle (the split axis points the other way);
- near `β = 0` the outline barely depends on `β` (it enters through `cos β`), so `β` is
  *observable* only where turning it by `BETA_TOLERANCE_DEG` changes the drawn outline by
  more than the IoU bar allows (`beta_observable`).

The root is given to the extraction (as `hairfit extract --root` would be): a lone bundle
on white has no hair mass to meet, so nothing in the picture says which end is the root.

What the outline leaves open the drawing's inside shows: where one child passes in front of
another the toon draws the nearer one's outline across the farther one, and the tones
follow the surface. The fit solves for the outline alone and then reads only which child
is in front from the inner lines (`fit.solve.orient_in_depth`); `inside_difference` scores
its toon render against the drawing inside the lock (`Recovery.inside_difference`), so a
fit in the wrong basin can be told from one near the truth by evidence it did not use, and
each split row says whether the fit is the bundle's mirror image in depth
(`Recovery.mirrored`).

The fit is told how the drawing was drawn (`fit.solve.LineArt`): a line `outline_px` wide
outside the shape. The extraction takes the line's middle, half a line outside the true
silhouette, and where children part the line shuts the gap between them until it is two
lines wide (measured before the fit modelled it: the split came out ~0.1 late in `u`).

`python -m fit.recovery [--size N] [--bundles N] [--thorough] [--shift RAD] [--line-bias PX]
[--only K …] [--start guess|truth] [--outline-only]` draws, fits and scores the bench's
bundles (or the ones named), one JSON line each, then how many meet each bar (`summary`);
`hairfit bench recovery` runs it at 512² with `--thorough`, three draws. `--start truth`
and `--outline-only` ask where the loss's minimum lies (`recover`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from fit.io.keyframes import Camera
from fit.scoring import iou
from fit.solving.init import CAMERA_SCALE
from model import Pose, Shape, Topology, build_mesh, mesh_faces

BETA_TOLERANCE_DEG = 10.0
IOU_BAR = 0.97


@dataclasses.dataclass(frozen=True)
class Configuration:
    """A known bundle and the camera it is drawn with."""

    topology: Topology
    shape: Shape
    pose: Pose
    camera: Camera

    def vertices(self, beta: float | None = None) -> np.ndarray:
        pose = self.pose
        if beta is not None:
            pose = eqx.tree_at(lambda p: p.beta, pose, jnp.float32(beta))
        return np.asarray(build_mesh(self.topology, self.shape, pose), np.float32)


def random_configuration(rng: np.random.Generator, children: int, size: int = 256):
    """A hanging lock with `children` children at a random split, spread toward its tips.

    World units as the fitter's (`fit.init.frame_camera`): the root at the origin, about
    one unit long, `CAMERA_SCALE × size` pixels per unit, a little depth (σ 0.02).
    """
    c = 4
    length = rng.uniform(0.85, 1.1)
    tilt = rng.uniform(-0.35, 0.35)
    bend = rng.uniform(-0.12, 0.12)
    down = np.array([math.sin(tilt), -math.cos(tilt), 0.0])
    side = np.array([math.cos(tilt), math.sin(tilt), 0.0])
    t = np.linspace(0.0, 1.0, c)
    control = length * (t[:, None] * down + bend * np.sin(np.pi * t)[:, None] * side)
    control[1:, 2] = rng.normal(0.0, 0.02, c - 1)
    a = rng.uniform(0.075, 0.1)
    shape = Shape(a, 0.5 * a, 0.0, rng.uniform(0.6, 1.0))
    if children == 1:
        u, ratios, beta = 1.0, np.ones(1), 0.0
    else:
        u = rng.uniform(0.35, 0.7)
        while True:
            ratios = rng.dirichlet(np.full(children, 4.0))
            if ratios.min() >= 0.15:
                break
        beta = rng.uniform(-0.7, 0.7)
    offsets = np.zeros((children, c, 3))
    spread = rng.uniform(0.05, 0.12) * ((children - 1) / 2.0 - np.arange(children))
    offsets[:, :, 0] = spread[:, None] * t[None, :]  # child 0 on the split axis' + side
    pose = Pose(
        control.astype(np.float32),
        np.tile(np.float32([0.0, 0.0, 1.0]), (c, 1)),
        np.float32(u),
        ratios.astype(np.float32),
        np.float32(beta),
        offsets.astype(np.float32),
    )
    topology = Topology.for_taper(0.0, float(shape.exponent), children=children)
    root_px = (size * rng.uniform(0.42, 0.58), size * 0.14)
    camera = Camera.orthographic(CAMERA_SCALE * size, root_px, (size, size))
    return Configuration(topology, shape, pose, camera)


def render(config: Configuration, renderer, beta: float | None = None) -> np.ndarray:
    """`(H, W, 3)` uint8: the toon drawing (tones, outline, white background)."""
    from fit.rendering.toon import Mesh

    mesh = Mesh(config.vertices(beta), mesh_faces(config.topology))
    return np.array(renderer.render([mesh], config.camera)[..., :3])


def silhouette(config: Configuration, renderer, beta: float | None = None) -> np.ndarray:
    from fit.rendering.toon import Mesh

    return renderer.silhouette(
        [Mesh(config.vertices(beta), mesh_faces(config.topology))], config.camera
    )


def inside_difference(drawing, rendered, region) -> float:
    """Mean absolute RGB difference (0–255) of two drawings of a lock inside `region`
    (`(H, W)` bool: the bundle's own silhouette, which a toon outline, drawn outside the
    shape, enters only at its edge pixels): the inner lines (drawn where a part passes in
    front of another) and the tones, which the outline does not show."""
    region = np.asarray(region, bool)
    diff = np.abs(drawing[..., :3].astype(np.float64) - rendered[..., :3].astype(np.float64))
    return float(diff[region].mean()) if region.any() else 0.0


def beta_observable(config: Configuration, renderer) -> bool:
    """Whether turning `β` by the tolerance changes the drawn outline past the IoU bar."""
    if config.topology.children == 1:
        return False
    beta = float(config.pose.beta)
    step = math.radians(BETA_TOLERANCE_DEG)
    base = silhouette(config, renderer)
    return any(iou(base, silhouette(config, renderer, beta + d)) < IOU_BAR for d in (-step, step))


def _beta_distances(fitted: float, truth: float) -> list[float]:
    """Angular distances of `fitted` to `truth`, `π + truth` (the same bundle) and to `−truth`,
    `π − truth` (its mirror image in depth), in that order, radians."""
    out = []
    for candidate in (truth, math.pi + truth, -truth, math.pi - truth):
        out.append(abs((fitted - candidate + math.pi) % (2 * math.pi) - math.pi))
    return out


def beta_error_deg(fitted: float, truth: float) -> float:
    """Angular distance of `fitted` to the nearest of `±truth`, `π ± truth`, in degrees."""
    return math.degrees(min(_beta_distances(fitted, truth)))


def beta_mirrored(fitted: float, truth: float) -> bool:
    """Whether `fitted` is nearer the depth mirror's split axis (`−truth`, `π − truth`) than
    the bundle's own (`truth`, `π + truth`): the same outline, the other bundle inside."""
    same, flipped, mirror, mirror_flipped = _beta_distances(fitted, truth)
    return min(mirror, mirror_flipped) < min(same, flipped)


def ratio_error(fitted: np.ndarray, truth: np.ndarray) -> float:
    """Largest ratio difference, child order as fitted or reversed (`β + π`)."""
    fitted, truth = np.asarray(fitted), np.asarray(truth)
    return float(min(np.abs(fitted - truth).max(), np.abs(fitted[::-1] - truth).max()))


@dataclasses.dataclass(frozen=True)
class Recovery:
    """One configuration recovered: what was drawn, what was fitted, the errors."""

    children: int
    iou: float
    iou_truth: float
    u_truth: float
    u_fitted: float
    ratio_error: float
    beta_truth_deg: float
    beta_fitted_deg: float
    beta_error_deg: float
    beta_observable: bool
    seconds: float
    loss: float
    """The fit's final-stage loss (compare a fit from the truth with one from the guess: a
    lower loss from the truth means the fit from the guess stopped in another basin)."""
    iou_of_truth: float
    """The drawn keyframe itself scored as the fit is (its closed silhouette against the
    extraction): what the drawing, the extraction and the line model leave of the IoU bar.
    A fit above it has bent away from the truth to match the extraction's errors."""
    inside_difference: float
    """The fit's toon render against the drawing inside the keyframe's silhouette
    (`inside_difference`: evidence the fit does not use)."""

    @property
    def u_error(self) -> float:
        return abs(self.u_fitted - self.u_truth)

    @property
    def mirrored(self) -> bool:
        """The fit is the drawn bundle's mirror image in depth (`beta_mirrored`): the same
        outline; told apart only by the drawing's inside (the inner lines that
        `fit.solve.orient_in_depth` reads, the tones `inside_difference` scores)."""
        return beta_mirrored(math.radians(self.beta_fitted_deg), math.radians(self.beta_truth_deg))


def extract_drawing(config: Configuration, drawing: np.ndarray):
    """The lock taken out of its drawing (`fit.extract.Target`), as `hairfit extract` would
    with a seed on the trunk near the root and the root given."""
    from fit.extraction.lock import extract_lock

    root_px = np.asarray(config.camera.matrix)[:2, 3]
    inside = np.asarray(config.pose.control_points[1]) * 0.3  # on the trunk near the root
    seed_px = np.asarray(config.camera.matrix)[:2, :3] @ inside + root_px
    return extract_lock(drawing, seed=tuple(seed_px), root=tuple(root_px))


def iou_of_truth(config: Configuration, target, line) -> float:
    """The drawn keyframe itself scored as a fit is: its silhouette closed by the line
    model (`fit.solve.LineArt`) against the extraction `target` (`Recovery.iou_of_truth`)."""
    from fit.solving.loss import LossWeights
    from fit.solving.silhouette import hard_silhouette
    from fit.solving.stage_data import make_data

    truth = true_params(config)
    data = make_data(
        target, config.camera, max(target.image_size), truth, LossWeights(),
        b_over_a=float(config.shape.b) / float(config.shape.a), line=line,
    )  # fmt: skip
    return iou(hard_silhouette(config.topology, truth, data, line.shut), target.mask)


def boundary_offset(
    config: Configuration, target, line, outlined: bool = False
) -> tuple[float, float]:
    """How far the extraction's boundary lies from the drawn keyframe's, in frame pixels,
    as means along the outline: `(mean |offset|, mean signed offset)`, positive outward.

    The keyframe's silhouette closed by the line model (`fit.solve.closed_coverage`, to a
    fraction of a pixel) against `target`'s mask: the summed difference of their coverage
    over the target contour's length. The mask's whole pixels put a floor of ~¼ px under
    the first (a straight edge at a random offset); the second is what
    `fit.extract.BOUNDARY_BIAS_PX` says, with `line.bias` 0.
    `outlined`: the keyframe's mesh grown by the line (`line.grow`, not shrunk back)
    against the target's outlined region (`Target.outlined_distance`) instead."""
    from fit.solving.loss import LossWeights
    from fit.solving.silhouette import closed_coverage
    from fit.solving.stage_data import make_data

    truth = true_params(config)
    data = make_data(
        target, config.camera, max(target.image_size), truth, LossWeights(),
        b_over_a=float(config.shape.b) / float(config.shape.a), line=line,
    )  # fmt: skip
    if outlined:
        drawn = closed_coverage(config.topology, truth, data, 0.0)
        extracted = np.clip(0.5 - target.outlined_distance.astype(np.float64), 0.0, 1.0)
    else:
        drawn = closed_coverage(config.topology, truth, data, line.shut)
        extracted = target.mask.astype(np.float64)
    difference = extracted - drawn
    length = float(np.linalg.norm(np.diff(target.contour, axis=0), axis=1).sum())
    return float(np.abs(difference).sum() / length), float(difference.sum() / length)


def true_params(config: Configuration):
    """The solver's parameters (`fit.loss.FitParams`) of the configuration's own keyframe."""
    from fit.solving.init import FirstGuess
    from fit.solving.loss import encode

    shape, pose = config.shape, config.pose
    guess = FirstGuess(
        topology=config.topology, a=float(shape.a), b=float(shape.b), peak=float(shape.peak),
        exponent=float(shape.exponent), control_points=np.asarray(pose.control_points),
        sub_axes=np.asarray(pose.sub_axes), u=float(pose.u), ratios=np.asarray(pose.ratios),
        beta=float(pose.beta), child_offsets=np.asarray(pose.child_offsets),
    )  # fmt: skip
    return encode(guess)


def recover(
    config: Configuration,
    renderer,
    settings,
    drawn: bool = True,
    start: str = "guess",
    line_bias: float | None = None,
) -> Recovery:
    """Draw, extract, fit from the first guess (told the drawing's line), compare.

    `drawn=False` fits OpenGL's silhouette of the keyframe itself instead (no drawing, no
    extraction, no line): what the outline alone tells of the parameters.
    `start="truth"` fits from the keyframe itself (one start) instead of the first guess:
    where the loss's minimum near the truth lies, and whether the fit from the guess found
    its basin (`Recovery.loss`).
    `line_bias`: the line model's `LineArt.bias` (`fit.extract.BOUNDARY_BIAS_PX` measured;
    None: `settings.line`'s, which `fit.solve.thorough_settings` sets).
    """
    from fit.extraction.target import target_from_mask
    from fit.solving.init import first_guess
    from fit.solving.loss import decode
    from fit.solving.settings import LineArt
    from fit.solving.silhouette import hard_silhouette
    from fit.solving.solve import fit_frame, fit_guess
    from fit.solving.stage_data import make_data

    if start not in ("guess", "truth"):
        raise ValueError(f"start must be 'guess' or 'truth', got {start!r}")

    # The line as `render` draws it.
    bias = settings.line.bias if line_bias is None else line_bias
    line = LineArt(renderer.style.outline_px, True, bias) if drawn else LineArt()
    settings = dataclasses.replace(settings, line=line)

    truth_mask = silhouette(config, renderer)
    drawing = render(config, renderer)
    if drawn:
        target = extract_drawing(config, drawing)
    else:
        root_px = np.asarray(config.camera.matrix)[:2, 3]
        target = target_from_mask(truth_mask, root=tuple(root_px))
    q = config.topology.children
    truth = true_params(config)
    true_b_over_a = float(config.shape.b) / float(config.shape.a)
    if start == "truth":
        topology, b_over_a = config.topology, true_b_over_a
        result = fit_frame(
            target, config.camera, topology, truth, settings, b_over_a=b_over_a,
            multistart=False,
        )  # fmt: skip
    else:
        guess = first_guess(target, config.camera, children=q, hidden_gap=line.hidden_gap)
        topology, b_over_a = guess.topology, guess.b / guess.a
        result = fit_guess(target, config.camera, guess, settings)
    full = make_data(
        target, config.camera, max(target.image_size), result.params, settings.weights,
        b_over_a=b_over_a,
    )  # fmt: skip
    fitted_mask = hard_silhouette(topology, result.params, full)
    fitted = Configuration(topology, *decode(result.params, full), config.camera)
    difference = inside_difference(drawing, render(fitted, renderer), truth_mask)
    beta = float(config.pose.beta)
    return Recovery(
        children=q,
        iou=result.iou,
        iou_truth=iou(fitted_mask, truth_mask),
        u_truth=float(config.pose.u),
        u_fitted=float(result.keyframe.u),
        ratio_error=ratio_error(result.keyframe.ratios, np.asarray(config.pose.ratios)),
        beta_truth_deg=math.degrees(beta),
        beta_fitted_deg=math.degrees(result.keyframe.beta),
        beta_error_deg=beta_error_deg(result.keyframe.beta, beta),
        beta_observable=beta_observable(config, renderer),
        seconds=result.seconds,
        loss=result.loss,
        iou_of_truth=iou_of_truth(config, target, line),
        inside_difference=difference,
    )


U_TOLERANCE = 0.03
RATIO_TOLERANCE = 0.05
DRAW_SHIFTS = (0.0, 1e-4, -1e-4)
"""Radians by which the starts' `β` are moved, one draw each (`with_starts_shifted`): the
fits are chaotic in the float round-off, so a figure is a range over draws, not one fit."""


def bench_configurations(size: int = 256, bundles: int = 20) -> list[Configuration]:
    """The bench's and the tests' bundles (seed 2026, `q` cycling 1, 2, 3, 4)."""
    rng = np.random.default_rng(2026)
    return [random_configuration(rng, 1 + k % 4, size) for k in range(bundles)]


def with_starts_shifted(settings, d_beta: float):
    """`settings` with every multi-start's `β` moved by `d_beta` radians (a draw)."""
    starts = tuple((beta + d_beta, u) for beta, u in settings.starts)
    return dataclasses.replace(settings, starts=starts)


def misses(runs: Sequence[Recovery] | Mapping[int, Recovery]) -> dict[str, dict[int, float]]:
    """The bundles off each of item 1's bars, by bar: `"iou"` over all (the IoU), `"u"` and
    `"ratios"` over the split ones (`u` fitted − true, the ratio error), `"beta"` over the
    split ones where it is observable (the error in degrees). Each maps a bundle's index in
    `runs` (its key, for a mapping) to that figure, rounded to 4 places."""
    items = runs.items() if isinstance(runs, Mapping) else enumerate(runs)
    off = {"iou": {}, "u": {}, "ratios": {}, "beta": {}}
    for k, r in items:
        if r.iou < IOU_BAR:
            off["iou"][k] = round(r.iou, 4)
        if r.children == 1:
            continue
        if r.u_error > U_TOLERANCE:
            off["u"][k] = round(r.u_fitted - r.u_truth, 4)
        if r.ratio_error > RATIO_TOLERANCE:
            off["ratios"][k] = round(r.ratio_error, 4)
        if r.beta_observable and r.beta_error_deg > BETA_TOLERANCE_DEG:
            off["beta"][k] = round(r.beta_error_deg, 4)
    return off


def summary(runs: list[Recovery]) -> dict:
    """How many of `runs` meet each of item 1's bars (`misses`): the IoU over all, `u` and
    the ratios over the split ones, `β` over the split ones where it is observable."""
    split = [r for r in runs if r.children > 1]
    observable = [r for r in split if r.beta_observable]
    off = misses(runs)
    return {
        "bundles": len(runs),
        "iou_at_bar": len(runs) - len(off["iou"]),
        "iou_min": round(min(r.iou for r in runs), 4),
        "split": len(split),
        "u_at_bar": len(split) - len(off["u"]),
        "ratios_at_bar": len(split) - len(off["ratios"]),
        "beta_observable": len(observable),
        "beta_at_bar": len(observable) - len(off["beta"]),
    }


def main(argv: list[str] | None = None) -> None:
    """`python -m fit.recovery`: item 1's bundles drawn, fitted and scored, one JSON line
    each, then the counts at each bar (`summary`)."""
    import argparse
    import json

    from fit.rendering.toon import ToonRenderer
    from fit.solving.settings import SolveSettings, thorough_settings

    parser = argparse.ArgumentParser(prog="python -m fit.recovery", description=main.__doc__)
    parser.add_argument("--size", type=int, default=256, help="the drawings' side in pixels")
    parser.add_argument("--bundles", type=int, default=20, help="how many (the bench's first N)")
    parser.add_argument(
        "--thorough", action="store_true", help="fit with `fit.solve.thorough_settings`"
    )
    parser.add_argument(
        "--shift",
        type=float,
        default=0.0,
        help="move the starts' β by this (radians): a draw (a negative one: --shift=-1e-4)",
    )
    parser.add_argument(
        "--line-bias",
        type=float,
        default=None,
        help="the line model's `LineArt.bias` (px; default: the settings', 0.1 with --thorough)",
    )
    parser.add_argument(
        "--only",
        type=int,
        nargs="+",
        metavar="K",
        help="fit only these of the bundles (0-based indices, in the order given)",
    )
    parser.add_argument(
        "--start",
        choices=("guess", "truth"),
        default="guess",
        help="fit from the first guess (default) or from the true keyframe, one start: "
        "where the loss's minimum near the truth lies (compare the rows' `loss`)",
    )
    parser.add_argument(
        "--outline-only",
        action="store_true",
        help="fit OpenGL's silhouette of each keyframe itself (no drawing, no extraction, "
        "no line): what the outline alone tells of the parameters",
    )
    parser.add_argument(
        "--inner",
        type=float,
        default=0.0,
        metavar="WEIGHT",
        help="after the solve, one more stage with the drawing's inner lines in the loss "
        "at this weight (`fit.solve.SolveSettings.inner_steps`; default 0: none)",
    )
    parser.add_argument(
        "--inner-steps", type=int, default=300, help="that stage's steps (default 300)"
    )
    args = parser.parse_args(argv)
    chosen = range(args.bundles) if args.only is None else args.only
    for k in chosen:
        if not 0 <= k < args.bundles:
            parser.error(f"--only {k}: there are bundles 0 to {args.bundles - 1} (--bundles)")
    size = (args.size, args.size)
    settings = thorough_settings(size) if args.thorough else SolveSettings()
    settings = with_starts_shifted(settings, args.shift)
    if args.inner > 0:
        weights = dataclasses.replace(settings.weights, inner=args.inner)
        settings = dataclasses.replace(settings, weights=weights, inner_steps=args.inner_steps)
    configs = bench_configurations(args.size, args.bundles)
    renderer = ToonRenderer()
    runs = []
    try:
        for k in chosen:
            r = recover(
                configs[k], renderer, settings, drawn=not args.outline_only, start=args.start,
                line_bias=args.line_bias,
            )  # fmt: skip
            runs.append(r)
            row = {"bundle": k, "children": r.children, "iou": round(r.iou, 4)}
            row |= {"u_error": round(r.u_error, 4), "ratio_error": round(r.ratio_error, 4)}
            row |= {"beta_error_deg": round(r.beta_error_deg, 2), "observable": r.beta_observable}
            row |= {"mirrored": r.mirrored} if r.children > 1 else {}
            row |= {"loss": float(f"{r.loss:.6g}"), "seconds": round(r.seconds, 1)}
            print(json.dumps(row), flush=True)
    finally:
        renderer.release()
    print(json.dumps({"summary": summary(runs)}), flush=True)


if __name__ == "__main__":
    main()
