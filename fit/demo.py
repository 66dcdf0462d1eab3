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

from fit.errors import HairfitError
from fit.extras import require
from fit.io.atomic import atomic_write_bytes, atomic_write_text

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
        from fit.rendering.preview import png_bytes

        atomic_write_bytes(self.out / name, png_bytes(image))
        return name


def _label(image: np.ndarray, text: str) -> np.ndarray:
    import cv2

    out = image.copy()
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (40, 40, 40), 1, cv2.LINE_AA)
    return out


def thesis_gallery(report: Report) -> None:
    """Step 1: every thesis configuration rendered front and side, and exported."""
    from fit.io.export import export_glb, export_obj
    from fit.io.keyframes import Camera, load_keyframes
    from fit.rendering.preview import keyframe_meshes, over_background
    from fit.rendering.toon import ToonRenderer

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
        camera = Camera.from_any(kf.camera)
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
    from fit.extraction.frame import load_frame
    from fit.extraction.lock import extract_lock
    from fit.extraction.target import draw_target
    from fit.io.masks import read_mask
    from fit.scoring import iou

    manifest = json.loads((DATA / "synthetic" / "manifest.json").read_text())
    tiles, ious = [], []
    for entry in manifest["frames"][:12]:
        frame = load_frame(DATA / "synthetic" / entry["file"])
        target = extract_lock(frame, seed=tuple(entry["seed_xy"]))
        truth = read_mask(DATA / "synthetic" / entry["mask"])
        ious.append(iou(target.mask, truth))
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


def _fit_set(
    report: Report, name: str, frames: list[Path], masks: list[Path], children: int, seeds
) -> dict:
    """Extract (by seed), fit, preview, export and score one set of frames into `OUT/name*`."""
    from fit.extraction.frame import load_frame
    from fit.extraction.lock import extract_lock
    from fit.io.export import export_glb
    from fit.io.masks import read_mask
    from fit.rendering.preview import preview, silhouettes
    from fit.scoring import mean_scores, score_masks
    from fit.solving.sequence import fit_sequence

    targets = [
        extract_lock(load_frame(f), seed=tuple(s)) for f, s in zip(frames, seeds, strict=True)
    ]
    keyframes_path = report.out / f"{name}.json"
    kf, reports = fit_sequence(targets, [str(f) for f in frames], keyframes_path, children=children)
    overlay = preview(
        keyframes_path,
        frames=[str(f) for f in frames],
        out=report.out / f"{name}_overlay",
        mode="overlay",
    )
    gif = preview(keyframes_path, out=report.out / f"{name}.gif")
    export_glb(kf, report.out / f"{name}.glb")
    scores = [
        score_masks(fitted, read_mask(m)) for fitted, m in zip(silhouettes(kf), masks, strict=True)
    ]
    return {
        "reports": reports,
        "scores": scores,
        "mean": mean_scores(scores),
        "overlay": overlay,
        "gif": gif,
    }


def _scores_table(rows: list[tuple[str, object, object]]) -> str:
    head = "<tr><th>frame</th><th>IoU vs drawn mask</th><th>boundary F (2 px)</th><th>chamfer px</th><th>Hausdorff95 px</th><th>fit IoU</th><th>iterations</th><th>seconds</th></tr>"
    body = "".join(
        f"<tr><td>{html.escape(label)}</td><td>{s.iou:.3f}</td><td>{s.boundary_f:.3f}</td>"
        f"<td>{s.chamfer_px:.2f}</td><td>{s.hausdorff95_px:.2f}</td><td>{r.iou:.3f}</td>"
        f"<td>{r.iterations}</td><td>{r.seconds:.1f}</td></tr>"
        for label, s, r in rows
    )
    return f"<table>{head}{body}</table>"


def _sheets(result: dict, out: Path) -> str:
    """The overlay sheets of one fitted set as <img> tags (paths relative to `out`)."""
    folder = Path(result["overlay"]["out"])
    return "".join(f"<img src='{folder.name}/{p.name}'>" for p in sorted(folder.glob("*.png")))


