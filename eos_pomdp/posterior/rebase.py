"""The ``rebase`` step: the belief rebuilt on UncOS's look at t, with what the pushes taught carried over.

The tracked belief keeps what the pushes showed (which parts moved as one, each object's rigidity record, points
fused over views), but its masks are the tracker's, which drift, fray and slide onto neighbours; UncOS's look at t
has the masks of now. ``rebase`` takes the look at t as the belief's structure — its confident objects and its
regions' readings — and carries the evidence over mask by mask: a fresh mask that matches a tracked object (IoU
``iou`` or more) takes over that object's fused points and rigidity record, and each reading of a fresh region is
weighted by how far the tracked belief holds its masks as objects (``gain``·Σ_o a_o·log q(p_o), as the ``fresh``
step weighs the tracked readings by the look at t) and by what the push showed of it, which the look at t has not
seen: the ``coherence`` step's log-likelihood of the reading, each fresh object moved as the moved tracked object
under it (two pieces of one tracked object moved as one; ``motion`` times it). Where the push moved nothing, the
look at t is only another look at what the tracked belief has seen, and the tracked belief's opinion counts at
``still_gain`` (a re-read of an unmoved region would otherwise replace what every earlier look said). It runs last,
so the steps before it correct the tracked belief whose evidence it carries; the next update tracks the rebased
objects.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.errors import CapacityError
from eos_pomdp.perception.table import TablePlane
from eos_pomdp.perception.masks import areas, intersections, iou_matrix
from eos_pomdp.posterior.config import CoherenceConfig, CoMotionConfig, RebaseConfig, RegisterConfig
from eos_pomdp.posterior.context import UpdateContext, motion_gap, moved_as_one
from eos_pomdp.posterior.evidence import motion_log_likelihoods, per_object_log_likelihoods

#: Per-object fields a fresh object takes over from the tracked object it matches.
CARRIED = ("points", "point_valid", "wholeness", "score_sum", "weight_sum", "score_history", "weight_history")


@dataclasses.dataclass(frozen=True)
class RebaseInfo:
    """What ``rebase`` did: ``matched`` (fresh object, tracked object) pairs whose evidence was carried over;
    ``motion`` (R, Hmax): the push's log-likelihoods it gave the fresh readings (None: none read); ``kept``: why the
    tracked belief was kept instead (the look at t holds no object, or does not fit the belief's capacity)."""

    matched: tuple[tuple[int, int], ...] = ()
    motion: np.ndarray | None = None
    kept: str | None = None


def rebase_log_likelihoods(fresh: B.FactoredBelief, tracked: B.FactoredBelief, match: np.ndarray,
                           config: RebaseConfig, still: np.ndarray | None = None) -> np.ndarray:
    """(R, Hmax) log-likelihood of each reading of ``fresh`` under the ``tracked`` belief: Σ_o g_o·a_o·log q(p_o),
    a_o the object's share of the reading's pixels, p_o the tracked belief's probability that the tracked object
    matching o (``match`` (O_fresh,), −1 = none) is one object (:func:`~eos_pomdp.belief.whole_and_alone`; 0
    without a match), g_o = ``still_gain`` where ``still`` (O_fresh,) bool (default none) says the push moved
    nothing under o, ``gain`` elsewhere."""
    p_tracked = np.asarray(B.whole_and_alone(tracked), np.float64)
    p = np.where(match >= 0, p_tracked[np.maximum(match, 0)], 0.0)
    g = np.where(still if still is not None else False, config.still_gain, config.gain)
    return per_object_log_likelihoods(fresh, g * np.log(config.floor + (1.0 - config.floor) * p), 1.0)


def _best_tracked(fresh: B.FactoredBelief, tracked: B.FactoredBelief, theirs: np.ndarray, allowed) -> np.ndarray:
    """(O_fresh,) for each valid fresh object, the one of the tracked objects ``theirs`` whose mask it overlaps at
    the highest IoU among those ``allowed(masks, on, iou)`` admits ((n_fresh, n_theirs) bool; −1: none)."""
    mine = np.flatnonzero(np.asarray(fresh.object_valid))
    out = np.full(fresh.capacity.objects, -1)
    if len(mine) and len(theirs):
        masks, on = np.asarray(fresh.masks)[mine], np.asarray(tracked.masks)[theirs]
        iou = iou_matrix(masks, on)
        overlap = np.where(allowed(masks, on, iou), iou, -np.inf)
        best = overlap.argmax(axis=1)
        ok = np.isfinite(overlap[np.arange(len(mine)), best])
        out[mine[ok]] = theirs[best[ok]]
    return out


def _matches(fresh: B.FactoredBelief, tracked: B.FactoredBelief, iou: float) -> np.ndarray:
    """(O_fresh,) the tracked object whose mask each fresh object's matches best at IoU ``iou`` or more (−1: none)."""
    return _best_tracked(fresh, tracked, np.flatnonzero(np.asarray(tracked.object_valid)),
                         lambda masks, on, overlap: overlap >= iou)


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


def _per_tracked(ctx: UpdateContext, values: np.ndarray) -> np.ndarray:
    """``values`` (one per object when the motion was registered) padded with 0 to the tracked belief's capacity,
    which later steps may have grown."""
    return np.pad(values, (0, ctx.belief.capacity.objects - len(values)))


def movers(fresh: B.FactoredBelief, ctx: UpdateContext, cover: float) -> np.ndarray:
    """(O_fresh,) the moved tracked object each fresh object moved as: of the tracked objects that moved
    (``ctx.weights`` > 0) and cover ``cover`` or more of its pixels, the one of highest IoU (−1: none)."""
    tracked = ctx.belief
    theirs = np.flatnonzero((_per_tracked(ctx, ctx.weights) > 0) & np.asarray(tracked.object_valid))

    def covering(masks, on, iou):
        return (intersections(masks, on) / np.maximum(areas(masks), 1)[:, None] >= cover) & (iou > 0)

    return _best_tracked(fresh, tracked, theirs, covering)


def motion_evidence(fresh: B.FactoredBelief, ctx: UpdateContext, src: np.ndarray, config: RebaseConfig,
                    coherence: CoherenceConfig, comotion: CoMotionConfig, register: RegisterConfig) -> np.ndarray:
    """(R, Hmax) ``motion`` times the log-likelihood of the push's motion under each reading of ``fresh``
    (:func:`~eos_pomdp.posterior.evidence.motion_log_likelihoods`), each fresh object moved as its tracked mover
    ``src`` (:func:`movers`): two fresh objects on one mover moved as one; on two, as the tracked belief judges
    them."""
    has = src >= 0
    weights = np.where(has, _per_tracked(ctx, ctx.weights)[src], 0.0)
    scores = np.where(has, _per_tracked(ctx, ctx.scores)[src], 0.0)

    def gap(a, c):  # a fresh object without a mover stood still
        if src[a] == src[c]:
            return 0.0
        mover, other = (a, c) if has[a] else (c, a)
        return motion_gap(ctx, int(src[mover]), int(src[other]) if has[other] else None)

    def as_one(a, c, g):
        return bool(src[a] == src[c]) or moved_as_one(ctx, comotion, register, int(src[a]), int(src[c]), g)

    return config.motion * motion_log_likelihoods(fresh, coherence, comotion, scores, weights, gap, as_one)


def rebase(ctx: UpdateContext, config: RebaseConfig, *, coherence: CoherenceConfig | None = CoherenceConfig(),
           comotion: CoMotionConfig = CoMotionConfig(), register: RegisterConfig = RegisterConfig()
           ) -> tuple[UpdateContext, RebaseInfo]:
    """The belief rebuilt on ``ctx.fresh`` in the tracked belief's table frame, with each matched object's
    evidence carried over and each fresh reading reweighted by :func:`rebase_log_likelihoods`; the tracked belief
    when the look finds nothing (a look that misses every object is not evidence that they left) or does not fit.
    ``coherence``, ``comotion``, ``register``: how the push's motion is read (:func:`motion_evidence`; ``coherence``
    None: not read)."""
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
    motion = None
    if fresh.num_regions:
        pushed = ctx.weights is not None and (ctx.weights > 0).any()
        src = movers(fresh, ctx, config.cover) if pushed else np.full(fresh.capacity.objects, -1)
        log_lik = rebase_log_likelihoods(fresh, tracked, match, config, still=src < 0)
        if coherence is not None and config.motion and pushed:
            motion = motion_evidence(fresh, ctx, src, config, coherence, comotion, register)
            log_lik = log_lik + motion
        fresh, _ = B.reweight(fresh, log_lik)
    pairs = tuple((int(i), int(match[i])) for i in np.flatnonzero(match >= 0))
    return ctx.replace(belief=fresh), RebaseInfo(matched=pairs, motion=motion)


__all__ = ["CARRIED", "RebaseInfo", "movers", "motion_evidence", "rebase", "rebase_log_likelihoods"]
