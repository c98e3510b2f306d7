"""The rebase step: the belief rebuilt on UncOS's look at t, the tracked belief's evidence carried over mask by mask."""

from __future__ import annotations

import numpy as np
import pytest
from posterior_helpers import moved, still_context
from toy_beliefs import toy_belief

from eos_pomdp import belief as B
from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses
from eos_pomdp.posterior import (CoherenceConfig, RebaseConfig, RebaseInfo, UpdateConfig, make_update, rebase,
                                 rebase_log_likelihoods)

SHAPE = (12, 16)


def _tracked(p_whole: float):
    """The toy belief (region [[0], [1, 2]], confident 3) after pushes that left the whole (object 0) at posterior
    ``p_whole``, object 0 with a rigidity record and fused points of its own."""
    b = toy_belief()
    log_w = np.asarray(b.log_weight).copy()
    log_w[0, :2] = np.log([p_whole, 1 - p_whole])
    wholeness, score_sum, weight_sum = (np.asarray(f).copy() for f in (b.wholeness, b.score_sum, b.weight_sum))
    wholeness[0], score_sum[0], weight_sum[0] = 0.95, 0.05, 0.05
    points = np.asarray(b.points).copy()
    points[0] += 0.3
    return b.replace(log_weight=log_w, wholeness=wholeness, score_sum=score_sum, weight_sum=weight_sum,
                     points=points, step=np.int32(2))


def _look(masks: np.ndarray, weights=(0.3, 0.7), extra=()):
    """UncOS at t: confident object 3 (and ``extra`` masks), one region read as the whole or its two halves."""
    region = Region(masks[0], (Hypothesis(masks[0:1], weights[0]), Hypothesis(masks[1:3], weights[1])))
    return SegmentationHypotheses(np.stack([masks[3], *extra]), (region,), SHAPE)


def _context(tracked, seg):
    depth = np.where(np.asarray(tracked.masks).any(axis=0), 0.5, 0.0).astype(np.float32)
    return still_context(tracked, depth=depth, fresh=seg)


def _pushed(tracked, seg, scores=(1.0,), shifts=(0.03,)):
    """The context of a push that moved tracked object i by ``shifts[i]`` (m) with step score ``scores[i]`` (by
    default the whole, object 0, 3 cm as one rigid body, and nothing else); UncOS at t is ``seg``."""
    ctx = moved(tracked, list(scores), list(shifts))
    depth = np.where(np.asarray(tracked.masks).any(axis=0), 0.5, 0.0).astype(np.float32)
    return ctx.replace(depth=depth, prev_depth=depth, fresh=seg)


def test_a_reading_the_pushes_settled_outweighs_the_new_look_at_a_full_gain():
    """The pushes left the whole at 0.9; the look at t prefers the halves (0.7): at gain 1 the rebased belief holds
    the look's masks, its most likely world is the whole, and the whole took over object 0's points and rigidity
    record."""
    tracked = _tracked(0.9)
    masks = np.asarray(tracked.masks)[:4]
    out, info = rebase(_context(tracked, _look(masks)), RebaseConfig(gain=1.0))
    b = out.belief
    valid = np.flatnonzero(np.asarray(b.object_valid))
    assert len(valid) == 4 and all(any(np.array_equal(np.asarray(b.masks)[i], m) for i in valid) for m in masks)
    world = np.asarray(B.most_likely_world(b).active)
    chosen = [i for i in valid if world[i]]
    assert sorted(int(np.asarray(b.masks)[i].sum()) for i in chosen) == sorted([int(masks[0].sum()),
                                                                                 int(masks[3].sum())])
    whole = next(i for i in valid if np.array_equal(np.asarray(b.masks)[i], masks[0]))
    assert dict(info.matched)[whole] == 0 and info.kept is None
    assert float(b.wholeness[whole]) == pytest.approx(0.95)
    assert np.allclose(np.asarray(b.points[whole]), np.asarray(tracked.points[0]))
    assert int(b.step) == 2 and b.capacity == tracked.capacity


def test_where_the_push_moved_the_region_the_tracked_belief_only_breaks_near_ties():
    """The same look after a push that moved the region (its motion not read here, ``motion`` 0): at the default
    gain the look's preference (the halves) stands, the whole's weight moves toward the tracked belief by a hair,
    and a look that weighs both readings alike goes the pushes' way."""
    tracked = _tracked(0.9)
    masks = np.asarray(tracked.masks)[:4]
    config = RebaseConfig(motion=0.0)
    out, _ = rebase(_pushed(tracked, _look(masks)), config)
    assert np.asarray(B.most_likely_world(out.belief).active).sum() == 3  # the two halves and the confident object
    w = np.exp(np.asarray(out.belief.log_weight)[0, :2])
    assert 0.3 < w.min() / w.sum() < 0.31  # the whole: 0.3 in the look
    tied, _ = rebase(_pushed(tracked, _look(masks, weights=(0.5, 0.5))), config)
    assert np.asarray(B.most_likely_world(tied.belief).active).sum() == 2  # the whole and the confident object


