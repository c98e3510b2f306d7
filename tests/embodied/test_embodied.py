"""The embodied loop on hand-built simulator scenes: splitting flush boxes by motion, keeping a single box whole,
tracking accuracy against the simulator's poses, the update chain against its steps, and determinism."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from embodied_helpers import toy_belief

from eos_pomdp import belief as B
from eos_pomdp.camera import Intrinsics, backproject
from eos_pomdp.embodied import UpdateConfig, UpdateContext
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.loop import EOS, run_episode
from eos_pomdp.push import Push
from eos_pomdp.sim import CameraConfig, TabletopSim, single_box, two_flush_boxes

CAMERA = CameraConfig(320, 240)
RIGIDITY = UpdateConfig(observation="rigidity")


def _pushed(spec, x: float, seed: int = 0):
    """(before, after, push in the camera frame, GT camera-frame motion of label 1 or 2 at x): a push along world
    +y, 9 cm, of the object at world x."""
    with TabletopSim(spec, camera=CAMERA, seed=seed) as sim:
        before, poses0 = sim.observe(), sim.object_poses()
        push = Push((x, -0.09, 0.0), (0.0, 1.0, 0.0), 0.09, 0.02, frame="world")
        push_cam = push.transformed(np.linalg.inv(before.camera_pose), "camera")
        after, poses1 = sim.push(push_cam), sim.object_poses()
    cam, world = np.linalg.inv(before.camera_pose), before.camera_pose
    truth = {i: cam @ poses1[i] @ np.linalg.inv(poses0[i]) @ world for i in poses0}
    return before, after, push_cam, truth


@pytest.fixture(scope="module")
def flush():
    return _pushed(two_flush_boxes(), 0.031)


@pytest.fixture(scope="module")
def single():
    return _pushed(single_box(), 0.0)


def _update(case, config=RIGIDITY):
    before, after, push, _ = case
    eos = EOS(update=config, seed=0)
    eos.observe(before.rgb, before.depth, before.K)
    prior = eos.belief
    ctx = eos.update(push, after.rgb, after.depth)
    return eos, prior, ctx


def test_push_that_separates_flush_boxes_makes_two_objects_most_likely(flush):
    eos, prior, ctx = _update(flush)
    assert prior.num_regions == 0 and prior.num_objects == 1  # UncOS saw one object: only a split can help
    assert len(ctx.splits) == 1
    world = B.most_likely(eos.belief)
    assert int(np.asarray(world.active).sum()) == 2
    labels = eos.most_likely()
    gt = flush[1].label
    for i in (1, 2):  # each box is covered mostly by one predicted object
        ids, counts = np.unique(labels[gt == i], return_counts=True)
        assert counts[ids > 0].max() > 0.7 * (gt == i).sum()


@pytest.mark.parametrize("odds", [0.3, 1.0])
def test_a_split_enters_its_region_at_its_prior_odds_against_the_whole(flush, odds):
    """The confident one-box reading is split by motion: the region it opens weighs the split at ``split_odds``
    against the whole before any evidence (the step scores come later, in ``coherence``)."""
    from eos_pomdp.embodied import register_step, split_step, track_step

    before, after, _, _ = flush
    config = dataclasses.replace(RIGIDITY, split_odds=odds)
    eos = EOS(update=config, seed=0)
    eos.observe(before.rgb, before.depth, before.K)
    b = eos.belief
    ctx = UpdateContext(b, b, before.rgb, before.depth, after.rgb, after.depth, before.K)
    out = split_step(config)(register_step(config)(track_step()(ctx)))
    (whole, a, c), = out.splits
    (r,) = np.flatnonzero(np.asarray(out.belief.region_valid))
    slots = dict((tuple(sorted(objs)), j) for j, objs in out.belief.hypothesis_slots(int(r)))
    lw = np.asarray(out.belief.log_weight[r])
    assert np.exp(lw[slots[tuple(sorted((a, c)))]] - lw[slots[(whole,)]]) == pytest.approx(odds, rel=1e-4)


def test_push_of_a_single_box_keeps_one_object(single):
    eos, prior, ctx = _update(single)
    assert ctx.splits == () and eos.belief.num_objects == 1
    assert int(np.asarray(B.most_likely(eos.belief).active).sum()) == 1
    assert float(eos.belief.wholeness[0]) > float(prior.wholeness[0]) + 0.2  # a rigid move confirms wholeness


def test_a_split_of_a_box_that_moved_as_one_body_is_dropped(single):
    """A hair-trigger split (every moved object tried, 2 mm flow residuals count as another motion) proposes
    parts of the pushed box; their own motions fit them no better than the box's, so the split is dropped —
    unless the gain it must show is turned off (split_gain -1)."""
    from eos_pomdp.tracking import MotionSplitConfig

    hair = dataclasses.replace(RIGIDITY, split_below=1.0, motion=MotionSplitConfig(residual_distance=0.002))
    _, _, kept = _update(single, dataclasses.replace(hair, split_gain=-1.0))
    assert len(kept.splits) == 1  # the trigger does propose a split of the box
    eos, _, ctx = _update(single, hair)
    assert ctx.splits == () and eos.belief.num_objects == 1


def test_a_whole_that_registered_badly_takes_its_parts_motion_and_stays_whole(single):
    """The box's registration is spoilt (it 'stayed put', step score of that): the hair-trigger split's parts then
    fit far better than the whole. Registered again from a part's motion, the whole fits as well, so the split is
    dropped and the whole keeps the true motion."""
    from eos_pomdp.embodied import register_step, split_step, track_step
    from eos_pomdp.tracking import MotionSplitConfig, seen_agreement

    before, after, push, truth = single
    hair = dataclasses.replace(RIGIDITY, split_below=1.0, motion=MotionSplitConfig(residual_distance=0.002))
    eos = EOS(update=hair, seed=0)
    eos.observe(before.rgb, before.depth, before.K)
    b = eos.belief
    ctx = register_step(hair)(track_step()(UpdateContext(b, b, before.rgb, before.depth, after.rgb, after.depth,
                                                         before.K)))
    pts = backproject(before.depth, before.K, before.label == 1)
    spoilt = ctx.transforms.copy()
    spoilt[0] = np.eye(4)
    scores = ctx.scores.copy()
    scores[0] = seen_agreement(pts, spoilt[0], after.depth, after.K, hair.seen_tolerance)
    assert scores[0] < 0.5  # the box did move: standing still explains little
    out = split_step(hair)(ctx.replace(transforms=spoilt, scores=scores))
    assert out.splits == ()
    assert out.scores[0] > 0.9
    T, true = out.transforms[0], truth[1]
    err = np.linalg.norm(pts @ T[:3, :3].T + T[:3, 3] - (pts @ true[:3, :3].T + true[:3, 3]), axis=1).mean()
    assert err < 0.005


def test_tracked_transform_matches_the_simulator(single):
    before, after, push, truth = single
    _, _, ctx = _update(single)
    T, true = ctx.transforms[0], truth[1]
    pts = backproject(before.depth, before.K, before.label == 1)
    err = np.linalg.norm(pts @ T[:3, :3].T + T[:3, 3] - (pts @ true[:3, :3].T + true[:3, 3]), axis=1).mean()
    deg = np.degrees(Rotation.from_matrix(T[:3, :3] @ true[:3, :3].T).magnitude())
    assert np.linalg.norm(true[:3, 3]) > 0.02  # the push did move it
    assert err < 0.005 and deg < 5.0


def _belief_arrays(b):
    return {f.name: np.asarray(getattr(b, f.name)) for f in dataclasses.fields(b) if f.name != "config"}


def test_chain_equals_its_steps_one_by_one_and_is_deterministic(flush):
    before, after, push, _ = flush
    eos = EOS(update=UpdateConfig(observation="both"), seed=0)
    eos.observe(before.rgb, before.depth, before.K)
    b = eos.belief
    push_table = push.transformed(np.asarray(b.table_from_camera, np.float64), "table")
    ctx0 = UpdateContext(b, b, before.rgb, before.depth, after.rgb, after.depth, before.K, push_table)
    assert eos.chain.names == ("track", "register", "split", "join", "wholeness", "fuse", "coherence", "likelihood",
                               "perceive", "refresh", "merge", "fresh", "coverage", "forget", "reveal")
    by_chain = eos.chain(ctx0)
    by_hand = ctx0
    for step in eos.chain.steps:
        by_hand = step(by_hand)
    a, h = _belief_arrays(by_chain.belief), _belief_arrays(by_hand.belief)
    assert a.keys() == h.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], h[name], err_msg=name)
    np.testing.assert_array_equal(by_chain.scores, by_hand.scores)
    assert by_chain.splits == by_hand.splits


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def test_refresh_puts_a_drifted_mask_back_on_the_fresh_one(single):
    from eos_pomdp.embodied import refresh_step

    _, _, ctx = _update(single)
    gt = single[1].label == 1
    assert ctx.fresh is not None and 0 in ctx.refreshed
    assert _iou(np.asarray(ctx.belief.masks[0]), gt) > 0.85
    mask = np.asarray(ctx.belief.masks[0])
    drifted = np.roll(mask, 3, axis=1) & np.roll(mask, -2, axis=0)  # a tracked mask that slid and frayed
    masks = np.asarray(ctx.belief.masks).copy()
    masks[0] = drifted
    out = refresh_step(RIGIDITY)(ctx.replace(belief=ctx.belief.replace(masks=masks), refreshed=()))
    assert out.refreshed == (0,) and _iou(np.asarray(out.belief.masks[0]), gt) > _iou(drifted, gt) + 0.05


def _confident_pair(config=B.BeliefConfig(max_objects=4, max_regions=1, max_hypotheses=2, max_parts=2,
                                          points_per_object=8)):
    """A belief of two confident objects, A (48 px) and its neighbour B (18 px), and a context maker: the update's
    context on it with ``fresh`` masks from UncOS at t."""
    from eos_pomdp.perception.hypotheses import SegmentationHypotheses

    masks = np.zeros((2, 12, 16), bool)
    masks[0, 2:8, 2:10] = masks[1, 2:8, 10:13] = True
    rng = np.random.default_rng(0)
    b = B.make_belief(config, points=[rng.normal(size=(10, 3)) * 0.01 for _ in range(2)], masks=masks,
                      confident=[True, True], hypotheses=[], weights=[], intrinsics=Intrinsics(20, 20, 8, 6, 16, 12))
    img, depth = np.zeros((12, 16, 3), np.uint8), np.zeros((12, 16), np.float32)

    def context(fresh, belief=b):
        return UpdateContext(belief, belief, img, depth, img, depth, b.camera(),
                             fresh=SegmentationHypotheses(np.stack(fresh), (), (12, 16)))

    return b, masks, context


def test_refresh_does_not_hand_a_neighbour_to_an_object():
    """A fresh mask that merges object A with its neighbour B matches A well (IoU 0.73) but would give it B's
    pixels: A takes the fresh mask of itself alone instead, and B keeps its own."""
    from eos_pomdp.embodied import copresent, refresh_step

    b, masks, context = _confident_pair()
    merged, alone = np.zeros((12, 16), bool), np.zeros((12, 16), bool)
    merged[2:8, 2:13] = True
    alone[2:8, 3:10] = True  # A less a column (IoU 0.875)
    out = refresh_step(RIGIDITY)(context([merged, alone]))
    assert np.array_equal(np.asarray(out.belief.masks[0]), alone)
    assert np.array_equal(np.asarray(out.belief.masks[1]), masks[1])
    only_merged = refresh_step(RIGIDITY)(context([merged]))
    assert only_merged.refreshed == () and np.array_equal(np.asarray(only_merged.belief.masks)[:2], masks)
    # in the toy belief, the whole (0) and its parts (1, 2) are alternatives; the parts share a world, and the
    # confident object 3 shares every world
    together = copresent(toy_belief(), np.arange(4))
    assert together.tolist() == [[False, False, False, True], [False, False, True, True],
                                 [False, True, False, True], [True, True, True, False]]


def test_refresh_settles_pixels_a_drifted_neighbour_shares():
    """B's tracked mask drifted two columns onto A. The fresh mask of A covers 40% of B, but only pixels that A
    holds too, so it hands A nothing of B's: A and B both take their fresh masks."""
    from eos_pomdp.embodied import refresh_step

    b, masks, context = _confident_pair()
    drifted = masks.copy()
    drifted[1, 2:8, 8:10] = True
    out = refresh_step(RIGIDITY)(context([masks[0], masks[1]], belief=b.replace(masks=drifted)))
    assert out.refreshed == (0, 1) and np.array_equal(np.asarray(out.belief.masks)[:2], masks)


