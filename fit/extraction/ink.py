"""Ink and regions of a drawn frame (`hairstyle.md`, "Segmenting one colour into locks": ink first, regions)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage as ndi
from skimage.segmentation import watershed

from fit.extraction.regions import MAX_GAP_PX, MAX_LINE_PX, _gap_links, _pocket_markers


def _lab(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)


def _hue_de(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Colour difference with lightness down-weighted: a shadow tone of a fill is near it."""
    d = np.asarray(a, float) - np.asarray(b, float)
    return np.sqrt((0.4 * d[..., 0]) ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)


# --------------------------------------------------------------------------------------------
# Region graph


def _ink_strength(rgb: np.ndarray, scale: int) -> tuple[np.ndarray, np.ndarray]:
    """Ink mask and strength (>= 1 on ink) at the working scale.

    `fit.extract`'s black-hat (dark valleys narrower than a stroke) relative to the local
    fill, read on two channels and the stronger kept: Lab lightness, and the brightest
    RGB channel, on which a grey line stands out from a saturated dark fill (navy hair
    and its dark-grey outline have about the same lightness). The floor is low in dark
    fills, so the line between near-black hair and its neighbour still counts.
    """
    strength = paper = light = None
    for channel in (_lab(rgb)[..., 0], rgb.max(axis=2).astype(np.float32) * (100.0 / 255.0)):
        if scale > 1:
            channel = cv2.resize(channel, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
        channel = cv2.GaussianBlur(channel, (0, 0), 0.35 * scale)
        size = int(2 * round(MAX_LINE_PX * scale / 2) + 1)
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        closed = cv2.morphologyEx(channel, cv2.MORPH_CLOSE, disc)
        one = (closed - channel) / np.maximum(_INK_FLOOR, _INK_SHARE * closed)
        strength = one if strength is None else np.maximum(strength, one)
        if paper is None:
            paper, light = closed > _PAPER_L, channel
    ink = strength > 1.0
    pencil = ink.any() and np.median(light[ink]) > _PENCIL_L
    if pencil and paper.mean() > 1.0 - _FILLED_SHARE:
        # Pencil (line art, hardly a fill darker than the paper, its strokes light): a
        # faint stretch of a stroke is ink where it runs on from a stretch dark enough on
        # its own (hysteresis). Not in colour, where a shadow band's edge beside an outline
        # would join it, nor on inked line art, where it joins children's tips.
        comp, _n = ndi.label(strength > _INK_LOW)
        ink = np.isin(comp, np.unique(comp[ink]))
        # The few fills (an eye, a mouth) are edged as by a line: a light stroke crossing
        # a darker fill is lost in it, and the lock it bounds would open into the face.
        fill = cv2.dilate((~paper).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        ink |= fill & paper
    k = 2 * scale + 1
    ink = cv2.morphologyEx(
        ink.astype(np.uint8), cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    ).astype(bool)
    return ink, strength


# Ink strength (1: ink on its own) down to which a stroke running on from ink is ink.
_INK_LOW = 0.65
# Lab lightness of the local fill above which it is paper-white, and the share of the
# frame filled darker than that below which the frame is line art (pencil hysteresis).
_PAPER_L = 90
_FILLED_SHARE = 0.05
# Median Lab lightness of the ink above which the strokes are pencil.
_PENCIL_L = 55

# The least black-hat (Lab L units) that is ink, in the darkest fills.
_INK_FLOOR = 4.0
# The least black-hat that is ink, as a share of the local lightness (light pencil).
_INK_SHARE = 0.15


def _regions(rgb: np.ndarray, background: np.ndarray):
    """Labels (every pixel, ink included), ink and scale: `fit.extract`'s region stage,
    with the frame border eroded as if it were ink, so a line that stops a pixel short of
    the border does not join the regions on its two sides (an edge-replicated gap would)."""
    h, w = rgb.shape[:2]
    scale = 2 if max(h, w) <= 1024 else 1
    ink, strength = _ink_strength(rgb, scale)
    if background.any():
        bg = background
        if scale > 1:
            bg = cv2.resize(
                bg.astype(np.uint8), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST
            ).astype(bool)
        # The edge of a figure on transparent paper parts it from the paper like a line,
        # even where its own outline is faint or half transparent.
        edge = cv2.dilate(bg.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~bg
        ink = (ink & ~bg) | cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(
            bool
        )
    links = _gap_links(ink, scale)
    ink = ink | links
    strength = np.where(links, np.maximum(strength, 2.0), strength)
    free = ~ink
    r = int(np.ceil((MAX_GAP_PX / 2 + 1.0) * scale))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    cores = cv2.erode(free.astype(np.uint8), disc, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    n, markers = cv2.connectedComponents(cores, connectivity=4)
    if n <= 1:
        markers = np.ones(ink.shape, np.int32)
        n = 2
    markers, _pockets = _pocket_markers(free, markers, n, scale)
    elevation = cv2.GaussianBlur(
        np.clip(strength, 0.0, 8.0).astype(np.float32), (0, 0), 0.5 * scale
    )
    labels = watershed(elevation, markers, connectivity=1).astype(np.int32)
    return labels, ink, scale


def _adjacency(labels: np.ndarray, ink: np.ndarray, n: int):
    """(contacts, inky): (n, n) counts of 4-neighbour pairs between labels, and how many
    of those pairs touch ink."""
    cont = np.zeros((n, n), np.int64)
    inky = np.zeros((n, n), np.int64)
    for a, b, ia, ib in (
        (labels[:, :-1], labels[:, 1:], ink[:, :-1], ink[:, 1:]),
        (labels[:-1], labels[1:], ink[:-1], ink[1:]),
    ):
        m = a != b
        la, lb = a[m], b[m]
        k = ia[m] | ib[m]
        np.add.at(cont, (la, lb), 1)
        np.add.at(inky, (la[k], lb[k]), 1)
    return cont + cont.T, inky + inky.T


def _centroids(labels: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean row and column per label (NaN for an empty label)."""
    cnt = np.bincount(labels.ravel(), minlength=n).astype(float)
    rows = np.bincount(labels.ravel(), np.repeat(np.arange(labels.shape[0]), labels.shape[1]), n)
    cols = np.bincount(labels.ravel(), np.tile(np.arange(labels.shape[1]), labels.shape[0]), n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return rows / cnt, cols / cnt


def _relabel(labels: np.ndarray, parent: np.ndarray) -> np.ndarray:
    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    roots = np.array([find(i) for i in range(len(parent))])
    return roots[labels]


# Mean colours (Lab ΔE) further apart than this are two regions even across a neck.
_NECK_DE = 15.0


def _merge_necks(labels: np.ndarray, ink: np.ndarray, s: int, lab_big: np.ndarray) -> np.ndarray:
    """Join neighbours whose shared border is mostly ink-free and whose mean colours agree:
    one region cut by a neck (a skin region and a hair region meeting at a gap in the
    line are not one)."""
    n = int(labels.max()) + 1
    cont, inky = _adjacency(labels, ink, n)
    free = ~ink
    cnt = np.maximum(np.bincount(labels[free], minlength=n), 1).astype(float)
    mean = np.stack(
        [np.bincount(labels[free], lab_big[..., c][free], n) / cnt for c in range(3)], 1
    )
    de = np.linalg.norm(mean[:, None, :] - mean[None, :, :], axis=2)
    parent = np.arange(n)
    a_idx, b_idx = np.nonzero(np.triu(cont, 1))
    for a, b in zip(a_idx, b_idx, strict=True):
        free = cont[a, b] - inky[a, b]
        if free >= 3 * s and free > 0.5 * cont[a, b] and de[a, b] < _NECK_DE:
            ra, rb = a, b
            while parent[ra] != ra:
                ra = parent[ra]
            while parent[rb] != rb:
                rb = parent[rb]
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    return _relabel(labels, parent)
