"""The structure steps: splitting flush boxes by motion and keeping a single box whole, joining pieces that moved
as one, and merging readings that came to say the same."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from posterior_helpers import TRACKED, confident, halves, iou, run_update, start, still_context, two_readings, updated
from toy_beliefs import toy_belief

from eos_pomdp import belief as B
from eos_pomdp.camera import backproject
from eos_pomdp.loop import EOS
from eos_pomdp.posterior import (JoinInfo, MergeInfo, SplitInfo, chain, convex_share, join, joined_readings, merge,
                                 register, same_reading, split, track)
from eos_pomdp.posterior.build import make_update
from eos_pomdp.tracking import FlowTracker, seen_agreement

HAIR = TRACKED.with_settings({"split.below": 1.0, "split.motion": {"residual_distance": 0.002}})


def _tracked_and_registered(case, config):
    """(loop, context after track and register) of the case's first frame read by UncOS."""
    before = case[0]
    eos = EOS(update=config, seed=0)
    eos.observe(before.rgb, before.depth, before.K)
    ctx, _ = track(start(case, eos.belief), tracker=FlowTracker())
    return eos, register(ctx, config.register)[0]


def _split(ctx, config):
    return split(ctx, config.split, register=config.register, tracker=FlowTracker())


def test_push_that_separates_flush_boxes_makes_two_objects_most_likely(flush):
    eos, prior, ctx, info = run_update(flush)
    assert prior.num_regions == 0 and prior.num_objects == 1  # UncOS saw one object: only a split can help
    assert len(ctx.splits) == 1 and info["split"] == SplitInfo(ctx.splits)
    world = B.most_likely_world(eos.belief)
    assert int(np.asarray(world.active).sum()) == 2
    labels = eos.most_likely()
    gt = flush[1].label
    for i in (1, 2):  # each box is covered mostly by one predicted object
        ids, counts = np.unique(labels[gt == i], return_counts=True)
        assert counts[ids > 0].max() > 0.7 * (gt == i).sum()


@pytest.mark.parametrize("odds", [0.3, 1.0])
def test_a_split_enters_its_region_at_its_prior_odds_against_the_whole(flush, odds):
    """The confident one-box reading is split by motion: the region it opens weighs the split at ``split.odds``
    against the whole before any evidence (the step scores come later, in ``coherence``)."""
    config = TRACKED.with_settings({"split.odds": odds})
    _, ctx = _tracked_and_registered(flush, config)
    out, _ = _split(ctx, config)
    (whole, a, c), = out.splits
    (r,) = np.flatnonzero(np.asarray(out.belief.region_valid))
    slots = dict((tuple(sorted(objs)), j) for j, objs in out.belief.hypothesis_slots(int(r)))
    lw = np.asarray(out.belief.log_weight[r])
    assert np.exp(lw[slots[tuple(sorted((a, c)))]] - lw[slots[(whole,)]]) == pytest.approx(odds, rel=1e-4)


def test_push_of_a_single_box_keeps_one_object(single):
    eos, prior, ctx, _ = run_update(single)
    assert ctx.splits == () and eos.belief.num_objects == 1
    assert int(np.asarray(B.most_likely_world(eos.belief).active).sum()) == 1
    assert float(eos.belief.wholeness[0]) > float(prior.wholeness[0]) + 0.2  # a rigid move confirms wholeness


def test_a_split_of_a_box_that_moved_as_one_body_is_dropped(single):
    """A hair-trigger split (every moved object tried, 2 mm flow residuals count as another motion) proposes
    parts of the pushed box; their own motions fit them no better than the box's, so the split is dropped —
    unless the gain it must show is turned off (split.gain -1)."""
    _, _, kept, _ = run_update(single, HAIR.with_settings({"split.gain": -1.0}))
    assert len(kept.splits) == 1  # the trigger does propose a split of the box
    eos, _, ctx, _ = run_update(single, HAIR)
    assert ctx.splits == () and eos.belief.num_objects == 1


def test_a_whole_that_registered_badly_takes_its_parts_motion_and_stays_whole(single):
    """The box's registration is spoilt (it 'stayed put', step score of that): the hair-trigger split's parts then
    fit far better than the whole. Registered again from a part's motion, the whole fits as well, so the split is
    dropped and the whole keeps the true motion."""
    before, after, push, truth = single
    _, ctx = _tracked_and_registered(single, HAIR)
    pts = backproject(before.depth, before.K, before.label == 1)
    spoilt = ctx.transforms.copy()
    spoilt[0] = np.eye(4)
    scores = ctx.scores.copy()
    scores[0] = seen_agreement(pts, spoilt[0], after.depth, after.K, HAIR.register.seen_tolerance)
    assert scores[0] < 0.5  # the box did move: standing still explains little
    out, info = _split(ctx.replace(transforms=spoilt, scores=scores), HAIR)
    assert out.splits == () and info == SplitInfo(())
    assert out.scores[0] > 0.9
    T, true = out.transforms[0], truth[1]
    err = np.linalg.norm(pts @ T[:3, :3].T + T[:3, 3] - (pts @ true[:3, :3].T + true[:3, 3]), axis=1).mean()
    assert err < 0.005


