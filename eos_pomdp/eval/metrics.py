"""Instance-segmentation metrics of a predicted label image against a ground-truth one.

Both images are H×W non-negative integer label images: 0 is background (table, floor, missing), every other
id is one segment (prediction) or one rigid object (ground truth). Everything is computed from the label
contingency table (``np.bincount`` over ``pred * (N_g + 1) + gt``), so a scene with 20 objects at 640×480
never builds a K1×K2×H×W array; boundary matching works on per-pair crops.

Metrics (all fractions in [0, 1]; benchmarks convert to percent):

- **Matching.** For every pair (predicted segment i, GT object j) the pixel precision
  ``P_ij = |s_i ∩ g_j| / |s_i|``, recall ``R_ij = |s_i ∩ g_j| / |g_j|`` and ``F_ij = 2 P R / (P + R)``.
  The assignment of segments to objects (or none) maximising ``Σ F_ij`` is found with
  ``scipy.optimize.linear_sum_assignment``; pairs with ``F_ij = 0`` (no shared pixel) count as unmatched.
- **Object-size-normalised** (UncOS/EOS, "osn"): ``P_n = Σ_matched P_ij / N_s``, ``R_n = Σ_matched R_ij / N_g``,
  ``F_n = Σ_matched F_ij / max(N_s, N_g)`` with ``N_s`` predicted segments and ``N_g`` GT objects. Every object
  weighs the same, whatever its size.
- **Overlap** (UOIS, Xie et al.): pixel counts pooled over matched pairs,
  ``P = Σ_matched |s_i ∩ g_j| / Σ_all |s_i|``, ``R = Σ_matched |s_i ∩ g_j| / Σ_all |g_j|``, ``F = 2PR/(P+R)``.
- **Boundary** (UOIS, after DAVIS): the boundary of a mask is its pixels with an 8-neighbour outside it (the image
  edge is not a boundary). For a matched pair, a predicted boundary pixel is correct when it lies within
  ``r`` pixels of the object's boundary (dilation by a disk of radius ``r``) and vice versa;
  ``boundary_P = Σ_matched correct pred-boundary px / Σ_all pred-boundary px``, ``boundary_R`` likewise over GT.
  Two small departures from the UOIS code, both deliberate: the boundary is the 8-neighbour inner boundary rather
  than DAVIS' half-pixel-shifted ``seg2bmap`` (so values differ from UOIS in the last digit or so), and pairs with no
  shared pixel are not matched (UOIS keeps them in the assignment, where they can only add boundary credit between
  adjacent, non-overlapping masks; every other score is unaffected).
- **frac_F75** (UOIS "%75"): the fraction of GT objects whose matched segment has ``F_ij > 0.75``.

Empty images follow the convention of the UOIS evaluation code and of the UncOS benchmark script, so numbers stay
comparable with the papers (precision-type = ``P_n, P, boundary_P``; recall-type = ``R_n, R, boundary_R``;
F-type = ``F_n, F, boundary_F``):

- both empty: everything 1 (nothing to find, nothing predicted);
- no prediction, some GT: precision-type 1 (nothing was predicted wrongly), recall-type 0, F-type 0, frac_F75 0;
- some prediction, no GT: precision-type 0, recall-type 1 (nothing was missed), F-type 0, frac_F75 0.

When both are non-empty but every segment's (or object's) boundary is empty — only a segment covering the whole
image has none — the boundary precision (recall) is 1 by the same "nothing to get wrong" rule.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
from scipy import ndimage
from scipy.optimize import linear_sum_assignment
from skimage.morphology import disk

from eos_pomdp.errors import InputError

DEFAULT_BOUNDARY_TOLERANCE = 0.003
"""Boundary tolerance of UOIS/DAVIS: 0.3 % of the image diagonal, i.e. 3 px at 640×480 and 1 px at 160×120."""

_LOOKUP_MAX_ID = 1 << 20  # ids below this are compacted through a lookup table of this length at most

DEFAULT_F_THRESHOLD = 0.75
"""A GT object counts as segmented when its matched segment has pixel F above this (UOIS "%75")."""


@dataclasses.dataclass(frozen=True)
class SegmentationMetrics:
    """Scores of one predicted label image against its ground truth; fractions in [0, 1].

    ``P_n, R_n, F_n``: object-size-normalised precision/recall/F; ``P, R, F``: pooled overlap;
    ``boundary_P, boundary_R, boundary_F``: boundary with tolerance; ``frac_F75``: fraction of GT objects matched
    with F above the threshold; ``num_pred`` (N_s) and ``num_gt`` (N_g): segment counts without background;
    ``num_F75``: the count behind ``frac_F75``.
    """

    P_n: float
    R_n: float
    F_n: float
    P: float
    R: float
    F: float
    boundary_P: float
    boundary_R: float
    boundary_F: float
    frac_F75: float
    num_pred: int
    num_gt: int
    num_F75: int

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


SCORE_FIELDS = ("P_n", "R_n", "F_n", "P", "R", "F", "boundary_P", "boundary_R", "boundary_F", "frac_F75")
"""Names of the [0, 1] score fields of :class:`SegmentationMetrics`, in declaration order."""


def segmentation_metrics(
    pred_label: np.ndarray,
    gt_label: np.ndarray,
    *,
    boundary_tolerance: float = DEFAULT_BOUNDARY_TOLERANCE,
    f_threshold: float = DEFAULT_F_THRESHOLD,
) -> SegmentationMetrics:
    """Score a predicted label image against the ground truth (see the module docstring for every definition).

    Args:
      pred_label: H×W integer (or bool) label image, ids >= 0, 0 = background; ids need not be contiguous.
      gt_label: H×W integer (or bool) ground-truth label image, same convention.
      boundary_tolerance: below 1, a fraction of the image diagonal (UOIS/DAVIS convention, rounded up to whole
        pixels); from 1 up, a radius in pixels. 0 demands exact boundary pixels.
      f_threshold: pixel-F threshold of ``frac_F75``.

    Raises:
      InputError: shapes differ, an image is not 2-D, not integer, or holds negative ids; a bad tolerance.
    """
    (pred, pred_ids, n_s), (_, gt_ids, n_g) = _label_pair(pred_label, gt_label)
    if not (math.isfinite(boundary_tolerance) and boundary_tolerance >= 0):
        raise InputError(f"boundary_tolerance must be a finite number >= 0, got {boundary_tolerance}")
    if not 0.0 <= f_threshold < 1.0:
        raise InputError(f"f_threshold must lie in [0, 1), got {f_threshold}")

    if n_s == 0 or n_g == 0:
        return _empty_case(n_s, n_g)

    table = _contingency(pred_ids, gt_ids, n_s, n_g)
    pred_size = table[1:, :].sum(axis=1)  # N_s
    gt_size = table[:, 1:].sum(axis=0)  # N_g
    inter = table[1:, 1:].astype(np.float64)  # N_s × N_g
    precision = inter / pred_size[:, None]
    recall = inter / gt_size[None, :]
    fscore = 2.0 * inter / (pred_size[:, None] + gt_size[None, :])

    rows, cols = linear_sum_assignment(fscore, maximize=True)
    keep = fscore[rows, cols] > 0
    rows, cols = rows[keep], cols[keep]

    matched_inter = inter[rows, cols].sum()
    P = matched_inter / pred_size.sum()
    R = matched_inter / gt_size.sum()
    bP, bR = _boundary_scores(pred_ids, gt_ids, rows + 1, cols + 1, _tolerance_px(boundary_tolerance, pred.shape))
    num_f75 = int((fscore[rows, cols] > f_threshold).sum())
    return SegmentationMetrics(
        P_n=float(precision[rows, cols].sum() / n_s),
        R_n=float(recall[rows, cols].sum() / n_g),
        F_n=float(fscore[rows, cols].sum() / max(n_s, n_g)),
        P=float(P),
        R=float(R),
        F=_harmonic(P, R),
        boundary_P=bP,
        boundary_R=bR,
        boundary_F=_harmonic(bP, bR),
        frac_F75=num_f75 / n_g,
        num_pred=n_s,
        num_gt=n_g,
        num_F75=num_f75,
    )


def object_contingency(pred_label: np.ndarray, gt_label: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(table, objects): the (segments + 1) × (objects + 1) pixel counts of every (predicted segment, ground-truth
    object) pair, row and column 0 the background, and the ids > 0 of ``gt_label`` in the order of the table's
    columns 1…; the contingency table of :func:`segmentation_metrics`. Raises :class:`InputError` as that does."""
    (_, pred_ids, n_s), (gt, gt_ids, n_g) = _label_pair(pred_label, gt_label)
    return _contingency(pred_ids, gt_ids, n_s, n_g), np.unique(gt[gt > 0])  # _compact numbered them in this order


