"""Scores, κ, most likely segmentation, top-k worlds, vmap and compilation counts of the belief."""

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from belief_helpers import SMALL, box, random_belief

import eos_pomdp.belief as B


def _hyp_scores_by_hand(belief):
    """Eq. 1 in plain numpy over the host-side membership lists."""
    lam = belief.config.lam
    out = {}
    whole = np.asarray(belief.wholeness)
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        hyps = belief.region_hypotheses(r)
        smallest = min(len(h) for h in hyps)
        out[r] = [whole[h].mean() - lam * (len(h) - smallest) for h in hyps]
    return out


def test_scores_match_eq1_and_kappa_counts_above_delta():
    b = random_belief(1)
    S, kappa = np.asarray(B.hypothesis_scores(b)), np.asarray(B.region_uncertainty(b))
    expected = _hyp_scores_by_hand(b)
    assert set(expected) == {0, 1, 2}
    for r, scores in expected.items():
        np.testing.assert_allclose(S[r, : len(scores)], scores, rtol=1e-6)
        assert np.all(np.isneginf(S[r, len(scores):]))
        assert kappa[r] == sum(s > b.config.delta for s in scores)
    assert kappa[3] == 0 and np.all(np.isneginf(S[3]))


def test_kappa_moves_with_delta(two_boxes):
    # Both hypotheses start at S = 0.5 and 0.4: above δ = 0.3, only h0 above δ = 0.45, none above 0.6.
    for delta, expected in ((0.3, 2), (0.45, 1), (0.6, 0)):
        b = two_boxes.replace(config=dataclasses.replace(two_boxes.config, delta=delta))
        assert int(B.region_uncertainty(b)[0]) == expected


def test_lambda_prefers_fewer_objects_at_equal_wholeness(two_boxes):
    S = np.asarray(B.hypothesis_scores(two_boxes))[0, :2]
    np.testing.assert_allclose(S, [0.5, 0.5 - two_boxes.config.lam], rtol=1e-6)
    # h1 has the larger bootstrap weight (0.6), but the paper's rule picks the coarser h0.
    assert int(B.most_likely_world(two_boxes).choice[0]) == 0
    no_penalty = two_boxes.replace(config=dataclasses.replace(two_boxes.config, lam=0.0))
    assert int(B.most_likely_world(no_penalty).choice[0]) == 1  # tie in S: the higher weight wins


def test_most_likely_returns_expected_masks(two_boxes):
    b, _ = B.update_wholeness(two_boxes, jnp.array([1.0, 0.1, 0.95, 0.95] + [0.0] * 8), jnp.full(12, 0.05))
    world = B.most_likely_world(b)
    assert world.choice.tolist() == [1, -1, -1, -1]
    idx, masks = B.world_masks(b, world.active)
    assert idx.tolist() == [0, 2, 3]
    np.testing.assert_array_equal(masks, np.asarray(two_boxes.masks)[[0, 2, 3]])
    label = B.label_image(b, world.active)
    expected = np.zeros((24, 32), np.int32)
    expected[box((24, 32), 0, 5, 0, 5)] = 1
    expected[box((24, 32), 10, 20, 0, 5)] = 3
    expected[box((24, 32), 10, 20, 5, 10)] = 4
    np.testing.assert_array_equal(label, expected)
    np.testing.assert_allclose(float(world.log_prob), np.log(0.6), rtol=1e-5)


def test_posterior_selection_counts_the_weights(two_boxes):
    post = two_boxes.replace(config=dataclasses.replace(two_boxes.config, selection="posterior"))
    assert int(B.most_likely_world(post).choice[0]) == 1  # 0.4 + log 0.6 > 0.5 + log 0.4
    assert int(B.most_likely_world(two_boxes).choice[0]) == 0  # the paper's rule ignores the weights
    toward_h0 = jnp.zeros((4, 4)).at[0, 0].set(3.0)
    post, _ = B.reweight(post, toward_h0)
    assert int(B.most_likely_world(post).choice[0]) == 0


def test_most_uncertain_region_breaks_ties_by_weight_entropy():
    b = random_belief(3)
    kappa = np.asarray(B.region_uncertainty(b))
    r, k = B.most_uncertain_region(b)
    assert int(k) == kappa.max() and kappa[int(r)] == kappa.max()
    flat = b.replace(wholeness=jnp.full_like(b.wholeness, 0.5), config=dataclasses.replace(b.config, lam=0.0))
    w = np.exp(np.asarray(flat.log_weight))
    entropy = -np.sum(np.where(w > 0, w * np.log(np.where(w > 0, w, 1)), 0), axis=1)
    kappa = np.asarray(B.region_uncertainty(flat))
    best = max(range(3), key=lambda i: (kappa[i], entropy[i]))
    assert int(B.most_uncertain_region(flat)[0]) == best