def test_a_split_that_no_hypothesis_has_room_for_adds_no_objects(flush):
    """Pushed apart, the 'one object' reading of the flush boxes (the other reading cuts them into top and bottom) is
    split by motion; when the region has no room for another hypothesis the parts are not kept as objects of no
    world (they would hide foreground from reveal)."""
    boxes = flush[0].label > 0
    top = boxes & (np.arange(boxes.shape[0]) < np.median(np.nonzero(boxes)[0]))[:, None]  # a wrong second reading
    roomy, _ = two_readings(flush, top, boxes & ~top)
    assert 0 in [whole for whole, _, _ in roomy.splits]  # the trigger proposes splitting the one-object reading
    full = two_readings(flush, top, boxes & ~top, B.BeliefConfig(max_hypotheses=2))[0].belief
    held = np.isin(np.arange(full.capacity.objects), np.asarray(full.members)[np.asarray(full.region_valid)])
    assert not (np.asarray(full.object_valid) & ~held & ~np.asarray(full.confident)).any()


def _up_to_join(config):
    """The update's steps up to ``join`` (the full chain's first four)."""
    return chain(*make_update(config, segment=None).steps[:4])


def test_two_confident_halves_of_a_box_that_slid_as_one_join_into_the_box(single, flush):
    """A box read as two confident halves (no reading holds the box) slides as one body: ``join`` opens a region of
    the halves and of the box, weighted 1 : ``join.odds``, the box's mask being both halves' tracked masks. After
    the whole update (the halves pay ``comotion_cost``, UncOS at t makes one object of the box) the box is the most
    likely reading. Flush boxes read as two objects and pushed apart are not joined; a belief with no room for the
    box keeps its two halves."""
    assert _up_to_join(TRACKED).names == ("track", "register", "split", "join")
    pieces = confident(*halves(single[0].label == 1))
    full, info = updated(single, pieces, _up_to_join(TRACKED), B.BeliefConfig(max_objects=2))
    assert info["join"] == JoinInfo(()) and full.belief.num_objects == 2 and full.belief.num_regions == 0
    joined, info = updated(single, pieces, _up_to_join(TRACKED))
    (a, c, box), = info["join"].joins
    b = joined.belief
    (r,) = np.flatnonzero(np.asarray(b.region_valid))
    slots = {tuple(sorted(objs)): j for j, objs in b.hypothesis_slots(int(r))}
    assert set(slots) == {tuple(sorted((a, c))), (box,)} and not np.asarray(b.confident).any()
    lw = np.asarray(b.log_weight[r])
    assert np.exp(lw[slots[(box,)]] - lw[slots[tuple(sorted((a, c)))]]) == pytest.approx(TRACKED.join.odds, rel=1e-4)
    truth = single[1].label == 1
    assert iou(np.asarray(b.masks[box]), truth) > 0.75  # the halves' tracked masks at t
    after, _ = updated(single, pieces, EOS(update=TRACKED, seed=0).chain)
    assert np.flatnonzero(np.asarray(B.most_likely_world(after.belief).active)).tolist() == [box]
    assert iou(np.asarray(after.belief.masks[box]), truth) > 0.9  # refreshed: UncOS at t sees the box
    rebased, _ = updated(single, pieces, EOS(seed=0).chain)  # the default update: rebased on UncOS at t
    (one,) = np.flatnonzero(np.asarray(B.most_likely_world(rebased.belief).active))
    assert iou(np.asarray(rebased.belief.masks[one]), truth) > 0.9
    label = flush[0].label
    apart, info = updated(flush, confident(label == 1, label == 2), EOS(update=TRACKED, seed=0).chain)
    assert info["join"] == JoinInfo(()) and apart.belief.num_regions == 0


def test_pieces_that_moved_as_one_but_make_no_convex_object_are_not_joined(single):
    """The box's left half and the lower two thirds of its right half slide as one body too, but together they make
    an L, which leaves a corner of its convex hull empty (``convex_share`` 0.94 before the push): below
    ``join.convexity`` they are not joined (two objects side by side seldom make a convex one); with the test off
    they are."""
    left, right = halves(single[0].label == 1)
    lower = right & (np.arange(right.shape[0]) >= np.percentile(np.nonzero(right)[0], 33))[:, None]
    assert convex_share(left | lower) < 0.95 and convex_share(left | right) > 0.99
    pieces = confident(left, lower)

    def joins(config):
        return updated(single, pieces, _up_to_join(config))[1]["join"].joins

    assert joins(TRACKED) == ()
    assert len(joins(TRACKED.with_settings({"join.convexity": 0.0}))) == 1


