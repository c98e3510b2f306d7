"""The re-segmentation steps: UncOS on the frame at t (``perceive``), and what it corrects in the tracked belief.

- ``refresh`` — a tracked mask drifts and frays over pushes (flow at boundaries, self-occlusion); each object's mask
  is replaced by the fresh UncOS mask (confident or of any hypothesis) that matches it best, unless that mask would
  hand it the pixels of another object that can be in the same world (pixels the two both hold do not count: two
  objects of one world overlap where a tracked mask drifted onto the other, and the fresh mask may settle whose they
  are). The belief keeps which pixels form one object; the image at t says where exactly they are.
- ``forget`` — where tracking lost what the belief describes (an object of the most likely world moved, did not
  register rigidly and matches no fresh mask, e.g. a stack that toppled; or its mask at t lies mostly off the
  foreground no other object of that world claims: the object left it, or its mask slid onto the neighbour that
  took its place; or it moved and the colour under its mask changed: the mask slid onto a neighbour of another
  colour, which a rigid object's own pixels do not do), the region holding it, or the confident object, is removed,
  and ``reveal`` puts the fresh segmentation there.
- ``reveal`` — foreground at t that no tracked object explains is segmented (UncOS, from ``perceive``) and added;
  so is a confident UncOS object that no tracked object touches, however low it stands (a thin object leaves no
  unexplained foreground, and the first frame may have missed it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import cv2
import jax
import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.camera import Intrinsics, backproject
from eos_pomdp.errors import CapacityError
from eos_pomdp.perception.hierarchy import colour_features
from eos_pomdp.perception.hypotheses import SegmentationHypotheses
from eos_pomdp.perception.masks import areas, intersections, iou_matrix
from eos_pomdp.posterior.config import ForgetConfig, PerceiveConfig, RefreshConfig, RevealConfig
from eos_pomdp.posterior.context import UpdateContext, to_table


@dataclasses.dataclass(frozen=True)
class PerceiveInfo:
    """What ``perceive`` saw: ``confident`` and ``regions``, the numbers of UncOS's confident objects and regions
    at t."""

    confident: int
    regions: int


@dataclasses.dataclass(frozen=True)
class RefreshInfo:
    """What ``refresh`` did: ``refreshed``, the objects whose mask a fresh one replaced (also ``ctx.refreshed``)."""

    refreshed: tuple[int, ...]


@dataclasses.dataclass(frozen=True)
class ForgetInfo:
    """What ``forget`` removed: ``objects`` (confident ones) and ``regions``."""

    objects: tuple[int, ...] = ()
    regions: tuple[int, ...] = ()


@dataclasses.dataclass(frozen=True)
class RevealInfo:
    """What ``reveal`` added: ``revealed``, the new objects' indices."""

    revealed: tuple[int, ...]


def foreground_pixels(belief: B.FactoredBelief, depth: np.ndarray, K: Intrinsics, height: float) -> np.ndarray:
    """H×W bool: the pixels of ``depth`` whose point lies more than ``height`` (m) above the belief's table."""
    fg = depth > 0
    fg[fg] = to_table(belief, backproject(depth, K))[:, 2] > height  # same pixel order
    return fg


def perceive(ctx: UpdateContext, config: PerceiveConfig, *, segment: Callable[..., SegmentationHypotheses],
             seed: int) -> tuple[UpdateContext, PerceiveInfo]:
    """UncOS on the frame at t: ``segment(rgb, depth, K, seed=)`` → ``ctx.fresh``; its foreground (points above the
    table, :func:`foreground_pixels`) → ``ctx.foreground``."""
    seg = segment(ctx.rgb, ctx.depth, ctx.K, seed=seed)
    fg = foreground_pixels(ctx.belief, ctx.depth, ctx.K, config.foreground_height)
    return ctx.replace(fresh=seg, foreground=fg), PerceiveInfo(len(seg.confident), len(seg.regions))


# -- refresh ----------------------------------------------------------------------------------------------------
def _fresh_masks(seg: SegmentationHypotheses) -> np.ndarray:
    """Every mask of a segmentation result (confident ones and those of every hypothesis), N×H×W bool."""
    masks = list(seg.confident) + [m for region in seg.regions for h in region.hypotheses for m in h.masks]
    return np.stack(masks).astype(bool) if masks else np.zeros((0,) + tuple(seg.shape), bool)


def copresent(belief: B.FactoredBelief, objects: np.ndarray) -> np.ndarray:
    """(N, N) bool over ``objects``: the two can be objects of one world — either is confident, they lie in
    different regions, or one hypothesis holds both (diagonal False)."""
    confident = np.asarray(belief.confident)[objects]
    region = np.full(len(objects), -1)
    together = np.zeros((len(objects), len(objects)), bool)
    where = {int(o): k for k, o in enumerate(objects)}
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        for objs in belief.region_hypotheses(int(r)):
            idx = [where[o] for o in objs if o in where]
            region[idx] = r
            together[np.ix_(idx, idx)] = True
    out = confident[:, None] | confident[None] | (region[:, None] != region[None]) | together
    np.fill_diagonal(out, False)
    return out


