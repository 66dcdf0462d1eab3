"""Draw synthetic anime-style hair locks in 2D, with ground truth, for `fit/extract` tests.

Independent of the 3D model (`model/`), so that the fitter is never judged on its own
renders. Each frame: a lock hanging from a hair cap near the top (a Bezier centreline, a
tapering width, a split into k sub-locks that spread), flat fill with a shadow band and a
highlight, inner strands, a dark outline of varying width with occasional gaps, a
neighbouring lock of the same colour, a face-coloured shape behind, and some frames
re-encoded as JPEG. Styles vary: clean, sketchy, coloured and doubled lines, line art only,
pale blonde on white.

Ground truth (`manifest.json`): the lock's mask (its boundary on the centre of the
outline stroke, i.e. the drawn shape minus what is drawn over it), k, the split position
``u`` (fraction of the centreline length where the split starts, the model's ``u``: 1 =
unsplit), ratios, root (where the centreline leaves the hair cap's outline) and tips.

    python data/make_synthetic.py           # regenerates data/synthetic, data/sequences
    python data/make_synthetic.py --sheet   # and the contact sheet data/contact_sheet.png

Deterministic: every frame draws from its own seeded generator.
"""

from __future__ import annotations

import argparse
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
SIZE = 256
SS = 4  # supersampling factor for anti-aliasing
N_FRAMES = 24
SEQ_FRAMES = 8

HAIR = {
    "blonde": (238, 214, 150),
    "pale_blonde": (248, 238, 200),
    "brown": (150, 98, 62),
    "pink": (240, 150, 180),
    "blue": (110, 140, 210),
    "red": (205, 80, 60),
    "navy": (80, 88, 130),
    "silver": (205, 210, 220),
}
SKIN = (252, 222, 196)
BACKGROUNDS = [(255, 255, 255), (236, 242, 250), (250, 240, 228), (170, 190, 170), (95, 105, 125)]


@dataclass
class LockSpec:
    root: tuple[float, float]  # start of the centreline (hidden under the cap)
    bend: float  # lateral bend of the centreline (px at the far end)
    angle: float  # direction from straight down, radians
    length: float  # centreline length, px
    half_width: float  # at the root, px
    k: int = 1
    u: float = 1.0
    ratios: list[float] = field(default_factory=lambda: [1.0])
    spread: float = 0.0  # radians between neighbouring children