def fit_sequence_step(report: Report) -> None:
    """Step 3a: the shipped sequence, extracted by seed and fitted frame by frame."""
    folder = DATA / "sequences" / "swing_a"
    manifest = json.loads((folder / "manifest.json").read_text())
    entries = manifest["frames"]
    frames = [folder / e["file"] for e in entries]
    result = _fit_set(
        report,
        "sequence",
        frames,
        [folder / e["mask"] for e in entries],
        entries[0]["k_topology"],
        [e["seed_xy"] for e in entries],
    )
    rows = [
        (f.name, s, r) for f, s, r in zip(frames, result["scores"], result["reports"], strict=True)
    ]
    mean = result["mean"]
    report.add(
        "A sequence: a lock swings, splits and closes (data/sequences/swing_a)",
        f"<p>Each frame's lock extracted from its seed pixel, fitted warm-started from the previous frame "
        f"(q = {entries[0]['k_topology']}), written to <a href='sequence.json'>sequence.json</a>; "
        f"<a href='sequence.glb'>sequence.glb</a> plays it in Blender. Mean IoU against the drawn masks "
        f"{mean['iou']:.3f}.</p><img src='sequence.gif'>"
        + _scores_table(rows)
        + "<p>Drawn frame | fit | the fit's contour over the drawing:</p>"
        + _sheets(result, report.out),
    )
    report.figures["sequence_iou_mean"] = mean["iou"]
    report.figures["sequence_iou_min"] = float(min(s.iou for s in result["scores"]))


def fit_frames_step(report: Report) -> None:
    """Step 3b: single drawn frames of the synthetic set (three children, one compile)."""
    manifest = json.loads((DATA / "synthetic" / "manifest.json").read_text())
    entries = [e for e in manifest["frames"] if e["k"] == 3][:3]
    rows, sheets = [], []
    for e in entries:
        name = Path(e["file"]).stem
        result = _fit_set(
            report,
            name,
            [DATA / "synthetic" / e["file"]],
            [DATA / "synthetic" / e["mask"]],
            3,
            [e["seed_xy"]],
        )
        rows.append((e["file"], result["scores"][0], result["reports"][0]))
        sheets.append(_sheets(result, report.out))
    report.add(
        "Single drawn frames (data/synthetic, three children)",
        _scores_table(rows) + "".join(sheets),
    )
    report.figures["frames_iou_mean"] = float(np.mean([s.iou for _, s, _ in rows]))


def fit_real_step(report: Report) -> None:
    """Step 3c: a real drawing's two key frames (line art only), downscaled to 256 px."""
    import cv2

    from fit.extraction.frame import load_frame
    from fit.io.masks import read_mask
    from fit.rendering.preview import png_bytes

    manifest = json.loads((DATA / "real" / "manifest.json").read_text())
    entries = [e for e in manifest["frames"] if e["file"].startswith("jostc-ponytail")]
    small = report.out / "real_input"
    small.mkdir(exist_ok=True)
    frames, masks, seeds = [], [], []
    for e in entries:
        frame = load_frame(DATA / "real" / e["file"])
        h, w = frame.rgb.shape[:2]
        scale = 256 / max(h, w)
        size = (round(w * scale), round(h * scale))
        # Padded to 256² (white, as the paper): the fit then reuses the compiled solver of
        # the synthetic frames instead of compiling one for another frame size.
        pad = ((0, 256 - size[1]), (0, 256 - size[0]))
        rgb = cv2.resize(frame.rgb, size, interpolation=cv2.INTER_AREA)
        rgb = np.pad(rgb, pad + ((0, 0),), constant_values=255)
        mask = cv2.resize(
            read_mask(DATA / "real" / e["mask"]).astype(np.uint8) * 255,
            size,
            interpolation=cv2.INTER_AREA,
        )
        mask = np.pad(mask, pad)
        atomic_write_bytes(small / e["file"], png_bytes(rgb))
        atomic_write_bytes(
            small / e["mask"], png_bytes(np.where(mask >= 128, 255, 0).astype(np.uint8))
        )
        frames.append(small / e["file"])
        masks.append(small / e["mask"])
        seeds.append([v * scale for v in e["seed_xy"]])
    result = _fit_set(report, "real", frames, masks, 3, seeds)
    rows = [
        (f.name, s, r) for f, s, r in zip(frames, result["scores"], result["reports"], strict=True)
    ]
    report.add(
        "A real drawing: the side ponytail's two key frames (data/real, line art only)",
        _scores_table(rows) + _sheets(result, report.out),
    )
    report.figures["real_iou_mean"] = result["mean"]["iou"]


