"""The evidence steps: move the objects to t (``fuse``) and reweight the hypotheses by what the push showed.

Each reweighting step builds an (R, Hmax) table of log-likelihoods and hands it to
:func:`~eos_pomdp.belief.reweight`:

- ``coherence`` — the motion read as evidence between a region's hypotheses (the paper's score averages each
  object's rigidity, which barely moves a hypothesis against UncOS's weights). A hypothesis is as likely as its
  moved objects are rigid, log L(h) = ``rigid_gain``·Σ_o a_o·log s_o (a_o: the object's share of the hypothesis'
  pixels — the parts of a split cover what the whole covered); two of its touching objects that moved as one rigid
  body cost it ``comotion_cost``, since separate objects seldom move as one; two of its touching objects that moved
  apart earn it ``separation_gain`` times the lower step score of the moved ones, once per hypothesis (the step
  score barely sees a box slide off its neighbour along their shared flat top, so the whole still registers well).
- ``likelihood`` — every top world of the belief at t−1 simulates the executed push; the tempered robust likelihood
  of the observed depth reweights the hypotheses (Bayes).
- ``fresh`` — UncOS on the frame at t takes a new look at every region a push moved, and it replaces the look
  counted before (the belief's ``perceived``): a reading UncOS gives on every frame (two colours of one object read
  as two objects) is counted once, while one the push changed (two boxes pushed apart, now plainly two) moves the
  weights. A region whose objects all stood still is not reweighted; its new look is kept.
- ``coverage`` — the hypotheses of a region are alternative readings of the same pixels, but an update can leave
  one with less (a split whose parts tracked onto one of the two objects it held, a part that shrank); such a
  reading predicts table where the camera sees an object.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.camera import Intrinsics, backproject
from eos_pomdp.errors import EmptySceneError, InputError
from eos_pomdp.perception.hypotheses import SegmentationHypotheses
from eos_pomdp.models.rollout import (BeliefWorlds, RolloutConfig, WorldPrediction, hypothesis_log_likelihoods,
                                      predict_push)
from eos_pomdp.perception.masks import areas, iou_matrix
from eos_pomdp.posterior.config import (CoherenceConfig, CoMotionConfig, CoverageConfig, FreshConfig, FuseConfig,
                                        LikelihoodStepConfig, RegisterConfig)
from eos_pomdp.posterior.context import UpdateContext, camera_points, motion_gap, moved_as_one, to_table, touching
from eos_pomdp.push import Push
from eos_pomdp.tracking import apply_transform, downsample_depth, fuse_points, world_log_likelihoods


@dataclasses.dataclass(frozen=True)
class FuseInfo:
    """What ``fuse`` did: ``fused``, the objects whose moved points were fused with the new ones; ``replaced``, those
    that did not move as one body and keep only the points under their mask at t."""

    fused: tuple[int, ...]
    replaced: tuple[int, ...]


@dataclasses.dataclass(frozen=True)
class EvidenceInfo:
    """What a reweighting step did: ``table`` (R, Hmax) the log-likelihoods it applied and ``reweight`` the
    reweighting's diagnostics; both None when the step had nothing to read (no region, nothing moved, no push)."""

    table: np.ndarray | None = None
    reweight: B.ReweightInfo | None = None


def _pixel_shares(size: np.ndarray, objs) -> np.ndarray:
    """a_o: each of a hypothesis' objects' share of its pixels (``size``: every object's pixel count, at least 1;
    the parts of a split cover what the whole covered)."""
    return size[objs] / size[objs].sum()


def per_object_log_likelihoods(belief: B.FactoredBelief, per_object: np.ndarray, gain: float,
                               regions=None) -> np.ndarray:
    """(R, Hmax) ``gain``·Σ_o a_o·``per_object[o]`` for every reading of ``regions`` (default: every valid region;
    0 elsewhere), a_o each object's share of the reading's pixels (:func:`_pixel_shares`)."""
    table = np.zeros(np.asarray(belief.hyp_valid).shape)
    size = np.maximum(areas(np.asarray(belief.masks)), 1).astype(np.float64)
    for r in np.flatnonzero(np.asarray(belief.region_valid)) if regions is None else regions:
        for j, objs in belief.hypothesis_slots(int(r)):
            table[r, j] = gain * float(np.sum(_pixel_shares(size, objs) * per_object[objs]))
    return table


def _reweighted(ctx: UpdateContext, table: np.ndarray) -> tuple[UpdateContext, EvidenceInfo]:
    b, info = B.reweight(ctx.belief, table)
    return ctx.replace(belief=b), EvidenceInfo(table, info)


