"""How well a stack of object masks explains the ground-truth objects of one image region.

Used for evaluation only (the single-image oracle of UncOS, the calibration of the belief's region posteriors):
the ground truth never reaches the method.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from eos_pomdp.errors import InputError

#: Pairwise overlap measures of two masks with intersection i and areas a, b.
MEASURES = {
    "f": lambda i, a, b: 2 * i / np.maximum(a + b, 1),
    "iou": lambda i, a, b: i / np.maximum(a + b - i, 1),
}


def region_object_ids(gt_label: np.ndarray, area: np.ndarray) -> np.ndarray:
    """[n] the ground-truth objects of a region: the ids > 0 of the H×W non-negative label image ``gt_label`` with
    at least half of their pixels inside the H×W bool ``area``, ascending."""
    gt, area = np.asarray(gt_label), np.asarray(area, dtype=bool)
    if gt.shape != area.shape:
        raise InputError(f"ground-truth labels {gt.shape} and region area {area.shape} differ in shape")
    ids, inside = np.unique(gt[area], return_counts=True)
    total = np.bincount(gt.ravel())[ids]
    return ids[(ids > 0) & (inside >= 0.5 * total)]


def region_objects(gt_label: np.ndarray, area: np.ndarray) -> np.ndarray:
    """[n,H,W] bool: the ground-truth objects of :func:`region_object_ids`, each clipped to the H×W bool
    ``area``."""
    gt, area = np.asarray(gt_label), np.asarray(area, dtype=bool)
    ids = region_object_ids(gt, area)
    if not len(ids):
        return np.zeros((0, *gt.shape), dtype=bool)
    return np.stack([(gt == i) & area for i in ids])


def matched_overlap(masks: np.ndarray, gt_masks: np.ndarray, measure: str = "f") -> float:
    """The sum of ``measure`` ("f": pixel F-measure, "iou") over Hungarian-matched (mask, object) pairs of two
    [k,H,W] / [n,H,W] bool stacks, over max(k, n): the mean over objects, where an unmatched mask or object counts
    0. 1 when both are empty, 0 when only one is."""
    if measure not in MEASURES:
        raise InputError(f"unknown overlap measure {measure!r}; known: {sorted(MEASURES)}")
    if len(masks) == 0 or len(gt_masks) == 0:
        return float(len(masks) == len(gt_masks))
    a = np.asarray(masks).reshape(len(masks), -1).astype(np.float32)
    b = np.asarray(gt_masks).reshape(len(gt_masks), -1).astype(np.float32)
    score = MEASURES[measure](a @ b.T, a.sum(1)[:, None], b.sum(1)[None, :])
    r, c = linear_sum_assignment(score, maximize=True)
    return float(score[r, c].sum() / max(len(masks), len(gt_masks)))


__all__ = ["MEASURES", "matched_overlap", "region_object_ids", "region_objects"]
