"""The `hairfit` command (`architecture.md`, "The command line").

Every command has `--help`, refuses bad input with one line naming the file and the
problem (a `HairfitError`, or a `ValueError` from a parameter check) and a non-zero exit,
and prints one JSON object on stdout with `--json`. The work itself lives in the other
`fit` modules; this file only parses arguments and reports.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

import typer

from fit.errors import HairfitError

app = typer.Typer(
    name="hairfit",
    help="Fit the branching hair-bundle model to drawn anime key frames.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root(ctx: typer.Context) -> None:
    """hairfit: drawn key frames of a hair lock in, 3D keyframes of the branching bundle out."""
    # The bench measures compiling from cold (`compile_seconds`); every other command keeps
    # its compiles for the next run.
    keep_compiles(enabled=ctx.invoked_subcommand != "bench")


def emit_json(obj: Any) -> None:
    """Print the one JSON object a `--json` command writes on stdout."""
    typer.echo(json.dumps(obj, indent=2))


def parse_xy(text: str, option: str) -> tuple[float, float]:
    """Parse `X,Y` (pixels) for `option`, or refuse with a clear message."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise HairfitError(
            f"{option} takes X,Y in pixels (for example 120,40), got {text!r}"
        ) from None
    return x, y


VARIADIC_OPTIONS = ("--frames", "--masks")
"""Options that take several values after one flag (`--frames A.png B.png`), as the contract
writes them; click wants the flag repeated, so `spread_variadic_options` repeats it."""


def spread_variadic_options(argv: list[str]) -> list[str]:
    """`--frames A B --json` → `--frames A --frames B --json` for the `VARIADIC_OPTIONS`.

    The values run up to the next token that starts with `-` (or the end).
    """
    out: list[str] = []
    current = None
    for token in argv:
        if token in VARIADIC_OPTIONS:
            current = token
            continue
        if token.startswith("-"):
            current = None
        elif current is not None:
            out.extend([current, token])
            continue
        out.append(token)
    return out


