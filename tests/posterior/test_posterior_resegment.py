"""The re-segmentation steps: refreshing drifted masks from UncOS at t, forgetting what tracking lost, and revealing
what no tracked object explains."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from posterior_helpers import TRACKED, confident_pair, iou, run_update, still_context
from toy_beliefs import toy_belief

from eos_pomdp import belief as B
from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses
from eos_pomdp.posterior import (ForgetInfo, PerceiveInfo, RefreshInfo, RevealInfo, copresent, forget, perceive,
                                 refresh, reveal)


def test_perceive_runs_the_segmenter_at_t_and_finds_the_foreground():
    b = toy_belief()
    seg = SegmentationHypotheses(np.asarray(b.masks)[3:4], (), (12, 16))
    calls = []

    def segment(rgb, depth, K, seed):
        calls.append(seed)
        return seg

    depth = np.where(np.asarray(b.masks)[0], 0.5, 0.0).astype(np.float32)
    ctx = still_context(b, depth=depth, foreground=None)
    out, info = perceive(ctx, TRACKED.perceive, segment=segment, seed=7)
    assert calls == [7] and out.fresh is seg and info == PerceiveInfo(1, 0)
    assert out.foreground.sum() > 0 and not (out.foreground & ~(depth > 0)).any()


def test_refresh_puts_a_drifted_mask_back_on_the_fresh_one(single):
    _, _, ctx, info = run_update(single)
    gt = single[1].label == 1
    assert ctx.fresh is not None and 0 in ctx.refreshed and info["refresh"] == RefreshInfo(ctx.refreshed)
    assert iou(np.asarray(ctx.belief.masks[0]), gt) > 0.85
    mask = np.asarray(ctx.belief.masks[0])
    drifted = np.roll(mask, 3, axis=1) & np.roll(mask, -2, axis=0)  # a tracked mask that slid and frayed
    masks = np.asarray(ctx.belief.masks).copy()
    masks[0] = drifted
    out, _ = refresh(ctx.replace(belief=ctx.belief.replace(masks=masks), refreshed=()), TRACKED.refresh)
    assert out.refreshed == (0,) and iou(np.asarray(out.belief.masks[0]), gt) > iou(drifted, gt) + 0.05


def test_refresh_does_not_hand_a_neighbour_to_an_object():
    """A fresh mask that merges object A with its neighbour B matches A well (IoU 0.73) but would give it B's
    pixels: A takes the fresh mask of itself alone instead, and B keeps its own."""
    b, masks, context = confident_pair()
    merged, alone = np.zeros((12, 16), bool), np.zeros((12, 16), bool)
    merged[2:8, 2:13] = True
    alone[2:8, 3:10] = True  # A less a column (IoU 0.875)
    out, _ = refresh(context([merged, alone]), TRACKED.refresh)
    assert np.array_equal(np.asarray(out.belief.masks[0]), alone)
    assert np.array_equal(np.asarray(out.belief.masks[1]), masks[1])
    only_merged, info = refresh(context([merged]), TRACKED.refresh)
    assert info == RefreshInfo(()) and np.array_equal(np.asarray(only_merged.belief.masks)[:2], masks)
    # in the toy belief, the whole (0) and its parts (1, 2) are alternatives; the parts share a world, and the
    # confident object 3 shares every world
    together = copresent(toy_belief(), np.arange(4))
    assert together.tolist() == [[False, False, False, True], [False, False, True, True],
                                 [False, True, False, True], [True, True, True, False]]


def test_refresh_settles_pixels_a_drifted_neighbour_shares():
    """B's tracked mask drifted two columns onto A. The fresh mask of A covers 40% of B, but only pixels that A
    holds too, so it hands A nothing of B's: A and B both take their fresh masks."""
    b, masks, context = confident_pair()
    drifted = masks.copy()
    drifted[1, 2:8, 8:10] = True
    out, _ = refresh(context([masks[0], masks[1]], belief=b.replace(masks=drifted)), TRACKED.refresh)
    assert out.refreshed == (0, 1) and np.array_equal(np.asarray(out.belief.masks)[:2], masks)


def test_refresh_grows_a_fragment_into_the_fresh_mask_that_holds_it():
    """Tracking kept only A's left half (IoU 0.5 with the fresh mask of A, below ``refresh.iou``): the fresh mask
    covers all of it and takes nothing from B, so A takes it (``refresh.cover``); without that rule A stays a
    fragment, and B's fresh mask never goes to A."""
    b, masks, context = confident_pair()
    fragment = masks.copy()
    fragment[0, :, 6:] = False
    ctx = context([masks[0], masks[1]], belief=b.replace(masks=fragment))
    out, _ = refresh(ctx, TRACKED.refresh)
    assert out.refreshed == (0, 1) and np.array_equal(np.asarray(out.belief.masks)[:2], masks)
    kept, _ = refresh(ctx, TRACKED.with_settings({"refresh.cover": None}).refresh)
    assert kept.refreshed == (1,) and np.array_equal(np.asarray(kept.belief.masks[0]), fragment[0])


