"""Drawn whole hairstyles with lock-level truth, made in 2D without the 3D model (`hairstyle.md`).

Each frame is a head (face ellipse, eyes, neck) with a hair cap over the skull and 3–8
locks drawn far to near: back locks behind the face, then the cap, then side locks, bangs
and sometimes a lock laid across another (which then shows in two pieces). A lock is a
tapered stroke along a curved centreline that may split into 2–3 children near its tip.
Every shape is filled, shadowed (a darker band of the same hue, no ink) and outlined, so
a nearer outline cuts across a farther one as in a real drawing.

Styles: ``cel`` (fill, shadow band, line art; optionally JPEG), ``lineart`` (lines on white),
``lineart_alpha`` (lines only, in the alpha channel of an RGBA file) and ``sketch`` (light
grey, doubled, broken 1 px strokes). Options: near-black or pale hair, bold outlines (tips
narrower than the stroke end as solid ink strands), zoom so that hair leaves the frame.

Writes per frame ``<name>.png|.jpg``, ``<name>_labels.png`` (0 = not hair, else the region's
label; the boundary between two regions on the centre of the nearer one's outline) and
``<name>.json`` (regions with kind, depth (0 = back), children, root, tips, whether every
tip is visible; the face click). Run ``python data/hairstyles/make_hairstyles.py`` to
rebuild the shipped sample set; ``make_frame(seed, style, ...)`` makes one in memory.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import cv2
import numpy as np

SS = 4  # supersampling of the drawing and of the truth
STYLES = ("cel", "lineart", "lineart_alpha", "sketch")


def _bezier(p0, p1, p2, n=40):
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t**2 * p2


def _tapered(centre: np.ndarray, w0: float, w1: float, power: float = 1.0) -> np.ndarray:
    """Polygon of a stroke along `centre` whose half-width goes from w0 to w1."""
    d = np.gradient(centre, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1)
    t = np.linspace(0.0, 1.0, len(centre))[:, None]
    w = w0 + (w1 - w0) * t**power
    left = centre + nrm * w
    right = centre - nrm * w
    return np.concatenate([left, right[::-1]], axis=0)


def _fill(mask: np.ndarray, poly: np.ndarray) -> None:
    pts = np.round(poly * SS * 16).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=4)


def _lock_shape(rng, root, direction, length, width, children, size):
    """Mask (supersampled) of one lock, its tips, and its centreline."""
    mask = np.zeros((size * SS, size * SS), np.uint8)
    d = direction / np.linalg.norm(direction)
    bend = rng.uniform(-0.45, 0.45) * length
    nrm = np.array([-d[1], d[0]])
    fork_t = rng.uniform(0.55, 0.75) if children > 1 else 1.0
    p2 = root + d * length + nrm * bend * 0.4
    p1 = root + d * length * 0.5 + nrm * bend
    trunk = _bezier(root, p1, p2, 60)
    k = max(1, int(round(fork_t * (len(trunk) - 1))))
    tips = []
    if children == 1:
        poly = _tapered(trunk, width, rng.uniform(0.0, 0.6), rng.uniform(0.8, 1.6))
        _fill(mask, poly)
        tips.append(trunk[-1])
    else:
        stem = trunk[: k + 1]
        wf = width * (1.0 - 0.35 * fork_t)
        _fill(mask, _tapered(stem, width, wf))
        base = stem[-1]
        tang = stem[-1] - stem[-2]
        tang /= np.linalg.norm(tang)
        rest = length * (1.0 - fork_t) * rng.uniform(1.0, 1.5)
        spread = rng.uniform(0.35, 0.7)
        for i in range(children):
            a = (i - (children - 1) / 2) * spread + rng.uniform(-0.1, 0.1)
            c, s = np.cos(a), np.sin(a)
            dd = np.array([c * tang[0] - s * tang[1], s * tang[0] + c * tang[1]])
            off = np.array([-tang[1], tang[0]]) * (i - (children - 1) / 2) * wf * 0.9
            end = base + off + dd * rest * rng.uniform(0.8, 1.2)
            mid = base + off * 0.6 + (tang * 0.6 + dd * 0.4) * rest * 0.5
            ch = _bezier(base + off * 0.5, mid, end, 30)
            _fill(mask, _tapered(ch, wf / children * 1.1, 0.0, rng.uniform(0.8, 1.4)))
            tips.append(end)
    return mask.astype(bool), np.array(tips), trunk


def _outline(canvas, mask, colour, width, rng, style, alpha=None):
    """Draw the outline of `mask` (supersampled) onto canvas (and alpha)."""
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    th = max(1, int(round(width * SS)))
    S0, S1 = mask.shape
    for c in cs:
        pts = c.reshape(-1, 2)
        if len(pts) < 3:
            continue
        # The frame border is not a line: no stroke where the shape runs off the canvas.
        on_edge = (
            (pts[:, 0] <= 0) | (pts[:, 1] <= 0) | (pts[:, 0] >= S1 - 1) | (pts[:, 1] >= S0 - 1)
        )
        passes = 2 if style == "sketch" else 1
        n = len(pts)
        for _pass in range(passes):
            keep = ~on_edge
            q = pts.astype(float)
            if style == "sketch":
                jit = rng.normal(0, 0.5 * SS, 2)
                wob = np.cumsum(rng.normal(0, 0.08 * SS, (n, 2)), axis=0)
                wob -= np.linspace(0, 1, n)[:, None] * wob[-1]
                q = pts + jit + np.clip(wob, -1.2 * SS, 1.2 * SS)
                keep = keep.copy()
                i = int(rng.integers(0, 60 * SS))
                while i < n:
                    g = int(rng.uniform(1.5, 3.5) * SS)
                    keep[i : i + g] = False
                    i += g + int(rng.uniform(25, 90) * SS)
            if keep.all():
                segs = [np.append(np.arange(n), 0)]
            else:
                start = int(np.argmin(keep))  # begin at a gap so no run wraps around
                order = np.roll(np.arange(n), -start)
                kk = keep[order]
                segs = [sg for sg in np.split(order, np.nonzero(~kk)[0]) if len(sg)]
                segs = [sg[keep[sg]] for sg in segs]
            for sg in segs:
                if len(sg) > 1:
                    poly = np.round(q[sg]).astype(np.int32).reshape(-1, 1, 2)
                    cv2.polylines(canvas, [poly], False, colour, th, cv2.LINE_8)
                    if alpha is not None:
                        cv2.polylines(alpha, [poly], False, 255, th, cv2.LINE_8)


def _hair_colours(rng, hair):
    if hair == "black":
        fill = np.array([rng.uniform(30, 50), rng.uniform(28, 45), rng.uniform(35, 60)])
    elif hair == "pale":
        fill = np.array([rng.uniform(245, 253), rng.uniform(238, 248), rng.uniform(205, 232)])
    else:
        hsv = np.uint8([[[rng.integers(0, 180), rng.integers(90, 230), rng.integers(120, 240)]]])
        fill = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(float)
    shadow = fill * rng.uniform(0.68, 0.82)
    return fill, shadow


def make_frame(
    seed: int,
    style: str = "cel",
    size: int = 384,
    hair: str | None = None,
    bold: bool | None = None,
    zoom: float | None = None,
):
    """One drawn hairstyle: (image array RGB or RGBA uint8, labels uint8, truth dict)."""
    if style not in STYLES:
        raise ValueError(f"style must be one of {STYLES}, got {style!r}")
    rng = np.random.default_rng(seed)
    if hair is None:
        hair = (
            rng.choice(["normal", "normal", "normal", "black", "pale"])
            if style == "cel"
            else "normal"
        )
    if bold is None:
        bold = bool(rng.random() < 0.3) and style != "sketch"
    if zoom is None:
        zoom = rng.uniform(1.0, 1.5) if rng.random() < 0.4 else rng.uniform(0.75, 1.0)
    S = size * SS
    paper = np.array([255.0, 255.0, 255.0])
    if style == "cel" and rng.random() < 0.3:
        paper = np.array(rng.uniform(200, 250, 3))
    canvas = np.empty((S, S, 3), np.uint8)
    canvas[:] = paper.astype(np.uint8)
    alpha = np.zeros((S, S), np.uint8) if style == "lineart_alpha" else None
    labels = np.zeros((S, S), np.uint16)
    fill, shadow = _hair_colours(rng, hair)
    skin = np.array([rng.uniform(235, 255), rng.uniform(195, 225), rng.uniform(170, 200)])
    if style == "sketch":
        ink = np.full(3, rng.uniform(110, 175))
        lw = 1.0
    else:
        g = rng.uniform(0, 30) if hair != "black" else rng.uniform(0, 12)
        ink = np.array([g, g * 0.9, g * 1.1])
        lw = rng.uniform(2.6, 3.4) if bold else rng.uniform(1.2, 2.2)
    coloured = style == "cel"

    cx = size * rng.uniform(0.4, 0.6)
    cy = size * rng.uniform(0.42, 0.56)
    rx = size * rng.uniform(0.15, 0.21) * zoom
    ry = rx * rng.uniform(1.1, 1.3)
    head_c = np.array([cx, cy])

    def paint(mask, colour, label, shade=None, shade_shift=None):
        canvas[mask] = (colour if coloured else paper).astype(np.uint8)
        if alpha is not None:
            alpha[mask] = 0  # an opaque fill hides the lines behind it
        if coloured and shade is not None:
            m8 = mask.astype(np.uint8)
            sh = np.roll(m8, shade_shift, axis=(0, 1))
            band = mask & ~sh.astype(bool)
            canvas[band] = shade.astype(np.uint8)
        labels[mask] = label
        _outline(canvas, mask, tuple(int(v) for v in ink), lw, rng, style, alpha)

    regions = []  # in drawing order: dicts with mask, kind, tips, root, children

    def add_lock(kind, root, direction, length, width, children):
        m, tips, trunk = _lock_shape(rng, root, direction, length, width, children, size)
        lab = len(regions) + 1
        shift = (int(rng.uniform(-6, 6) * SS), int(rng.uniform(3, 8) * SS * rng.choice([-1, 1])))
        paint(m, fill, lab, shadow, shift)
        regions.append(
            {"label": lab, "kind": kind, "tips": tips, "root": root, "children": children}
        )

    n_locks = int(rng.integers(3, 9))
    # Back locks hang from the sides of the head behind the face.
    n_back = int(rng.integers(0, 3))
    for _ in range(n_back):
        side = rng.choice([-1, 1])
        ang = rng.uniform(0.1, 0.9)
        root = head_c + np.array([side * rx * np.cos(ang) * 0.9, -ry * np.sin(ang) * 0.5])
        direction = np.array([side * rng.uniform(0.1, 0.6), 1.0])
        add_lock(
            "lock",
            root,
            direction,
            ry * rng.uniform(1.6, 2.6),
            rx * rng.uniform(0.3, 0.5),
            int(rng.choice([1, 1, 2, 3])),
        )
    # Face, neck, eyes: not hair (label 0), but they occlude the back locks.
    neck = np.zeros((S, S), np.uint8)
    nw = rx * rng.uniform(0.35, 0.5)
    _fill(
        neck,
        np.array(
            [[cx - nw, cy], [cx + nw, cy], [cx + nw * 1.1, size * 1.2], [cx - nw * 1.1, size * 1.2]]
        ),
    )
    face = np.zeros((S, S), np.uint8)
    cv2.ellipse(face, (int(cx * SS), int(cy * SS)), (int(rx * SS), int(ry * SS)), 0, 0, 360, 1, -1)
    for m in (neck, face):
        m = m.astype(bool)
        canvas[m] = (skin if coloured else paper).astype(np.uint8)
        if alpha is not None:
            alpha[m] = 0
        labels[m] = 0
        _outline(canvas, m, tuple(int(v) for v in ink), lw, rng, style, alpha)
    for sx in (-1, 1):
        eye = np.zeros((S, S), np.uint8)
        ex, ey = cx + sx * rx * 0.42, cy + ry * 0.15
        cv2.ellipse(
            eye,
            (int(ex * SS), int(ey * SS)),
            (int(rx * 0.16 * SS), int(ry * 0.12 * SS)),
            0,
            0,
            360,
            1,
            -1,
        )
        e = eye.astype(bool)
        canvas[e] = (np.array([250, 250, 250]) if coloured else paper).astype(np.uint8)
        if alpha is not None:
            alpha[e] = 0
        _outline(canvas, e, tuple(int(v) for v in ink), lw * 0.8, rng, style, alpha)
        pupil = cv2.erode(eye, np.ones((3 * SS, 3 * SS), np.uint8)).astype(bool)
        canvas[pupil] = (40, 30, 30) if coloured else tuple(int(v) for v in ink)
        if alpha is not None:
            alpha[pupil] = 255
    # Cap: the skull's hair, over the top of the face, its lower edge across the forehead.
    top = np.linspace(np.pi, 2 * np.pi, 30)
    vol = rng.uniform(1.08, 1.25)
    arc = np.stack(
        [cx + rx * vol * np.cos(top), cy + ry * vol * np.sin(top) * rng.uniform(0.95, 1.1)], 1
    )
    fringe_y = cy - ry * rng.uniform(0.15, 0.45)
    side_y = cy + ry * rng.uniform(-0.1, 0.3)
    edge = np.stack(
        [
            np.linspace(cx + rx * vol, cx - rx * vol, 9),
            np.concatenate([[side_y], fringe_y + rng.uniform(-0.08, 0.08, 7) * ry, [side_y]]),
        ],
        1,
    )
    cap = np.zeros((S, S), np.uint8)
    _fill(cap, np.concatenate([arc, edge], 0))
    lab = len(regions) + 1
    paint(
        cap.astype(bool),
        fill,
        lab,
        shadow,
        (int(-rng.uniform(3, 8) * SS), int(rng.uniform(-5, 5) * SS)),
    )
    regions.append(
        {
            "label": lab,
            "kind": "cap",
            "tips": np.zeros((0, 2)),
            "root": head_c - [0, ry],
            "children": 0,
        }
    )
    # Front locks: side locks from the temples, bangs from the fringe.
    n_front = max(1, n_locks - n_back)
    for _i in range(n_front):
        kind = rng.choice(["side", "bang", "bang"])
        if kind == "side":
            side = rng.choice([-1, 1])
            root = np.array(
                [cx + side * rx * rng.uniform(0.75, 1.05), side_y - ry * rng.uniform(0.2, 0.5)]
            )
            direction = np.array([side * rng.uniform(-0.1, 0.5), 1.0])
            length = ry * rng.uniform(1.0, 2.2)
            width = rx * rng.uniform(0.22, 0.4)
        else:
            u = rng.uniform(-0.8, 0.8)
            root = np.array([cx + u * rx, fringe_y - ry * rng.uniform(0.05, 0.2)])
            direction = np.array([u * rng.uniform(0.2, 0.9) + rng.uniform(-0.2, 0.2), 1.0])
            length = ry * rng.uniform(0.45, 0.75)
            width = rx * rng.uniform(0.16, 0.3)
        add_lock("lock", root, direction, length, width, int(rng.choice([1, 1, 2, 2, 3])))
    # Sometimes a lock laid across a back or side lock, cutting it in two.
    if rng.random() < 0.5 and len(regions) > 2:
        side = rng.choice([-1, 1])
        root = np.array([cx + side * rx * 0.6, cy - ry * 0.75])
        direction = np.array([side * 1.0, rng.uniform(0.8, 1.6)])
        add_lock("lock", root, direction, ry * rng.uniform(1.4, 2.0), rx * rng.uniform(0.2, 0.3), 1)

    # Down to frame resolution.
    img = cv2.resize(canvas, (size, size), interpolation=cv2.INTER_AREA)
    lab1 = labels[SS // 2 :: SS, SS // 2 :: SS]
    if style == "lineart_alpha":
        a1 = cv2.resize(alpha, (size, size), interpolation=cv2.INTER_AREA)
        rgb = np.zeros((size, size, 3), np.uint8)
        rgb[:] = ink.astype(np.uint8)
        img = np.dstack([rgb, a1])
    elif style == "sketch":
        noise = np.random.default_rng(seed + 1).normal(0, 2.0, img.shape)
        img = np.clip(img + noise, 0, 255).astype(np.uint8)
    # Drop what is barely visible; renumber 1..n in drawing (depth) order.
    areas = np.bincount(lab1.ravel(), minlength=len(regions) + 1)
    out_regions, remap = [], np.zeros(len(regions) + 1, np.uint16)
    for r in regions:
        if areas[r["label"]] < 40:
            continue
        new = len(out_regions) + 1
        remap[r["label"]] = new
        tips = r["tips"]
        vis = (
            all(
                0 <= t[0] < size
                and 0 <= t[1] < size
                and lab1[int(t[1]), int(t[0])] == r["label"]
                or (0 <= t[0] < size and 0 <= t[1] < size and _near_label(lab1, t, r["label"]))
                for t in tips
            )
            and len(tips) > 0
        )
        out_regions.append(
            {
                "label": new,
                "kind": "cap" if r["kind"] == "cap" else "lock",
                "depth": new - 1,
                "children": int(r["children"]),
                "tips": [[round(float(x), 2), round(float(y), 2)] for x, y in tips],
                "root": [round(float(r["root"][0]), 2), round(float(r["root"][1]), 2)],
                "tips_visible": bool(vis),
                "area": int(areas[r["label"]]),
            }
        )
    lab1 = remap[lab1].astype(np.uint8)
    face_xy = [round(float(cx), 1), round(float(cy + ry * 0.45), 1)]
    truth = {
        "format": "hairfit.hairstyle-truth/1",
        "seed": int(seed),
        "style": style,
        "hair": str(hair),
        "bold": bool(bold),
        "zoom": round(float(zoom), 3),
        "size": size,
        "face": face_xy,
        "regions": out_regions,
    }
    return img, lab1, truth


def _near_label(lab, t, label, r=3):
    x, y = int(t[0]), int(t[1])
    win = lab[max(0, y - r) : y + r + 1, max(0, x - r) : x + r + 1]
    return bool((win == label).any())


def write_frame(folder: Path, name: str, img, labels, truth, jpeg: int | None = None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    if img.shape[2] == 4:
        bgr = cv2.cvtColor(img, cv2.COLOR_RGBA2BGRA)
    else:
        bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if jpeg:
        fname = f"{name}.jpg"
        cv2.imwrite(str(folder / fname), bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg)])
    else:
        fname = f"{name}.png"
        cv2.imwrite(str(folder / fname), bgr, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    cv2.imwrite(str(folder / f"{name}_labels.png"), labels)
    truth = dict(truth, file=fname, labels=f"{name}_labels.png", jpeg_quality=jpeg)
    tmp = folder / f".{name}.json.tmp"
    tmp.write_text(json.dumps(truth, indent=1))
    os.replace(tmp, folder / f"{name}.json")


# The shipped sample set: (name, seed, style, options). Held-out checks use other seeds.
SAMPLES = [
    ("cel_000", 1000, "cel", {}),
    ("cel_001", 1001, "cel", {"hair": "black"}),
    ("cel_002", 1002, "cel", {"hair": "pale"}),
    ("cel_003", 1003, "cel", {"bold": True, "jpeg": 85}),
    ("cel_004", 1004, "cel", {"zoom": 1.45, "jpeg": 90}),
    ("lineart_000", 2000, "lineart", {}),
    ("lineart_001", 2001, "lineart", {"bold": True}),
    ("lineart_002", 2002, "lineart", {"zoom": 1.4}),
    ("lineart_alpha_000", 3000, "lineart_alpha", {}),
    ("lineart_alpha_001", 3001, "lineart_alpha", {}),
    ("sketch_000", 4000, "sketch", {}),
    ("sketch_001", 4001, "sketch", {}),
    ("sketch_002", 4002, "sketch", {"zoom": 1.3}),
]


def make_sample(seed, style, options, size=384):
    opts = dict(options)
    jpeg = opts.pop("jpeg", None)
    img, labels, truth = make_frame(seed, style, size=size, **opts)
    return img, labels, truth, jpeg


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).parent))
    ap.add_argument("--size", type=int, default=384)
    args = ap.parse_args(argv)
    out = Path(args.out)
    for name, seed, style, options in SAMPLES:
        img, labels, truth, jpeg = make_sample(seed, style, options, args.size)
        write_frame(out, name, img, labels, truth, jpeg)
        print(name, len(truth["regions"]), "regions")


if __name__ == "__main__":
    main()