def best_iou(pred_label: np.ndarray, gt_label: np.ndarray) -> dict[int, float]:
    """``{object id: the largest IoU of any predicted segment with it}`` for every id > 0 of ``gt_label`` (0 where
    no segment overlaps it), from the same contingency table as :func:`segmentation_metrics`. Raises
    :class:`InputError` as that does."""
    table, objects = object_contingency(pred_label, gt_label)
    if not len(objects):
        return {}
    inter = table[1:, 1:]
    union = table[1:, :].sum(axis=1)[:, None] + table[:, 1:].sum(axis=0)[None, :] - inter
    best = (inter / union).max(axis=0) if len(table) > 1 else np.zeros(len(objects))
    return {int(k): float(v) for k, v in zip(objects, best)}


def mean_metrics(results) -> dict:
    """Average a sequence of :class:`SegmentationMetrics` over frames (each frame weighs the same).

    Returns a dict with the mean of every score field (``P_n`` … ``frac_F75``, fractions in [0, 1]),
    ``num_pred`` and ``num_gt`` (mean counts per frame) and ``num_frames``.
    Raises :class:`InputError` for an empty sequence or an item of another type.
    """
    results = list(results)
    if not results:
        raise InputError("mean_metrics needs at least one SegmentationMetrics; got an empty sequence")
    for r in results:
        if not isinstance(r, SegmentationMetrics):
            raise InputError(f"mean_metrics takes SegmentationMetrics items, got {type(r).__name__}")
    out = {name: float(np.mean([getattr(r, name) for r in results])) for name in SCORE_FIELDS}
    out["num_pred"] = float(np.mean([r.num_pred for r in results]))
    out["num_gt"] = float(np.mean([r.num_gt for r in results]))
    out["num_frames"] = len(results)
    return out


