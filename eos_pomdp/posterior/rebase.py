"""The ``rebase`` step: the belief rebuilt on UncOS's look at t, with what the pushes taught carried over.

The tracked belief keeps what the pushes showed (which parts moved as one, each object's rigidity record, points
fused over views), but its masks are the tracker's, which drift, fray and slide onto neighbours; UncOS's look at t
has the masks of now. ``rebase`` takes the look at t as the belief's structure — its confident objects and its
regions' readings — and carries the evidence over mask by mask: a fresh mask that matches a tracked object (IoU
``iou`` or more) takes over that object's fused points and rigidity record, and each reading of a fresh region is
weighted by how far the tracked belief holds its masks as objects (``gain``·Σ_o a_o·log q(p_o), as the ``fresh``
step weighs the tracked readings by the look at t). It runs last, so the steps before it correct the tracked
belief whose evidence it carries; the next update tracks the rebased objects.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.errors import CapacityError
from eos_pomdp.perception.masks import iou_matrix
from eos_pomdp.perception.table import TablePlane
from eos_pomdp.posterior.config import RebaseConfig
from eos_pomdp.posterior.context import UpdateContext
from eos_pomdp.posterior.evidence import per_object_log_likelihoods

#: Per-object fields a fresh object takes over from the tracked object it matches.
CARRIED = ("points", "point_valid", "wholeness", "score_sum", "weight_sum", "score_history", "weight_history")


@dataclasses.dataclass(frozen=True)
class RebaseInfo:
    """What ``rebase`` did: ``matched`` (fresh object, tracked object) pairs whose evidence was carried over;
    ``kept``: why the tracked belief was kept instead (the look at t holds no object, or does not fit the belief's
    capacity)."""

    matched: tuple[tuple[int, int], ...] = ()
    kept: str | None = None


def rebase_log_likelihoods(fresh: B.FactoredBelief, tracked: B.FactoredBelief, match: np.ndarray,
                           config: RebaseConfig) -> np.ndarray:
    """(R, Hmax) log-likelihood of each reading of ``fresh`` under the ``tracked`` belief: ``gain``·Σ_o a_o·log
    q(p_o), a_o the object's share of the reading's pixels, p_o the tracked belief's probability that the tracked
    object matching o (``match`` (O_fresh,), −1 = none) is one object (:func:`~eos_pomdp.belief.whole_and_alone`;
    0 without a match)."""
    p_tracked = np.asarray(B.whole_and_alone(tracked), np.float64)
    p = np.where(match >= 0, p_tracked[np.maximum(match, 0)], 0.0)
    return per_object_log_likelihoods(fresh, np.log(config.floor + (1.0 - config.floor) * p), config.gain)


def _matches(fresh: B.FactoredBelief, tracked: B.FactoredBelief, iou: float) -> np.ndarray:
    """(O_fresh,) the tracked object whose mask each fresh object's matches best at IoU ``iou`` or more (−1: none)."""
    mine, theirs = np.flatnonzero(np.asarray(fresh.object_valid)), np.flatnonzero(np.asarray(tracked.object_valid))
    match = np.full(fresh.capacity.objects, -1)
    if len(mine) and len(theirs):
        overlap = iou_matrix(np.asarray(fresh.masks)[mine], np.asarray(tracked.masks)[theirs])
        best = overlap.argmax(axis=1)
        ok = overlap[np.arange(len(mine)), best] >= iou
        match[mine[ok]] = theirs[best[ok]]
    return match


def _carried(fresh: B.FactoredBelief, tracked: B.FactoredBelief, match: np.ndarray) -> B.FactoredBelief:
    """``fresh`` with each matched object's :data:`CARRIED` fields taken from its tracked object."""
    to = np.flatnonzero(match >= 0)
    if not len(to):
        return fresh
    changes = {}
    for name in CARRIED:
        field = np.array(getattr(fresh, name))
        field[to] = np.asarray(getattr(tracked, name))[match[to]]
        changes[name] = jax.device_put(field)
    return fresh.replace(**changes, step=tracked.step)


def rebase(ctx: UpdateContext, config: RebaseConfig) -> tuple[UpdateContext, RebaseInfo]:
    """The belief rebuilt on ``ctx.fresh`` in the tracked belief's table frame, with each matched object's
    evidence carried over and each fresh reading reweighted by :func:`rebase_log_likelihoods`; the tracked belief
    when the look finds nothing (a look that misses every object is not evidence that they left) or does not fit."""
    tracked, seg = ctx.belief, ctx.fresh
    if not (len(seg.confident) or seg.regions):
        return ctx, RebaseInfo(kept="the look at t holds no object")
    T = np.asarray(tracked.table_from_camera, np.float64)
    table = (dataclasses.replace(seg.table, table_from_camera=T) if seg.table is not None
             else TablePlane(np.linalg.inv(T)[:3, 2], float(T[2, 3]), T, np.zeros((0, 2))))
    try:
        fresh = B.from_segmentation(seg, ctx.rgb, ctx.depth, ctx.K, tracked.config, table=table)
    except CapacityError as e:
        return ctx, RebaseInfo(kept=str(e))
    # never below the tracked belief's buckets: the steps of the next update pad the prior to the belief's
    fresh = B.grow(fresh, B.Capacity(*map(max, fresh.capacity, tracked.capacity)))
    match = _matches(fresh, tracked, config.iou)
    # the look at t counted as every object's ``perceived`` (the ``fresh`` step's reference at t+1)
    fresh = _carried(fresh, tracked, match).replace(perceived=B.whole_and_alone(fresh))
    if fresh.num_regions:
        fresh, _ = B.reweight(fresh, rebase_log_likelihoods(fresh, tracked, match, config))
    pairs = tuple((int(i), int(match[i])) for i in np.flatnonzero(match >= 0))
    return ctx.replace(belief=fresh), RebaseInfo(matched=pairs)


__all__ = ["CARRIED", "RebaseInfo", "rebase", "rebase_log_likelihoods"]