def refresh(ctx: UpdateContext, config: RefreshConfig) -> tuple[UpdateContext, RefreshInfo]:
    """Replace each valid object's mask by the fresh mask (``ctx.fresh``) it overlaps with IoU >= ``iou`` or that
    covers ``cover`` of it, the best such one by IoU that covers at most ``overlap`` of any object that can be in
    its world (of the pixels that object does not share with this one) → ``ctx.refreshed``."""
    fresh = _fresh_masks(ctx.fresh)
    b = ctx.belief
    objects = np.flatnonzero(np.asarray(b.object_valid))
    if not len(fresh) or not len(objects):
        return ctx, RefreshInfo(())
    masks = np.array(b.masks)
    mine = masks[objects]
    size = np.maximum(areas(mine), 1)[:, None]
    iou = iou_matrix(mine, fresh)
    # share of each object (rows) that each fresh mask (columns) covers; a fresh mask that takes over too much
    # of an object that can share a world with object k is not object k
    covered = intersections(mine, fresh) / size
    neighbour = copresent(b, objects)
    # ... counting only the neighbour's pixels that object k does not hold too: where two objects of one world
    # overlap, one tracked mask drifted onto the other, and the fresh mask may settle whose the pixels are
    taken = np.broadcast_to(covered[None], (len(objects),) + covered.shape).copy()  # [k, neighbour, fresh]
    k, n = np.nonzero(neighbour & (intersections(mine, mine) > 0))
    if len(k):
        taken[k, n] -= intersections(mine[k] & mine[n], fresh) / size[n]
    takes = (neighbour[:, :, None] & (taken > config.overlap)).any(axis=1)
    ok = iou >= config.iou
    if config.cover is not None:
        # an object's own foreground: its pixels above the table that no object of its worlds claims; a fresh
        # mask that leaves out more of it than 1 − cover is a part of the object, not the object
        flat = mine.reshape(len(objects), -1).astype(np.float32)
        claimed = (neighbour.astype(np.float32) @ flat > 0).reshape(mine.shape)
        own = mine & ctx.require_foreground()[None] & ~claimed
        dropped = (areas(own)[:, None] - intersections(own, fresh)) / size
        ok = (ok | (covered >= config.cover)) & (dropped <= 1 - config.cover)
    iou = np.where(takes | ~ok, -1.0, iou)
    best = iou.argmax(axis=1)
    take = iou[np.arange(len(objects)), best] >= 0
    masks[objects[take]] = fresh[best[take]]
    refreshed = tuple(int(i) for i in objects[take])
    return (ctx.replace(belief=B.refresh_region_areas(b.replace(masks=jax.device_put(masks))), refreshed=refreshed),
            RefreshInfo(refreshed))


# -- forget -----------------------------------------------------------------------------------------------------
def _colour_change(ctx: UpdateContext) -> np.ndarray:
    """(O,) how far (chromaticity units, :func:`~eos_pomdp.perception.hierarchy.colour_features`) the mean colour under
    each moved object's mask at t lies from that under its mask at t−1; 0 for unmoved or empty masks."""
    before, after = np.asarray(ctx.prior.masks), np.asarray(ctx.belief.masks)
    out = np.zeros(len(after))
    moved = np.flatnonzero((ctx.weights > 0) & (areas(before) > 0) & (areas(after) > 0))
    if len(moved):
        was, now = colour_features(ctx.prev_rgb)[..., 1:], colour_features(ctx.rgb)[..., 1:]
        for i in moved:
            out[i] = np.linalg.norm(was[before[i]].mean(axis=0) - now[after[i]].mean(axis=0))
    return out


def largest_piece_share(masks: np.ndarray, which: np.ndarray) -> np.ndarray:
    """(N,) the share of each of N masks (N, H, W) in its largest 8-connected piece, for those ``which`` (N,) bool
    selects (1 for the others and for empty masks)."""
    share = np.ones(len(masks))
    for o in np.flatnonzero(which):
        n, _, stats, _ = cv2.connectedComponentsWithStats(masks[o].astype(np.uint8), connectivity=8)
        if n > 1:
            pieces = stats[1:, cv2.CC_STAT_AREA]
            share[o] = pieces.max() / pieces.sum()
    return share