def loss_plot_step(report: Report) -> None:
    """Step 3d: the loss per iteration of one frame's first stage (needs `[plots]`)."""
    try:
        matplotlib = require("matplotlib", "plots", "the loss plot")
    except HairfitError as missing:
        report.add("Loss per iteration", f"<p>Skipped: {html.escape(str(missing))}</p>")
        return

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fit.extraction.frame import load_frame
    from fit.extraction.lock import extract_lock
    from fit.solving.history import loss_history
    from fit.solving.init import frame_camera

    folder = DATA / "sequences" / "swing_a"
    entry = json.loads((folder / "manifest.json").read_text())["frames"][3]
    target = extract_lock(load_frame(folder / entry["file"]), seed=tuple(entry["seed_xy"]))
    losses = loss_history(target, frame_camera(target.image_size, target.root), entry["k_topology"])
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=100)
    ax.semilogy(np.arange(len(losses)), losses)
    ax.set_xlabel("BFGS iteration (first stage: 128², σ = 0.5 px²)")
    ax.set_ylabel("loss")
    ax.set_title(f"{folder.name}/{entry['file']}: loss per iteration")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(report.out / "loss.png")
    plt.close(fig)
    report.add(
        "Convergence",
        f"<p>Loss per iteration, from the first guess ({losses[0]:.4f} → {losses[-1]:.4f} in {len(losses) - 1} iterations).</p><img src='loss.png'>",
    )


SEGMENT_STYLES = ("cel", "lineart", "lineart_alpha", "sketch")
"""The shipped hairstyle styles the demo segments (one frame each)."""
SEGMENT_REAL = None
"""The real drawings with lock labels it segments (None: all of `data/real/*_locks.json`)."""


