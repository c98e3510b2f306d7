"""Properties of the belief operations, over beliefs drawn by hypothesis: weights stay normalised, permuting the
hypotheses (the belief's particles) changes nothing observable, the compiled operations equal the traceable ones run
eagerly, and ``jax.vmap`` over a stacked batch of beliefs equals a Python loop.

The compiled operations of :mod:`eos_pomdp.belief` (scores, κ, the most uncertain region, the most likely and top-k
worlds and labels, reweighting, wholeness, per-object confidence) and the planner's belief inputs are the ones
checked under vmap, one test each, over batches of distinct beliefs; the structural hooks (``add_objects``,
``add_region``, ...) run on the host, check capacities and do not vmap.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from eos_pomdp import belief as B
from eos_pomdp.belief import confidence as C
from eos_pomdp.belief import ops, scoring
from eos_pomdp.camera import Intrinsics
from eos_pomdp.planner import plan_inputs

CONFIG = B.BeliefConfig(max_objects=40, max_regions=3, max_hypotheses=4, max_parts=3, points_per_object=8,
                        history=4, selection="posterior", buckets=False)  # one fixed shape: the ops, not the buckets
R, HM = CONFIG.max_regions, CONFIG.max_hypotheses
SHAPE = (10, 12)
EXAMPLES = settings(max_examples=15, deadline=None, database=None)


@st.composite
def beliefs(draw):
    """1–2 confident objects and 0–3 regions of 2–4 hypotheses of 1–3 fresh objects each, random weights and
    wholeness; masks are random boxes."""
    parts = draw(st.lists(st.lists(st.integers(1, CONFIG.max_parts), min_size=2, max_size=HM), max_size=R))
    confident = draw(st.integers(1, 2))
    weights = [draw(st.lists(st.floats(0.05, 1.0), min_size=len(r), max_size=len(r))) for r in parts]
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    hypotheses, n = [], confident
    for region in parts:
        rows = []
        for k in region:
            rows.append(list(range(n, n + k)))
            n += k
        hypotheses.append(rows)
    masks = np.zeros((n, *SHAPE), bool)
    for m in masks:
        y, x = rng.integers(0, SHAPE[0] - 2), rng.integers(0, SHAPE[1] - 2)
        m[y:y + rng.integers(2, 5), x:x + rng.integers(2, 5)] = True
    points = [rng.normal(size=(int(rng.integers(3, 12)), 3)) for _ in range(n)]
    belief = B.make_belief(CONFIG, points=points, masks=masks, confident=[True] * confident + [False] * (n - confident),
                           hypotheses=hypotheses, weights=weights,
                           intrinsics=Intrinsics(12.0, 12.0, 6, 5, SHAPE[1], SHAPE[0]))
    wholeness = draw(st.lists(st.floats(0.0, 1.0), min_size=CONFIG.max_objects, max_size=CONFIG.max_objects))
    return belief.replace(wholeness=jnp.where(belief.object_valid, jnp.asarray(wholeness, jnp.float32), 0.0))


log_likelihoods = st.lists(st.one_of(st.floats(-30.0, 30.0), st.just(-np.inf)), min_size=R * HM,
                           max_size=R * HM).map(lambda v: jnp.asarray(np.reshape(v, (R, HM)), jnp.float32))


def normalised(belief) -> np.ndarray:
    """[R] log Σ_h w(h) over each valid region's valid hypotheses (0 when normalised)."""
    lw = np.where(np.asarray(belief.hyp_valid), np.asarray(belief.log_weight, np.float64), -np.inf)
    with np.errstate(divide="ignore"):
        return np.log(np.exp(lw).sum(axis=1))[np.asarray(belief.region_valid)]