def test_join_returns_the_context_unchanged_when_fewer_than_two_objects_moved():
    ctx = still_context(toy_belief(), tracked=np.arange(4), weights=np.zeros(8), scores=np.zeros(8),
                        transforms=np.tile(np.eye(4), (8, 1, 1)))
    out, info = join(ctx, TRACKED.join, register=TRACKED.register, comotion=TRACKED.comotion, fuse=TRACKED.fuse,
                     seed=0)
    assert out is ctx and info == JoinInfo(())


def test_joined_readings_are_the_units_readings_side_by_side_and_with_the_pieces_as_one():
    """The toy region [[0], [1, 2]] (0.5 each) joined with confident object 3, pieces 2 and 3 joined as object 4:
    [0, 3] and [1, 2, 3] at 0.5 each, and [1, 4] beside the reading that holds both pieces at ``odds`` times its
    weight; readings of more than ``max_parts`` objects are left out. ``join_regions`` puts them in one region and
    frees the objects no reading holds any more."""
    b = toy_belief()
    masks = np.asarray(b.masks)
    b, (four,) = B.add_objects(b, [np.asarray(b.points[2])[:8]], (masks[2] | masks[3])[None])
    first, second = [([0], 0.5), ([1, 2], 0.5)], [([3], 1.0)]
    readings = joined_readings(first, second, 2, 3, int(four), 0.3, b.config)
    assert readings == [([0, 3], 0.5), ([1, 2, 3], 0.5), ([1, 4], pytest.approx(0.15))]
    narrow = dataclasses.replace(b.config, max_parts=2)
    assert [objs for objs, _ in joined_readings(first, second, 2, 3, int(four), 0.3, narrow)] == [[0, 3], [1, 4]]
    two = dataclasses.replace(b.config, max_hypotheses=2)
    assert [objs for objs, _ in joined_readings(first, second, 2, 3, int(four), 0.3, two)] == [[0, 3], [1, 2, 3]]
    out, r = B.join_regions(b, [0], *zip(*[(objs, w) for objs, w in readings if objs != [0, 3]]))
    assert out.num_regions == 1 and out.region_hypotheses(r) == [[1, 2, 3], [1, 4]]
    np.testing.assert_allclose(np.exp(np.asarray(out.log_weight[r, :2])), [0.5 / 0.65, 0.15 / 0.65], rtol=1e-5)
    assert np.asarray(out.object_valid)[:5].tolist() == [False, True, True, True, True]  # object 0 is held no more
    assert not np.asarray(out.confident).any()


def test_readings_that_came_to_say_the_same_merge_and_a_region_of_one_reading_resolves():
    """A fragment of the toy region's whole that grew back to it (object 4, the whole's mask) is a third reading
    [[4]] saying what [[0]] says: it merges into the whole, whose weight takes its share, and is freed; the split
    [[1, 2]] reads the pixels otherwise and stays. A region whose two readings say the same resolves: its object
    becomes confident and the other is freed."""
    b = toy_belief()
    masks = np.asarray(b.masks)
    b, (frag,) = B.add_objects(b, [np.asarray(b.points[0])[:8]], masks[:1])
    frag = int(frag)
    b = B.add_hypothesis(b, 0, [frag], 0.2)  # weights 0.4 / 0.4 / 0.2
    every = np.asarray(b.masks)
    assert same_reading(every, [0], [frag], 0.9)
    assert not same_reading(every, [0], [1, 2], 0.5) and not same_reading(every, [1, 2], [1, 1], 0.9)
    out, info = merge(still_context(b), TRACKED.merge)
    assert info == MergeInfo(((0, 0, 2),)) and out.belief.region_hypotheses(0) == [[0], [1, 2]]
    np.testing.assert_allclose(np.exp(np.asarray(out.belief.log_weight[0, :2])), [0.6, 0.4], rtol=1e-5)
    assert not bool(out.belief.object_valid[frag]) and bool(out.belief.region_valid[0])
    same = B.make_belief(b.config, points=[np.asarray(b.points[0])] * 3, masks=masks[[0, 0, 3]],
                         confident=[False, False, True], hypotheses=[[[0], [1]]], weights=[[0.3, 0.7]],
                         intrinsics=b.camera())
    res, info = merge(still_context(same), TRACKED.merge)
    assert info == MergeInfo(((0, 1, 0),)) and res.belief.num_regions == 0
    assert np.asarray(res.belief.confident)[:3].tolist() == [False, True, True]
    assert np.asarray(res.belief.object_valid)[:3].tolist() == [False, True, True]