def bezier(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    t = t[:, None]
    return (
        (1 - t) ** 3 * p[0] + 3 * (1 - t) ** 2 * t * p[1] + 3 * (1 - t) * t**2 * p[2] + t**3 * p[3]
    )


def centreline(spec: LockSpec, n: int = 400) -> np.ndarray:
    """(n, 2) points of the lock's centreline (x, y), root first, arc-length-uniform."""
    down = np.array([math.sin(spec.angle), math.cos(spec.angle)])
    side = np.array([down[1], -down[0]])
    p0 = np.array(spec.root, float)
    L = spec.length
    ctrl = np.array(
        [
            p0,
            p0 + down * L / 3,
            p0 + down * 2 * L / 3 + side * spec.bend * 0.5,
            p0 + down * L + side * spec.bend,
        ]
    )
    dense = bezier(ctrl, np.linspace(0, 1, 4000))
    seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    target = np.linspace(0, s[-1], n)
    return np.stack([np.interp(target, s, dense[:, 0]), np.interp(target, s, dense[:, 1])], 1)


def _normals(line: np.ndarray) -> np.ndarray:
    d = np.gradient(line, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-12
    return np.stack([-d[:, 1], d[:, 0]], 1)


def _ribbon(line: np.ndarray, half: np.ndarray) -> np.ndarray:
    n = _normals(line)
    left = line + n * half[:, None]
    right = line - n * half[:, None]
    return np.concatenate([left, right[::-1]], 0)


def lock_pieces(spec: LockSpec) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """Polygons (x, y) of the lock's pieces (trunk, children), child centrelines, trunk line."""
    line = centreline(spec)
    s = np.linspace(0, 1, len(line))
    h0 = spec.half_width
    if spec.k == 1 or spec.u >= 1.0:
        taper = np.clip((1 - s) / 0.35, 0, 1) ** 0.7
        half = h0 * (1 - 0.45 * s) * taper
        return [_ribbon(line, half)], [line], line
    iu = int(round(spec.u * (len(line) - 1)))
    trunk = line[: iu + 1]
    trunk_half = h0 * (1 - 0.45 * s[: iu + 1])
    pieces = [_ribbon(trunk, trunk_half)]
    H = trunk_half[-1]
    normal = _normals(line)[iu]
    tangent = np.array([normal[1], -normal[0]])
    if tangent @ (line[-1] - line[iu]) < 0:
        tangent = -tangent
    edges = np.concatenate([[0], np.cumsum(spec.ratios)]) * 2 * H - H
    child_lines = []
    rest = (1 - spec.u) * spec.length
    for j in range(spec.k):
        off = 0.5 * (edges[j] + edges[j + 1])
        hb = 0.5 * (edges[j + 1] - edges[j])
        base = line[iu] + normal * off
        theta = (j - (spec.k - 1) / 2) * spec.spread
        # rotate the trunk tangent towards the child's side (normal points to +off)
        c, si = math.cos(theta), math.sin(theta)
        d = tangent * c + normal * si
        length = rest * (1.0 - 0.08 * abs(j - (spec.k - 1) / 2))
        t = np.linspace(0, 1, 120)
        # a slight curve back towards the trunk direction
        ctrl = np.array(
            [
                base - d * 2.0,
                base + d * length / 3,
                base + (d + tangent) / 2 * 2 * length / 3,
                base + (0.7 * d + 0.3 * tangent) * length,
            ]
        )
        cl = bezier(ctrl, t)
        half = hb * (1 - t) ** 0.55
        pieces.append(_ribbon(cl, half))
        child_lines.append(cl)
    return pieces, child_lines, line


def fill_polys(shape: tuple[int, int], polys: list[np.ndarray]) -> np.ndarray:
    """Union of polygons (frame px, x/y) rasterised at the supersampled resolution."""
    m = np.zeros(shape, np.uint8)
    for p in polys:
        pts = np.round(p * SS * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(m, [pts], 1, lineType=cv2.LINE_8, shift=4)
    return m.astype(bool)


def ellipse_poly(cx, cy, rx, ry, rot=0.0, n=240) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x, y = rx * np.cos(t), ry * np.sin(t)
    c, s = math.cos(rot), math.sin(rot)
    return np.stack([cx + c * x - s * y, cy + s * x + c * y], 1)


class Canvas:
    def __init__(self, bg):
        self.n = SIZE * SS
        self.img = np.empty((self.n, self.n, 3), np.float32)
        self.img[:] = bg

    def paint(self, mask: np.ndarray, colour) -> None:
        self.img[mask] = colour


def stroke_mask(
    paths: list[np.ndarray],
    width_fn,
    gaps: list[tuple[float, float]] | None,
    rng,
    closed=True,
    jitter=0.0,
    shape=None,
    straddle=False,
) -> np.ndarray:
    """Stamp discs along paths (frame px); width_fn(t) in px; gaps as (t0, t1) path fractions.

    `jitter` wobbles the stroke sideways; with `straddle` two passes wobble by ±half of it,
    so that the pair's middle stays on the path (a doubled line drawn about the true edge).
    """
    m = np.zeros(shape, np.uint8)
    for path in paths:
        pts = np.concatenate([path, path[:1]]) if closed else path
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0], np.cumsum(seg)])
        total = s[-1]
        if total <= 0:
            continue
        n = max(2, int(total * SS * 1.5))
        ts = np.linspace(0, total, n)
        xs = np.interp(ts, s, pts[:, 0])
        ys = np.interp(ts, s, pts[:, 1])
        passes = [(xs, ys)]
        if jitter:
            phase = rng.uniform(0, 2 * np.pi, 3)
            wob = jitter * (np.sin(ts / 9 + phase[0]) + 0.5 * np.sin(ts / 3.7 + phase[1]))
            nx = -np.gradient(ys)
            ny = np.gradient(xs)
            nn = np.hypot(nx, ny) + 1e-9
            shifts = (0.5 * wob, -0.5 * wob) if straddle else (wob,)
            passes = [(xs + d * nx / nn, ys + d * ny / nn) for d in shifts]
        frac = ts / total
        widths = width_fn(frac)
        keep = np.ones(n, bool)
        for g0, g1 in gaps or []:
            keep &= ~((frac >= g0) & (frac <= g1))
        for px, py in passes:
            for x, y, w, k in zip(px, py, widths, keep, strict=True):
                if not k:
                    continue
                r = max(1, int(round(w * SS / 2)))
                cv2.circle(m, (int(round(x * SS)), int(round(y * SS))), r, 1, -1)
    return m.astype(bool)