def test_most_uncertain_region_under_posterior_selection_is_the_least_settled():
    """Region 0 has three hypotheses, all plausible by S (κ 3), but pushes settled its weights (0.96 / 0.02 /
    0.02); region 1 was never pushed: two hypotheses (κ 2), weights 0.55 / 0.45. The paper's rule pushes region 0
    again, the posterior rule region 1 — and region 0 once its weights are even again."""
    from eos_pomdp.belief import make_belief
    from eos_pomdp.camera import Intrinsics

    shape = (12, 16)
    masks = np.stack([box(shape, 0, 4, 0, 4), box(shape, 0, 4, 0, 2), box(shape, 0, 4, 2, 4), box(shape, 0, 4, 1, 4),
                      box(shape, 6, 10, 0, 6), box(shape, 6, 10, 0, 3), box(shape, 6, 10, 3, 6)])
    config = dataclasses.replace(SMALL, selection="posterior")
    b = make_belief(config, points=[np.zeros((4, 3))] * 7, masks=masks, confident=[False] * 7,
                    hypotheses=[[[0], [1, 2], [1, 3]], [[4], [5, 6]]], weights=[[0.96, 0.02, 0.02], [0.55, 0.45]],
                    intrinsics=Intrinsics(20, 20, 8, 6, 16, 12))
    b = b.replace(wholeness=b.wholeness.at[:4].set(0.95))
    assert np.asarray(B.region_uncertainty(b))[:2].tolist() == [3, 2]
    assert int(B.most_uncertain_region(b)[0]) == 1
    assert int(B.most_uncertain_region(b.replace(config=SMALL))[0]) == 0
    even = b.replace(log_weight=b.log_weight.at[0, :3].set(np.log(1 / 3)))
    assert int(B.most_uncertain_region(even)[0]) == 0


def test_top_k_worlds_match_brute_force():
    b = random_belief(5)
    b = b.replace(config=dataclasses.replace(b.config, selection="posterior"))
    obj = np.asarray(B.selection_objective(b))
    lw = np.asarray(b.log_weight)
    counts = [len(b.region_hypotheses(r)) for r in range(3)]
    brute = sorted((sum(obj[r, j] for r, j in enumerate(c)), c) for c in itertools.product(*map(range, counts)))[::-1]
    k = 5
    worlds = B.top_k_worlds(b, k)
    np.testing.assert_allclose(np.asarray(worlds.score), [s for s, _ in brute[:k]], rtol=1e-5)
    assert [tuple(c[:3]) for c in np.asarray(worlds.choice).tolist()] == [c for _, c in brute[:k]]
    np.testing.assert_allclose(np.asarray(worlds.log_prob), [sum(lw[r, j] for r, j in enumerate(c)) for _, c in brute[:k]],
                               rtol=1e-5)
    first = worlds.choice[0]
    np.testing.assert_array_equal(np.asarray(worlds.active[0]), np.asarray(B.most_likely_world(b).active))
    assert first.tolist() == B.most_likely_world(b).choice.tolist()
    np.testing.assert_allclose(float(worlds.probabilities().sum()), 1.0, rtol=1e-6)
    # More worlds asked than exist: padding is marked invalid and has no active object.
    total = int(np.prod(counts))
    many = B.top_k_worlds(b, total + 3)
    assert np.asarray(many.valid).tolist() == [True] * total + [False] * 3
    assert not np.asarray(many.active[total:]).any()


def test_reweight_is_bayes_and_keeps_weights_normalised():
    b = random_belief(7)
    rng = np.random.default_rng(0)
    ll = rng.normal(scale=30.0, size=(4, 4)).astype(np.float32)  # large magnitudes: log space must cope
    new, info = B.reweight(b, ll)
    w_old, w_new = np.exp(np.asarray(b.log_weight, np.float64)), np.exp(np.asarray(new.log_weight, np.float64))
    valid = np.asarray(b.hyp_valid) & np.asarray(b.region_valid)[:, None]
    np.testing.assert_allclose(w_new.sum(axis=1)[:3], 1.0, rtol=1e-5)
    assert np.all(w_new[~valid] == 0) and np.all(w_new[3] == 0)
    for r in range(3):
        post = w_old[r] * np.exp(ll[r].astype(np.float64) - ll[r][valid[r]].max()) * valid[r]
        np.testing.assert_allclose(w_new[r], post / post.sum(), atol=1e-5)
    assert np.all(np.asarray(info.ess)[:3] >= 1 - 1e-5)
    again, _ = B.reweight(new, np.zeros((4, 4), np.float32))  # a flat likelihood changes nothing
    np.testing.assert_allclose(np.asarray(again.log_weight), np.asarray(new.log_weight), atol=1e-6)
    assert again.masks is b.masks  # image fields pass through untouched


def test_reweight_that_rules_out_everything_keeps_the_weights(two_boxes):
    ll = jnp.full((4, 4), -jnp.inf)
    new, info = B.reweight(two_boxes, ll)
    np.testing.assert_array_equal(np.asarray(new.log_weight), np.asarray(two_boxes.log_weight))
    assert np.isneginf(float(info.log_evidence[0]))


