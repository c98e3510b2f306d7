"""The structure steps: what the belief's objects and readings are, read from how they moved.

- ``split``: an object whose flow one rigid motion does not explain was probably two. Its t−1 mask is split by
  motion, the parts are tracked and added as objects, and the split enters as a hypothesis of its region at prior
  odds against the reading it refines (a confident object opens a region ``[[whole], [part_a, part_b]]``); the
  whole becomes the union of the parts at t (what its hypotheses claim is one object). The whole is first
  registered again from each part's motion, so a rigid whole is not split for its own poor registration; and since
  two parts always fit at least as well as their whole, a split is kept only when one part's own motion explains it
  clearly better than the whole's motion does (otherwise it would win by overfitting noisy flow).
- ``join`` (the counterpart of ``split``): UncOS may cut one object into pieces of two units of the belief (two
  regions, a region and a confident object, or two confident objects), and then no reading makes it whole. Two
  touching objects of the most likely world at t−1 in two units that moved as one rigid body and together make a
  convex shape (separate objects pushed into each other move as one too, but seldom make one convex outline) may
  be one: their units become one region holding every pair of their readings side by side and, beside each pair
  holding both pieces, the reading with the pieces as one object (UncOS never read them so: its ``perceived`` is
  0). ``coherence`` then charges the readings that keep the pieces apart, and later pushes and looks decide.
- ``wholeness``: the paper's displacement-weighted average of step scores
  (:func:`eos_pomdp.belief.update_wholeness`).
- ``merge``: refreshed masks can make two hypotheses of a region say the same (a fragment that grew back to the
  whole object it was a fragment of). Readings whose objects match one to one are one reading: their weights add
  up in the more probable one, and a region left with one reading is resolved. Otherwise the region keeps the
  entropy of two names for one reading, and the planner goes on pushing it instead of a region in doubt.
"""

from __future__ import annotations

import dataclasses

import cv2
import jax
import numpy as np
from scipy.optimize import linear_sum_assignment
from skimage.morphology import convex_hull_image

from eos_pomdp import belief as B
from eos_pomdp.camera import backproject
from eos_pomdp.errors import CapacityError
from eos_pomdp.perception.masks import iou_matrix
from eos_pomdp.posterior.config import (CoMotionConfig, FuseConfig, JoinConfig, MergeConfig, RegisterConfig,
                                        SplitConfig, WholenessConfig)
from eos_pomdp.posterior.context import (UpdateContext, best_step_score, camera_points, fit_objects,
                                         flow_displacement, motion_gap, moved_as_one, step_score, to_table,
                                         touching)
from eos_pomdp.tracking import MaskTracker, apply_transform, fuse_points, seen_agreement, split_mask_by_motion


@dataclasses.dataclass(frozen=True)
class SplitInfo:
    """What ``split`` did: ``splits``, the (object, part_a, part_b) triples added (also ``ctx.splits``)."""

    splits: tuple[tuple[int, int, int], ...]


@dataclasses.dataclass(frozen=True)
class JoinInfo:
    """What ``join`` did: ``joins``, the (piece_a, piece_b, joined object) triples added."""

    joins: tuple[tuple[int, int, int], ...]


@dataclasses.dataclass(frozen=True)
class MergeInfo:
    """What ``merge`` did: ``merged``, the (region, kept, dropped) hypotheses merged."""

    merged: tuple[tuple[int, int, int], ...]


# -- split ------------------------------------------------------------------------------------------------------
def _add_split(belief: B.FactoredBelief, whole: int, parts: list[int], odds: float) -> B.FactoredBelief:
    """Add hypothesis 'whole → parts' beside every hypothesis holding ``whole``, ``odds`` times as probable as its
    parent (the evidence for the split is in the scores; the odds say that UncOS did not read it so); a confident
    ``whole`` opens a region ``[[whole], parts]`` with weights 1 : ``odds``. Raises :class:`CapacityError` when no
    hypothesis had room (the parts would be objects of no world)."""
    if bool(np.asarray(belief.confident)[whole]):
        return B.add_region(belief, [[whole], parts], [1 / (1 + odds), odds / (1 + odds)])[0]
    proposed = False
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        for j, objs in belief.hypothesis_slots(int(r)):
            if whole in objs:
                w = odds * float(np.exp(np.asarray(belief.log_weight)[r, j]))
                new = [o for o in objs if o != whole] + parts
                try:
                    belief = B.add_hypothesis(belief, int(r), new, min(max(w / (1 + w), 1e-6), 1 - 1e-6))
                    proposed = True
                except CapacityError:
                    pass  # the region is full: this split stays unproposed there
    if not proposed:
        raise CapacityError(f"no region holding object {whole} has room for its split")
    return belief


