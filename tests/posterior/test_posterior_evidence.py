"""The evidence steps: coherence of the observed motions, the fresh look of UncOS at t, the coverage of a region's
foreground, and the likelihood step's guards."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from posterior_helpers import TRACKED, halves, moved, start, still_context, two_readings
from toy_beliefs import toy_belief

from eos_pomdp.camera import backproject
from eos_pomdp.loop import EOS
from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses
from eos_pomdp.posterior import (EvidenceInfo, FuseInfo, chain, coherence, coherence_log_likelihoods, coverage,
                                 fresh, fresh_log_likelihoods, fresh_object_probabilities, fuse, likelihood,
                                 make_update)
from eos_pomdp.posterior.context import camera_points, motion_gap, to_table
from eos_pomdp.tracking import seen_agreement

SHARED = {"register": TRACKED.register, "comotion": TRACKED.comotion}


def _coherence(ctx, config=TRACKED.coherence, comotion=TRACKED.comotion):
    return coherence(ctx, config, register=TRACKED.register, comotion=comotion)


def test_coherence_favours_the_parts_that_moved_apart_and_the_whole_that_moved_as_one():
    b = toy_belief()
    apart, info = _coherence(moved(b, [0.3, 0.95, 0.9], [0.02, 0.02, 0.0]))  # part 2 stayed: no rigid whole
    assert info.table[0, 1] > info.table[0, 0] + 1.0
    assert float(apart.belief.log_weight[0, 1]) > np.log(0.5) + 0.5
    together, info = _coherence(moved(b, [0.95, 0.95, 0.95], [0.02, 0.02, 0.02]))  # one motion moved both parts
    assert info.table[0, 0] > info.table[0, 1]
    assert float(together.belief.log_weight[0, 0]) > np.log(0.5)
    assert (info.table[1] == 0).all()  # no second region
    still = moved(b, [0.0] * 4, [0.0] * 4)
    assert _coherence(still) == (still, EvidenceInfo())  # nothing moved: nothing to read


def test_parts_that_moved_apart_count_even_when_the_whole_registers_well():
    """A box that slid off its neighbour along their shared top face leaves a 'whole' that registers well (the
    depth check barely sees a slide along a flat face): the parts' own motions, 2 cm apart, still make the split
    the likelier reading, by ``separation_gain`` times the moved part's step score. Parts whose motions differ by
    less than ``separation_share`` of their displacement (the noise of two registrations of one turning body) earn
    nothing."""
    b = toy_belief()
    no_bonus = TRACKED.with_settings({"coherence.separation_gain": 0.0}).coherence
    gain = TRACKED.coherence.separation_gain
    ctx = moved(b, [0.95, 0.95, 0.9], [0.02, 0.02, 0.0])  # part 1 moved 2 cm, part 2 stayed
    table = coherence_log_likelihoods(ctx, TRACKED.coherence, **SHARED)
    without = coherence_log_likelihoods(ctx, no_bonus, **SHARED)
    assert table[0, 1] - without[0, 1] == pytest.approx(gain * 0.95)
    assert table[0, 0] == without[0, 0]
    assert without[0, 1] - without[0, 0] < 0.5 < gain < table[0, 1] - table[0, 0]
    near = moved(b, [0.95, 0.95, 0.95], [0.04, 0.04, 0.03])  # 1 cm apart after 4 cm: within the share
    assert (coherence_log_likelihoods(near, TRACKED.coherence, **SHARED)
            == coherence_log_likelihoods(near, no_bonus, **SHARED)).all()


def test_coherence_reads_boxes_pushed_apart_and_a_box_cut_in_two(flush, single):
    """Pushed at one of two flush boxes, they part: 'two objects' wins. A single box read as two halves slides as
    one body (the halves' motions agree within ``comotion.tolerance``): 'two objects' pays ``comotion_cost`` and
    'one object' wins."""
    label = flush[0].label
    _, info = two_readings(flush, label == 1, label == 2)
    assert info["coherence"].table[0, 1] > info["coherence"].table[0, 0] + 1.0
    cut, info = two_readings(single, *halves(single[0].label == 1))
    assert (cut.weights[:3] >= TRACKED.comotion.min_move).all()  # the whole and both halves moved
    assert info["coherence"].table[0, 0] > info["coherence"].table[0, 1] + 0.5
    assert float(cut.belief.log_weight[0, 0]) > np.log(0.5) + 0.2


def test_the_gap_to_an_object_that_stood_still_is_how_far_the_other_moved():
    """``motion_gap(ctx, a, None)``: ``a``'s points moved by its own motion against standing still. It reads no other
    slot, so a belief whose last slot holds an object that moved the other way gives the same gap."""
    b = toy_belief()
    ctx = moved(b, [1.0], [0.03])
    assert motion_gap(ctx, 0, None) == pytest.approx(0.03)
    last = b.capacity.objects - 1
    full = moved(b.replace(object_valid=b.object_valid.at[last].set(True), points=b.points.at[last].set(b.points[3]),
                           point_valid=b.point_valid.at[last].set(b.point_valid[3])), [1.0], [0.03])
    T = full.transforms.copy()
    T[last, 0, 3] = -0.05
    full = full.replace(transforms=T)
    assert motion_gap(full, 0, None) == pytest.approx(0.03)
    assert motion_gap(full, 0, last) > 0.05


def test_a_half_registered_off_still_moved_as_one_when_the_other_half_s_motion_explains_it(single):
    """The smaller part of one object registers on its own to a motion a centimetre or two off (1.5 cm between two
    halves of one box, over ``comotion.tolerance``). The neighbour's motion explains that part's points as well as
    its own off motion does, so the halves still moved as one: 'two objects' pays ``comotion_cost``; with
    ``comotion.cross`` None only the motions' gap counts and it pays nothing."""
    cut, _ = two_readings(single, *halves(single[0].label == 1))
    half = 2  # objects: 0 the whole, 1 and 2 the halves
    off = cut.transforms.copy()
    off[half, 0, 3] += 0.015
    scores = cut.scores.copy()
    scores[half] = seen_agreement(camera_points(cut.prior, half), off[half], cut.depth, cut.K,
                                  TRACKED.register.seen_tolerance)
    ctx = cut.replace(transforms=off, scores=scores)
    cross = coherence_log_likelihoods(ctx, TRACKED.coherence, **SHARED)
    gap_only = coherence_log_likelihoods(ctx, TRACKED.coherence, register=TRACKED.register,
                                         comotion=TRACKED.with_settings({"comotion.cross": None}).comotion)
    assert gap_only[0, 1] - cross[0, 1] == pytest.approx(TRACKED.coherence.comotion_cost)
    assert cross[0, 0] == gap_only[0, 0]


def test_fuse_moves_a_rigid_object_s_points_and_keeps_only_the_new_points_of_one_that_broke(single):
    """The pushed box (object 0) moved rigidly: its points at t are its old points moved and fused with the new
    ones. Given a step score below ``fuse.rigid_score`` instead, it did not move as one body and keeps only the
    points under its mask at t."""
    before = single[0]
    eos = EOS(update=TRACKED, seed=0)
    eos.observe(before.rgb, before.depth, before.K)
    ctx, _ = chain(*make_update(TRACKED, segment=None).steps[:2])(start(single, eos.belief))
    rigid, info = fuse(ctx, TRACKED.fuse, seed=0)
    assert info == FuseInfo((0,), ())
    scores = ctx.scores.copy()
    scores[0] = 0.5 * TRACKED.fuse.rigid_score
    broke, info = fuse(ctx.replace(scores=scores), TRACKED.fuse, seed=0)
    assert info == FuseInfo((), (0,))
    new = to_table(ctx.belief, backproject(ctx.depth, ctx.K, ctx.track.masks_next[0]))
    kept = np.asarray(broke.belief.points[0])[np.asarray(broke.belief.point_valid[0])]
    assert np.abs(kept[:, None] - new[None].astype(np.float32)).max(axis=2).min(axis=1).max() < 1e-6  # new points only
    np.testing.assert_array_equal(np.asarray(rigid.belief.masks[0]), ctx.track.masks_next[0])


def test_a_fresh_look_at_a_moved_region_replaces_the_look_counted_before():
    """The toy region's first look (bootstrap weights 0.5 / 0.5) made an object of each of its masks with
    probability 0.5. UncOS on the new frame reads the region as its two parts with weight 0.75 and as the whole with
    0.25: where the push moved the region, the split gains on the whole, the new look becomes the one counted, and
    the same look again moves nothing. A confident fresh mask counts as certain; a region that stood still is not
    reweighted."""
    b = toy_belief()
    np.testing.assert_allclose(np.asarray(b.perceived)[:4], [0.5, 0.5, 0.5, 1.0])
    assert np.isnan(np.asarray(b.perceived)[4:]).all()
    masks = np.asarray(b.masks)
    seg = SegmentationHypotheses(masks[3:4], (Region(masks[0], (Hypothesis(masks[:1], 0.25),
                                                                Hypothesis(masks[1:3], 0.75))),), (12, 16))
    np.testing.assert_allclose(fresh_object_probabilities(masks[:4], seg, 0.7), [0.25, 0.75, 0.75, 1.0])
    assert fresh_object_probabilities(masks[:2, :, ::-1], seg, 0.7).tolist() == [0.0, 0.0]  # nothing matches

    def context(belief, objects):
        weights = np.zeros(b.capacity.objects)
        weights[objects] = 0.02
        return still_context(belief, fresh=seg, weights=weights)

    config = TRACKED.fresh
    q = lambda p: 0.1 + 0.9 * p  # noqa: E731  (fresh.floor 0.1)
    table = fresh_log_likelihoods(context(b, [0, 1, 2]), config)
    np.testing.assert_allclose(table[0, :2], 0.5 * np.log([q(0.25) / q(0.5), q(0.75) / q(0.5)]))
    out, info = fresh(context(b, [0, 1, 2]), config)
    np.testing.assert_array_equal(info.table, table)
    assert np.exp(np.asarray(out.belief.log_weight[0, 1])) > 0.6
    np.testing.assert_allclose(np.asarray(out.belief.perceived)[:4], [0.25, 0.75, 0.75, 1.0])
    assert (fresh_log_likelihoods(context(out.belief, [0, 1, 2]), config) == 0).all()  # counted once
    assert (fresh_log_likelihoods(context(b, [3]), config) == 0).all()  # only the confident object moved
    kept, info = fresh(context(b, []), config)  # nothing moved: the new look is kept, no weight changes
    assert info == EvidenceInfo() and np.array_equal(np.asarray(kept.belief.log_weight), np.asarray(b.log_weight))
    np.testing.assert_allclose(np.asarray(kept.belief.perceived)[:4], [0.25, 0.75, 0.75, 1.0])


def test_coverage_penalises_a_reading_that_lost_part_of_its_region():
    """Part 2 of the toy region's split shrank to one column: the split now leaves 37% of the region's foreground
    uncovered and loses weight, the whole keeps its own. A part one column short (12% uncovered, within
    ``coverage.tolerance``) costs nothing, nor do pixels of the region that an object outside it holds."""
    b = toy_belief()

    def covered(change):
        masks = np.asarray(b.masks).copy()
        change(masks)
        belief = b.replace(masks=jnp.asarray(masks))
        out, info = coverage(still_context(belief, foreground=np.ones((12, 16), bool)), TRACKED.coverage)
        return info.table[0, :2], np.exp(np.asarray(out.belief.log_weight[0, :2]))

    def shrink(m):
        m[2, :, 7:] = False

    table, w = covered(shrink)
    assert table[0] == 0 and table[1] < -1.0 and w[1] < 0.3 < 0.7 < w[0]
    table, w = covered(lambda m: m[2].__setitem__((slice(None), 9), False))
    assert (table == 0).all() and np.allclose(w, 0.5)
    table, _ = covered(lambda m: m[0].__setitem__((slice(2, 8), slice(12, 15)), True))  # the whole takes 3's pixels
    assert (table == 0).all()


def test_likelihood_reads_nothing_without_a_push_or_a_region():
    """An unknown push (None) or a belief without regions leaves the context as it was: nothing to tell apart."""
    config = TRACKED.with_settings({"likelihood": {}}).likelihood
    ctx = still_context(toy_belief())
    assert likelihood(ctx, config) == (ctx, EvidenceInfo())
    b = toy_belief()
    single = b.replace(region_valid=jnp.zeros_like(b.region_valid))
    ctx = still_context(single, push=object())
    assert likelihood(ctx, config) == (ctx, EvidenceInfo())