def contour_paths(mask: np.ndarray) -> list[np.ndarray]:
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return [(c[:, 0, :].astype(float) + 0.5) / SS for c in cs if len(c) > 8]


def _gaps(rng, perimeter: float, count: int, width: float) -> list[tuple[float, float]]:
    """`count` gaps of 1.5-3 px clear (between the round caps of a stroke `width` wide)."""
    out = []
    for _ in range(count):
        g = rng.uniform(1.5, 3.0)
        t0 = rng.uniform(0.05, 0.9)
        out.append((t0, t0 + (g + width) / perimeter))
    return out


def render(spec: LockSpec, scene: dict, rng) -> tuple[np.ndarray, dict]:
    """Draw one frame. Returns (RGB uint8 (SIZE, SIZE, 3), ground truth dict)."""
    shape = (SIZE * SS, SIZE * SS)
    style = scene["style"]
    line_art_only = style == "lineart"
    hair = np.array(HAIR[scene["hair"]], np.float32)
    bg = np.array(scene["bg"], np.float32)
    if line_art_only:
        hair = np.array([255, 255, 255], np.float32)
        bg = hair
    ink = {
        "clean": np.array([30, 24, 28], np.float32),
        "lineart": np.array([20, 20, 20], np.float32),
        "doubled": np.array([40, 32, 36], np.float32),
        # pencil grey, but never lighter than the hair it outlines
        "sketchy": np.minimum(np.array([115, 112, 122], np.float32), hair * 0.4),
        "coloured": hair * 0.42,
    }[style]
    base_w = {"clean": 2.2, "lineart": 1.8, "doubled": 1.1, "sketchy": 1.4, "coloured": 2.4}[style]
    canvas = Canvas(bg)

    def outline(mask, gaps=0, width=base_w):
        paths = contour_paths(mask)
        per = sum(float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) for p in paths)
        phase = rng.uniform(0, 2 * np.pi)

        def wfn(t, phase=phase, width=width):
            return width * (1 + 0.35 * np.sin(2 * np.pi * 3 * t + phase))

        gl = _gaps(rng, max(per, 1.0), gaps, width)
        if style == "doubled":
            # two passes apart by as much as before (up to ~2 px), the true edge between them
            m = stroke_mask(paths, wfn, gl, rng, jitter=1.3, shape=shape, straddle=True)
        elif style == "sketchy":
            m = stroke_mask(paths, wfn, gl, rng, jitter=0.5, shape=shape)
            m |= stroke_mask(paths, lambda t: 0.8 * wfn(t), gl, rng, jitter=0.9, shape=shape)
        else:
            m = stroke_mask(paths, wfn, gl, rng, shape=shape)
        canvas.paint(m, ink)

    def fill_lock(mask, shade_dx):
        canvas.paint(mask, hair)
        if line_art_only:
            return
        sh = np.roll(mask, int(shade_dx * SS), axis=1)
        canvas.paint(mask & ~sh, hair * 0.82)

    # face-coloured shape behind
    face = ellipse_poly(*scene["face"])
    fm = fill_polys(shape, [face])
    canvas.paint(fm, [255, 255, 255] if line_art_only else SKIN)
    outline(fm)

    # neighbour lock (same colour), below or above the main lock
    nspec = scene["neighbour"]
    npieces, _, _ = lock_pieces(nspec)
    nm = fill_polys(shape, npieces)
    pieces, child_lines, trunk_line = lock_pieces(spec)
    lm = fill_polys(shape, pieces)
    cap = ellipse_poly(*scene["cap"])
    cm = fill_polys(shape, [cap])

    order = ["neighbour", "main"] if not scene["neighbour_above"] else ["main", "neighbour"]
    for which in order:
        if which == "neighbour":
            fill_lock(nm, -5)
            outline(nm, gaps=1)
        else:
            fill_lock(lm, scene["shade_dx"])
            if not line_art_only:
                hl = fill_polys(shape, [ellipse_poly(*scene["highlight"])]) & lm
                canvas.paint(hl, np.minimum(hair * 0.5 + 255 * 0.5, 255))
            # inner strands: lines inside the lock, not boundaries
            strands = []
            for a, b, off in scene["strands"]:
                i0, i1 = int(a * (len(trunk_line) - 1)), int(b * (len(trunk_line) - 1))
                seg = trunk_line[i0:i1]
                nrm = _normals(trunk_line)[i0:i1]
                strands.append(seg + nrm * off)
            if strands:
                sm = stroke_mask(
                    strands,
                    lambda t: 1.1 * np.sin(np.pi * np.clip(t, 0, 1)) + 0.4,
                    None,
                    rng,
                    closed=False,
                    shape=shape,
                )
                canvas.paint(sm & lm, ink)
            outline(lm, gaps=scene["gaps"])
    # hair cap over the roots
    canvas.paint(cm, hair)
    outline(cm)

    visible = lm & ~cm
    if scene["neighbour_above"]:
        visible &= ~nm
    img = cv2.resize(canvas.img, (SIZE, SIZE), interpolation=cv2.INTER_AREA)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    cover = cv2.resize(visible.astype(np.float32), (SIZE, SIZE), interpolation=cv2.INTER_AREA)
    gt_mask = cover >= 0.5

    # root: where the centreline leaves the cap (frame px)
    cap_mask_small = cv2.resize(cm.astype(np.float32), (SIZE, SIZE), interpolation=cv2.INTER_AREA)
    root = None
    for p in trunk_line:
        x, y = p
        if not _inside_ellipse(x, y, scene["cap"]):
            root = p
            break
    del cap_mask_small
    tips = [cl[-1] for cl in child_lines]
    truth = {
        "k": spec.k,
        "u": round(spec.u, 4),
        "ratios": [round(r, 4) for r in spec.ratios],
        "root": [round(float(root[0]), 2), round(float(root[1]), 2)],
        "tips": [[round(float(t[0]), 2), round(float(t[1]), 2)] for t in tips],
        "spread_deg": round(math.degrees(spec.spread), 2),
        "style": style,
        "hair": scene["hair"],
        "jpeg_quality": scene["jpeg"],
        "seed_xy": scene["seed_xy"],
    }
    return img, gt_mask, truth


