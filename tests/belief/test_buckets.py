"""Capacity buckets: a belief's shapes are the buckets its scene needs, grow when the loop adds beyond them, and
one compilation serves every belief of a bucket."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from belief_helpers import box

import eos_pomdp.belief as B
from eos_pomdp.bench.compiles import CompileCounter
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import CapacityError, InputError

SHAPE = (24, 32)
K = Intrinsics(30.0, 30.0, 16.0, 12.0, SHAPE[1], SHAPE[0])
CONFIG = B.BeliefConfig(points_per_object=16, history=4)  # the default limits and buckets


def fragments(n: int, regions: int = 1, seed: int = 0, config: B.BeliefConfig = CONFIG) -> B.FactoredBelief:
    """A belief of ``n`` objects: ``regions`` regions of two readings each (one object, or it and the next as
    two), the other objects confident — a fragmented segmentation of many small pieces."""
    rng = np.random.default_rng(seed)
    masks = rng.random((n, *SHAPE)) < 0.05
    hyps = [[[2 * r], [2 * r, 2 * r + 1]] for r in range(regions)]
    in_region = {o for h in hyps for objs in h for o in objs}
    return B.make_belief(config, points=[rng.normal(size=(20, 3)) for _ in range(n)], masks=masks,
                         confident=[o not in in_region for o in range(n)], hypotheses=hyps,
                         weights=[[0.5, 0.5]] * regions, intrinsics=K)


def test_buckets_are_powers_of_two_from_the_smallest_up_to_the_limit():
    assert [B.bucket(n, 8, 128) for n in (0, 1, 8, 9, 17, 33, 89, 128)] == [8, 8, 8, 16, 32, 64, 128, 128]
    assert CONFIG.capacity(89, 3, 5) == B.Capacity(128, 8, 8, 8)
    assert CONFIG.capacity(33, 9, 9, hypotheses=9) == B.Capacity(64, 16, 16, 16)
    assert dataclasses.replace(CONFIG, buckets=False).capacity(3, 1, 1) == B.Capacity(128, 32, 32, 16)


def test_a_scene_of_89_fragments_builds_and_scores():
    b = fragments(89, regions=3)
    assert b.capacity == B.Capacity(128, 8, 8, 8)
    assert b.num_objects == 89 and b.points.shape == (128, 16, 3) and b.masks.shape == (128, *SHAPE)
    S = np.asarray(B.hypothesis_scores(b))
    assert np.isfinite(S[:3, :2]).all() and b.summary().startswith("FactoredBelief: 89/128 objects")
    labels = np.asarray(B.most_likely_labels(b))
    assert labels.max() <= 89 and labels.shape == SHAPE


def test_one_compilation_per_bucket():
    B.hypothesis_scores(fragments(9)), B.most_likely_world(fragments(9))  # the 32-object bucket, compiled
    with CompileCounter() as counter:
        for n in (3, 13, 32):  # other scenes of the same bucket
            b = fragments(n, regions=n % 3 + 1, seed=n)
            B.hypothesis_scores(b), B.most_likely_world(b)
    assert counter.count == 0, counter.by_name
    with CompileCounter() as counter:
        B.hypothesis_scores(fragments(33))  # the next bucket compiles anew
    assert counter.count >= 1


def test_adding_beyond_a_bucket_grows_the_belief_to_the_next_and_keeps_its_content():
    b = fragments(32, regions=8)
    assert b.capacity.objects == 32 and b.capacity.regions == 8
    before = np.asarray(B.hypothesis_scores(b))
    grown, idx = B.add_objects(b, [np.zeros((5, 3))] * 3, np.stack([box(SHAPE, 0, 3, 0, 3)] * 3))
    assert grown.capacity.objects == 64 and idx.tolist() == [32, 33, 34] and grown.num_objects == 35
    np.testing.assert_allclose(np.asarray(B.hypothesis_scores(grown))[:8], before, rtol=1e-6)
    for name in ("points", "masks", "wholeness", "confident"):
        np.testing.assert_array_equal(np.asarray(getattr(grown, name))[:32], np.asarray(getattr(b, name)), name)
    nine = list(range(20, 29))  # confident objects of b
    grown, r = B.add_region(grown, [[32], nine], [0.5, 0.5])  # a ninth region, of nine parts
    assert (r, grown.capacity.regions, grown.capacity.parts) == (8, 16, 16)
    assert grown.region_hypotheses(8) == [[32], nine] and grown.region_hypotheses(0) == b.region_hypotheses(0)
    for _ in range(6):  # region 0 holds 2 readings: splits fill its bucket of 8, and stop there
        grown = B.add_hypothesis(grown, 0, [20], 0.1)
    with pytest.raises(CapacityError, match="region 0 holds 8 hypotheses, all the slots of its bucket"):
        B.add_hypothesis(grown, 0, [20], 0.1)
    wide, r = B.add_region(grown, [[o] for o in range(20, 29)], [1.0] * 9)  # a region of nine readings grows it
    assert wide.capacity.hypotheses == 16 and len(wide.region_hypotheses(r)) == 9
    with pytest.raises(InputError, match="shrink"):
        B.grow(grown, b.capacity)


def test_over_the_largest_bucket_the_error_names_the_limit_the_value_needed_and_the_cost():
    small = dataclasses.replace(CONFIG, max_objects=16)
    with pytest.raises(CapacityError, match=r"20 distinct objects, over BeliefConfig.max_objects=16; raise "
                                            r"max_objects to 32 \(about [0-9.]+ MiB more per belief at 32x24"):
        fragments(20, config=small)
    b = fragments(16, config=small)
    with pytest.raises(CapacityError, match="max_objects=16; raise max_objects to 32"):
        B.add_objects(b, [np.zeros((5, 3))], box(SHAPE, 0, 3, 0, 3)[None])


def test_beliefs_of_two_buckets_stack_grown_to_the_larger_and_vmap_like_single_calls():
    import jax

    a, b = fragments(5), fragments(40, seed=1, regions=9)
    assert a.capacity == B.Capacity(32, 8, 8, 8) and b.capacity == B.Capacity(64, 16, 8, 8)
    batch = B.stack_beliefs([a, b])
    assert batch.members.shape == (2, 16, 8, 8) and batch.masks.shape == (2, 64, *SHAPE)
    batched = np.asarray(jax.vmap(B.scoring.hypothesis_scores)(batch))
    np.testing.assert_allclose(batched[0, :8], np.asarray(B.hypothesis_scores(a)), rtol=1e-6)
    assert np.isneginf(batched[0, 8:]).all()  # the slots a gained are invalid
    np.testing.assert_allclose(batched[1], np.asarray(B.hypothesis_scores(b)), rtol=1e-6)
    grown_a, _ = B.unstack_beliefs(batch)
    np.testing.assert_array_equal(B.most_likely_labels(grown_a), B.most_likely_labels(a))
    assert grown_a.num_objects == 5 and grown_a.capacity == b.capacity


def test_an_update_step_that_grows_the_belief_leaves_the_later_steps_a_context_of_one_capacity():
    from eos_pomdp.posterior import UpdateContext

    prior = fragments(32, regions=2)
    grown, idx = B.add_objects(prior, [np.zeros((5, 3))], box(SHAPE, 0, 3, 0, 3)[None])  # what a split does
    frame = np.zeros((*SHAPE, 3), np.uint8), np.full(SHAPE, 0.8, np.float32)
    ctx = UpdateContext(grown, prior, *frame, *frame, K, scores=np.ones(32), weights=np.full(32, 0.02),
                        transforms=np.tile(np.eye(4), (32, 1, 1))).fitted()
    assert ctx.prior.capacity == ctx.belief.capacity == grown.capacity and grown.capacity.objects == 64
    assert not np.asarray(ctx.prior.object_valid)[idx].any()  # the new object was not in the prior
    assert ctx.scores.shape == ctx.weights.shape == (64,) and ctx.transforms.shape == (64, 4, 4)
    assert ctx.scores[idx[0]] == 0 and ctx.weights[:32].tolist() == [0.02] * 32