# -- fuse and coherence -----------------------------------------------------------------------------------------
def fuse(ctx: UpdateContext, config: FuseConfig, *, seed: int) -> tuple[UpdateContext, FuseInfo]:
    """η^t = T·η^{t−1} ∪ points under the tracked mask (only the new points for an object that did not move as one
    body), and the tracked masks, for every tracked object; region areas with them."""
    b = ctx.belief
    P = b.config.points_per_object
    points, pvalid, masks = np.array(b.points), np.array(b.point_valid), np.array(b.masks)
    split_wholes = {whole for whole, _, _ in ctx.splits}  # already at t: the union of its parts (split step)
    fused, replaced = [], []
    for k, i in enumerate(ctx.tracked):
        if i in split_wholes:
            continue
        mask = ctx.track.masks_next[k]
        new = backproject(ctx.depth, ctx.K, mask)
        moved = apply_transform(ctx.transforms[i], camera_points(b, i))
        rigid = ctx.weights[i] <= 0 or ctx.scores[i] >= config.rigid_score
        if rigid or len(new) < 4:
            points_t = fuse_points(moved, new, 4 * P, seed, voxel_size=config.voxel)
            fused.append(int(i))
        else:  # did not move as one body: its old points are not where T puts them
            points_t = new
            replaced.append(int(i))
        points[i], pvalid[i] = B.subsample_points(to_table(b, points_t), P)
        masks[i] = mask
    b = B.refresh_region_areas(b.replace(points=jax.device_put(np.asarray(points, np.float32)),
                                         point_valid=jax.device_put(pvalid), masks=jax.device_put(masks)))
    return ctx.replace(belief=b), FuseInfo(tuple(fused), tuple(replaced))


def motion_log_likelihoods(belief: B.FactoredBelief, config: CoherenceConfig, comotion: CoMotionConfig,
                           scores: np.ndarray, weights: np.ndarray, gap, as_one) -> np.ndarray:
    """(R, Hmax) log-likelihood of an observed motion under each reading of ``belief`` (the module docstring):
    ``scores`` and ``weights`` (O,) each object's step score and displacement (0: unmoved), ``gap(a, c)`` the
    distance between where two objects' motions put their points (:func:`motion_gap`) and ``as_one(a, c, gap)``
    whether one rigid motion moved both (:func:`moved_as_one`)."""
    R, Hm = np.asarray(belief.hyp_valid).shape
    table = np.zeros((R, Hm))
    masks = np.asarray(belief.masks)
    moved = weights > 0
    size = np.maximum(areas(masks), 1).astype(np.float64)
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        for j, objs in belief.hypothesis_slots(int(r)):
            objs = np.asarray(objs, np.int64)
            if not moved[objs].any():
                continue
            share = _pixel_shares(size, objs)
            log_s = np.log(np.clip(scores[objs], 1e-3, 1.0))
            ll = config.rigid_gain * float(np.sum(np.where(moved[objs], share * log_s, 0.0)))
            far = weights[objs] >= comotion.min_move
            apart = 0.0  # the lowest moved step score of the best touching pair that moved apart
            pairs = zip(*np.nonzero(np.triu(touching(masks[objs]), 1))) if far.any() else ()
            for a, c in pairs:
                pair = objs[[a, c]]
                if not far[[a, c]].any():
                    continue
                g = gap(int(pair[0]), int(pair[1]))
                if far[[a, c]].all() and as_one(int(pair[0]), int(pair[1]), g):
                    ll -= config.comotion_cost
                elif g >= max(config.separation_gap, config.separation_share * weights[pair].max()):
                    apart = max(apart, min(scores[o] for o in pair if moved[o]))
            ll += config.separation_gain * apart
            table[r, j] = ll
    return table


def coherence_log_likelihoods(ctx: UpdateContext, config: CoherenceConfig, *,
                              register: RegisterConfig = RegisterConfig(),
                              comotion: CoMotionConfig = CoMotionConfig()) -> np.ndarray:
    """(R, Hmax) log-likelihood of the observed motion under each hypothesis of the tracked belief
    (:func:`motion_log_likelihoods` with the tracked objects' motions)."""
    return motion_log_likelihoods(ctx.belief, config, comotion, ctx.scores, ctx.weights,
                                  gap=lambda a, c: motion_gap(ctx, a, c),
                                  as_one=lambda a, c, g: moved_as_one(ctx, comotion, register, a, c, g))