def _check_label(label, name: str) -> np.ndarray:
    label = np.asarray(label)
    if label.ndim != 2:
        raise InputError(f"{name} must be an H×W label image, got shape {label.shape}")
    if label.dtype == bool:
        return label.astype(np.int64)
    if not np.issubdtype(label.dtype, np.integer):
        raise InputError(f"{name} must hold integer instance ids (0 = background), got dtype {label.dtype}")
    if label.size and label.min() < 0:
        raise InputError(f"{name} has negative ids (min {label.min()}); ids must be >= 0 with 0 = background")
    return label


def _compact(label: np.ndarray) -> tuple[np.ndarray, int]:
    """Relabel to 0..n (0 stays background, other ids in increasing order); returns (H×W int64, n)."""
    flat = label.ravel().astype(np.int64)
    if flat.size and flat.max() < _LOOKUP_MAX_ID:  # a lookup table is ~10x faster than np.unique's sort
        present = np.flatnonzero(np.bincount(flat))
        objects = present[present > 0]
        lookup = np.zeros(int(present[-1]) + 1, np.int64)
        lookup[objects] = np.arange(1, objects.size + 1)
        return lookup[flat].reshape(label.shape), int(objects.size)
    values, inverse = np.unique(flat, return_inverse=True)
    offset = 0 if values.size and values[0] == 0 else 1
    return (inverse + offset).reshape(label.shape), int(values.size - 1 + offset)