def test_refresh_keeps_a_merged_reading_whole():
    """The whole of the toy region (48 px) overlaps a fresh mask of its first part with IoU 0.625, above
    ``refresh.iou``; taking it would turn the reading "one object" into "the first part, the rest background". The
    pixels it would drop lie above the table and no object of its worlds claims them, so it keeps its mask while the
    part takes the fresh one; on a frame where nothing stands above the table the rule has nothing to protect."""
    b = toy_belief()
    masks = np.asarray(b.masks)
    part = np.zeros((12, 16), bool)
    part[2:8, 2:7] = True
    depth = np.where(masks[:3].any(axis=0), 0.5, 0.0).astype(np.float32)  # the region's pixels stand 0.5 m up

    def refreshed(depth):
        ctx = still_context(b, depth=depth, fresh=SegmentationHypotheses(part[None], (), (12, 16)))
        return np.asarray(refresh(ctx, TRACKED.refresh)[0].belief.masks)

    out = refreshed(depth)
    assert np.array_equal(out[0], masks[0]) and np.array_equal(out[1], part)
    assert np.array_equal(refreshed(np.zeros_like(depth))[0], part)


def test_a_lost_object_is_forgotten_and_segmented_afresh(single):
    _, _, ctx, info = run_update(single)
    assert info["forget"] == ForgetInfo() and ctx.weights[0] > 0  # tracked well: nothing forgotten
    lost = ctx.replace(scores=np.zeros_like(ctx.scores), refreshed=())  # as if it had not registered, nor matched
    out, info = forget(lost, TRACKED.forget)
    assert info == ForgetInfo((0,), ()) and out.belief.num_objects == 0
    assert out.weights[0] == 0  # the freed slot's motion goes with it: ``reveal`` may put a new object there
    out, info = reveal(out, TRACKED.reveal)
    gt = single[1].label == 1
    assert out.belief.num_objects == 1 and iou(np.asarray(out.belief.masks[info.revealed[0]]), gt) > 0.85
    assert info.revealed[0] == 0 and out.weights[0] == 0
    # a mask that tracking left on bare table holds no object, however well the object registered
    # (``forget.foreground``): it is forgotten, and with the rule off it stays — once the colour rule is off too
    # (the table's colour is not the box's)
    masks = np.asarray(ctx.belief.masks).copy()
    masks[0] = np.roll(gt, gt.shape[1] // 3, axis=1) & (single[1].label == 0)
    left = ctx.replace(belief=ctx.belief.replace(masks=jnp.asarray(masks)), refreshed=())

    def forgotten(c, settings=None):
        return forget(c, TRACKED.with_settings(settings or {}).forget)[1]

    assert forgotten(left) == ForgetInfo((0,), ())
    assert forgotten(left, {"forget.foreground": None}) == ForgetInfo((0,), ())
    assert forgotten(left, {"forget.foreground": None, "forget.colour": None}) == ForgetInfo()
    # a mask that slid onto a neighbour of its world (a confident object on the box's left third) lies on
    # foreground, but on foreground the box claims: it is forgotten, and the box, which keeps 70% to itself, stays
    slid = gt & (np.arange(gt.shape[1]) < np.percentile(np.nonzero(gt)[1], 30))[None, :]
    points = np.asarray(ctx.belief.points[0])[np.asarray(ctx.belief.point_valid[0])]
    b, idx = B.add_objects(ctx.belief, [points], slid[None])
    onto = ctx.replace(belief=b.replace(confident=b.confident.at[idx].set(True)), refreshed=())
    assert forgotten(onto) == ForgetInfo((int(idx[0]),), ())


def test_a_mask_that_tracking_scattered_into_pieces_is_forgotten(single):
    from eos_pomdp.posterior.resegment import largest_piece_share

    _, _, ctx, _ = run_update(single)
    gt = single[1].label == 1
    scattered = gt & (np.add.outer(np.arange(gt.shape[0]), np.arange(gt.shape[1])) % 6 == 0)  # diagonal strokes
    assert largest_piece_share(np.stack([gt, scattered, np.zeros_like(gt)]), np.ones(3, bool)).tolist()[::2] == [1, 1]
    assert largest_piece_share(scattered[None], np.ones(1, bool))[0] < 0.3
    assert largest_piece_share(scattered[None], np.zeros(1, bool))[0] == 1  # not asked: whole
    masks = np.asarray(ctx.belief.masks).copy()
    masks[0] = scattered
    torn = ctx.replace(belief=ctx.belief.replace(masks=jnp.asarray(masks)), refreshed=())
    rules = {"forget.foreground": None, "forget.colour": None}
    assert forget(torn, TRACKED.with_settings(rules).forget)[1] == ForgetInfo()
    assert forget(torn, TRACKED.with_settings(rules | {"forget.whole": 0.6}).forget)[1] == ForgetInfo((0,), ())
    whole = ctx.replace(refreshed=())
    assert forget(whole, TRACKED.with_settings(rules | {"forget.whole": 0.6}).forget)[1] == ForgetInfo()


def test_a_moved_object_whose_mask_changed_colour_is_forgotten():
    """A (red) and B (blue) both moved and registered well; at t, A's tracked mask lies on blue pixels — it slid
    onto a neighbour of another colour — so A is lost (``forget.colour``); where A's pixels stay red nothing is
    lost, and with the rule off A stays."""
    b, masks, _ = confident_pair()
    depth = np.full((12, 16), 0.5, np.float32)
    before = np.zeros((12, 16, 3), np.uint8)
    before[masks[0]], before[masks[1]] = (200, 40, 40), (40, 40, 200)
    slid = before.copy()
    slid[masks[0]] = (40, 40, 200)
    moved, scores = np.zeros(4), np.zeros(4)
    moved[:2], scores[:2] = 0.02, 1.0

    def forgotten(after, config=TRACKED):
        ctx = still_context(b, depth=depth, rgb=before, weights=moved, scores=scores, foreground=masks.any(axis=0))
        return forget(ctx.replace(rgb=after), config.forget)[1]

    assert forgotten(slid) == ForgetInfo((0,), ())
    assert forgotten(before) == ForgetInfo()
    assert forgotten(slid, TRACKED.with_settings({"forget.colour": None})) == ForgetInfo()


def test_reveal_adds_a_confident_object_no_tracked_object_touches_however_low_it_stands():
    """UncOS at t is sure of C, which no tracked object touches, but C stands lower than the foreground height (a
    thin object: no unexplained foreground): it joins the belief as a confident object. A confident fresh mask of A
    (tracked) and one that touches B add nothing."""
    b, masks, _ = confident_pair()
    low = np.full((12, 16), 0.005, np.float32)  # 5 mm above the table

    def revealed(*fresh):
        seg = SegmentationHypotheses(np.stack(fresh), (), (12, 16))
        return reveal(still_context(b, depth=low, fresh=seg), TRACKED.reveal)

    thin, touching = np.zeros((12, 16), bool), np.zeros((12, 16), bool)
    thin[9:11, 3:8] = True
    touching[2:8, 12:15] = True  # overlaps B's last column
    out, info = revealed(masks[0], thin)
    assert len(info.revealed) == 1 and bool(out.belief.confident[info.revealed[0]])
    assert np.array_equal(np.asarray(out.belief.masks[info.revealed[0]]), thin)
    assert revealed(masks[0], touching)[1] == RevealInfo(())


def test_reveal_keeps_the_readings_of_a_fresh_region_that_claim_no_tracked_object():
    """Below the tracked A and B lies foreground no object explains, C. UncOS at t reads it as one object (0.5), as
    two halves (0.3), or as its left half beside its right half merged with A (0.2), which claims A's pixels. The
    two consistent readings join as a region, their weights renormalised; where only one reading is consistent, its
    object joins as a confident one."""
    b, masks, _ = confident_pair(B.BeliefConfig(max_objects=8, max_regions=2, max_hypotheses=4, max_parts=2,
                                                points_per_object=8))
    C, left, right = (np.zeros((12, 16), bool) for _ in range(3))
    C[10:12, 2:14] = left[10:12, 2:8] = right[10:12, 8:14] = True
    whole, halves = Hypothesis(C[None], 0.5), Hypothesis(np.stack([left, right]), 0.3)
    claims_a = Hypothesis(np.stack([left, right | masks[0]]), 0.2)
    depth = np.full((12, 16), 0.5, np.float32)
    config = TRACKED.with_settings({"reveal.margin_px": 1}).reveal

    def revealed(*readings):
        seg = SegmentationHypotheses(np.zeros((0, 12, 16), bool), (Region(C | masks[0], readings),), (12, 16))
        ctx = still_context(b, depth=depth, fresh=seg, foreground=masks.any(axis=0) | C)
        return reveal(ctx, config)[0].belief

    out = revealed(whole, halves, claims_a)
    assert out.num_regions == 1 and not np.asarray(out.confident)[2:].any()
    (r,) = np.flatnonzero(np.asarray(out.region_valid))
    got = sorted([sorted(int(np.asarray(out.masks[o]).sum()) for o in h) for h in out.region_hypotheses(int(r))])
    assert got == [[12, 12], [24]]
    assert np.allclose(sorted(np.exp(np.asarray(out.log_weight[r]))[np.asarray(out.hyp_valid[r])]), [0.375, 0.625])
    out = revealed(whole, claims_a)
    assert out.num_regions == 0 and out.num_objects == 3 and bool(out.confident[2])
    assert np.array_equal(np.asarray(out.masks[2]), C)