def coherence(ctx: UpdateContext, config: CoherenceConfig, *, register: RegisterConfig = RegisterConfig(),
              comotion: CoMotionConfig = CoMotionConfig()) -> tuple[UpdateContext, EvidenceInfo]:
    """Reweight the hypotheses by :func:`coherence_log_likelihoods` (after ``fuse``: objects' points at t)."""
    if not ctx.belief.num_regions or not (ctx.weights > 0).any():
        return ctx, EvidenceInfo()
    return _reweighted(ctx, coherence_log_likelihoods(ctx, config, register=register, comotion=comotion))


# -- likelihood -------------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class WorldEvidence:
    """The executed push in the belief's top W worlds against what the camera saw, at the render size h×w:
    ``prediction`` (:class:`~eos_pomdp.models.rollout.WorldPrediction`), ``previous`` and ``observed`` (h, w) the
    depth before and after the push pooled to h×w (metres, 0 = missing), ``expected`` (W, h, w) what each world
    expects to see (:meth:`~eos_pomdp.models.rollout.WorldPrediction.expected_observation`) and
    ``log_likelihood`` (W,) the robust log-likelihood of ``observed`` under each world."""

    prediction: WorldPrediction
    previous: np.ndarray
    observed: np.ndarray
    expected: np.ndarray
    log_likelihood: np.ndarray


def world_evidence(prior: B.FactoredBelief, push: Push, prev_depth: np.ndarray, depth: np.ndarray, K: Intrinsics,
                   config: LikelihoodStepConfig, world: RolloutConfig = RolloutConfig(), *,
                   worlds: BeliefWorlds | None = None) -> WorldEvidence:
    """Simulate ``push`` (table frame) in the top worlds of ``prior`` (the belief at t−1, built from ``prev_depth``)
    and score the depth at t (``depth``, H×W metres, intrinsics ``K``) under each (``world``: the world models, the
    planner's ``rollout``; ``worlds``: those worlds already reconstructed, as
    :func:`~eos_pomdp.models.rollout.predict_push` takes them). Raises :class:`EmptySceneError` when no world has
    an object, :class:`InputError` when an object cannot be reconstructed."""
    pred = predict_push(prior, push, world, depth=prev_depth, worlds=worlds)
    h, w = pred.depth.shape[1:]
    observed, _ = downsample_depth(depth, K, (h, w), mode=config.pool)
    previous, _ = downsample_depth(prev_depth, K, (h, w), mode=config.pool)
    expected = pred.expected_observation(previous, config.change)
    return WorldEvidence(pred, previous, observed, expected,
                         world_log_likelihoods(observed, expected, config=config.depth))


def likelihood(ctx: UpdateContext, config: LikelihoodStepConfig, *, world: RolloutConfig = RolloutConfig()
               ) -> tuple[UpdateContext, EvidenceInfo]:
    """Reweight hypotheses by the likelihood of the observed depth under each world's simulated push outcome
    (:func:`world_evidence`; ``world``: the world models, the planner's ``rollout``)."""
    if ctx.push is None or not ctx.prior.num_regions:
        return ctx, EvidenceInfo()
    try:
        ev = world_evidence(ctx.prior, ctx.push, ctx.prev_depth, ctx.depth, ctx.K, config, world)
    except (EmptySceneError, InputError):  # nothing to simulate, or an object too thin to reconstruct
        return ctx, EvidenceInfo()
    return _reweighted(ctx, hypothesis_log_likelihoods(ctx.prior, ev.prediction, ev.log_likelihood))


# -- fresh ------------------------------------------------------------------------------------------------------
def fresh_object_probabilities(masks: np.ndarray, seg: SegmentationHypotheses, iou: float) -> np.ndarray:
    """(N,) for each of ``masks`` (N×H×W), the probability that segmentation ``seg`` makes an object of it: 1 where a
    confident mask of ``seg`` matches it with IoU ``iou`` or more, else the largest over ``seg``'s regions of the
    summed (normalised) weight of the readings that hold a matching mask; 0 where nothing matches."""
    p = np.zeros(len(masks))
    readings = [h.masks for region in seg.regions for h in region.hypotheses]
    if not len(masks) or not (len(seg.confident) or readings):
        return p
    match = iou_matrix(masks, np.concatenate([seg.confident.reshape(-1, *masks.shape[1:])] + readings)) >= iou
    n = len(seg.confident)
    p[match[:, :n].any(axis=1)] = 1.0
    for region in seg.regions:
        w = region.weights / region.weights.sum()
        held = []
        for h in region.hypotheses:
            held.append(match[:, n:n + h.num_objects].any(axis=1))
            n += h.num_objects
        p = np.maximum(p, np.stack(held, axis=1) @ w)
    return p


