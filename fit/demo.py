"""`hairfit demo`: the whole pipeline on the shipped samples, into a report folder.

Steps, each writing into `OUT/` and adding a section to `OUT/index.html`:

1. the thesis' figure configurations (`data/thesis/`): toon renders, OBJ and GLB exports;
2. extraction of the drawn locks (`data/synthetic/`, `data/real/`): a contact sheet;
3. fitting single frames, a sequence and a real drawing: keyframes, overlay sheets, a
   preview GIF, a GLB, scores and the loss per iteration.

The shipped samples are found next to the package (a source checkout) — `data/` is not
installed with the wheel, so the demo runs from the repository.
"""

from __future__ import annotations

import html
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fit._io import HairfitError, atomic_write_bytes, atomic_write_text

DATA = Path(__file__).resolve().parents[1] / "data"


@dataclass
class Report:
    """What the demo made: sections of (title, html) and the files it wrote."""

    out: Path
    sections: list[tuple[str, str]] = field(default_factory=list)
    figures: dict = field(default_factory=dict)

    def add(self, title: str, body: str) -> None:
        self.sections.append((title, body))

    def write_png(self, name: str, image: np.ndarray) -> str:
        from fit.preview import png_bytes

        atomic_write_bytes(self.out / name, png_bytes(image))
        return name


def _label(image: np.ndarray, text: str) -> np.ndarray:
    import cv2

    out = image.copy()
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (40, 40, 40), 1, cv2.LINE_AA)
    return out


def thesis_gallery(report: Report) -> None:
    """Step 1: every thesis configuration rendered front and side, and exported."""
    from fit._toon import PixelCamera, ToonRenderer
    from fit.export import export_glb, export_obj
    from fit.formats import load_keyframes
    from fit.preview import keyframe_meshes, over_background

    files = sorted((DATA / "thesis").glob("*.json"))
    if not files:
        raise HairfitError(
            f"{DATA / 'thesis'}: no thesis configurations found (run from a source checkout)"
        )
    renderer = ToonRenderer()
    tiles, rows = [], []
    for path in files:
        kf = load_keyframes(path)
        meshes = keyframe_meshes(kf, kf.frames[0])
        camera = PixelCamera.from_any(kf.camera)
        pivot = np.concatenate([m.vertices for m in meshes]).mean(axis=0)
        front = over_background(renderer.render(meshes, camera))
        side = over_background(renderer.render(meshes, camera.orbited(np.pi / 2, pivot)))
        tiles.append(_label(np.concatenate([front, side], axis=1), path.stem))
        export_obj(kf, report.out / "exports" / path.stem)
        export_glb(kf, report.out / "exports" / f"{path.stem}.glb")
        bundle = kf.bundles[0]
        key = bundle.keyframes[0]
        rows.append(
            f"<tr><td>{path.stem}</td><td>{bundle.topology.children}</td><td>{key.u:g}</td>"
            f"<td>{', '.join(f'{r:g}' for r in key.ratios)}</td><td>{np.degrees(key.beta):.0f}°</td>"
            f"<td><a href='exports/{path.stem}.glb'>glb</a> · <a href='exports/{path.stem}/frame_000.obj'>obj</a></td></tr>"
        )
    grid = [np.concatenate(tiles[i : i + 4], axis=1) for i in range(0, len(tiles), 4)]
    width = max(g.shape[1] for g in grid)
    grid = [np.pad(g, ((0, 0), (0, width - g.shape[1]), (0, 0)), constant_values=255) for g in grid]
    name = report.write_png("thesis_figures.png", np.concatenate(grid, axis=0))
    report.add(
        "The thesis' configurations (fig 3.1, 3.2)",
        f"<p>Front and side views, toon shading with outline.</p><img src='{name}'>"
        "<table><tr><th>configuration</th><th>q</th><th>u</th><th>ratios</th><th>β</th><th>export</th></tr>"
        + "".join(rows)
        + "</table>",
    )
    report.figures["thesis_configurations"] = len(files)


def extraction_sheet(report: Report) -> None:
    """Step 2: extract every shipped synthetic lock and the real drawings' locks."""
    from fit.extract import draw_target, extract_lock, load_frame, mask_iou, read_mask

    manifest = json.loads((DATA / "synthetic" / "manifest.json").read_text())
    tiles, ious = [], []
    for entry in manifest["frames"][:12]:
        frame = load_frame(DATA / "synthetic" / entry["file"])
        target = extract_lock(frame, seed=tuple(entry["seed_xy"]))
        truth = read_mask(DATA / "synthetic" / entry["mask"])
        ious.append(mask_iou(target.mask, truth))
        tiles.append(
            _label(draw_target(frame.rgb, target, entry), f"{entry['file']} IoU {ious[-1]:.3f}")
        )
    grid = np.concatenate(
        [np.concatenate(tiles[i : i + 6], axis=1) for i in range(0, len(tiles), 6)], axis=0
    )
    name = report.write_png("extraction.png", grid)
    report.add(
        "Extraction of drawn locks",
        f"<p>Mask (magenta), contour (green), skeleton (blue), tips (red), root (yellow); "
        f"ground truth as white crosses. IoU against the ground-truth masks: median "
        f"{np.median(ious):.3f}, min {np.min(ious):.3f} over {len(ious)} frames.</p><img src='{name}'>",
    )
    report.figures["extraction_iou_median"] = float(np.median(ious))


STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
table { border-collapse: collapse; margin: 0.5em 0; }
td, th { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }
th { background: #f3f3f3; }
h2 { border-bottom: 1px solid #ddd; padding-bottom: 0.2em; }
"""


def write_index(report: Report, seconds: float) -> Path:
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>hairfit demo</title>",
        f"<style>{STYLE}</style></head><body>",
        "<h1>hairfit demo</h1>",
        f"<p>The whole pipeline on the shipped samples, in {seconds:.0f} s.</p>",
    ]
    for title, body in report.sections:
        parts.append(f"<h2>{html.escape(title)}</h2>{body}")
    parts.append("</body></html>")
    return atomic_write_text(report.out / "index.html", "\n".join(parts))


def run_demo(out: str | Path, steps=None) -> Report:
    """Run the demo's steps into `out`; returns the report (figures for `--json`)."""
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    report = Report(out)
    steps = steps or DEFAULT_STEPS
    start = time.perf_counter()
    for step in tqdm(steps, desc="demo", unit="step", disable=None):
        step(report)
    report.figures["seconds"] = time.perf_counter() - start
    report.figures["index"] = str(write_index(report, report.figures["seconds"]))
    return report


DEFAULT_STEPS = [thesis_gallery, extraction_sheet]