def test_refresh_grows_a_fragment_into_the_fresh_mask_that_holds_it():
    """Tracking kept only A's left half (IoU 0.5 with the fresh mask of A, below ``refresh_iou``): the fresh mask
    covers all of it and takes nothing from B, so A takes it (``refresh_cover``); without that rule A stays a
    fragment, and B's fresh mask never goes to A."""
    from eos_pomdp.embodied import refresh_step

    b, masks, context = _confident_pair()
    fragment = masks.copy()
    fragment[0, :, 6:] = False
    ctx = context([masks[0], masks[1]], belief=b.replace(masks=fragment))
    out = refresh_step(RIGIDITY)(ctx)
    assert out.refreshed == (0, 1) and np.array_equal(np.asarray(out.belief.masks)[:2], masks)
    kept = refresh_step(dataclasses.replace(RIGIDITY, refresh_cover=None))(ctx)
    assert kept.refreshed == (1,) and np.array_equal(np.asarray(kept.belief.masks[0]), fragment[0])


def test_refresh_keeps_a_merged_reading_whole():
    """The whole of the toy region (48 px) overlaps a fresh mask of its first part with IoU 0.625, above
    ``refresh_iou``; taking it would turn the reading "one object" into "the first part, the rest background". The
    pixels it would drop lie above the table and no object of its worlds claims them, so it keeps its mask while the
    part takes the fresh one; on a frame where nothing stands above the table the rule has nothing to protect."""
    from eos_pomdp.embodied import refresh_step
    from eos_pomdp.perception.hypotheses import SegmentationHypotheses

    b = toy_belief()
    masks = np.asarray(b.masks)
    part = np.zeros((12, 16), bool)
    part[2:8, 2:7] = True
    img = np.zeros((12, 16, 3), np.uint8)
    depth = np.where(masks[:3].any(axis=0), 0.5, 0.0).astype(np.float32)  # the region's pixels stand 0.5 m up

    def refreshed(depth):
        ctx = UpdateContext(b, b, img, depth, img, depth, b.camera(),
                            fresh=SegmentationHypotheses(part[None], (), (12, 16)))
        return np.asarray(refresh_step(RIGIDITY)(ctx).belief.masks)

    out = refreshed(depth)
    assert np.array_equal(out[0], masks[0]) and np.array_equal(out[1], part)
    assert np.array_equal(refreshed(np.zeros_like(depth))[0], part)