def segmentation_step(report: Report) -> None:
    """Step 4: whole drawn hairstyles split into locks (shipped samples, real drawings)."""
    import cv2

    from fit.extraction.frame import load_frame
    from fit.extraction.segment import draw_overlay, segment_hairstyle
    from fit.extraction.segment_metrics import rasterise_locks, score

    cases = []
    for style in SEGMENT_STYLES:
        truth = sorted((DATA / "hairstyles").glob(f"{style}_0*.json"))[:1]
        cases += [(t, "shipped") for t in truth]
    real = sorted((DATA / "real").glob("*_locks.json"))
    cases += [(t, "real") for t in real if SEGMENT_REAL is None or t.name in SEGMENT_REAL]
    tiles, rows = [], []
    for truth_path, kind in cases:
        meta = json.loads(truth_path.read_text())
        image = truth_path.parent / (meta["file"] if kind == "shipped" else meta["image"])
        if kind == "shipped":
            labels = cv2.imread(str(truth_path.parent / meta["labels"]), cv2.IMREAD_UNCHANGED)
            regions = meta["regions"]
        else:
            labels, regions, _ = rasterise_locks(truth_path)
        frame = load_frame(image)
        face = tuple(meta["face"]) if meta.get("face") else None
        hairstyle = segment_hairstyle(frame, face=face)
        scores = score(labels, regions, hairstyle.labels, hairstyle.to_json()["regions"])
        rows.append((image.name, len(hairstyle.regions), scores))
        picture = draw_overlay(frame.rgb, hairstyle)
        side = 320
        h, w = picture.shape[:2]
        k = side / max(h, w)
        small = cv2.resize(picture, (round(w * k), round(h * k)), interpolation=cv2.INTER_AREA)
        tile = np.full((side, side, 3), 255, np.uint8)
        tile[: small.shape[0], : small.shape[1]] = small
        tiles.append(_label(tile, image.name[:40]))
    while len(tiles) % 4:
        tiles.append(np.full_like(tiles[0], 255))
    grid = np.concatenate(
        [np.concatenate(tiles[i : i + 4], axis=1) for i in range(0, len(tiles), 4)], axis=0
    )
    name = report.write_png("segmentation.png", grid)
    table = "<tr><th>frame</th><th>regions</th><th>lock IoU median</th><th>hair IoU</th><th>depth right</th></tr>"
    table += "".join(
        f"<tr><td>{html.escape(n)}</td><td>{count}</td><td>{sc['median_iou']:.3f}</td>"
        f"<td>{sc['hair_iou']:.3f}</td><td>{sc['depth_right']}/{sc['depth_pairs']}</td></tr>"
        for n, count, sc in rows
    )
    report.add(
        "Whole hairstyles split into locks",
        "<p>Each region in its own colour, its depth number at its root (0 farthest back; "
        "c: the cap), tips as dots; scored against the generator's truth or the hand-placed "
        f"lock polygons of the real drawings.</p><table>{table}</table><img src='{name}'>",
    )
    report.figures["segment_lock_iou_median"] = float(
        np.median([sc["median_iou"] for _, _, sc in rows])
    )


def hairstyle_step(report: Report) -> None:
    """Step 5: one drawn hairstyle fitted whole on a head: front, side and turning round."""
    from fit.extraction.frame import load_frame
    from fit.io.export import export_glb
    from fit.rendering.preview import preview
    from fit.solving.hairstyle import fit_hairstyle, lock_colour_sheet

    truth = json.loads((DATA / "hairstyles" / "cel_001.json").read_text())
    image = DATA / "hairstyles" / truth["file"]
    keyframes_path = report.out / "hairstyle.json"
    result = fit_hairstyle([image], face=tuple(truth["face"]), out=keyframes_path)
    sheet = report.write_png(
        "hairstyle_sheet.png", lock_colour_sheet(result.keyframes, load_frame(image).rgb)
    )
    gif = preview(keyframes_path, out=report.out / "hairstyle_turntable.gif", turntable=True)
    export_glb(result.keyframes, report.out / "hairstyle.glb")
    (frame,) = result.reports
    locks = [row for row in frame.as_dict()["locks"] if row.get("kind") == "lock"]
    report.add(
        "A whole hairstyle fitted on a head",
        f"<p>{html.escape(image.name)}: {len(locks)} locks, hair IoU {frame.hair_iou:.3f}, "
        f"{frame.seconds:.0f} s. The drawing, each bundle in its own colour from the "
        "drawing's view and from the side (the head ellipsoid outlined), and turning round. "
        f"<a href='hairstyle.glb'>hairstyle.glb</a>, <a href='hairstyle.json'>keyframes</a>.</p>"
        f"<img src='{sheet}'><img src='{Path(gif['out']).name}'>",
    )
    report.figures["hairstyle_hair_iou"] = frame.hair_iou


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
    seconds = {}
    for step in tqdm(steps, desc="demo", unit="step", disable=None):
        begin = time.perf_counter()
        step(report)
        seconds[step.__name__] = round(time.perf_counter() - begin, 1)
    report.figures["step_seconds"] = seconds
    report.figures["seconds"] = time.perf_counter() - start
    report.figures["index"] = str(write_index(report, report.figures["seconds"]))
    return report


DEFAULT_STEPS = [
    thesis_gallery,
    extraction_sheet,
    fit_sequence_step,
    fit_frames_step,
    fit_real_step,
    segmentation_step,
    hairstyle_step,
    loss_plot_step,
]