@EXAMPLES
@given(beliefs(), log_likelihoods)
def test_reweighting_keeps_the_weights_normalised(belief, log_likelihood):
    np.testing.assert_allclose(normalised(belief), 0.0, atol=1e-5)
    new, info = B.reweight(belief, log_likelihood)
    np.testing.assert_allclose(normalised(new), 0.0, atol=1e-5)
    lw, valid = np.asarray(new.log_weight), np.asarray(new.hyp_valid & new.region_valid[:, None])
    assert np.isneginf(lw[~valid]).all()
    ruled_out = ~np.isfinite(np.asarray(info.log_evidence)) & np.asarray(belief.region_valid)
    np.testing.assert_array_equal(lw[ruled_out], np.asarray(belief.log_weight)[ruled_out])  # kept as they were
    regions = np.asarray(belief.region_valid)
    ess, count = np.asarray(info.ess)[regions], np.asarray(belief.hyp_valid).sum(1)[regions]
    assert ((ess >= 1 - 1e-4) & (ess <= count + 1e-4)).all()


@EXAMPLES
@given(beliefs(), st.lists(st.floats(0.0, 1.0), min_size=40, max_size=40),
       st.lists(st.floats(0.0, 0.1), min_size=40, max_size=40))
def test_scoring_keeps_wholeness_in_range_and_weights_untouched(belief, scores, weights):
    new, info = B.update_wholeness(belief, jnp.asarray(scores), jnp.asarray(weights))
    w = np.asarray(new.wholeness)[np.asarray(new.object_valid)]
    assert ((w >= 0) & (w <= 1 + 1e-6)).all()
    np.testing.assert_array_equal(np.asarray(new.log_weight), np.asarray(belief.log_weight))
    assert (np.asarray(info.kappa) <= np.asarray(belief.hyp_valid).sum(1)).all()
    conf = np.asarray(B.whole_and_alone(new))
    assert ((conf >= 0) & (conf <= 1 + 1e-6)).all()


def permute_hypotheses(belief, perms):
    """The belief with region r's hypothesis slots in the order ``perms[r]``."""
    idx = jnp.asarray(np.stack(perms))
    take = lambda a: jnp.take_along_axis(a, idx.reshape(idx.shape + (1,) * (a.ndim - 2)), axis=1)  # noqa: E731
    return belief.replace(members=take(belief.members), hyp_valid=take(belief.hyp_valid),
                          log_weight=take(belief.log_weight))


@EXAMPLES
@given(beliefs(), st.lists(st.permutations(range(HM)), min_size=R, max_size=R), log_likelihoods)
def test_permuting_the_hypotheses_changes_nothing_observable(belief, perms, log_likelihood):
    objective = np.asarray(B.selection_objective(belief))
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        top = np.sort(objective[r][np.isfinite(objective[r])])[::-1]
        assume(top[0] - top[1] > 1e-3)  # a tie is broken by slot order
    permuted = permute_hypotheses(belief, perms)
    np.testing.assert_array_equal(B.most_likely_labels(permuted), B.most_likely_labels(belief))
    np.testing.assert_array_equal(np.asarray(B.region_uncertainty(permuted)), np.asarray(B.region_uncertainty(belief)))
    np.testing.assert_allclose(np.asarray(B.whole_and_alone(permuted)), np.asarray(B.whole_and_alone(belief)),
                               atol=1e-6)
    assert B.object_confidence(permuted) == B.object_confidence(belief)
    worlds, worlds_p = B.top_k_worlds(belief, k=4), B.top_k_worlds(permuted, k=4)
    np.testing.assert_allclose(np.asarray(worlds_p.score), np.asarray(worlds.score), atol=1e-5)
    np.testing.assert_allclose(np.asarray(worlds_p.log_prob)[np.asarray(worlds.valid)],
                               np.asarray(worlds.log_prob)[np.asarray(worlds.valid)], atol=1e-5)
    # reweighting commutes with the permutation
    new, _ = B.reweight(belief, log_likelihood)
    new_p, _ = B.reweight(permuted, permute_hypotheses(belief.replace(log_weight=log_likelihood), perms).log_weight)
    np.testing.assert_allclose(np.asarray(new_p.log_weight), np.asarray(permute_hypotheses(new, perms).log_weight),
                               atol=1e-5)


def eager(fn, *args, **kwargs):
    with jax.disable_jit():
        return fn(*args, **kwargs)