def test_update_wholeness_is_the_displacement_weighted_average(two_boxes):
    c = two_boxes.config
    b = two_boxes
    steps = [(0.9, 0.02), (0.1, 0.0), (0.3, 0.01)]  # (score of o1, displacement)
    for t, (s, w) in enumerate(steps):
        b, info = B.update_wholeness(b, jnp.full(12, s), jnp.full(12, w))
    expected = (c.prior_weight * c.p0 + sum(s * w for s, w in steps)) / (c.prior_weight + sum(w for _, w in steps))
    np.testing.assert_allclose(np.asarray(b.wholeness[:4]), expected, rtol=1e-5)
    assert np.all(np.asarray(b.wholeness[4:]) == 0)  # invalid objects stay empty
    assert int(b.step) == 3
    np.testing.assert_allclose(np.asarray(b.score_history[1, :3]), [0.9, 0.1, 0.3], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(info.scores), np.asarray(B.hypothesis_scores(b)))
    unmoved, _ = B.update_wholeness(two_boxes, jnp.zeros(12), jnp.zeros(12))
    np.testing.assert_allclose(np.asarray(unmoved.wholeness), np.asarray(two_boxes.wholeness))


def test_where_masks_overlap_the_label_is_the_lower_object_index(two_boxes):
    every = np.asarray(two_boxes.object_valid)  # o1 (the whole) overlaps o2 and o3 (its halves)
    label = B.label_image(two_boxes, every)
    assert label.dtype == np.int32 and label[15, 2] == label[15, 7] == 2 and label[2, 2] == 1 and label[22, 30] == 0
    halves = every & (np.arange(len(every)) != 1)
    assert B.label_image(two_boxes, halves)[15, 2] == 3 and B.label_image(two_boxes, halves)[15, 7] == 4


def test_the_compiled_operations_vmap_like_single_calls():
    """(The traceable ones, operation by operation over drawn beliefs: test_properties.)"""
    beliefs = [random_belief(s) for s in range(8)]
    batch = B.stack_beliefs(beliefs)
    ll = jnp.asarray(np.random.default_rng(1).normal(size=(8, 4, 4)), jnp.float32)
    steps = jnp.asarray(np.random.default_rng(2).uniform(size=(8, 40)), jnp.float32)
    ops = {
        "scores": (B.hypothesis_scores, lambda b, i: (b,)),
        "kappa": (B.region_uncertainty, lambda b, i: (b,)),
        "uncertain": (B.most_uncertain_region, lambda b, i: (b,)),
        "likely": (B.most_likely_world, lambda b, i: (b,)),
        "worlds": (lambda b: B.top_k_worlds(b, 4), lambda b, i: (b,)),
        "reweight": (B.reweight, lambda b, i: (b, ll[i])),
        "wholeness": (B.update_wholeness, lambda b, i: (b, steps[i], steps[i] * 0.01)),
    }
    for name, (fn, args) in ops.items():
        batched = jax.vmap(fn)(*args(batch, slice(None)))
        for i, b in enumerate(beliefs):
            single = fn(*args(b, i))
            for got, want in zip(jax.tree.leaves(batched), jax.tree.leaves(single)):
                np.testing.assert_allclose(np.asarray(got[i]), np.asarray(want), rtol=1e-5, err_msg=name)


def test_second_belief_of_same_capacities_does_not_recompile():
    a = random_belief(11)
    b = random_belief(12, shape=(20, 30))  # other content, other image size
    fns = [B.hypothesis_scores, B.region_uncertainty, B.most_uncertain_region, B.most_likely_world, B.reweight,
           B.update_wholeness]
    args = {B.reweight: lambda x: (jnp.zeros((4, 4)),), B.update_wholeness: lambda x: (jnp.zeros(40), jnp.zeros(40))}
    for fn in fns:
        extra = args.get(fn, lambda x: ())
        fn(a, *extra(a))
        size = fn.compiled._cache_size()
        out = fn(b, *extra(b))
        if isinstance(out, tuple) and isinstance(out[0], B.FactoredBelief):
            fn(out[0], *extra(b))  # a belief returned by an update is served by the same compilation
        assert fn.compiled._cache_size() == size, fn.__name__
    B.top_k_worlds(a, 3)
    size = B.top_k_worlds.compiled._cache_size()
    B.top_k_worlds(b, 3)
    assert B.top_k_worlds.compiled._cache_size() == size


def test_other_capacities_compile_anew():
    small = random_belief(0)
    other = random_belief(0, dataclasses.replace(SMALL, max_objects=41))
    B.hypothesis_scores(small)
    size = B.hypothesis_scores.compiled._cache_size()
    B.hypothesis_scores(other)
    assert B.hypothesis_scores.compiled._cache_size() == size + 1


@pytest.mark.parametrize("selection", ["score", "posterior"])
def test_scores_are_finite_on_valid_slots(selection):
    b = random_belief(4)
    b = b.replace(config=dataclasses.replace(b.config, selection=selection))
    obj = np.asarray(B.selection_objective(b))
    valid = np.asarray(b.hyp_valid) & np.asarray(b.region_valid)[:, None]
    assert np.all(np.isfinite(obj[valid])) and np.all(np.isneginf(obj[~valid]))
