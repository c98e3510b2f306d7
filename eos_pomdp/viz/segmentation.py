"""Overlay PNGs of a :class:`~eos_pomdp.perception.hypotheses.SegmentationHypotheses`.

:func:`hypotheses_panel` draws a grid: the first panel shows the most likely segmentation (confident masks in
colour, uncertain regions outlined in white); then one row per uncertain region with each of its alternatives
(hypotheses) and its bootstrap weight, the rest of the image dimmed.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from eos_pomdp.io import atomic_write_png

_PALETTE = np.array([
    (230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240),
    (240, 50, 230), (210, 245, 60), (250, 190, 212), (0, 128, 128), (220, 190, 255), (170, 110, 40),
    (255, 250, 200), (128, 0, 0), (170, 255, 195), (128, 128, 0), (255, 215, 180), (0, 0, 128), (128, 128, 128),
], np.uint8)


def overlay_masks(rgb: np.ndarray, masks, alpha: float = 0.55, outline=None, dim: float = 1.0,
                  colour_offset: int = 0) -> np.ndarray:
    """H×W×3 uint8: ``rgb`` (scaled by ``dim``) with each H×W bool mask blended in its palette colour and
    contoured; ``outline``: optional H×W bool areas drawn as white contours."""
    out = (rgb.astype(np.float32) * dim)
    for i, m in enumerate(masks):
        c = _PALETTE[(i + colour_offset) % len(_PALETTE)].astype(np.float32)
        out[m] = (1 - alpha) * rgb[m].astype(np.float32) + alpha * c
    out = np.clip(out, 0, 255).astype(np.uint8)
    for i, m in enumerate(masks):
        c = tuple(int(x) for x in _PALETTE[(i + colour_offset) % len(_PALETTE)])
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, c, 1)
    for area in ([] if outline is None else outline):
        contours, _ = cv2.findContours(area.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, (255, 255, 255), 2)
    return out


def _caption(img: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((18, img.shape[1], 3), 32, np.uint8)
    cv2.putText(bar, text, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], axis=0)


def hypotheses_panel(rgb: np.ndarray, result, max_regions: int = 4, max_hypotheses: int = 3,
                     panel_width: int = 320) -> np.ndarray:
    """The overlay grid described in the module docstring, as an H'×W'×3 uint8 image."""
    h, w = rgb.shape[:2]
    size = (panel_width, int(round(h * panel_width / w)))
    shrink = lambda img: cv2.resize(img, size, interpolation=cv2.INTER_AREA)  # noqa: E731
    first = list(result.confident)
    for r in result.regions:
        first.extend(r.hypotheses[0].masks)
    head = overlay_masks(rgb, first, outline=[r.area for r in result.regions])
    rows = [[_caption(shrink(head), f"most likely: {len(result.confident)} confident, "
                                     f"{result.num_regions} uncertain")]]
    n_conf = len(result.confident)
    for k, region in enumerate(result.regions[:max_regions]):
        row = []
        for j, hyp in enumerate(region.hypotheses[:max_hypotheses]):
            img = overlay_masks(rgb, hyp.masks, outline=[region.area], dim=0.45, colour_offset=n_conf + 3 * k)
            row.append(_caption(shrink(img), f"region {k} hyp {j}: {hyp.num_objects} obj, w={hyp.weight:.2f}"))
        rows.append(row)
    width = max(len(r) for r in rows)
    blank = np.zeros_like(rows[0][0])
    return np.concatenate([np.concatenate(r + [blank] * (width - len(r)), axis=1) for r in rows], axis=0)


def save_png(path: str | Path, img: np.ndarray) -> None:
    """Write an H×W×3 uint8 image as PNG, atomically, creating the folder."""
    atomic_write_png(path, img)


__all__ = ["overlay_masks", "hypotheses_panel", "save_png"]