@app.command()
def extract(
    frame: str = typer.Argument(..., help="the drawn frame (PNG, JPEG, WebP; RGB, RGBA or grey)"),
    seed: str | None = typer.Option(None, "--seed", help="X,Y: a pixel inside the lock"),
    color: str | None = typer.Option(
        None, "--color", help="#rrggbb or R,G,B: the lock's fill colour, instead of --seed"
    ),
    mask: str | None = typer.Option(
        None, "--mask", help="a mask you painted (lock white), instead of --seed"
    ),
    root: str | None = typer.Option(None, "--root", help="X,Y: where the lock meets the head"),
    out: str | None = typer.Option(None, "--out", help="write the mask here (8-bit PNG, 0/255)"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Take the lock under --seed (or of --color, or --mask) out of a drawn frame."""
    from fit.extraction.frame import load_frame
    from fit.extraction.lock import extract_lock
    from fit.io.masks import read_mask, save_mask

    chosen = [v for v in (seed, color, mask) if v is not None]
    if len(chosen) != 1:
        raise HairfitError("give exactly one of --seed X,Y, --color or --mask")
    image = load_frame(frame)
    root_xy = parse_xy(root, "--root") if root is not None else None
    if seed is not None:
        target = extract_lock(image, seed=parse_xy(seed, "--seed"), root=root_xy)
    elif color is not None:
        target = extract_lock(image, color=color, root=root_xy)
    else:
        target = extract_lock(image, mask=read_mask(mask), root=root_xy)
    if out is not None:
        save_mask(out, target.mask)
    if json_out:
        emit_json(target.as_json())
    else:
        h, w = target.image_size
        typer.echo(
            f"{frame}: lock of {target.area} px in {w}x{h}, root "
            f"({target.root[0]:.1f}, {target.root[1]:.1f}), {len(target.tips)} tip(s), "
            f"{target.children} child(ren)" + (f"; mask written to {out}" if out else "")
        )


@app.command()
def fit(
    frames: list[str] = typer.Argument(..., help="the drawn frames, in order (one keyframe each)"),
    seed: str | None = typer.Option(
        None, "--seed", help="X,Y: the lock under this pixel, every frame"
    ),
    masks: list[str] | None = typer.Option(
        None,
        "--masks",
        help="the lock's masks, one per frame (8-bit, lock white), instead of --seed",
    ),
    root: str | None = typer.Option(None, "--root", help="X,Y: where the lock meets the head"),
    children: str | None = typer.Option(
        None,
        "--children",
        help="N, or auto (the estimate and its neighbours, best by a penalised score)",
    ),
    init: str | None = typer.Option(
        None, "--init", help="keyframe file to start from (its camera, topology, shape)"
    ),
    out: str = typer.Option("keyframes.json", "--out", help="the keyframe file to write"),
    resume: bool = typer.Option(
        False, "--resume", help="continue after the keyframes already in --out"
    ),
    solver: str = typer.Option(
        "bfgs", "--solver", help="bfgs (scalar loss) or lm (Levenberg–Marquardt)"
    ),
    line_width: float = typer.Option(
        0.0,
        "--line-width",
        help="the drawing's line width in pixels: gaps narrower than it are drawn shut, "
        "and the fit draws its bundle so (0: not modelled)",
    ),
    line_outside: bool = typer.Option(
        False,
        "--line-outside",
        help="the line lies outside the shape (toon renders: an inverted hull), not centred",
    ),
    thorough: bool = typer.Option(
        False,
        "--thorough",
        help="two more stages at the frame's resolution (up to 512 px), "
        "two more starts, each solved to the end on the first frame; with --line-outside "
        "(toon renders) also straighter child offsets, the extraction's boundary bias "
        "modelled and the drawing's outlined region fitted to a fraction of a pixel "
        "(slower, closer; frames up to 256 px only with --line-outside)",
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Fit the bundle to drawn frames: one keyframe per frame, each warm-started from the last."""
    import dataclasses
    from pathlib import Path

    from tqdm import tqdm

    from fit.extraction.frame import load_frame
    from fit.extraction.lock import extract_lock
    from fit.io.keyframes import load_keyframes
    from fit.io.masks import read_mask
    from fit.solving import settings as solve
    from fit.solving.init import frame_camera
    from fit.solving.sequence import choose_children, estimate_children, fit_sequence

    if masks and seed is not None:
        raise HairfitError("give either --masks or --seed, not both")
    if not masks and seed is None:
        raise HairfitError("give --seed X,Y (a pixel inside the lock) or --masks MASK...")
    if masks and len(masks) != len(frames):
        raise HairfitError(f"--masks: {len(masks)} mask(s) for {len(frames)} frame(s)")
    if solver not in ("bfgs", "lm"):
        raise HairfitError(f"--solver must be bfgs or lm, got {solver!r}")
    if not 0.0 <= line_width <= 64.0:
        raise HairfitError(f"--line-width must be between 0 and 64 pixels, got {line_width}")
    if line_outside and line_width == 0.0:
        raise HairfitError("--line-outside needs --line-width")
    q: int | str | None = None
    if children is not None:
        if children == "auto":
            q = "auto"
        else:
            try:
                q = int(children)
            except ValueError:
                raise HairfitError(
                    f"--children takes a number ≥ 1 or auto, got {children!r}"
                ) from None
            if q < 1:
                raise HairfitError(f"--children must be ≥ 1, got {q}")
    root_xy = parse_xy(root, "--root") if root is not None else None
    seed_xy = parse_xy(seed, "--seed") if seed is not None else None
    targets = []
    for k, name in enumerate(frames):
        image = load_frame(name)
        if masks:
            target = extract_lock(image, mask=read_mask(masks[k]), root=root_xy)
        else:
            target = extract_lock(image, seed=seed_xy, root=root_xy)
        targets.append(target)
    init_kf = load_keyframes(init) if init is not None else None
    line = solve.LineArt(line_width, outside=line_outside)
    settings = solve.SolveSettings(stages=solve.DEFAULT_STAGES, solver=solver, line=line)
    if thorough:
        shipped = settings
        settings = solve.thorough_settings(targets[0].image_size, solver=solver, line=line)
        if settings == shipped:  # said, so that the flag is not silently a no-op
            typer.echo(
                "hairfit: --thorough: frames up to 256 px are fitted with the shipped settings "
                "unless their line is drawn outside the shape (--line-outside, toon renders): "
                "on drawn frames the thorough ones fitted looser",
                err=True,
            )
    scores = None
    if q == "auto":
        estimate = estimate_children(targets)
        probe = max(range(len(targets)), key=lambda k: (targets[k].children, -k))
        camera = init_kf.camera if init_kf else frame_camera(targets[0].image_size, targets[0].root)
        quick = dataclasses.replace(settings, stages=settings.stages[:2])
        q, scores = choose_children(
            targets[probe], camera, [estimate - 1, estimate, estimate + 1], quick
        )
    bar = tqdm(total=len(frames), desc="fit", unit="frame", file=sys.stderr, disable=None)

    def on_frame(report):
        bar.update(1)
        bar.set_postfix_str(f"{Path(report.frame).name} IoU {report.iou:.3f}")

    try:
        kf, reports = fit_sequence(
            targets,
            list(frames),
            out,
            children=q,
            init=init_kf,
            resume=resume,
            settings=settings,
            on_frame=on_frame,
        )
    finally:
        bar.close()
    bundle = kf.bundles[0]
    for r in reports:
        if r.fallback:
            typer.echo(f"hairfit: {r.frame}: {r.message}", err=True)
    if json_out:
        obj = {
            "out": out,
            "children": bundle.topology.children,
            "frames": [r.as_dict() for r in reports],
        }
        if scores is not None:
            obj["children_scores"] = {str(k): round(v, 5) for k, v in scores.items()}
        emit_json(obj)
    else:
        for r in reports:
            typer.echo(
                f"{r.frame}: IoU {r.iou:.4f}, loss {r.loss:.4g}, {r.iterations} iterations, "
                f"{r.seconds:.1f} s"
                + (f" ({r.message})" if r.fallback else "")
                + (", turned in depth by the drawing's inner lines" if r.mirrored else "")
            )
        typer.echo(
            f"wrote {len(bundle.keyframes)} keyframe(s), q = {bundle.topology.children}, to {out}"
        )


@app.command()
def score(
    keyframes: str = typer.Argument(..., help="keyframe file (hairfit.keyframes/1 JSON)"),
    frames: list[str] = typer.Option(
        ..., "--frames", help="the drawn frames, one per keyframe, in order"
    ),
    masks: list[str] | None = typer.Option(
        None, "--masks", help="the reference masks, one per frame (8-bit, lock white)"
    ),
    seed: str | None = typer.Option(
        None, "--seed", help="X,Y: extract each frame's lock under this pixel instead"
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Score each keyframe's silhouette against the drawn lock: IoU, boundary F (2 px), chamfer, Hausdorff95."""
    from fit.scoring import score_keyframe_file

    if masks and seed is not None:
        raise HairfitError("give either --masks or --seed, not both")
    xy = parse_xy(seed, "--seed") if seed is not None else None
    result = score_keyframe_file(keyframes, list(frames), list(masks) if masks else None, xy)
    if json_out:
        emit_json(result)
        return
    keys = ("iou", "boundary_f", "chamfer_px", "hausdorff95_px")
    typer.echo(f"{'frame':<32} {'key':>6} " + " ".join(f"{k:>14}" for k in keys))
    for row in result["frames"]:
        name = row["frame"] if len(row["frame"]) <= 32 else "…" + row["frame"][-31:]
        typer.echo(
            f"{name:<32} {row['keyframe']:>6g} " + " ".join(f"{row[k]:>14.4f}" for k in keys)
        )
    mean = result["mean"]
    typer.echo(f"{'mean':<32} {'':>6} " + " ".join(f"{mean[k]:>14.4f}" for k in keys))


@app.command()
def preview(
    keyframes: str = typer.Argument(..., help="keyframe file (hairfit.keyframes/1 JSON)"),
    frames: list[str] | None = typer.Option(
        None, "--frames", help="drawn frames for --mode overlay, one per keyframe"
    ),
    out: str | None = typer.Option(
        None, "--out", help="OUT.gif, OUT.mp4 or a folder (default: named after KEYFRAMES)"
    ),
    fps: float | None = typer.Option(
        None, "--fps", help="frame rate of the animation (default: the file's)"
    ),
    size: int | None = typer.Option(
        None, "--size", help="longer image side in pixels (default: the camera's)"
    ),
    mode: str = typer.Option(
        "toon", "--mode", help="toon (animation), silhouette (mask PNG per keyframe) or overlay"
    ),
    turntable: bool = typer.Option(
        False, "--turntable", help="orbit the camera once about the vertical axis"
    ),
    outline: float = typer.Option(2.0, "--outline", help="outline width in pixels (0: none)"),
    background: str = typer.Option(
        "white", "--background", help="white, black, #rrggbb or transparent (PNG frames)"
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Render the keyframes: a toon animation, each keyframe's silhouette, or overlays on the drawn frames."""
    from fit.rendering.preview import parse_background
    from fit.rendering.preview import preview as run_preview
    from fit.rendering.toon import ToonStyle

    if not outline >= 0:
        raise HairfitError(f"--outline must be ≥ 0 pixels, got {outline}")
    style = ToonStyle(outline_px=outline, background=parse_background(background))
    summary = run_preview(
        keyframes,
        frames=list(frames) if frames else None,
        out=out,
        fps=fps,
        size=size,
        mode=mode,
        turntable=turntable,
        style=style,
        progress=not json_out,
    )
    if json_out:
        emit_json(summary)
    else:
        w, h = summary["size"]
        typer.echo(f"wrote {summary['frames']} frame(s), {w}x{h}, to {summary['out']}")


@app.command()
def export(
    keyframes: str = typer.Argument(..., help="keyframe file (hairfit.keyframes/1 JSON)"),
    out: str = typer.Option(..., "--out", help="FILE.glb, or a folder with --format obj"),
    format: str = typer.Option(
        "glb", "--format", help="glb (baked morph targets) or obj (one per keyframe)"
    ),
    fps: float | None = typer.Option(
        None, "--fps", help="bake rate for glb (default: the file's fps)"
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Export keyframes as glTF 2.0 (animation baked as morph targets) or as OBJ files."""
    from fit.io.export import export_glb, export_obj
    from fit.io.keyframes import load_keyframes

    if fps is not None and fps <= 0:
        raise HairfitError(f"--fps must be positive, got {fps}")
    kf = load_keyframes(keyframes)
    if format == "obj":
        paths = [str(p) for p in export_obj(kf, out)]
    elif format == "glb":
        paths = [str(export_glb(kf, out, fps))]
    else:
        raise HairfitError(f"--format must be glb or obj, got {format!r}")
    if json_out:
        emit_json({"files": paths})
    else:
        typer.echo(f"wrote {len(paths)} file(s): {paths[0]}{' …' if len(paths) > 1 else ''}")


@app.command()
def demo(
    out: str = typer.Option("hairfit-demo", "--out", help="report folder"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Run the whole pipeline on the shipped samples and write a report folder (index.html)."""
    from fit.demo import run_demo

    report = run_demo(out)
    if json_out:
        emit_json(report.figures)
    else:
        typer.echo(f"report: {report.figures['index']}  (open it in a browser)")


@app.command()
def bench(
    section: str = typer.Argument("all", help="model, raster, fit, preview, recovery or all"),
    json_file: str | None = typer.Option(None, "--json", help="also write the figures here"),
) -> None:
    """Measure the performance figures and print them as a table (medians, after compiling)."""
    from fit.bench import run_bench

    run_bench(section, json_file)


def dispatch_inline() -> None:
    """Run JAX computations on the calling thread, unless `JAX_CPU_ENABLE_ASYNC_DISPATCH` is set.

    With JAX's default asynchronous dispatch on CPU each call is handed to a worker thread
    while the caller waits for the result: for a mesh (~20 µs of kernels) the hand-off cost
    more than the work (`hairfit bench model` here: 21 µs a mesh inline, 55–90 µs
    asynchronous); a fit, whose solves run for seconds inside one call, is no slower. Acts
    only before JAX starts its CPU backend, so `main` calls it first.
    """
    if "JAX_CPU_ENABLE_ASYNC_DISPATCH" not in os.environ:
        import jax

        jax.config.update("jax_cpu_enable_async_dispatch", False)


COMPILE_CACHE_ENV = "HAIRFIT_COMPILE_CACHE"
COMPILE_CACHE_BYTES = 1 << 30
"""The most the compile cache keeps, least recently used out first (a compiled solve
takes 0.2–0.6 MB on disk, all of a frame's compiles ~2 MB)."""


def keep_compiles(enabled: bool = True) -> str | None:
    """Keep compiled programs on disk between runs (JAX's persistent compilation cache).

    A fit compiles one solve per topology, stage size and capacity (`fit.solve`), 13–37 s
    for a new topology on this 2-core CPU; with the cache a later `hairfit` run that needs
    the same solves reads them back instead (`hairfit fit` of one synthetic frame: 13.6 s
    the second time, 23-25 s without the cache; tracing the solves is not cached). In
    `platformdirs.user_cache_dir("hairfit")` by default; `HAIRFIT_COMPILE_CACHE` names
    another directory, or `off` for none. A directory JAX was already given
    (`JAX_COMPILATION_CACHE_DIR`) is left as it is.
    `enabled=False` sets none up (the bench's compiles are cold, but for that directory).
    Acts only before JAX compiles anything, so it runs before every command. Returns the
    directory in use, or None.
    """
    import jax

    if jax.config.jax_compilation_cache_dir:
        return jax.config.jax_compilation_cache_dir
    if not enabled:
        return None
    where = os.environ.get(COMPILE_CACHE_ENV, "").strip()
    if where.lower() == "off":
        return None
    if not where:
        import platformdirs

        where = os.path.join(platformdirs.user_cache_dir("hairfit"), "jax")
    jax.config.update("jax_compilation_cache_dir", where)
    # A size limit makes JAX lock the cache's files: two runs at once can share it.
    jax.config.update("jax_compilation_cache_max_size", COMPILE_CACHE_BYTES)
    # Every compile, not only those over JAX's default second: a fit's ~150 small ones
    # (meshes, pair counts, the reported IoU's silhouette) add up. `hairfit fit` of one
    # frame, the second time: 13.6 s, 15.1 s keeping those over 0.2 s, 19.8 s over 1 s;
    # 23-25 s without the cache, 26 s from cold keeping all (writing them costs).
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return where


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app, turning input errors into one line and exit code 2."""
    dispatch_inline()
    try:
        args = sys.argv[1:] if argv is None else list(argv)
        app(args=spread_variadic_options(args), prog_name="hairfit", standalone_mode=False)
    except (HairfitError, ValueError) as error:
        typer.echo(f"hairfit: error: {error}", err=True)
        return 2
    except typer.Abort:
        typer.echo("hairfit: aborted", err=True)
        return 130
    except KeyboardInterrupt:
        typer.echo("hairfit: interrupted; finished work was kept", err=True)
        return 130
    except typer.Exit as done:
        return done.exit_code
    except Exception as error:
        # Usage errors (unknown option, missing argument) come from the click that typer
        # carries; they print themselves and carry their exit code.
        if hasattr(error, "show") and hasattr(error, "exit_code"):
            error.show()
            return error.exit_code
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