def test_a_lost_object_is_forgotten_and_segmented_afresh(single):
    from eos_pomdp.embodied import forget_step, reveal_step

    _, _, ctx = _update(single)
    assert ctx.forgotten == ((), ()) and ctx.weights[0] > 0  # tracked well: nothing forgotten
    lost = ctx.replace(scores=np.zeros_like(ctx.scores), refreshed=())  # as if it had not registered, nor matched
    out = forget_step(RIGIDITY)(lost)
    assert out.forgotten == ((0,), ()) and out.belief.num_objects == 0
    out = reveal_step(RIGIDITY)(out)
    gt = single[1].label == 1
    assert out.belief.num_objects == 1 and _iou(np.asarray(out.belief.masks[out.revealed[0]]), gt) > 0.85
    # a mask that tracking left on bare table holds no object, however well the object registered
    # (``lost_foreground``): it is forgotten, and with the rule off it stays — once the colour rule is off too (the
    # table's colour is not the box's)
    masks = np.asarray(ctx.belief.masks).copy()
    masks[0] = np.roll(gt, gt.shape[1] // 3, axis=1) & (single[1].label == 0)
    left = ctx.replace(belief=ctx.belief.replace(masks=jnp.asarray(masks)), refreshed=())
    assert forget_step(RIGIDITY)(left).forgotten == ((0,), ())
    assert forget_step(dataclasses.replace(RIGIDITY, lost_foreground=None))(left).forgotten == ((0,), ())
    assert forget_step(dataclasses.replace(RIGIDITY, lost_foreground=None, lost_colour=None))(left).forgotten == ((), ())
    # a mask that slid onto a neighbour of its world (a confident object on the box's left third) lies on
    # foreground, but on foreground the box claims: it is forgotten, and the box, which keeps 70% to itself, stays
    slid = gt & (np.arange(gt.shape[1]) < np.percentile(np.nonzero(gt)[1], 30))[None, :]
    points = np.asarray(ctx.belief.points[0])[np.asarray(ctx.belief.point_valid[0])]
    b, idx = B.add_objects(ctx.belief, [points], slid[None])
    onto = ctx.replace(belief=b.replace(confident=b.confident.at[idx].set(True)), refreshed=())
    assert forget_step(RIGIDITY)(onto).forgotten == ((int(idx[0]),), ())


def test_a_moved_object_whose_mask_changed_colour_is_forgotten():
    """A (red) and B (blue) both moved and registered well; at t, A's tracked mask lies on blue pixels — it slid
    onto a neighbour of another colour — so A is lost (``lost_colour``); where A's pixels stay red nothing is lost,
    and with the rule off A stays."""
    from eos_pomdp.embodied import forget_step

    b, masks, _ = _confident_pair()
    depth = np.full((12, 16), 0.5, np.float32)
    before = np.zeros((12, 16, 3), np.uint8)
    before[masks[0]], before[masks[1]] = (200, 40, 40), (40, 40, 200)
    slid = before.copy()
    slid[masks[0]] = (40, 40, 200)
    moved, scores = np.zeros(4), np.zeros(4)
    moved[:2], scores[:2] = 0.02, 1.0

    def forgotten(after, config=RIGIDITY):
        ctx = UpdateContext(b, b, before, depth, after, depth, b.camera(), weights=moved, scores=scores,
                            foreground=masks.any(axis=0))
        return forget_step(config)(ctx).forgotten

    assert forgotten(slid) == ((0,), ())
    assert forgotten(before) == ((), ())
    assert forgotten(slid, dataclasses.replace(RIGIDITY, lost_colour=None)) == ((), ())


def test_reveal_adds_a_confident_object_no_tracked_object_touches_however_low_it_stands():
    """UncOS at t is sure of C, which no tracked object touches, but C stands lower than ``reveal_height`` (a thin
    object: no unexplained foreground): it joins the belief as a confident object. A confident fresh mask of A
    (tracked) and one that touches B add nothing."""
    from eos_pomdp.embodied import reveal_step
    from eos_pomdp.perception.hypotheses import SegmentationHypotheses

    b, masks, _ = _confident_pair()
    img, low = np.zeros((12, 16, 3), np.uint8), np.full((12, 16), 0.005, np.float32)  # 5 mm above the table

    def revealed(*fresh):
        seg = SegmentationHypotheses(np.stack(fresh), (), (12, 16))
        return reveal_step(RIGIDITY)(UpdateContext(b, b, img, low, img, low, b.camera(), fresh=seg))

    thin, touching = np.zeros((12, 16), bool), np.zeros((12, 16), bool)
    thin[9:11, 3:8] = True
    touching[2:8, 12:15] = True  # overlaps B's last column
    out = revealed(masks[0], thin)
    assert len(out.revealed) == 1 and bool(out.belief.confident[out.revealed[0]])
    assert np.array_equal(np.asarray(out.belief.masks[out.revealed[0]]), thin)
    assert revealed(masks[0], touching).revealed == ()


def test_reveal_keeps_the_readings_of_a_fresh_region_that_claim_no_tracked_object():
    """Below the tracked A and B lies foreground no object explains, C. UncOS at t reads it as one object (0.5), as
    two halves (0.3), or as its left half beside its right half merged with A (0.2), which claims A's pixels. The
    two consistent readings join as a region, their weights renormalised; where only one reading is consistent, its
    object joins as a confident one. (The whole region used to be rejected for its one inconsistent reading.)"""
    from eos_pomdp.embodied import reveal_step
    from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses

    b, masks, _ = _confident_pair(B.BeliefConfig(max_objects=8, max_regions=2, max_hypotheses=4, max_parts=2,
                                                 points_per_object=8))
    C, left, right = (np.zeros((12, 16), bool) for _ in range(3))
    C[10:12, 2:14] = left[10:12, 2:8] = right[10:12, 8:14] = True
    whole, halves = Hypothesis(C[None], 0.5), Hypothesis(np.stack([left, right]), 0.3)
    claims_a = Hypothesis(np.stack([left, right | masks[0]]), 0.2)
    img, depth = np.zeros((12, 16, 3), np.uint8), np.full((12, 16), 0.5, np.float32)
    config = dataclasses.replace(RIGIDITY, reveal_margin_px=1)

    def revealed(*readings):
        seg = SegmentationHypotheses(np.zeros((0, 12, 16), bool), (Region(C | masks[0], readings),), (12, 16))
        ctx = UpdateContext(b, b, img, depth, img, depth, b.camera(), fresh=seg, foreground=masks.any(axis=0) | C)
        return reveal_step(config)(ctx).belief

    out = revealed(whole, halves, claims_a)
    assert out.num_regions == 1 and not np.asarray(out.confident)[2:].any()
    (r,) = np.flatnonzero(np.asarray(out.region_valid))
    got = sorted([sorted(int(np.asarray(out.masks[o]).sum()) for o in h) for h in out.region_hypotheses(int(r))])
    assert got == [[12, 12], [24]]
    assert np.allclose(sorted(np.exp(np.asarray(out.log_weight[r]))[np.asarray(out.hyp_valid[r])]), [0.375, 0.625])
    out = revealed(whole, claims_a)
    assert out.num_regions == 0 and out.num_objects == 3 and bool(out.confident[2])
    assert np.array_equal(np.asarray(out.masks[2]), C)


def test_coverage_penalises_a_reading_that_lost_part_of_its_region():
    """Part 2 of the toy region's split shrank to one column: the split now leaves 37% of the region's foreground
    uncovered and loses weight, the whole keeps its own. A part one column short (12% uncovered, within
    ``coverage_tolerance``) costs nothing, nor do pixels of the region that an object outside it holds."""
    from eos_pomdp.embodied import coverage_step

    b = toy_belief()
    img, depth = np.zeros((12, 16, 3), np.uint8), np.full((12, 16), 0.5, np.float32)

    def covered(change):
        masks = np.asarray(b.masks).copy()
        change(masks)
        belief = b.replace(masks=jnp.asarray(masks))
        ctx = UpdateContext(belief, belief, img, depth, img, depth, b.camera(), foreground=np.ones((12, 16), bool))
        out = coverage_step(RIGIDITY)(ctx)
        return out.coverage[0, :2], np.exp(np.asarray(out.belief.log_weight[0, :2]))

    def shrink(m):
        m[2, :, 7:] = False

    table, w = covered(shrink)
    assert table[0] == 0 and table[1] < -1.0 and w[1] < 0.3 < 0.7 < w[0]
    table, w = covered(lambda m: m[2].__setitem__((slice(None), 9), False))
    assert (table == 0).all() and np.allclose(w, 0.5)
    table, _ = covered(lambda m: m[0].__setitem__((slice(2, 8), slice(12, 15)), True))  # the whole takes 3's pixels
    assert (table == 0).all()


def test_readings_that_came_to_say_the_same_merge_and_a_region_of_one_reading_resolves():
    """A fragment of the toy region's whole that grew back to it (object 4, the whole's mask) is a third reading
    [[4]] saying what [[0]] says: it merges into the whole, whose weight takes its share, and is freed; the split
    [[1, 2]] reads the pixels otherwise and stays. A region whose two readings say the same resolves: its object
    becomes confident and the other is freed."""
    from eos_pomdp.embodied import merge_step, same_reading

    b = toy_belief()
    masks = np.asarray(b.masks)
    b, (frag,) = B.add_objects(b, [np.asarray(b.points[0])[:8]], masks[:1])
    frag = int(frag)
    b = B.add_hypothesis(b, 0, [frag], 0.2)  # weights 0.4 / 0.4 / 0.2
    img, depth = np.zeros((12, 16, 3), np.uint8), np.zeros((12, 16), np.float32)
    every = np.asarray(b.masks)
    assert same_reading(every, [0], [frag], 0.9)
    assert not same_reading(every, [0], [1, 2], 0.5) and not same_reading(every, [1, 2], [1, 1], 0.9)
    out = merge_step(RIGIDITY)(UpdateContext(b, b, img, depth, img, depth, b.camera()))
    assert out.merged == ((0, 0, 2),) and out.belief.region_hypotheses(0) == [[0], [1, 2]]
    np.testing.assert_allclose(np.exp(np.asarray(out.belief.log_weight[0, :2])), [0.6, 0.4], rtol=1e-5)
    assert not bool(out.belief.object_valid[frag]) and bool(out.belief.region_valid[0])
    same = B.make_belief(b.config, points=[np.asarray(b.points[0])] * 3, masks=masks[[0, 0, 3]],
                         confident=[False, False, True], hypotheses=[[[0], [1]]], weights=[[0.3, 0.7]],
                         intrinsics=b.camera())
    res = merge_step(RIGIDITY)(UpdateContext(same, same, img, depth, img, depth, b.camera()))
    assert res.merged == ((0, 1, 0),) and res.belief.num_regions == 0
    assert np.asarray(res.belief.confident)[:3].tolist() == [False, True, True]
    assert np.asarray(res.belief.object_valid)[:3].tolist() == [False, True, True]
    assert "merge" not in EOS(update=dataclasses.replace(RIGIDITY, merge_iou=None)).chain.names


def test_a_fresh_look_at_a_moved_region_replaces_the_look_counted_before():
    """The toy region's first look (bootstrap weights 0.5 / 0.5) made an object of each of its masks with
    probability 0.5. UncOS on the new frame reads the region as its two parts with weight 0.75 and as the whole with
    0.25: where the push moved the region, the split gains on the whole, the new look becomes the one counted, and
    the same look again moves nothing. A confident fresh mask counts as certain; a region that stood still is not
    reweighted."""
    from eos_pomdp.embodied import fresh_log_likelihoods, fresh_object_probabilities, fresh_step
    from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses

    b = toy_belief()
    np.testing.assert_allclose(np.asarray(b.perceived)[:4], [0.5, 0.5, 0.5, 1.0])
    assert np.isnan(np.asarray(b.perceived)[4:]).all()
    masks = np.asarray(b.masks)
    fresh = SegmentationHypotheses(masks[3:4], (Region(masks[0], (Hypothesis(masks[:1], 0.25),
                                                                  Hypothesis(masks[1:3], 0.75))),), (12, 16))
    np.testing.assert_allclose(fresh_object_probabilities(masks[:4], fresh, 0.7), [0.25, 0.75, 0.75, 1.0])
    assert fresh_object_probabilities(masks[:2, :, ::-1], fresh, 0.7).tolist() == [0.0, 0.0]  # nothing matches
    img, depth = np.zeros((12, 16, 3), np.uint8), np.zeros((12, 16), np.float32)
    O = b.config.max_objects

    def context(belief, moved):
        weights = np.zeros(O)
        weights[moved] = 0.02
        return UpdateContext(belief, belief, img, depth, img, depth, b.camera(), fresh=fresh, weights=weights)

    q = lambda p: 0.1 + 0.9 * p  # noqa: E731  (fresh_floor 0.1)
    table = fresh_log_likelihoods(context(b, [0, 1, 2]), RIGIDITY)
    np.testing.assert_allclose(table[0, :2], 0.5 * np.log([q(0.25) / q(0.5), q(0.75) / q(0.5)]))
    out = fresh_step(RIGIDITY)(context(b, [0, 1, 2])).belief
    assert np.exp(np.asarray(out.log_weight[0, 1])) > 0.6
    np.testing.assert_allclose(np.asarray(out.perceived)[:4], [0.25, 0.75, 0.75, 1.0])
    assert (fresh_log_likelihoods(context(out, [0, 1, 2]), RIGIDITY) == 0).all()  # counted once
    assert (fresh_log_likelihoods(context(b, [3]), RIGIDITY) == 0).all()  # only the confident object moved


def _moved(b, scores, shifts):
    """A context on ``b`` where object i moved by ``shifts[i]`` (m, along x) with step score ``scores[i]``."""
    O = b.config.max_objects
    T = np.tile(np.eye(4), (O, 1, 1))
    T[: len(shifts), 0, 3] = shifts
    weights = np.zeros(O)
    weights[: len(shifts)] = np.abs(shifts)
    sc = np.zeros(O)
    sc[: len(scores)] = scores
    img, depth = np.zeros((12, 16, 3), np.uint8), np.zeros((12, 16), np.float32)
    return UpdateContext(b, b, img, depth, img, depth, b.camera(), transforms=T, scores=sc, weights=weights)


def test_coherence_favours_the_parts_that_moved_apart_and_the_whole_that_moved_as_one():
    from eos_pomdp.embodied import coherence_step

    b = toy_belief()
    step = coherence_step(RIGIDITY)
    apart = step(_moved(b, [0.3, 0.95, 0.9], [0.02, 0.02, 0.0]))  # part 1 moved, part 2 stayed: no rigid whole
    assert apart.coherence[0, 1] > apart.coherence[0, 0] + 1.0
    assert float(apart.belief.log_weight[0, 1]) > np.log(0.5) + 0.5
    together = step(_moved(b, [0.95, 0.95, 0.95], [0.02, 0.02, 0.02]))  # one rigid motion moved both parts
    assert together.coherence[0, 0] > together.coherence[0, 1]
    assert float(together.belief.log_weight[0, 0]) > np.log(0.5)
    assert (together.coherence[1] == 0).all()  # no second region


def test_parts_that_moved_apart_count_even_when_the_whole_registers_well():
    """A box that slid off its neighbour along their shared top face leaves a 'whole' that registers well (the
    depth check barely sees a slide along a flat face): the parts' own motions, 2 cm apart, still make the split
    the likelier reading, by ``separation_gain`` times the moved part's step score. Parts whose motions differ by
    less than ``separation_share`` of their displacement (the noise of two registrations of one turning body) earn
    nothing."""
    from eos_pomdp.embodied import coherence_step

    b = toy_belief()
    ctx = _moved(b, [0.95, 0.95, 0.9], [0.02, 0.02, 0.0])  # part 1 moved 2 cm, part 2 stayed
    table = coherence_step(RIGIDITY)(ctx).coherence
    without = coherence_step(dataclasses.replace(RIGIDITY, separation_gain=0.0))(ctx).coherence
    assert table[0, 1] - without[0, 1] == pytest.approx(RIGIDITY.separation_gain * 0.95)
    assert table[0, 0] == without[0, 0]
    assert without[0, 1] - without[0, 0] < 0.5 < RIGIDITY.separation_gain < table[0, 1] - table[0, 0]
    near = _moved(b, [0.95, 0.95, 0.95], [0.04, 0.04, 0.03])  # 1 cm apart after 4 cm: within the share
    assert (coherence_step(RIGIDITY)(near).coherence == coherence_step(
        dataclasses.replace(RIGIDITY, separation_gain=0.0))(near).coherence).all()


def _updated(case, seg, update_chain, config=B.BeliefConfig()):
    """The case's first frame read as ``seg`` (built by hand from its labels: a test of the update, not of
    perception), updated by ``update_chain`` after the case's push: the chain's final context."""
    from eos_pomdp.loop import update_context

    before, after, push, _ = case
    belief = B.from_segmentation(seg, before.rgb, before.depth, before.K, config)
    return update_context(belief, push, after.rgb, after.depth, update_chain)


def _two_readings(case, first, second, config=B.BeliefConfig()):
    """Update a belief of one region read as one object or as two (``first``, ``second``), 0.5 each, after the
    case's push."""
    from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses

    seg = SegmentationHypotheses(np.zeros((0,) + first.shape, bool), [Region(first | second, (
        Hypothesis((first | second)[None], 0.5), Hypothesis(np.stack([first, second]), 0.5)))], first.shape)
    return _updated(case, seg, EOS(update=RIGIDITY, seed=0).chain, config)


def _halves(box):
    """A mask cut at its median column: (left, right)."""
    left = box & (np.arange(box.shape[1]) < np.median(np.nonzero(box)[1]))[None, :]
    return left, box & ~left


def test_coherence_reads_boxes_pushed_apart_and_a_box_cut_in_two(flush, single):
    """Pushed at one of two flush boxes, they part: 'two objects' wins. A single box read as two halves slides as
    one body (the halves' motions agree within ``comotion_tolerance``): 'two objects' pays ``comotion_cost`` and
    'one object' wins."""
    label = flush[0].label
    apart = _two_readings(flush, label == 1, label == 2)
    assert apart.coherence[0, 1] > apart.coherence[0, 0] + 1.0
    cut = _two_readings(single, *_halves(single[0].label == 1))
    assert (cut.weights[:3] >= RIGIDITY.comotion_min_move).all()  # the whole and both halves moved
    assert cut.coherence[0, 0] > cut.coherence[0, 1] + 0.5
    assert float(cut.belief.log_weight[0, 0]) > np.log(0.5) + 0.2


def test_a_half_registered_off_still_moved_as_one_when_the_other_half_s_motion_explains_it(single):
    """The smaller part of one object registers on its own to a motion a centimetre or two off (seed 500 scene 5:
    1.5 cm between two halves of one box, over ``comotion_tolerance``). The neighbour's motion explains that part's
    points as well as its own off motion does, so the halves still moved as one: 'two objects' pays
    ``comotion_cost``; with ``comotion_cross`` None only the motions' gap counts and it pays nothing."""
    from eos_pomdp.embodied.update import _camera_points, coherence_log_likelihoods
    from eos_pomdp.tracking import seen_agreement

    cut = _two_readings(single, *_halves(single[0].label == 1))
    half = 2  # objects: 0 the whole, 1 and 2 the halves
    off = cut.transforms.copy()
    off[half, 0, 3] += 0.015
    scores = cut.scores.copy()
    scores[half] = seen_agreement(_camera_points(cut.prior, half), off[half], cut.depth, cut.K,
                                  RIGIDITY.seen_tolerance)
    ctx = cut.replace(transforms=off, scores=scores)
    cross = coherence_log_likelihoods(ctx, RIGIDITY)
    gap_only = coherence_log_likelihoods(ctx, dataclasses.replace(RIGIDITY, comotion_cross=None))
    assert gap_only[0, 1] - cross[0, 1] == pytest.approx(RIGIDITY.comotion_cost)
    assert cross[0, 0] == gap_only[0, 0]


def test_a_split_that_no_hypothesis_has_room_for_adds_no_objects(flush):
    """Pushed apart, the 'one object' reading of the flush boxes (the other reading cuts them into top and bottom) is
    split by motion; when the region has no room for another hypothesis the parts are not kept as objects of no
    world (they would hide foreground from reveal)."""
    boxes = flush[0].label > 0
    top = boxes & (np.arange(boxes.shape[0]) < np.median(np.nonzero(boxes)[0]))[:, None]  # a wrong second reading
    roomy = _two_readings(flush, top, boxes & ~top)
    assert 0 in [whole for whole, _, _ in roomy.splits]  # the trigger proposes splitting the one-object reading
    full = _two_readings(flush, top, boxes & ~top, B.BeliefConfig(max_hypotheses=2)).belief
    held = np.isin(np.arange(full.config.max_objects), np.asarray(full.members)[np.asarray(full.region_valid)])
    assert not (np.asarray(full.object_valid) & ~held & ~np.asarray(full.confident)).any()


def _confident(*pieces):
    """A segmentation of confident objects ``pieces`` (masks)."""
    from eos_pomdp.perception.hypotheses import SegmentationHypotheses

    return SegmentationHypotheses(np.stack(pieces), (), pieces[0].shape)


def _up_to_join(config):
    """The update's steps up to ``join``."""
    from eos_pomdp.embodied import chain, join_step, register_step, split_step, track_step

    return chain(track_step(), register_step(config), split_step(config), join_step(config))


def test_two_confident_halves_of_a_box_that_slid_as_one_join_into_the_box(single, flush):
    """A box read as two confident halves (no reading holds the box) slides as one body: ``join`` opens a region of
    the halves and of the box, weighted 1 : ``join_odds``, the box's mask being both halves' tracked masks. After
    the whole update (the halves pay ``comotion_cost``, UncOS at t makes one object of the box) the box is the most
    likely reading. Flush boxes read as two objects and pushed apart are not joined; a belief with no room for the
    box keeps its two halves."""
    halves = _confident(*_halves(single[0].label == 1))
    full = _updated(single, halves, _up_to_join(RIGIDITY), B.BeliefConfig(max_objects=2))
    assert full.joins == () and full.belief.num_objects == 2 and full.belief.num_regions == 0
    joined = _updated(single, halves, _up_to_join(RIGIDITY))
    (a, c, box), = joined.joins
    b = joined.belief
    (r,) = np.flatnonzero(np.asarray(b.region_valid))
    slots = {tuple(sorted(objs)): j for j, objs in b.hypothesis_slots(int(r))}
    assert set(slots) == {tuple(sorted((a, c))), (box,)} and not np.asarray(b.confident).any()
    lw = np.asarray(b.log_weight[r])
    assert np.exp(lw[slots[(box,)]] - lw[slots[tuple(sorted((a, c)))]]) == pytest.approx(RIGIDITY.join_odds, rel=1e-4)
    truth = single[1].label == 1
    assert _iou(np.asarray(b.masks[box]), truth) > 0.75  # the halves' tracked masks at t
    after = _updated(single, halves, EOS(update=RIGIDITY, seed=0).chain)
    assert np.flatnonzero(np.asarray(B.most_likely(after.belief).active)).tolist() == [box]
    assert _iou(np.asarray(after.belief.masks[box]), truth) > 0.9  # refreshed: UncOS at t sees the box
    label = flush[0].label
    apart = _updated(flush, _confident(label == 1, label == 2), EOS(update=RIGIDITY, seed=0).chain)
    assert apart.joins == () and apart.belief.num_regions == 0
    assert "join" not in EOS(update=dataclasses.replace(RIGIDITY, join_odds=None)).chain.names


def test_pieces_that_moved_as_one_but_make_no_convex_object_are_not_joined(single):
    """The box's left half and the lower two thirds of its right half slide as one body too, but together they make
    an L, which leaves a corner of its convex hull empty (``convex_share`` 0.94 before the push): below
    ``join_convexity`` they are not joined (two objects side by side seldom make a convex one); with the test off
    they are."""
    from eos_pomdp.embodied.update import convex_share

    left, right = _halves(single[0].label == 1)
    lower = right & (np.arange(right.shape[0]) >= np.percentile(np.nonzero(right)[0], 33))[:, None]
    assert convex_share(left | lower) < 0.95 and convex_share(left | right) > 0.99
    pieces = _confident(left, lower)

    def joins(config):
        return _updated(single, pieces, _up_to_join(config)).joins

    assert joins(RIGIDITY) == ()
    assert len(joins(dataclasses.replace(RIGIDITY, join_convexity=0.0))) == 1


def test_joined_readings_are_the_units_readings_side_by_side_and_with_the_pieces_as_one():
    """The toy region [[0], [1, 2]] (0.5 each) joined with confident object 3, pieces 2 and 3 joined as object 4:
    [0, 3] and [1, 2, 3] at 0.5 each, and [1, 4] beside the reading that holds both pieces at ``odds`` times its
    weight; readings of more than ``max_parts`` objects are left out. ``join_regions`` puts them in one region and
    frees the objects no reading holds any more."""
    from eos_pomdp.embodied import joined_readings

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


def test_functional_update_matches_the_loop_and_leaves_its_input_alone(single):
    import eos_pomdp as eos
    from eos_pomdp.embodied import make_update
    from eos_pomdp.loop import EMBODIED_UNCOS
    from eos_pomdp.tracking import FlowTracker

    before, after, push, _ = single
    uncos = eos.UncOS(EMBODIED_UNCOS)  # as EOS runs it
    belief = eos.belief_from(uncos(before.rgb, before.depth, before.K, seed=0), before.rgb, before.depth, before.K)
    np.testing.assert_array_equal(np.asarray(belief.depth), before.depth)
    chain = make_update(dataclasses.replace(RIGIDITY, seed=0), segment=uncos, tracker=FlowTracker())
    new = eos.update(belief, push, after.rgb, after.depth, chain=chain)
    np.testing.assert_array_equal(np.asarray(belief.depth), before.depth)  # the input is unchanged
    np.testing.assert_array_equal(np.asarray(new.depth), after.depth)  # the result carries the new frame
    loop, _, _ = _update(single)
    a, h = _belief_arrays(new), _belief_arrays(loop.belief)
    for name in a:
        np.testing.assert_array_equal(a[name], h[name], err_msg=name)
    with pytest.raises(InputError, match="carries no frame"):
        eos.update(belief.replace(rgb=None), push, after.rgb, after.depth, chain=chain)


def test_update_rejects_bad_input(single):
    before, after, push, _ = single
    eos = EOS(update=RIGIDITY)
    with pytest.raises(InputError):
        eos.most_likely()  # no frame yet
    eos.observe(before.rgb, before.depth, before.K)
    with pytest.raises(InputError):
        eos.update(Push(push.start, push.direction, 0.05, 0.02, frame="world"), after.rgb, after.depth)
    with pytest.raises(InputError):
        eos.update(push, after.rgb[:100], after.depth[:100])
    for bad in ({"observation": "magic"}, {"refresh_cover": 0.0}, {"refresh_cover": 1.5}, {"separation_gain": -1.0},
                {"separation_gap": 0.0}, {"separation_share": 1.5}, {"merge_iou": 0.5}, {"fresh_gain": -1.0},
                {"fresh_floor": 0.0}, {"comotion_cross": -0.1}, {"split_odds": 0.0}):
        with pytest.raises(ConfigError):
            UpdateConfig(**bad)


@pytest.mark.slow
def test_random_episode_is_deterministic():
    runs = []
    for _ in range(2):
        with TabletopSim(two_flush_boxes(), camera=CAMERA, seed=3) as sim:
            runs.append(run_episode(sim, "random", steps=1, seed=3, eos=EOS(update=RIGIDITY, seed=3)))
    a, b = runs
    assert a.pushes[0] is not None
    np.testing.assert_array_equal(a.pushes[0].start, b.pushes[0].start)
    for la, lb in zip(a.labels, b.labels):
        np.testing.assert_array_equal(la, lb)


def test_track_layers_keep_alternative_hypotheses_apart():
    from eos_pomdp.embodied.update import track_layers

    layers = track_layers(toy_belief())
    assert [layer.tolist() for layer in layers] == [[0, 3], [1, 2]]


def test_hypothesis_likelihoods_are_max_marginals_and_reweight_towards_the_better_world():
    from eos_pomdp.embodied import WorldPrediction, hypothesis_log_likelihoods

    b = toy_belief()
    choice = np.array([[0, -1], [1, -1]], np.int32)
    pred = WorldPrediction(choice, np.zeros((2, 8), bool), np.log([0.5, 0.5]), np.zeros((2, 3, 4)),
                           np.zeros((2, 3, 4)))
    table = hypothesis_log_likelihoods(b, pred, np.array([-1.0, 3.0]))
    assert table[0, 0] == -1.0 and table[0, 1] == 3.0 and table[0, 2] == -1.0  # unseen: the region's worst
    assert (table[1] == 0).all()  # invalid region
    new, _ = B.reweight(b, table)
    assert np.exp(float(new.log_weight[0, 1])) == pytest.approx(np.exp(3) / (np.exp(3) + np.exp(-1)), rel=1e-5)


def test_expected_observation_changes_only_where_the_world_predicts_a_change():
    from eos_pomdp.embodied import WorldPrediction

    settled = np.full((1, 3, 4), 0.7, np.float32)
    after = settled.copy()
    after[0, 1, 1] = 0.65
    after[0, 2, 2] = 0.705  # below the change threshold: the previous observation is expected there
    pred = WorldPrediction(np.zeros((1, 1), np.int32), np.zeros((1, 8), bool), np.zeros(1), after, settled)
    previous = np.full((3, 4), 0.8, np.float32)
    exp = pred.expected_observation(previous, 0.01)
    assert exp[0, 1, 1] == pytest.approx(0.65) and exp[0, 2, 2] == pytest.approx(0.8) and exp[0, 0, 0] == pytest.approx(0.8)


@pytest.mark.slow
def test_bench_writes_the_table_json(tmp_path):
    import json

    from eos_pomdp.bench.embodied import replay_episodes, run_bench_embodied

    out = tmp_path / "bench.json"
    r = run_bench_embodied(scenes=1, seed=0, steps=1, methods=("random", "final_frame"), json_out=out,
                           observation="rigidity", progress=False, panels_dir=tmp_path / "panels", panels=1,
                           record_dir=tmp_path / "frames")
    assert json.loads(out.read_text()) == json.loads(json.dumps(r))
    assert r["scenes"] == 1 and r["steps"] == 1
    for m in ("random", "final_frame"):
        row = r["methods"][m]
        assert len(row["F"]) == len(row["F_n"]) == 2 and all(0 <= v <= 100 for v in row["F"] + row["F_n"])
        assert row["dF_n_mean"] == pytest.approx(row["F_n"][1] - row["F_n"][0], abs=0.02)
        assert len(row["scene_ids"]) == 1 and row["F_n_per_scene"][0] == pytest.approx(row["F_n"], abs=0.01)
    assert len(list((tmp_path / "panels").glob("*.png"))) == 4
    # Replaying the recorded episode through the same update gives the same answers, push for push.
    again = replay_episodes(tmp_path / "frames", json_out=tmp_path / "replay.json", progress=False)
    assert again["episodes"] == 1
    assert again["F_n_per_scene"][0] == pytest.approx(r["methods"]["random"]["F_n_per_scene"][0])
    with pytest.raises(InputError):
        replay_episodes(tmp_path / "panels", progress=False)


def test_step_panel_draws_the_most_likely_reading_of_a_region_whose_first_slot_was_freed(monkeypatch):
    """Region 0 of the toy belief reads [[0], [1, 2]]; adding [1] (weight 0.6) in slot 2 and merging slot 0 into
    slot 1 leaves valid slots 1 and 2. The panel must draw slot 2's reading, found by slot index, not by position
    in the list of valid readings."""
    import eos_pomdp.viz.embodied as V

    b = B.add_hypothesis(toy_belief(), 0, [1], 0.6)
    b = B.merge_hypotheses(b, 0, keep=1, drop=0)
    assert [j for j, _ in b.hypothesis_slots(0)] == [1, 2]
    drawn = []
    real = V.overlay_masks
    monkeypatch.setattr(V, "overlay_masks", lambda rgb, masks, **kw: drawn.append(masks) or real(rgb, masks, **kw))
    label = np.zeros((12, 16), np.int32)
    panel = V.step_panel(np.zeros((12, 16, 3), np.uint8), b, label, label)
    assert panel.dtype == np.uint8
    np.testing.assert_array_equal(np.stack(drawn[0]), np.asarray(b.masks)[[1]])
