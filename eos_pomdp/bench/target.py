"""The embodied benchmark's task: a target object per scene, the pixel that names it, and the target's F.

The benchmark reads the ground truth to pose the task and to score it, never to answer: the target is the
ground-truth object lying most in the belief's uncertain regions at t = 0 (what is ambiguous comes from the method's
own first look), the task at each step is the object's centre, the pixel deepest inside it (a user pointing at it;
only the pixel reaches the method), and the score is the pixel F-measure between the predicted object under that
pixel and the target's ground-truth mask.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from eos_pomdp.planner import Task

#: A ground-truth object is a target when at least this share of its pixels lies in an uncertain region.
MIN_SHARE = 0.5


def pick_target(belief, label: np.ndarray) -> int | None:
    """The ground-truth id (of ``label``, H×W int) of the object with the largest share of its pixels inside the
    union of ``belief``'s valid regions (at least :data:`MIN_SHARE`; ties to the larger object, then the lower id),
    or ``None`` when no object lies in one."""
    area = np.asarray(belief.region_area)[np.asarray(belief.region_valid)].any(axis=0)
    best, key = None, (MIN_SHARE, 0)
    for i in np.unique(label[label > 0]):
        mask = label == i
        k = (float((area & mask).sum() / mask.sum()), int(mask.sum()))
        if k > key:
            best, key = int(i), k
    return best


def target_task(label: np.ndarray, target: int) -> Task | None:
    """The task naming object ``target`` in ``label``: its centre, the pixel farthest from its boundary (among
    equals the nearest to its centroid, then the first in row-major order), or ``None`` when the object is out of
    view."""
    mask = label == target
    if not mask.any():
        return None
    depth = distance_transform_edt(mask)
    deepest = np.argwhere(depth == depth.max())
    v, u = deepest[np.argmin(((deepest - np.argwhere(mask).mean(axis=0)) ** 2).sum(axis=1))]
    return Task((int(u), int(v)))


def target_f(pred: np.ndarray, label: np.ndarray, task: Task | None, target: int) -> float:
    """Pixel F-measure (2PR/(P+R), in [0, 1]) between the predicted object under ``task``'s pixel (``pred`` H×W
    labels; background there: an empty prediction) and ground-truth object ``target`` of ``label``; NaN when the
    target is out of view (``task`` None)."""
    if task is None:
        return float("nan")
    u, v = task.pixel
    truth = label == target
    guess = (pred == pred[v, u]) if pred[v, u] > 0 else np.zeros_like(truth)
    hit = float((guess & truth).sum())
    return 0.0 if hit == 0 else 2 * hit / float(guess.sum() + truth.sum())


__all__ = ["MIN_SHARE", "pick_target", "target_f", "target_task"]
