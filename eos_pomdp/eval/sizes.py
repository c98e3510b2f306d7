"""Which objects a segmentation reads whole, by the objects' size, and why the others are not.

A network trained on objects of some sizes votes well for those and cuts larger ones into pieces; the mean scores
hide where that begins. :func:`object_lengths` measures each ground-truth object by its visible points (the length
of a uniform bar with the same spread along their principal axis, √12 times the standard deviation), and
:func:`whole_by_size` bins them with each one's best IoU with any predicted segment
(:func:`~eos_pomdp.eval.metrics.best_iou`): ``bench segment`` reports, per size bin (:data:`SIZE_BINS`), the share
of objects some segment covers at IoU ≥ :data:`WHOLE_IOU`. :func:`object_outcomes` says, of each object, whether
it is read whole and, if not, how it fails (:data:`OUTCOMES`): merged with a neighbour, split into pieces, missed,
or covered in part; :func:`segment_outcomes` says of each predicted segment whether it is an object's, a fragment
of one, or on no object at all. A push can separate a merge and show a split to be one body; a miss it cannot mend.
"""

from __future__ import annotations

import numpy as np

from eos_pomdp.camera import Intrinsics, pixel_grid_points
from eos_pomdp.errors import InputError
from eos_pomdp.eval.metrics import object_contingency

SIZE_BINS = (0.08, 0.12, 0.16, 0.22)
"""Edges (m) of the size bins: the benchmark's objects are 4–11 cm long, the randomised views' up to about 25 cm,
and real tabletop objects (cereal boxes, canisters, drills) 20–30 cm."""

WHOLE_IOU = 0.75
"""An object is read whole when one segment covers it at this IoU or more."""

OUTCOMES = ("whole", "merged", "split", "missed", "partial")
"""What :func:`object_outcomes` says of an object, tested in this order: ``whole`` (a segment covers it at IoU ≥
:data:`WHOLE_IOU`); ``merged`` (the segment that covers most of it also covers :data:`MERGED_SHARE` or more of
another object); ``split`` (two or more segments each cover :data:`PIECE_SHARE` or more of it); ``missed`` (more
than half of it is background); ``partial`` (any other: one segment covers it, too little or spilling over)."""

SEGMENT_OUTCOMES = ("object", "fragment", "false")
"""What :func:`segment_outcomes` says of a predicted segment: ``false`` (half of it or more lies on no object: the
table, the background); ``object`` (it is the segment that covers most of the object it overlaps most);
``fragment`` (any other: a piece of an object beside the segment that covers most of it)."""

MERGED_SHARE = 0.3
PIECE_SHARE = 0.15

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


def object_outcomes(pred_label: np.ndarray, gt_label: np.ndarray) -> dict[int, str]:
    """``{object id: outcome}`` (:data:`OUTCOMES`) for every id > 0 of ``gt_label``, from the contingency table of
    :func:`~eos_pomdp.eval.metrics.segmentation_metrics`. Raises :class:`InputError` as that does."""
    table, objects = object_contingency(pred_label, gt_label)
    segs = table[1:].astype(np.float64)  # (segments, objects + 1): column 0 the background
    sizes = table[:, 1:].sum(axis=0).astype(np.float64)
    out = {}
    for j, k in enumerate(objects):
        col = segs[:, j + 1]
        if not len(col) or col.max() == 0:
            out[int(k)] = "missed"
            continue
        i = int(col.argmax())
        iou = col[i] / (segs[i].sum() + sizes[j] - col[i])
        others = np.delete(segs[i, 1:] / sizes, j)
        if iou >= WHOLE_IOU:
            out[int(k)] = "whole"
        elif (others >= MERGED_SHARE).any():
            out[int(k)] = "merged"
        elif (col >= PIECE_SHARE * sizes[j]).sum() >= 2:
            out[int(k)] = "split"
        elif table[0, j + 1] > 0.5 * sizes[j]:
            out[int(k)] = "missed"
        else:
            out[int(k)] = "partial"
    return out


def segment_outcomes(pred_label: np.ndarray, gt_label: np.ndarray) -> list[str]:
    """The outcome (:data:`SEGMENT_OUTCOMES`) of each predicted segment of ``pred_label`` (ids > 0, increasing), from
    the same contingency table as :func:`object_outcomes`. Raises :class:`InputError` as that does."""
    table, objects = object_contingency(pred_label, gt_label)
    segs = table[1:]
    main = segs[:, 1:].argmax(axis=0) if len(objects) and len(segs) else None  # per object: the segment covering most
    out = []
    for i, row in enumerate(segs):
        if not len(objects) or 2 * row[0] >= row.sum():
            out.append("false")
        else:
            out.append("object" if main[row[1:].argmax()] == i else "fragment")
    return out


def outcome_counts(outcomes: list[str], names: tuple[str, ...] = OUTCOMES) -> dict[str, int]:
    """How many of ``outcomes`` are each of ``names``."""
    return {name: int(sum(o == name for o in outcomes)) for name in names}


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


__all__ = ["MERGED_SHARE", "MIN_POINTS", "OUTCOMES", "PIECE_SHARE", "SEGMENT_OUTCOMES", "SIZE_BINS", "WHOLE_IOU",
           "object_lengths", "object_outcomes", "outcome_counts", "segment_outcomes", "size_bin_names",
           "whole_by_size"]