def test_where_the_push_moved_nothing_the_tracked_belief_counts_at_the_still_gain():
    """The look at t of a region no push moved is another look at what the tracked belief has seen: its opinion (the
    whole at 0.9) counts at ``still_gain`` 1 and outweighs the look's halves (0.7); at ``still_gain`` 0.001, as
    where things moved, the look's halves stand."""
    tracked = _tracked(0.9)
    masks = np.asarray(tracked.masks)[:4]
    out, info = rebase(_context(tracked, _look(masks)), RebaseConfig())
    assert info.motion is None and np.asarray(B.most_likely_world(out.belief).active).sum() == 2
    w = np.exp(np.asarray(out.belief.log_weight)[0, :2])
    q = lambda p: 0.1 + 0.9 * p  # noqa: E731  (q(p) at the default floor; each half held alone at 0.1)
    assert w.max() / w.sum() == pytest.approx(0.3 * q(0.9) / (0.3 * q(0.9) + 0.7 * q(0.1)), rel=1e-3)
    faint, _ = rebase(_context(tracked, _look(masks)), RebaseConfig(still_gain=0.001))
    assert np.asarray(B.most_likely_world(faint.belief).active).sum() == 3


def test_without_evidence_from_the_pushes_the_new_look_decides():
    """A tracked belief still at 50/50 says nothing between the readings: the look's own preference (the halves)
    stays, and a fresh mask that matches no tracked object counts as the floor."""
    tracked = _tracked(0.5)
    masks = np.asarray(tracked.masks)[:4]
    out, _ = rebase(_context(tracked, _look(masks)), RebaseConfig())
    world = np.asarray(B.most_likely_world(out.belief).active)
    assert world.sum() == 3  # the two halves and the confident object
    fresh = out.belief
    match = np.full(fresh.capacity.objects, -1)
    table = rebase_log_likelihoods(fresh, tracked, match, RebaseConfig(gain=1.0, floor=0.2))
    valid = np.asarray(fresh.hyp_valid) & np.asarray(fresh.region_valid)[:, None]
    assert np.allclose(table[valid], np.log(0.2))


def test_a_look_over_the_capacity_keeps_the_tracked_belief():
    tracked = _tracked(0.9)
    masks = np.asarray(tracked.masks)[:4]
    small = tracked.config.max_objects
    extra = [np.roll(masks[3], -k, axis=1) & ~masks[0] for k in range(1, small + 2)]
    ctx = _context(tracked, _look(masks, extra=extra))
    out, info = rebase(ctx, RebaseConfig())
    assert out is ctx and info.matched == () and "max_objects" in info.kept
    empty = _context(tracked, SegmentationHypotheses(np.zeros((0,) + SHAPE, bool), (), SHAPE))
    out, info = rebase(empty, RebaseConfig())
    assert out is empty and "no object" in info.kept


def test_rebase_is_on_by_default_and_last_in_the_chain():
    assert UpdateConfig().rebase == RebaseConfig()
    chain = make_update(UpdateConfig(), segment=lambda *a, **k: None)
    assert chain.steps[-1].name == "rebase" and chain.steps[-1].enabled
    assert not make_update(UpdateConfig(rebase=None), segment=lambda *a, **k: None).steps[-1].enabled
    assert RebaseInfo() == RebaseInfo((), None)
    with pytest.raises(Exception, match="RebaseConfig.iou"):
        RebaseConfig(iou=0.4)


def test_the_push_that_moved_the_whole_as_one_counts_against_the_look_of_two_halves():
    """The look at t prefers the halves (0.7) of an object the push moved as one rigid body: the two halves lie on
    one mover, which costs their reading ``comotion_cost``, so the whole wins. With ``motion`` 0 or no ``coherence``
    the look's halves stay, and they win when the push tore the whole (step score 0.5) and moved its halves apart."""
    tracked = _tracked(0.5)
    masks = np.asarray(tracked.masks)[:4]
    seg = _look(masks)
    out, info = rebase(_pushed(tracked, seg), RebaseConfig())
    table = info.motion[0][np.asarray(out.belief.hyp_valid)[0]]
    assert sorted(table.tolist()) == pytest.approx([-CoherenceConfig().comotion_cost, 0.0])
    assert np.asarray(B.most_likely_world(out.belief).active).sum() == 2  # the whole and the confident object
    off, info_off = rebase(_pushed(tracked, seg), RebaseConfig(motion=0.0))
    assert info_off.motion is None and np.asarray(B.most_likely_world(off.belief).active).sum() == 3
    unread, info_unread = rebase(_pushed(tracked, seg), RebaseConfig(), coherence=None)
    assert info_unread.motion is None and np.asarray(B.most_likely_world(unread.belief).active).sum() == 3
    torn, info_torn = rebase(_pushed(tracked, seg, scores=(0.5, 1.0, 1.0), shifts=(0.03, 0.03, 0.01)), RebaseConfig())
    assert np.asarray(B.most_likely_world(torn.belief).active).sum() == 3
    assert sorted(info_torn.motion[0][np.asarray(torn.belief.hyp_valid)[0]].tolist()) == pytest.approx(
        [8 * np.log(0.5), CoherenceConfig().separation_gain])
