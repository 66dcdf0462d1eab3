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

from fit.compile_cache import dispatch_inline, keep_compiles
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
    from fit.extraction.lock import extract_lock
    from fit.io.masks import save_mask

    if sum(v is not None for v in (seed, color, mask)) != 1:
        raise HairfitError("give exactly one of --seed X,Y, --color or --mask")
    target = extract_lock(
        frame,
        seed=parse_xy(seed, "--seed") if seed is not None else None,
        color=color,
        mask=mask,
        root=parse_xy(root, "--root") if root is not None else None,
    )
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
def segment(
    frame: str = typer.Argument(..., help="the drawn frame (PNG, JPEG, WebP; RGB, RGBA or grey)"),
    face: str | None = typer.Option(
        None, "--face", help="X,Y: a pixel on the face, to tell skin from hair"
    ),
    out: str | None = typer.Option(
        None, "--out", help="write the label image here (8-bit PNG; 16-bit above 255 regions)"
    ),
    overlay: str | None = typer.Option(
        None, "--overlay", help="write a picture of the locks over the drawing here (PNG)"
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Split a drawn hair mass into its locks: labels, depth order, children, roots, tips."""
    from fit.extraction.segment import draw_overlay, segment_hairstyle, write_labels
    from fit.io.atomic import atomic_write_bytes
    from fit.rendering.preview import png_bytes

    # The segment contract: bad input is one line and exit code 1, nothing written.
    try:
        for path in (out, overlay):
            if path is not None and not path.lower().endswith(".png"):
                raise HairfitError(f"{path}: --out and --overlay write PNG files (.png)")
        hairstyle = segment_hairstyle(frame, face=parse_xy(face, "--face") if face else None)
    except HairfitError as error:
        raise HairfitError(str(error), exit_code=1) from None
    if out is not None:
        write_labels(out, hairstyle)
    if overlay is not None:
        from fit.extraction.frame import load_frame

        atomic_write_bytes(overlay, png_bytes(draw_overlay(load_frame(frame).rgb, hairstyle)))
    if json_out:
        emit_json(hairstyle.to_json())
    else:
        locks = [r for r in hairstyle.regions if r.kind == "lock"]
        typer.echo(
            f"{frame}: {len(locks)} lock(s)"
            + (", a cap" if any(r.kind == "cap" for r in hairstyle.regions) else "")
            + (f"; labels written to {out}" if out else "")
            + (f"; overlay written to {overlay}" if overlay else "")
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
    face: str | None = typer.Option(
        None, "--face", help="X,Y: a pixel on the face (whole hairstyles: no --seed or --masks)"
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
    """Fit drawn frames: the lock under --seed (or --masks), or without them the whole
    hairstyle (every lock a bundle, on a head); one keyframe per frame, warm-started."""
    from pathlib import Path

    from tqdm import tqdm

    from fit.api import fit_frames

    if seed is None and not masks:
        asked = {
            "--children": children is not None,
            "--init": init is not None,
            "--root": root is not None,
            "--line-width": line_width != 0.0,
            "--line-outside": line_outside,
            "--thorough": thorough,
            "--solver": solver != "bfgs",
        }
        given = [flag for flag, yes in asked.items() if yes]
        if given:
            raise HairfitError(
                f"{given[0]} is for one lock (--seed or --masks); a whole hairstyle is fitted "
                "with the hairstyle's own settings"
            )
        _fit_hairstyle(list(frames), face, out, resume, json_out)
        return
    if face is not None:
        raise HairfitError("--face is for whole hairstyles: leave out --seed and --masks")
    bar = tqdm(total=len(frames), desc="fit", unit="frame", file=sys.stderr, disable=None)

    def on_frame(report):
        bar.update(1)
        bar.set_postfix_str(f"{Path(report.frame).name} IoU {report.iou:.3f}")

    try:
        result = fit_frames(
            list(frames),
            seed=parse_xy(seed, "--seed") if seed is not None else None,
            masks=list(masks) if masks else None,
            root=parse_xy(root, "--root") if root is not None else None,
            children=children,
            init=init,
            solver=solver,
            line_width=line_width,
            line_outside=line_outside,
            thorough=thorough,
            out=out,
            resume=resume,
            on_frame=on_frame,
            on_note=lambda line: typer.echo(f"hairfit: {line}", err=True),
        )
    finally:
        bar.close()
    kf, reports = result.keyframes, result.reports
    bundle = kf.bundles[0]
    for r in reports:
        if r.fallback:
            typer.echo(f"hairfit: {r.frame}: {r.message}", err=True)
    if json_out:
        emit_json({"out": out, **result.as_json()})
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


def _fit_hairstyle(
    frames: list[str], face: str | None, out: str, resume: bool, json_out: bool
) -> None:
    """`hairfit fit` without a lock: segment each frame, fit every lock on a head."""
    from pathlib import Path

    from tqdm import tqdm

    from fit.solving.hairstyle import fit_hairstyle

    bar = tqdm(total=len(frames), desc="hairstyle", unit="frame", file=sys.stderr, disable=None)

    def on_progress(report):
        bar.update(1)
        bar.set_postfix_str(f"{Path(report.frame).name} hair IoU {report.hair_iou:.3f}")

    try:
        result = fit_hairstyle(
            frames,
            face=parse_xy(face, "--face") if face is not None else None,
            out=out,
            resume=resume,
            on_progress=on_progress,
            on_lock=lambda k, j, n, _: bar.set_postfix_str(f"frame {k + 1}: bundle {j + 1}/{n}"),
        )
    finally:
        bar.close()
    if json_out:
        emit_json({"out": out, **result.as_json()})
        return
    for r in result.reports:
        locks = [row for row in r.as_dict()["locks"] if row.get("kind") == "lock"]
        ious = sorted(row["iou"] for row in locks)
        median = ious[len(ious) // 2] if ious else float("nan")
        typer.echo(
            f"{r.frame}: {len(locks)} lock(s), lock IoU median {median:.3f}, "
            f"hair IoU {r.hair_iou:.3f}, {r.seconds:.1f} s"
        )
    bundles = result.keyframes.bundles
    typer.echo(f"wrote {len(result.reports)} keyframe(s) of {len(bundles)} bundles to {out}")


@app.command()
def score(
    keyframes: str = typer.Argument(..., help="keyframe file (hairfit.keyframes JSON)"),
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
    from fit.api import score as score_keyframes

    result = score_keyframes(
        keyframes,
        list(frames),
        masks=list(masks) if masks else None,
        seed=parse_xy(seed, "--seed") if seed is not None else None,
    )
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
    keyframes: str = typer.Argument(..., help="keyframe file (hairfit.keyframes JSON)"),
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
    from fit.api import preview as write_preview

    summary = write_preview(
        keyframes,
        frames=list(frames) if frames else None,
        out=out,
        fps=fps,
        size=size,
        mode=mode,
        turntable=turntable,
        outline=outline,
        background=background,
        progress=not json_out,
    )
    if json_out:
        emit_json(summary)
    else:
        w, h = summary["size"]
        typer.echo(f"wrote {summary['frames']} frame(s), {w}x{h}, to {summary['out']}")


@app.command()
def export(
    keyframes: str = typer.Argument(..., help="keyframe file (hairfit.keyframes JSON)"),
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
    from fit.api import export as write_export

    paths = [str(p) for p in write_export(keyframes, out, format=format, fps=fps)]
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
    section: str = typer.Argument(
        "all",
        help="model, raster, fit, preview, recovery, segment, hairstyle, studio, batch or all",
    ),
    json_file: str | None = typer.Option(None, "--json", help="also write the figures here"),
) -> None:
    """Measure the performance figures and print them as a table (medians, after compiling)."""
    from fit.bench import run_bench

    run_bench(section, json_file)


@app.command()
def warmup(
    children: str = typer.Option("1,2,3,4", "--children", help="the q to compile, e.g. 1,2,3,4"),
    solver: str = typer.Option("bfgs", "--solver", help="bfgs or lm"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Compile the shipped topologies' solves into the on-disk cache, for quicker first fits."""
    from fit.solving.warmup import warmup as compile_ahead

    try:
        qs = [int(v) for v in children.split(",") if v.strip()]
    except ValueError:
        raise HairfitError(f"--children takes numbers like 1,2,3,4, got {children!r}") from None
    if not qs or min(qs) < 1:
        raise HairfitError(f"--children takes numbers ≥ 1, got {children!r}")
    if solver not in ("bfgs", "lm"):
        raise HairfitError(f"--solver must be bfgs or lm, got {solver!r}")
    where = keep_compiles()
    seconds = compile_ahead(
        qs,
        solver,
        on_topology=None if json_out else lambda q, s: typer.echo(f"q = {q}: {s:.1f} s"),
    )
    if json_out:
        emit_json({"cache": where, "seconds": {str(q): round(s, 2) for q, s in seconds.items()}})
    else:
        typer.echo(
            f"compiled {len(seconds)} topologies into {where or '(no cache: HAIRFIT_COMPILE_CACHE=off)'}"
        )


@app.command()
def batch(
    cuts: str = typer.Argument(..., help="a folder of cuts: one sub-folder of frames per cut"),
    out: str = typer.Option(..., "--out", help="the output folder (report.json, index.html)"),
    workers: int = typer.Option(
        2, "--workers", help="worker processes: cuts fitted at once (--ray local: its CPUs)"
    ),
    ray: str | None = typer.Option(
        None, "--ray", help="auto or ADDRESS: run the cuts on that Ray cluster (local: start one)"
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Fit every cut (sub-folder) of CUTS as one sequence, resumably; a report with sheets.

    A cut is a whole hairstyle (every lock a bundle, on a head) unless its optional
    CUTS/<cut>/cut.json names one lock: {"seed": \\[x, y]} or {"seeds": \\[\\[x, y], ...]}
    (one per frame), optionally "children": N or "auto"; {"face": \\[x, y]} clicks the face.
    A rerun skips finished cuts and resumes a stopped one at its last finished frame.
    When a cut failed, says so on stderr and exits 2 (each is reported with its reason).
    """
    from fit.batch import run_batch

    report = run_batch(cuts, out, workers=workers, ray=ray, progress=True)
    if json_out:
        emit_json(report)
    else:
        for row in report["cuts"]:
            figures = (
                f"IoU worst {row['iou_worst']:.3f}, median {row['iou_median']:.3f}, "
                if row["iou_worst"] is not None
                else ""
            )
            typer.echo(
                f"{row['name']}: {row['status']}, {row['frames']} frame(s), {figures}"
                f"{row['seconds']:.1f} s" + (f" ({row['reason']})" if row["reason"] else "")
            )
        typer.echo(
            f"{report['ok']} ok, {report['failed']} failed, {report['skipped']} skipped; "
            f"report: {os.path.join(out, 'index.html')}"
        )
    if report["failed"]:
        raise HairfitError(
            f"{report['failed']} of {len(report['cuts'])} cut(s) failed (each with its reason "
            f"in {os.path.join(out, 'report.json')})"
        )


@app.command()
def studio(
    frames: list[str] = typer.Argument(None, help="drawn frames, in sequence order"),
    out: str = typer.Option("hairstyle.json", "--out", help="the keyframe file (in this folder)"),
    host: str = typer.Option("127.0.0.1", "--host", help="address to serve on"),
    port: int = typer.Option(8080, "--port", help="port to serve on"),
) -> None:
    """Open the studio in the browser: segment, fix, fit, edit and export, in this folder."""
    from fit.extras import require

    require("viser", "studio", "hairfit studio")
    from fit.studio.app import serve

    def ready(studio) -> None:
        typer.echo(
            f"hairfit studio: {studio.address}  (reads and writes under {studio.session.root}; Ctrl-C stops)"
        )

    serve(frames or [], root=".", out=out, host=host, port=port, on_ready=ready)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app, turning input errors into one line and exit code 2."""
    dispatch_inline()
    try:
        args = sys.argv[1:] if argv is None else list(argv)
        app(args=spread_variadic_options(args), prog_name="hairfit", standalone_mode=False)
    except (HairfitError, ValueError) as error:
        typer.echo(f"hairfit: error: {error}", err=True)
        return getattr(error, "exit_code", 2)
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