def _known(parts: np.ndarray, tracked: np.ndarray, iou: float) -> bool:
    """Whether every part (k×H×W) already is a tracked object (IoU >= ``iou`` with one of ``tracked`` N×H×W): the
    split is then already a hypothesis of the belief."""
    if not len(tracked):
        return False
    inter = np.einsum("khw,nhw->kn", parts.astype(np.float32), tracked.astype(np.float32))
    union = parts.sum((1, 2))[:, None] + tracked.sum((1, 2))[None] - inter
    return bool(((inter / np.maximum(union, 1)) >= iou).any(axis=1).all())


def split(ctx: UpdateContext, config: SplitConfig, *, register: RegisterConfig, tracker: MaskTracker
          ) -> tuple[UpdateContext, SplitInfo]:
    """Split objects that moved non-rigidly (the module docstring); add the parts, tracked to t and scored, and the
    split hypotheses → ``ctx.splits``."""
    b, tr = ctx.belief, ctx.track
    prev_masks = np.asarray(ctx.prior.masks)
    scores, weights, transforms = ctx.scores.copy(), ctx.weights.copy(), ctx.transforms.copy()
    splits = []
    for k, i in enumerate(ctx.tracked):
        # The trigger is the flow's rigidity (the share of the object's correspondences one rigid motion
        # explains): the registration's inlier fraction also drops with self-occlusion of a rigid object.
        if weights[i] <= 0 or not tr.inlier_fraction[k] < config.below:  # NaN: the flow failed, no trigger
            continue
        parts_split = split_mask_by_motion(prev_masks[i], ctx.prev_depth, ctx.depth, ctx.K, tr.flow,
                                           tr.transforms[k], config=config.motion)
        if parts_split is None:
            continue
        parts_prev = np.stack([parts_split.follows, parts_split.rest])
        pt = tracker.track(ctx.prev_rgb, ctx.prev_depth, ctx.rgb, ctx.depth, ctx.K, parts_prev)
        next_pts = [backproject(ctx.depth, ctx.K, m) for m in pt.masks_next]
        if any(len(p) < config.motion.min_points for p in next_pts) or _known(pt.masks_next, tr.masks_next,
                                                                              config.known_iou):
            continue
        parts = []  # (points at t−1, transform, step score, displacement) of each part; displacement 0: unmoved
        for m_prev, p_next, T in zip(parts_prev, next_pts, pt.transforms):
            moved = flow_displacement(m_prev, ctx.prev_depth, ctx.depth, ctx.K, tr.flow)
            if moved < register.min_displacement:
                parts.append((None, np.eye(4), 0.0, 0.0))
                continue
            p_prev = backproject(ctx.prev_depth, ctx.K, m_prev)
            parts.append((p_prev, *step_score(p_prev, p_next, T, ctx.depth, ctx.K, register), moved))
        moved_parts = [part for part in parts if part[3] > 0]
        # The whole's registration started from flow that one rigid motion did not explain; started from a
        # part's motion it may find a better one: the whole moved by the best of them.
        whole_prev, whole_next = camera_points(b, int(i)), backproject(ctx.depth, ctx.K, tr.masks_next[k])
        if moved_parts:
            T, s = best_step_score(whole_prev, whole_next, [T for _, T, _, _ in moved_parts], ctx.depth, ctx.K,
                                   register)
            if s > scores[i]:
                transforms[i], scores[i] = T, s
        # Of each moved part: its step score under its own motion less that under the whole's.
        gains = [s - seen_agreement(p, transforms[i], ctx.depth, ctx.K, register.seen_tolerance)
                 for p, _, s, _ in moved_parts]
        # Two parts always fit at least as well as their whole: the split must explain some part clearly
        # better than the whole's motion does.
        if max(gains, default=0.0) < config.gain:
            continue
        try:
            added, idx = B.add_objects(b, [to_table(b, p) for p in next_pts], pt.masks_next)
            b = _add_split(added, int(i), [int(j) for j in idx], config.odds)
        except CapacityError:
            continue  # no room: the parts are not added (objects of no world would only hide foreground)
        transforms, scores, weights = fit_objects(b, transforms, scores, weights)  # b may have grown
        # The whole, as its hypotheses claim it, is both parts where they are now.
        pts, pvalid = B.subsample_points(to_table(b, np.concatenate(next_pts)), b.config.points_per_object)
        b = B.replace_object(b, int(i), points=pts, point_valid=pvalid, mask=pt.masks_next.any(axis=0))
        for j, (_, T, s, moved) in zip(idx, parts):
            transforms[j], scores[j], weights[j] = T, s, moved
        splits.append((int(i), int(idx[0]), int(idx[1])))
    splits = tuple(splits)
    return (ctx.replace(belief=b, scores=scores, weights=weights, transforms=transforms, splits=splits),
            SplitInfo(splits))


