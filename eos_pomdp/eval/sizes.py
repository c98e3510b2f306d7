"""Which objects a segmentation reads whole, by the objects' size.

A network trained on objects of some sizes votes well for those and cuts larger ones into pieces; the mean scores
hide where that begins. :func:`object_lengths` measures each ground-truth object by its visible points (the length
of a uniform bar with the same spread along their principal axis, √12 times the standard deviation), and
:func:`whole_by_size` bins them with each one's best IoU with any predicted segment
(:func:`~eos_pomdp.eval.metrics.best_iou`): ``bench segment`` reports, per size bin (:data:`SIZE_BINS`), the share
of objects some segment covers at IoU ≥ :data:`WHOLE_IOU`.
"""

from __future__ import annotations

import numpy as np

from eos_pomdp.camera import Intrinsics, pixel_grid_points
from eos_pomdp.errors import InputError

SIZE_BINS = (0.08, 0.12, 0.16, 0.22)
"""Edges (m) of the size bins: the benchmark's objects are 4–11 cm long, the randomised views' up to about 25 cm,
and real tabletop objects (cereal boxes, canisters, drills) 20–30 cm."""

WHOLE_IOU = 0.75
"""An object is read whole when one segment covers it at this IoU or more."""

MIN_POINTS = 10
"""An object with fewer visible points with depth has no length (NaN)."""


def size_bin_names(edges=SIZE_BINS) -> list[str]:
    """Names of the bins that ``edges`` (m, increasing) make, in centimetres: ``"<8"``, ``"8-12"``, …, ``">=22"``."""
    cm = [f"{100 * e:g}" for e in edges]
    return [f"<{cm[0]}"] + [f"{a}-{b}" for a, b in zip(cm, cm[1:])] + [f">={cm[-1]}"]


def object_lengths(label: np.ndarray, depth: np.ndarray, K: Intrinsics) -> dict[int, float]:
    """``{object id: length (m)}`` for every id > 0 of ``label`` (H×W int) from its pixels with depth in ``depth``
    (H×W metres, ``K``'s resolution); NaN for an object with fewer than :data:`MIN_POINTS` such pixels."""
    label, depth = np.asarray(label), np.asarray(depth, np.float64)
    if label.shape != depth.shape:
        raise InputError(f"label {label.shape} and depth {depth.shape} differ in shape")
    points = pixel_grid_points(depth, K)
    out = {}
    for k in np.unique(label):
        if k <= 0:
            continue
        p = points[(label == k) & (depth > 0)]
        if len(p) < MIN_POINTS:
            out[int(k)] = float("nan")
            continue
        centred = p - p.mean(0)
        out[int(k)] = float(np.sqrt(12.0 * np.linalg.eigvalsh(centred.T @ centred / len(p))[-1]))
    return out


def whole_by_size(lengths: list[float], ious: list[float], edges=SIZE_BINS) -> tuple[list[int], list[float]]:
    """Per size bin of ``edges``: the number of objects and the share of them read whole (IoU ≥
    :data:`WHOLE_IOU`; NaN for an empty bin), from parallel lists of objects' lengths (m; NaN ones are left out)
    and best IoUs."""
    lengths, ious = np.asarray(lengths, float), np.asarray(ious, float)
    keep = np.isfinite(lengths)
    bins = np.digitize(lengths[keep], edges)
    whole = ious[keep] >= WHOLE_IOU
    counts = np.bincount(bins, minlength=len(edges) + 1)
    hits = np.bincount(bins, weights=whole, minlength=len(edges) + 1)
    share = np.where(counts > 0, hits / np.maximum(counts, 1), np.nan)
    return counts.astype(int).tolist(), share.tolist()


__all__ = ["MIN_POINTS", "SIZE_BINS", "WHOLE_IOU", "object_lengths", "size_bin_names", "whole_by_size"]
