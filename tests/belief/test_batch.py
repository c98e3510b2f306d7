"""Batches of beliefs: stack_beliefs / unstack_beliefs round trips, the typed errors for beliefs that cannot share a
batch, and no recompilation for a second batch of the same shape. (Stacking beliefs of two buckets: test_buckets;
vmap equals a loop, operation by operation: test_properties.)"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from belief_helpers import RANDOM, random_belief

import eos_pomdp as eos
import eos_pomdp.belief as B
from eos_pomdp.bench.belief import batched_step
from eos_pomdp.bench.compiles import CompileCounter
from eos_pomdp.errors import InputError
from eos_pomdp.planner import plan_inputs


def assert_same(a: B.FactoredBelief, b: B.FactoredBelief) -> None:
    """Every field of ``a`` and ``b`` equal: shape, dtype and value (NaN = NaN); the same config."""
    assert a.config == b.config
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert x.shape == y.shape and x.dtype == y.dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_a_batch_of_one_round_trips_exactly():
    belief = random_belief(0)
    batch = eos.stack_beliefs([belief])
    assert batch.object_valid.shape == (1, 40) and batch.masks.shape == (1, 40, 12, 16) and batch.step.shape == (1,)
    (back,) = eos.unstack_beliefs(batch)
    assert_same(back, belief)


def test_unstack_gives_the_stacked_beliefs_in_order():
    beliefs = [random_belief(s) for s in range(3)]
    batch = B.stack_beliefs(beliefs)
    assert B.batch_size(batch) == 3 and B.batch_size(beliefs[0]) is None
    back = B.unstack_beliefs(batch)
    assert len(back) == 3
    for one, original in zip(back, beliefs):
        assert_same(one, original)
    assert not np.array_equal(np.asarray(back[0].log_weight), np.asarray(back[1].log_weight))


def test_beliefs_that_cannot_share_a_batch_are_typed_errors_saying_why():
    a = random_belief(0)
    cases = [
        ([], "at least one"),
        ([a, random_belief(1, dataclasses.replace(RANDOM, lam=0.2))], r"belief 1's config differs .*\['lam'\]"),
        ([a, random_belief(1, shape=(20, 30))], r"belief 1's images are \(20, 30\), belief 0's \(12, 16\)"),
        ([a, a.without_images()], r"belief 1 lacks \['masks', 'region_area'\]: stack beliefs all with or"),
        ([a, a.replace(rgb=jnp.zeros((12, 16, 3), jnp.uint8))], r"belief 1 has \['rgb'\], which belief 0 lacks:"),
        ([B.stack_beliefs([a, a])], "already a batch"),
        ([a, "belief"], "item 1 is a str"),
    ]
    for beliefs, message in cases:
        with pytest.raises(InputError, match=message):
            B.stack_beliefs(beliefs)
    with pytest.raises(InputError, match="this one is single"):
        B.unstack_beliefs(a)


def test_a_second_batch_of_the_same_shape_compiles_nothing():
    inputs = jax.jit(jax.vmap(functools.partial(plan_inputs, k=4)))

    def run(seeds):
        beliefs = [random_belief(s).without_images() for s in seeds]
        batch = B.stack_beliefs(beliefs)
        ll = jnp.asarray(np.random.default_rng(seeds[0]).normal(size=batch.log_weight.shape), jnp.float32)
        out = jax.block_until_ready((batched_step(batch, ll), inputs(batch)))
        return out, B.unstack_beliefs(batch)

    with CompileCounter() as first:
        run([0, 1, 2, 3])
    assert first.count >= 1  # at least the fresh jit of the planner's inputs
    with CompileCounter() as counter:
        (step, planned), _ = run([4, 5, 6, 7])  # other beliefs, the same shapes
    assert counter.count == 0, counter.by_name
    assert step[0].shape == (4, 4, 4) and planned.region.shape == (4,) and planned.worlds.active.shape == (4, 4, 40)