# -- join -------------------------------------------------------------------------------------------------------
def _unit_readings(belief: B.FactoredBelief, o: int) -> tuple[int | None, list[tuple[list[int], float]]] | None:
    """(region, [(objects, weight)]) of the unit of the belief that holds object ``o``: its region and the region's
    readings, or for a confident object (region None) the one reading ``[o]``; None when nothing holds it."""
    if bool(np.asarray(belief.confident)[o]):
        return None, [([o], 1.0)]
    held = (np.asarray(belief.members) == o).any(axis=(1, 2)) & np.asarray(belief.region_valid)
    if not held.any():
        return None
    r = int(np.flatnonzero(held)[0])
    lw = np.asarray(belief.log_weight, np.float64)[r]
    return r, [(objs, float(np.exp(lw[j]))) for j, objs in belief.hypothesis_slots(r)]


def joined_readings(first: list[tuple[list[int], float]], second: list[tuple[list[int], float]], a: int, b: int,
                    ab: int, odds: float, config: B.BeliefConfig) -> list[tuple[list[int], float]]:
    """The readings of two units joined into one region: every pair of their readings side by side (weights
    multiplied), and beside each pair that holds piece ``a`` and piece ``b`` the reading with both as one object
    ``ab``, ``odds`` times as probable. Readings of more than ``max_parts`` objects are left out, and the
    ``max_hypotheses`` most probable are kept."""
    out = []
    for objs_a, wa in first:
        for objs_b, wb in second:
            out.append((objs_a + objs_b, wa * wb))
            if a in objs_a and b in objs_b:
                out.append(([o for o in objs_a + objs_b if o not in (a, b)] + [ab], odds * wa * wb))
    out = [(objs, w) for objs, w in out if len(objs) <= config.max_parts]
    return sorted(out, key=lambda reading: -reading[1])[: config.max_hypotheses]


def convex_share(mask: np.ndarray, px: int = 1) -> float:
    """The share of a mask's convex hull that lies within ``px`` pixels of the mask: 1 for a convex shape, whatever a
    pixel of fraying along its edges and seams (a tracked mask's), less for two objects side by side (an L of three
    quarters of a box: 0.89); 0 for an empty mask."""
    if not mask.any():
        return 0.0
    hull = convex_hull_image(mask)
    near = cv2.dilate(mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1,) * 2)) > 0
    return float((hull & near).sum() / hull.sum())