def assert_trees_close(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x, np.float64), np.asarray(y, np.float64), atol=1e-5, rtol=1e-5)


#: (compiled, traceable, the drawn arguments it takes beyond the belief) of every compiled belief operation
OPERATIONS = {
    "hypothesis_scores": (B.hypothesis_scores, scoring.hypothesis_scores, ()),
    "region_uncertainty": (B.region_uncertainty, scoring.region_uncertainty, ()),
    "most_uncertain_region": (B.most_uncertain_region, scoring.most_uncertain_region, ()),
    "most_likely_world": (B.most_likely_world, scoring.most_likely_world, ()),
    "top_k_worlds": (functools.partial(B.top_k_worlds, k=4), functools.partial(scoring.top_k_worlds, k=4), ()),
    "whole_and_alone": (B.whole_and_alone, C.whole_and_alone, ()),
    "reweight": (B.reweight, ops.reweight, ("log_likelihood",)),
    "update_wholeness": (B.update_wholeness, ops.update_wholeness, ("scores", "weights")),
}
#: Under vmap also: the most likely labels (they read the masks: the compiled function returns a numpy image), and
#: what the planner reads from a belief (compiled inside ``plan``; here jitted alone).
PLAN_INPUTS = functools.partial(plan_inputs, k=4)
VMAPPED = OPERATIONS | {
    "most_likely_labels": (B.most_likely_labels, scoring.most_likely_labels, ()),
    "plan_inputs": (jax.jit(PLAN_INPUTS), PLAN_INPUTS, ()),
}


def drawn_arguments(seed: int, log_likelihood) -> dict:
    """The arguments beyond the belief an operation may take, for one belief."""
    rng = np.random.default_rng(seed)
    return {"log_likelihood": log_likelihood,
            "scores": jnp.asarray(rng.uniform(0, 1, CONFIG.max_objects), jnp.float32),
            "weights": jnp.asarray(rng.uniform(0, 0.1, CONFIG.max_objects), jnp.float32)}


def observable(out):
    """An operation's result, a returned belief without its image fields (compiled calls put the input's back)."""
    if isinstance(out, tuple) and isinstance(out[0], B.FactoredBelief):
        return out[0].without_images(), out[1]
    return out


@EXAMPLES
@given(beliefs(), log_likelihoods, st.integers(0, 2**16))
def test_compiled_operations_equal_the_eager_ones(belief, log_likelihood, seed):
    drawn = drawn_arguments(seed, log_likelihood)
    for name, (compiled, traceable, takes) in OPERATIONS.items():
        args = [drawn[a] for a in takes]
        assert_trees_close(observable(compiled(belief, *args)), observable(eager(traceable, belief.without_images(),
                                                                                 *args)))


BATCH = 3


@functools.cache
def batched(name):
    """The traceable operation ``name`` vmapped over a stacked batch, compiled once."""
    return jax.jit(jax.vmap(VMAPPED[name][1]))


#: Batches of beliefs that differ from one another in their hypothesis weights (and so in their regions).
distinct_batches = st.lists(beliefs(), min_size=BATCH, max_size=BATCH,
                            unique_by=lambda b: np.asarray(b.log_weight).tobytes())


@pytest.mark.parametrize("name", VMAPPED)
@settings(max_examples=6, deadline=None, database=None)
@given(distinct_batches, st.lists(log_likelihoods, min_size=BATCH, max_size=BATCH), st.integers(0, 2**16))
def test_vmap_over_a_stacked_batch_equals_a_loop(name, batch, log_likelihoods_, seed):
    compiled, _, takes = VMAPPED[name]
    drawn = [drawn_arguments(seed + i, ll) for i, ll in enumerate(log_likelihoods_)]
    stacked = B.stack_beliefs(batch)
    out = batched(name)(stacked, *[jnp.stack([d[a] for d in drawn]) for a in takes])
    for i, b in enumerate(B.unstack_beliefs(stacked)):
        want = compiled(b, *[drawn[i][a] for a in takes])
        assert_trees_close(observable(jax.tree.map(lambda x: x[i], out)), observable(want))