def _inside_ellipse(x, y, e) -> bool:
    cx, cy, rx, ry, rot = e
    c, s = math.cos(-rot), math.sin(-rot)
    dx, dy = x - cx, y - cy
    u, v = c * dx - s * dy, s * dx + c * dy
    return (u / rx) ** 2 + (v / ry) ** 2 <= 1.0


def random_ratios(rng, k: int) -> list[float]:
    while True:
        r = rng.dirichlet([4.0] * k)
        if r.min() >= 0.2 or k == 1:
            return [float(v) for v in r]


def make_scene(rng, spec: LockSpec, style: str, hair: str, bg, jpeg: int | None) -> dict:
    x0, y0 = spec.root
    cap_y = y0 + 14
    cap = (
        x0 + rng.uniform(-30, 30),
        cap_y - 70,
        rng.uniform(95, 130),
        70.0,
        rng.uniform(-0.1, 0.1),
    )
    side = rng.choice([-1, 1])
    nhw = rng.uniform(12, 18)
    neighbour = LockSpec(
        root=(x0 + side * (spec.half_width + nhw - 2.0), y0),
        bend=spec.bend * 0.6 + rng.uniform(-10, 10),
        angle=spec.angle + side * rng.uniform(0.02, 0.12),
        length=spec.length * rng.uniform(0.55, 0.85),
        half_width=nhw,
    )
    face_side = -side
    face = (
        x0 + face_side * rng.uniform(45, 70),
        cap_y + rng.uniform(30, 60),
        rng.uniform(40, 60),
        rng.uniform(55, 75),
        0.0,
    )
    line = centreline(spec)
    hi = line[int(0.22 * len(line))]
    ang = math.atan2(line[int(0.3 * len(line))][1] - hi[1], line[int(0.3 * len(line))][0] - hi[0])
    highlight = (hi[0], hi[1], spec.length * 0.07, spec.half_width * 0.45, ang)
    strands = []
    top = 0.12
    for _ in range(int(rng.integers(1, 4))):
        a = rng.uniform(top, min(0.45, spec.u - 0.15) if spec.u < 1 else 0.5)
        b = a + rng.uniform(0.12, 0.25)
        b = min(b, spec.u - 0.04 if spec.u < 1 else 0.62)
        if b - a < 0.05:
            continue
        off = rng.uniform(-0.45, 0.45) * spec.half_width * (1 - 0.45 * b)
        strands.append((float(a), float(b), float(off)))
    # a seed inside the trunk, beside the highlight and away from strands
    seed_p = line[int(0.12 * len(line))]
    scene = {
        "style": style,
        "hair": hair,
        "bg": bg,
        "jpeg": jpeg,
        "cap": cap,
        "face": face,
        "neighbour": neighbour,
        "neighbour_above": bool(rng.random() < 0.35),
        "shade_dx": float(rng.choice([-1, 1]) * rng.uniform(4, 7)),
        "highlight": highlight,
        "strands": strands,
        "gaps": int(rng.integers(0, 4)),
        "seed_xy": None,
    }
    # seed a little below the cap, nudged off any strand
    scene["seed_xy"] = [round(float(seed_p[0]), 1), round(float(seed_p[1] + 6), 1)]
    return scene