def join(ctx: UpdateContext, config: JoinConfig, *, register: RegisterConfig, comotion: CoMotionConfig,
         fuse: FuseConfig, seed: int) -> tuple[UpdateContext, JoinInfo]:
    """Join two units of the belief whose pieces a push moved as one (the module docstring): touching objects of
    the most likely world at t−1, each of another region or confident, that both moved ``comotion.min_move`` or
    more as one rigid body (:func:`~eos_pomdp.posterior.context.moved_as_one`) and whose masks' union is convex
    (:func:`convex_share` ``config.convexity`` or more, at t−1 or at t). Their object at t is both pieces' points
    moved by the better of their two motions (registered again), fused with the points under both tracked masks
    (``fuse.voxel``, ``seed``); the two units become one region of :func:`joined_readings` at ``config.odds``."""
    b = ctx.belief
    scores, weights, transforms = ctx.scores.copy(), ctx.weights.copy(), ctx.transforms.copy()
    row = {int(i): k for k, i in enumerate(ctx.tracked)}
    split_wholes = {whole for whole, _, _ in ctx.splits}  # at t already, and in a new reading of its own
    active = [int(o) for o in np.flatnonzero(np.asarray(B.most_likely_world(ctx.prior).active))
              if o in row and o not in split_wholes and weights[o] >= comotion.min_move]
    if len(active) < 2:
        return ctx, JoinInfo(())
    prior_masks = np.asarray(ctx.prior.masks)
    joins = []
    for p, q in zip(*np.nonzero(np.triu(touching(prior_masks[active]), 1))):
        pa, pb = active[p], active[q]
        units = _unit_readings(b, pa), _unit_readings(b, pb)
        if None in units or (units[0][0] is not None and units[0][0] == units[1][0]):
            continue  # one unit (its readings already say whether the two are one object), or a piece dropped
        (ra, first), (rb, second) = units
        mask = ctx.track.masks_next[row[pa]] | ctx.track.masks_next[row[pb]]
        before = prior_masks[pa] | prior_masks[pb]
        if (max(convex_share(mask), convex_share(before)) < config.convexity
                or not moved_as_one(ctx, comotion, register, pa, pb, motion_gap(ctx, pa, pb))):
            continue
        prev = np.concatenate([camera_points(b, pa), camera_points(b, pb)])
        seen = backproject(ctx.depth, ctx.K, mask)
        T, s = best_step_score(prev, seen, transforms[[pa, pb]], ctx.depth, ctx.K, register)
        fused = fuse_points(apply_transform(T, prev), seen, 4 * b.config.points_per_object, seed,
                            voxel_size=fuse.voxel)
        try:
            added, (ab,) = B.add_objects(b, [to_table(b, fused)], mask[None])
            # readings within the belief's current bucket: a join does not grow the belief's hypotheses or parts
            within = dataclasses.replace(b.config, max_parts=b.capacity.parts, max_hypotheses=b.capacity.hypotheses)
            readings = joined_readings(first, second, pa, pb, int(ab), config.odds, within)
            if not any(int(ab) in objs for objs, _ in readings):
                continue  # no room for the joined reading
            added, _ = B.join_regions(added, [r for r in (ra, rb) if r is not None], *zip(*readings))
        except CapacityError:
            continue
        # UncOS never made one object of the two pieces (it put them in two units): the look counted so far
        perceived = np.array(added.perceived)
        perceived[ab] = 0.0
        b = added.replace(perceived=jax.device_put(perceived))
        transforms, scores, weights = fit_objects(b, transforms, scores, weights)  # b may have grown
        transforms[ab], scores[ab], weights[ab] = T, s, max(weights[pa], weights[pb])
        joins.append((pa, pb, int(ab)))
    return ctx.replace(belief=b, scores=scores, weights=weights, transforms=transforms), JoinInfo(tuple(joins))


# -- wholeness and merge ----------------------------------------------------------------------------------------
def wholeness(ctx: UpdateContext, config: WholenessConfig) -> tuple[UpdateContext, B.WholenessInfo]:
    """Record the step scores with their displacement weights (the paper's weighted average); the info is
    :func:`~eos_pomdp.belief.update_wholeness`'s."""
    b, info = B.update_wholeness(ctx.belief, np.asarray(ctx.scores, np.float32), np.asarray(ctx.weights, np.float32))
    return ctx.replace(belief=b), info


def same_reading(masks: np.ndarray, a: list[int], b: list[int], iou: float) -> bool:
    """Hypotheses ``a`` and ``b`` (object indices into ``masks``) read their pixels alike: as many objects, matched
    one to one (:func:`scipy.optimize.linear_sum_assignment`) with mask IoU ``iou`` or more."""
    if len(a) != len(b):
        return False
    m = iou_matrix(masks[a], masks[b])
    rows, cols = linear_sum_assignment(-m)
    return bool((m[rows, cols] >= iou).all())


def merge(ctx: UpdateContext, config: MergeConfig) -> tuple[UpdateContext, MergeInfo]:
    """Merge the hypotheses of a region that read it alike (:func:`same_reading`) into the more probable one."""
    b = ctx.belief
    masks = np.asarray(b.masks)
    merged = []
    for r in np.flatnonzero(np.asarray(b.region_valid)):
        r = int(r)
        while bool(np.asarray(b.region_valid)[r]):
            lw = np.asarray(b.log_weight)[r]
            hyps = b.hypothesis_slots(r)
            pair = next(((i, j) for k, (i, hi) in enumerate(hyps) for j, hj in hyps[k + 1:]
                         if same_reading(masks, hi, hj, config.iou)), None)
            if pair is None:
                break
            keep, drop = pair if lw[pair[0]] >= lw[pair[1]] else pair[::-1]
            b = B.merge_hypotheses(b, r, keep, drop)
            merged.append((r, keep, drop))
    return ctx.replace(belief=b), MergeInfo(tuple(merged))


__all__ = ["SplitInfo", "JoinInfo", "MergeInfo", "split", "joined_readings", "convex_share", "join", "wholeness",
           "same_reading", "merge"]