def _label_pair(pred_label, gt_label) -> tuple[tuple, tuple]:
    """Both label images checked (:class:`InputError` for a bad one or differing shapes), each as (the image, its
    compacted ids, how many segments)."""
    pred = _check_label(pred_label, "pred_label")
    gt = _check_label(gt_label, "gt_label")
    if pred.shape != gt.shape:
        raise InputError(f"pred_label shape {pred.shape} differs from gt_label shape {gt.shape}")
    return (pred, *_compact(pred)), (gt, *_compact(gt))


def _contingency(pred_ids: np.ndarray, gt_ids: np.ndarray, n_s: int, n_g: int) -> np.ndarray:
    """(n_s+1)×(n_g+1) pixel counts of every (segment, object) pair of compacted label images, row and column 0
    the background."""
    table = np.bincount((pred_ids * (n_g + 1) + gt_ids).ravel(), minlength=(n_s + 1) * (n_g + 1))
    return table.reshape(n_s + 1, n_g + 1)


def _empty_case(n_s: int, n_g: int) -> SegmentationMetrics:
    both = n_s == 0 and n_g == 0
    p = 1.0 if n_s == 0 else 0.0  # precision of no segment is vacuous
    r = 1.0 if n_g == 0 else 0.0  # recall of no object is vacuous
    f = 1.0 if both else 0.0
    return SegmentationMetrics(p, r, f, p, r, f, p, r, f, f, n_s, n_g, 0)


def _harmonic(p: float, r: float) -> float:
    return float(2.0 * p * r / (p + r)) if p + r > 0 else 0.0


def _tolerance_px(tolerance: float, shape: tuple[int, int]) -> int:
    if tolerance >= 1:
        return int(round(tolerance))
    return int(math.ceil(tolerance * math.hypot(*shape)))


def _boundaries(ids: np.ndarray) -> np.ndarray:
    """H×W bool: labelled pixels with an 8-neighbour of another id (the image edge replicates: it is no boundary)."""
    f = ids.astype(np.float32)  # exact for < 2**24 segments; OpenCV morphology has no int64
    kernel = np.ones((3, 3), np.uint8)
    border = cv2.BORDER_REPLICATE
    changes = cv2.dilate(f, kernel, borderType=border) != cv2.erode(f, kernel, borderType=border)
    return changes & (ids > 0)


def _boundary_scores(pred_ids, gt_ids, pred_match, gt_match, radius: int) -> tuple[float, float]:
    """Pooled boundary precision and recall over the matched pairs (ids in compact numbering, 1-based)."""
    pred_b, gt_b = _boundaries(pred_ids), _boundaries(gt_ids)
    pred_total, gt_total = int(pred_b.sum()), int(gt_b.sum())
    pred_boxes, gt_boxes = ndimage.find_objects(pred_ids), ndimage.find_objects(gt_ids)
    footprint = disk(radius).astype(np.uint8)
    h, w = pred_ids.shape
    pad = radius + 1
    hit_pred = hit_gt = 0
    for i, j in zip(pred_match, gt_match):
        (ps, pc), (gs, gc) = pred_boxes[i - 1], gt_boxes[j - 1]
        crop = (
            slice(max(min(ps.start, gs.start) - pad, 0), min(max(ps.stop, gs.stop) + pad, h)),
            slice(max(min(pc.start, gc.start) - pad, 0), min(max(pc.stop, gc.stop) + pad, w)),
        )
        bp = (pred_b[crop] & (pred_ids[crop] == i)).astype(np.uint8)
        bg = (gt_b[crop] & (gt_ids[crop] == j)).astype(np.uint8)
        hit_pred += int(np.count_nonzero(bp & cv2.dilate(bg, footprint)))
        hit_gt += int(np.count_nonzero(bg & cv2.dilate(bp, footprint)))
    precision = hit_pred / pred_total if pred_total else 1.0
    recall = hit_gt / gt_total if gt_total else 1.0
    return float(precision), float(recall)