def _fresh_probabilities(ctx: UpdateContext, config: FreshConfig) -> np.ndarray:
    """(O,) :func:`fresh_object_probabilities` of the belief's valid objects under ``ctx.fresh`` (NaN for empty
    slots)."""
    b = ctx.belief
    valid = np.flatnonzero(np.asarray(b.object_valid))
    p = np.full(b.capacity.objects, np.nan)
    p[valid] = fresh_object_probabilities(np.asarray(b.masks)[valid], ctx.fresh, config.iou)
    return p


def fresh_log_likelihoods(ctx: UpdateContext, config: FreshConfig, p: np.ndarray | None = None) -> np.ndarray:
    """(R, Hmax) log-likelihood of UncOS's new look at the frame at t, against the look counted before, under each
    hypothesis of a region a push moved: log L(h) = ``gain``·Σ_o a_o·(log q(p_o) − log q(p_o^before)), p_o the
    probability that the fresh segmentation makes an object of o's mask (:func:`fresh_object_probabilities`),
    p_o^before the belief's ``perceived``. ``p``: :func:`_fresh_probabilities`, if already computed."""
    b = ctx.belief
    p = _fresh_probabilities(ctx, config) if p is None else p
    before = np.asarray(b.perceived, np.float64)
    before = np.where(np.isnan(before), p, before)  # an object no look has counted yet: nothing changed
    q = lambda x: np.log(config.floor + (1.0 - config.floor) * np.nan_to_num(x))  # noqa: E731
    moved = ctx.weights > 0
    pushed = [r for r in np.flatnonzero(np.asarray(b.region_valid))
              if any(moved[objs].any() for _, objs in b.hypothesis_slots(int(r)))]
    return per_object_log_likelihoods(b, q(p) - q(before), config.gain, pushed)


def fresh(ctx: UpdateContext, config: FreshConfig) -> tuple[UpdateContext, EvidenceInfo]:
    """Reweight the hypotheses of moved regions by :func:`fresh_log_likelihoods` (after ``refresh``: masks at t) and
    keep the new look as every object's ``perceived``."""
    if ctx.fresh is None:
        return ctx, EvidenceInfo()
    p = _fresh_probabilities(ctx, config)
    out, info = ctx, EvidenceInfo()
    if ctx.belief.num_regions and ctx.weights is not None and (ctx.weights > 0).any():
        out, info = _reweighted(ctx, fresh_log_likelihoods(ctx, config, p))
    return out.replace(belief=out.belief.replace(perceived=jax.device_put(np.asarray(p, np.float32)))), info


# -- coverage ---------------------------------------------------------------------------------------------------
def coverage_log_likelihoods(ctx: UpdateContext, config: CoverageConfig) -> np.ndarray:
    """(R, Hmax) log-likelihood of the foreground at t under each hypothesis: −``cost`` times the share of its
    region's foreground (what any of the region's hypotheses covers and no object outside the region holds) that
    the hypothesis' objects leave uncovered, beyond ``tolerance`` (the readings UncOS samples differ by a few
    boundary pixels)."""
    b = ctx.belief
    table = np.zeros(np.asarray(b.hyp_valid).shape)
    masks = np.asarray(b.masks) & ctx.require_foreground()[None]
    valid = np.asarray(b.object_valid)
    for r in np.flatnonzero(np.asarray(b.region_valid)):
        cols, hyps = np.flatnonzero(np.asarray(b.hyp_valid)[r]), b.region_hypotheses(int(r))
        outside = masks[valid & ~np.isin(np.arange(len(valid)), sum(hyps, []))].any(axis=0)
        cover = np.stack([masks[objs].any(axis=0) for objs in hyps]) & ~outside
        whole = cover.any(axis=0).sum()
        if len(cols) > 1 and whole:
            missing = 1.0 - cover.sum(axis=(1, 2)) / whole
            table[r, cols] = -config.cost * np.maximum(missing - config.tolerance, 0.0)
    return table


def coverage(ctx: UpdateContext, config: CoverageConfig) -> tuple[UpdateContext, EvidenceInfo]:
    """Reweight the hypotheses by :func:`coverage_log_likelihoods` (after ``refresh``: the masks at t)."""
    if not ctx.belief.num_regions:
        return ctx, EvidenceInfo()
    return _reweighted(ctx, coverage_log_likelihoods(ctx, config))


__all__ = ["FuseInfo", "EvidenceInfo", "WorldEvidence", "fuse", "motion_log_likelihoods", "coherence_log_likelihoods",
           "coherence",
           "world_evidence", "likelihood",
           "fresh_object_probabilities", "fresh_log_likelihoods", "fresh", "coverage_log_likelihoods", "coverage",
           "per_object_log_likelihoods"]