STYLES = ["clean", "clean", "sketchy", "coloured", "doubled", "lineart"]
HAIRS = list(HAIR)


def frame_spec(i: int) -> tuple[LockSpec, dict, np.random.Generator]:
    rng = np.random.default_rng(1000 + i)
    k = [1, 2, 3, 4, 2, 3][i % 6]
    u = 1.0 if k == 1 else float(rng.uniform(0.4, 0.72))
    spec = LockSpec(
        root=(float(rng.uniform(100, 156)), float(rng.uniform(24, 40))),
        bend=float(rng.uniform(-45, 45)),
        angle=float(rng.uniform(-0.3, 0.3)),
        length=float(rng.uniform(165, 200)),
        half_width=float(rng.uniform(21, 28)),
        k=k,
        u=u,
        ratios=random_ratios(rng, k),
        spread=float(np.radians(rng.uniform(9, 20))) if k > 1 else 0.0,
    )
    style = STYLES[(i // 1) % len(STYLES)] if i % 5 != 4 else "clean"
    hair = HAIRS[(i * 3) % len(HAIRS)]
    bg = BACKGROUNDS[i % len(BACKGROUNDS)]
    if i in (3, 11, 19):  # pale blonde on white
        hair, bg = "pale_blonde", (255, 255, 255)
    if hair == "navy" and bg == BACKGROUNDS[4]:
        bg = BACKGROUNDS[1]
    jpeg = int(rng.integers(60, 86)) if i % 3 == 2 else None
    scene = make_scene(rng, spec, style, hair, bg, jpeg)
    return spec, scene, rng


def encode(img: np.ndarray, jpeg: int | None) -> tuple[bytes, str]:
    buf = io.BytesIO()
    if jpeg:
        Image.fromarray(img).save(buf, format="JPEG", quality=jpeg)
        return buf.getvalue(), ".jpg"
    Image.fromarray(img).save(buf, format="PNG", optimize=True)
    return buf.getvalue(), ".png"


def _write(folder: Path, stem: str, img, gt_mask, jpeg) -> tuple[str, str]:
    data, ext = encode(img, jpeg)
    (folder / f"{stem}{ext}").write_bytes(data)
    mbuf = io.BytesIO()
    Image.fromarray(gt_mask.astype(np.uint8) * 255).save(mbuf, format="PNG", optimize=True)
    (folder / f"{stem}_mask.png").write_bytes(mbuf.getvalue())
    return f"{stem}{ext}", f"{stem}_mask.png"


def make_set(out: Path) -> list[dict]:
    out.mkdir(parents=True, exist_ok=True)
    frames = []
    for i in range(N_FRAMES):
        spec, scene, rng = frame_spec(i)
        img, gt_mask, truth = render(spec, scene, rng)
        name, mask_name = _write(out, f"lock_{i:03d}", img, gt_mask, scene["jpeg"])
        frames.append({"file": name, "mask": mask_name, **truth})
    manifest = {
        "format": "hairfit.synthetic/1",
        "image_size": [SIZE, SIZE],
        "conventions": "pixel (x, y), origin top-left, y down, pixel centres at +0.5; u = split "
        "position as a fraction of the centreline length (1 = unsplit); mask = the lock's drawn "
        "shape on the centre of its outline stroke minus what is drawn over it",
        "frames": frames,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    return frames


def make_sequence(out: Path, seed: int, k: int, hair: str, style: str, bg) -> list[dict]:
    """A lock that swings, splits open and closes again (thesis fig 1.2)."""
    out.mkdir(parents=True, exist_ok=True)
    base = np.random.default_rng(seed)
    ratios = random_ratios(base, k)
    root = (128.0 + base.uniform(-10, 10), 32.0)
    hw = base.uniform(19, 23)
    length = base.uniform(175, 190)
    swing = base.uniform(30, 40)
    u_min = base.uniform(0.45, 0.55)
    spread_max = np.radians(base.uniform(14, 18))
    scene0 = None
    frames = []
    for i in range(SEQ_FRAMES):
        t = i / (SEQ_FRAMES - 1)
        opening = math.sin(math.pi * t)
        u = 1.0 - (1.0 - u_min) * opening
        spec = LockSpec(
            root=root,
            bend=swing * math.sin(2 * math.pi * t),
            angle=0.18 * math.sin(2 * math.pi * t),
            length=length,
            half_width=hw,
            k=k if u < 0.999 else 1,
            u=u if u < 0.999 else 1.0,
            ratios=ratios if u < 0.999 else [1.0],
            spread=spread_max * opening,
        )
        rng = np.random.default_rng(seed * 100 + i)
        scene = make_scene(np.random.default_rng(seed), spec, style, hair, bg, None)
        if scene0 is None:
            scene0 = scene
        # keep the surroundings still: cap, face, neighbour from the first frame
        scene.update(
            {
                k2: scene0[k2]
                for k2 in ("cap", "face", "neighbour", "neighbour_above", "shade_dx", "gaps")
            }
        )
        img, gt_mask, truth = render(spec, scene, rng)
        truth["k_topology"] = k
        truth["phase"] = round(t, 4)
        name, mask_name = _write(out, f"frame_{i:03d}", img, gt_mask, None)
        frames.append({"file": name, "mask": mask_name, **truth})
    (out / "manifest.json").write_text(
        json.dumps(
            {
                "format": "hairfit.sequence/1",
                "image_size": [SIZE, SIZE],
                "fps": 12,
                "note": "k is the visible number of sub-locks (1 while closed); k_topology the lock's",
                "frames": frames,
            },
            indent=1,
        )
        + "\n"
    )
    return frames


def contact_sheet(out_path: Path, columns: int = 8, cell: int = 192) -> Path:
    """Every shipped frame with the extracted mask, tips and root drawn on (ground-truth
    tips and root as white crosses, the IoU written in the corner)."""
    from fit.errors import HairfitError
    from fit.extraction.frame import load_frame
    from fit.extraction.lock import extract_lock
    from fit.extraction.target import draw_target
    from fit.scoring import iou

    entries = []
    for folder in [
        HERE / "synthetic",
        HERE / "sequences" / "swing_a",
        HERE / "sequences" / "swing_b",
    ]:
        man = json.loads((folder / "manifest.json").read_text())
        for f in man["frames"]:
            entries.append((folder, f))
    real = json.loads((HERE / "real" / "manifest.json").read_text())
    for f in real["frames"]:
        entries.append((HERE / "real", {**f, "k": "?"}))
    rows = math.ceil(len(entries) / columns)
    sheet = np.full((rows * cell, columns * cell, 3), 40, np.uint8)
    for n, (folder, f) in enumerate(entries):
        frame = load_frame(folder / f["file"])
        gt = np.asarray(Image.open(folder / f["mask"])) > 127
        try:
            root = tuple(f["root_xy"]) if "root_xy" in f else None
            target = extract_lock(frame, seed=tuple(f["seed_xy"]), root=root)
        except HairfitError:
            pic = frame.rgb.copy()
            cv2.line(pic, (0, 0), (SIZE, SIZE), (255, 0, 0), 3)
            label = f"{f['file'][:9]} FAILED"
        else:
            score = iou(target.mask, gt)
            pic = draw_target(frame.rgb, target, truth=f if "root" in f else None)
            label = f"{f['file'][:9]} {score:.3f} k{f['k']}/{target.children}"
        pic = cv2.resize(pic, (cell, cell), interpolation=cv2.INTER_AREA)
        cv2.putText(pic, label, (3, cell - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (0, 0, 0), 2)
        cv2.putText(pic, label, (3, cell - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (255, 255, 255), 1)
        r, c = divmod(n, columns)
        sheet[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell] = pic
    Image.fromarray(sheet).save(out_path, optimize=True)
    return out_path


def report() -> None:
    """Print the accuracy figures of `fit.extraction` over the shipped frames (issue 4)."""
    from fit.extraction.frame import load_frame
    from fit.extraction.lock import extract_lock
    from fit.io.masks import read_mask
    from fit.scoring import iou

    sets = ["synthetic", "sequences/swing_a", "sequences/swing_b", "real"]
    for name in sets:
        man = json.loads((HERE / name / "manifest.json").read_text())
        ious, exact, roots = [], [], []
        for f in man["frames"]:
            root = tuple(f["root_xy"]) if "root_xy" in f else None
            t = extract_lock(
                load_frame(HERE / name / f["file"]), seed=tuple(f["seed_xy"]), root=root
            )
            ious.append(iou(t.mask, read_mask(HERE / name / f["mask"])))
            if "k" in f:
                exact.append(t.children == f["k"])
                roots.append(float(np.linalg.norm(t.root - np.array(f["root"]))))
            print(
                f"  {name}/{f['file']:34s} IoU {ious[-1]:.4f}"
                + (f"  k {f['k']}/{t.children}  root {roots[-1]:.1f} px" if "k" in f else "")
            )
        line = f"{name}: IoU min {min(ious):.4f} median {np.median(ious):.4f}"
        if exact:
            line += (
                f"; children exact {np.mean(exact):.1%}; root error max {max(roots):.1f} px,"
                f" within 5 px on {np.mean(np.array(roots) <= 5):.1%}"
            )
        print(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sheet", action="store_true", help="also draw data/contact_sheet.png")
    parser.add_argument("--report", action="store_true", help="only print the accuracy figures")
    args = parser.parse_args()
    if args.report:
        report()
        return
    make_set(HERE / "synthetic")
    make_sequence(
        HERE / "sequences" / "swing_a", seed=7, k=3, hair="brown", style="clean", bg=(255, 255, 255)
    )
    make_sequence(
        HERE / "sequences" / "swing_b",
        seed=11,
        k=2,
        hair="pink",
        style="sketchy",
        bg=(236, 242, 250),
    )
    if args.sheet:
        contact_sheet(HERE / "contact_sheet.png")


if __name__ == "__main__":
    main()