def forget(ctx: UpdateContext, config: ForgetConfig) -> tuple[UpdateContext, ForgetInfo]:
    """Remove what tracking lost (the module docstring): the regions holding a lost object of the most likely
    world, and lost confident objects. Objects that ``refresh`` matched to a fresh mask, and split wholes, stay."""
    b = ctx.belief
    active = np.asarray(B.most_likely_world(b).active)
    exempt = set(ctx.refreshed) | {whole for whole, _, _ in ctx.splits}
    gone = (ctx.weights > 0) & (ctx.scores < config.score)
    if config.foreground is not None:
        # the share of each mask on foreground that no other object of the most likely world claims (an
        # object of that world claims its own pixels: once is alone)
        masks = np.asarray(b.masks)
        alone = ctx.require_foreground() & (masks[active].sum(axis=0) <= 1)
        held = intersections(masks, alone[None])[:, 0] / np.maximum(areas(masks), 1)
        gone |= held < config.foreground
    if config.colour is not None:
        gone |= _colour_change(ctx) > config.colour
    if config.whole is not None:
        gone |= largest_piece_share(np.asarray(b.masks), active) < config.whole
    lost = [int(o) for o in np.flatnonzero(active & gone) if int(o) not in exempt]
    if not lost:
        return ctx, ForgetInfo()
    confident = np.asarray(b.confident)
    objects = tuple(o for o in lost if confident[o])
    members = np.asarray(b.members)
    regions = tuple(int(r) for r in np.flatnonzero(np.asarray(b.region_valid)) if np.isin(lost, members[r]).any())
    kept = B.remove(b, objects=objects, regions=regions)
    freed = (np.asarray(b.object_valid) & ~np.asarray(kept.object_valid))[:len(ctx.weights)]
    weights, scores = ctx.weights.copy(), ctx.scores.copy()  # a later step may fill the freed slots anew
    weights[freed], scores[freed] = 0.0, 0.0
    return ctx.replace(belief=kept, weights=weights, scores=scores), ForgetInfo(objects, regions)


# -- reveal -----------------------------------------------------------------------------------------------------
def _unexplained(ctx: UpdateContext, config: RevealConfig) -> np.ndarray:
    """H×W bool: foreground at t (points above the table) that no dilated tracked mask covers."""
    b = ctx.belief
    H, W = ctx.depth.shape
    fg = ctx.require_foreground()
    known = np.asarray(b.masks)[np.asarray(b.object_valid)].any(axis=0)
    r = config.margin_px
    if r:
        known = cv2.dilate(known.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1,) * 2)) > 0
    left = (fg & ~known).astype(np.uint8)
    left = cv2.morphologyEx(left, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(left, connectivity=8)
    big = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= config.min_area * H * W)
    return np.isin(labels, big[big > 0])


def reveal(ctx: UpdateContext, config: RevealConfig) -> tuple[UpdateContext, RevealInfo]:
    """Add what UncOS at t (``ctx.fresh``) finds on foreground no tracked object explains: confident masks as
    confident objects, its regions as new regions; and its confident masks that touch no tracked object. A region
    keeps the readings whose every mask fits (touches that foreground and lies at most ``overlap`` on tracked
    objects), their weights renormalised; a region left with one reading adds its objects as confident. (A region
    whose one reading also claims a tracked neighbour is not rejected whole: a push can scatter a region that
    ``forget`` drops, and UncOS's fresh region there may hold such a reading beside the right ones.)"""
    area = _unexplained(ctx, config)
    seg = ctx.fresh
    b = ctx.belief
    known = np.asarray(b.masks)[np.asarray(b.object_valid)].any(axis=0)

    def fits(m):
        n = m.sum()
        return n and (m & area).any() and (m & known).sum() <= config.overlap * n

    conf = [m for m in seg.confident if fits(m) or (m.any() and not (m & known).any())]
    if not conf and not area.any():
        return ctx, RevealInfo(())
    added = []
    try:
        if conf:
            b, idx = B.add_objects(b, [to_table(b, backproject(ctx.depth, ctx.K, m)) for m in conf], np.stack(conf),
                                   confident=True)
            added += [int(j) for j in idx]
        for region in seg.regions:  # the readings consistent with the tracked objects; one left: confident
            kept = [h for h in region.hypotheses if all(fits(m) for m in h.masks)]
            hyps = []
            for h in kept:
                b, idx = B.add_objects(b, [to_table(b, backproject(ctx.depth, ctx.K, m)) for m in h.masks],
                                       np.asarray(h.masks, bool), confident=len(kept) == 1)
                hyps.append([int(j) for j in idx])
                added += hyps[-1]
            if len(kept) > 1:
                b, _ = B.add_region(b, hyps, [h.weight for h in kept])
    except CapacityError:
        pass  # the belief is full: what is left stays unexplained
    return ctx.replace(belief=b), RevealInfo(tuple(added))


__all__ = ["PerceiveInfo", "RefreshInfo", "ForgetInfo", "RevealInfo", "foreground_pixels", "perceive", "copresent",
           "largest_piece_share",
           "refresh", "forget", "reveal"]
