"""The `hairfit` command (`architecture.md`, "The command line").

Every command has `--help`, refuses bad input with one line naming the file and the
problem (a `HairfitError`, or a `ValueError` from a parameter check) and a non-zero exit,
and prints one JSON object on stdout with `--json`. The work itself lives in the other
`fit` modules; this file only parses arguments and reports.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import typer

from fit._io import HairfitError

app = typer.Typer(
    name="hairfit",
    help="Fit the branching hair-bundle model to drawn anime key frames.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """hairfit: drawn key frames of a hair lock in, 3D keyframes of the branching bundle out."""


def emit_json(obj: Any) -> None:
    """Print the one JSON object a `--json` command writes on stdout."""
    typer.echo(json.dumps(obj, indent=2))


def parse_xy(text: str, option: str) -> tuple[float, float]:
    """Parse `X,Y` (pixels) for `option`, or refuse with a clear message."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise HairfitError(f"{option} takes X,Y in pixels (for example 120,40), got {text!r}")
    return x, y


@app.command()
def export(
    keyframes: str = typer.Argument(..., help="keyframe file (hairfit.keyframes/1 JSON)"),
    out: str = typer.Option(..., "--out", help="FILE.glb, or a folder with --format obj"),
    format: str = typer.Option("glb", "--format", help="glb (baked morph targets) or obj (one per keyframe)"),
    fps: float | None = typer.Option(None, "--fps", help="bake rate for glb (default: the file's fps)"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object on stdout"),
) -> None:
    """Export keyframes as glTF 2.0 (animation baked as morph targets) or as OBJ files."""
    from fit.export import export_glb, export_obj
    from fit.formats import load_keyframes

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
def bench(
    section: str = typer.Argument("all", help="model, raster, fit, preview or all"),
    json_file: str | None = typer.Option(None, "--json", help="also write the figures here"),
) -> None:
    """Measure the performance figures and print them as a table (medians, after compiling)."""
    from fit.bench import run_bench

    run_bench(section, json_file)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app, turning input errors into one line and exit code 2."""
    try:
        app(args=argv, standalone_mode=False)
    except (HairfitError, ValueError) as error:
        typer.echo(f"hairfit: error: {error}", err=True)
        return 2
    except typer.Abort:
        typer.echo("hairfit: aborted", err=True)
        return 130
    except KeyboardInterrupt:
        typer.echo("hairfit: interrupted; finished work was kept", err=True)
        return 130
    except Exception as error:  # click's usage errors carry their own exit code
        import click

        if isinstance(error, click.exceptions.ClickException):
            error.show()
            return error.exit_code
        if isinstance(error, click.exceptions.Exit):
            return error.exit_code
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
