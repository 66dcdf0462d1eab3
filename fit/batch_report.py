"""What `hairfit batch` writes besides the keyframes: each cut's sheet, the report, its page."""

from __future__ import annotations

import html
import urllib.parse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fit.io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text

SHEET = "sheet.png"
SHEET_ROW_PX = 256
"""Rows of a cut's sheet taller than this are scaled down to it (the page stays small)."""


def _sheet_row(sheet: np.ndarray) -> np.ndarray:
    """One frame's row of a sheet: at most `SHEET_ROW_PX` tall, a white gap under it."""
    import cv2

    if sheet.shape[0] > SHEET_ROW_PX:
        scale = SHEET_ROW_PX / sheet.shape[0]
        size = (round(sheet.shape[1] * scale), SHEET_ROW_PX)
        sheet = cv2.resize(sheet, size, interpolation=cv2.INTER_AREA)
    return np.pad(sheet, ((0, 4), (0, 0), (0, 0)), constant_values=255)


def hairstyle_sheet(keyframes, frames: Sequence[Path], out: Path) -> None:
    """Write `out`: one row per frame, the drawing | every bundle in its own colour from the
    drawing's view | from the side (`fit.solving.hairstyle.lock_colour_sheet`)."""
    from fit.extraction.frame import load_frame
    from fit.rendering.preview import png_bytes
    from fit.solving.hairstyle import lock_colour_sheet

    rows = [
        _sheet_row(lock_colour_sheet(keyframes, load_frame(str(path)).rgb, frame=time_k))
        for time_k, path in zip(keyframes.frames, frames, strict=True)
    ]
    atomic_write_bytes(out, png_bytes(np.concatenate(rows, axis=0)))


def lock_sheet(keyframes, frames: Sequence[Path], seeds, rows: list[dict], out: Path) -> list[dict]:
    """Write `out`: one row per frame, the drawing | the fit | its contour over the drawing
    (`fit.rendering.preview.overlay_sheet`). Returns the frames' report rows, each frame
    that lacks one (stopped between its keyframe and its report) scored here: the fit's
    silhouette against the frame's extracted lock."""
    from fit.extraction.lock import extract_lock
    from fit.io.keyframes import Camera
    from fit.rendering.preview import keyframe_meshes, load_drawn, overlay_sheet, png_bytes
    from fit.rendering.toon import ToonRenderer
    from fit.scoring import iou

    camera = Camera.from_any(keyframes.camera)
    renderer = ToonRenderer()
    sheets, rows = [], list(rows)
    try:
        for k, (time_k, path) in enumerate(zip(keyframes.frames, frames, strict=True)):
            meshes = keyframe_meshes(keyframes, time_k)
            mask = renderer.silhouette(meshes, camera)
            drawn = load_drawn(path, camera.image_size)
            sheet = overlay_sheet(drawn, renderer.render(meshes, camera), mask)
            if k >= len(rows):
                lock = extract_lock(str(path), seed=seeds[k]).mask
                rows.append({"frame": str(path), "keyframe": float(k), "iou": iou(mask, lock)})
            sheets.append(_sheet_row(sheet))
    finally:
        renderer.release()
    atomic_write_bytes(out, png_bytes(np.concatenate(sheets, axis=0)))
    return rows


def write_report(out_dir: Path, cuts: Sequence[Path], rows: dict, seconds: float) -> dict:
    """Write `report.json` and `index.html` (atomically) of the rows so far; the report."""
    ordered = [rows[c.name].as_dict() for c in cuts if c.name in rows]
    report = {
        "out": str(out_dir),
        "cuts": ordered,
        **{s: sum(r["status"] == s for r in ordered) for s in ("ok", "failed", "skipped")},
        "pending": len(cuts) - len(ordered),
        "seconds": round(seconds, 2),
    }
    atomic_write_json(out_dir / "report.json", report)
    atomic_write_text(out_dir / "index.html", _index_html(out_dir, report))
    return report


def _index_html(out_dir: Path, report: dict) -> str:
    def num(v) -> str:
        return "–" if v is None else f"{v:.3f}"

    body = []
    for r in report["cuts"]:
        name = html.escape(r["name"])
        sheet = out_dir / r["name"] / SHEET
        img = (
            f"<img src='{html.escape(urllib.parse.quote(r['name']))}/{SHEET}' alt='{name}'>"
            if sheet.is_file()
            else ""
        )
        body.append(
            f"<tr class='{r['status']}'><td>{name}</td><td>{r['status']}</td><td>{r['frames']}</td>"
            f"<td>{num(r['iou_worst'])}</td><td>{num(r['iou_median'])}</td>"
            f"<td>{r['seconds']:.1f}</td><td>{html.escape(r['reason'])}</td><td>{img}</td></tr>"
        )
    summary = ", ".join(f"{report[s]} {s}" for s in ("ok", "failed", "skipped", "pending"))
    return (
        "<!doctype html><html><head><meta charset='utf-8'><title>hairfit batch</title><style>"
        "body{font-family:system-ui,sans-serif;margin:2em;color:#222}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:.25em .6em;"
        "text-align:left;vertical-align:top}th{background:#f3f3f3}tr.failed td{background:#fee}"
        "img{max-width:900px}</style></head><body><h1>hairfit batch</h1>"
        f"<p>{len(report['cuts'])} cut(s): {summary}; {report['seconds']:.0f} s. IoU: of a lock's "
        "fit per frame; of a whole hairstyle, its locks' median per frame. Each sheet row: "
        "the drawn frame | the fit | its contour over the drawing (a lock), or the drawn "
        "frame | each bundle in its own colour | the same from the side (a hairstyle).</p>"
        "<table><tr>"
        "<th>cut</th><th>status</th><th>frames</th><th>IoU worst</th><th>IoU median</th>"
        "<th>seconds</th><th>reason</th><th>sheet</th></tr>" + "".join(body) + "</table>"
        "</body></html>\n"
    )
