"""Scores of a :class:`FactoredBelief`: the paper's hypothesis score S (Eq. 1), region uncertainty κ (Eq. 2),
the most uncertain region, the most likely segmentation and the top-k whole-scene worlds.

Pure functions of the belief; none but :func:`most_likely_labels` reads the image-sized fields.
:mod:`eos_pomdp.belief` exports their compiled versions (the one place where they are jitted); these are the
traceable ones for callers that jit or vmap a larger function around them (``jax.vmap(most_likely_labels)`` over
a batch of :func:`~eos_pomdp.belief.stack_beliefs`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief.state import FactoredBelief


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class World:
    """One whole-scene segmentation: the confident objects plus one hypothesis per region. From
    :func:`top_k_worlds` every field carries a leading axis k (best first).

    ``choice`` [R] int32: hypothesis picked in each region (-1 for invalid regions); ``active`` [O] bool: objects
    in the world; ``score`` [] float32: Σ_r objective(h_r) (see :func:`selection_objective`), the ranking key;
    ``log_prob`` [] float32: Σ_r log w(h_r), the world's log probability under the hypothesis weights;
    ``valid`` [] bool: False for padding worlds (a scene with fewer than k worlds)."""

    choice: jax.Array
    active: jax.Array
    score: jax.Array
    log_prob: jax.Array
    valid: jax.Array

    def probabilities(self) -> jax.Array:
        """[k] the top-k worlds' probabilities renormalised over the valid ones (what a planner averages with)."""
        return jax.nn.softmax(jnp.where(self.valid, self.log_prob, -jnp.inf), axis=-1)


def _parts(belief: FactoredBelief) -> jax.Array:
    """[R,Hmax,K] bool: slot k of hypothesis j of region r holds an object of a valid hypothesis."""
    return (belief.members >= 0) & belief.hyp_valid[..., None] & belief.region_valid[:, None, None]


def hypothesis_scores(belief: FactoredBelief) -> jax.Array:
    """S(h) = mean_k s_k − λ·(|h| − min_m |h_m|) (paper Eq. 1), [R,Hmax] float32; -inf for invalid slots."""
    parts = _parts(belief)
    s = jnp.where(parts, belief.wholeness[jnp.clip(belief.members, 0)], 0.0)
    size = parts.sum(-1)
    mean = s.sum(-1) / jnp.maximum(size, 1)
    valid = belief.hyp_valid & belief.region_valid[:, None]
    smallest = jnp.min(jnp.where(valid, size, jnp.iinfo(jnp.int32).max), axis=-1, keepdims=True)
    return jnp.where(valid, mean - belief.config.lam * (size - smallest), -jnp.inf)


def region_uncertainty(belief: FactoredBelief) -> jax.Array:
    """κ(u) = number of hypotheses with S(h) > δ (paper Eq. 2), [R] int32; 0 for invalid regions."""
    return (hypothesis_scores(belief) > belief.config.delta).sum(-1).astype(jnp.int32)


def entropy(log_p: jax.Array) -> jax.Array:
    """[R] entropy (nats) of each row of log-probabilities ([R,Hmax]; -inf or NaN slots count for nothing)."""
    return -jnp.sum(jnp.where(jnp.isfinite(log_p), jnp.exp(log_p) * log_p, 0.0), axis=-1)


def most_uncertain_region(belief: FactoredBelief) -> tuple[jax.Array, jax.Array]:
    """(index [] int32, κ [] int32 of that region) of the region to push next; index -1 (κ 0) when the belief has
    no region. With ``selection="score"`` (paper): the largest κ, ties to the region whose weights have the larger
    entropy (the entropy, < log Hmax + 1, is added as a fraction so it never outranks κ). With ``"posterior"``: the
    region whose posterior over its hypotheses — the softmax of :func:`selection_objective`, S(h) + weight_coef·log
    w(h) — has the largest entropy. κ counts the hypotheses with S > δ, and pushes that show every object of a
    region rigid raise every S alike, so κ stays put while the weights settle: a region pushed and resolved went
    on outranking one that was never pushed (closed loop, eos ΔF_n paired over scenes, entropy − κ: +1.7 ± 1.4 on
    the development seed 1500, −0.1, −0.1 and +0.5 on the held-out seeds 0, 500 and 2500)."""
    kappa = region_uncertainty(belief)
    if belief.config.selection == "posterior":
        # empty slots stay -inf; an invalid region's row (all -inf) comes out NaN, which entropy skips
        key = entropy(jax.nn.log_softmax(selection_objective(belief), axis=-1))
    else:
        key = kappa + entropy(belief.log_weight) / (jnp.log(belief.log_weight.shape[-1]) + 1.0)
    key = jnp.where(belief.region_valid, key, -jnp.inf)
    r = jnp.argmax(key).astype(jnp.int32)
    any_region = belief.region_valid.any()
    return jnp.where(any_region, r, -1), jnp.where(any_region, kappa[r], 0)


def selection_objective(belief: FactoredBelief) -> jax.Array:
    """[R,Hmax] what the most likely hypothesis maximises: S(h) (``selection="score"``, paper) or
    S(h) + weight_coef·log w(h) (``selection="posterior"``); -inf for invalid slots."""
    S = hypothesis_scores(belief)
    if belief.config.selection == "posterior":
        return S + belief.config.weight_coef * belief.log_weight
    return S


def active_objects(belief: FactoredBelief, choice: jax.Array) -> jax.Array:
    """[O] bool: the valid confident objects plus the objects of hypothesis ``choice[r]`` ([R] int32, -1 = none)
    of every region."""
    R, O = belief.members.shape[0], belief.object_valid.shape[0]
    picked = belief.members[jnp.arange(R), jnp.clip(choice, 0)]  # [R,K]
    ok = (choice >= 0)[:, None] & (picked >= 0)
    active = jnp.zeros(O, bool).at[jnp.where(ok, picked, O)].set(True, mode="drop")
    return (active | belief.confident) & belief.object_valid


def _world(belief: FactoredBelief, choice: jax.Array, objective: jax.Array) -> World:
    R = choice.shape[0]
    chosen = choice >= 0
    j = jnp.clip(choice, 0)
    score = jnp.sum(jnp.where(chosen, objective[jnp.arange(R), j], 0.0))
    log_prob = jnp.sum(jnp.where(chosen, belief.log_weight[jnp.arange(R), j], 0.0))
    return World(choice, active_objects(belief, choice), score, log_prob, jnp.isfinite(score))


def most_likely_world(belief: FactoredBelief) -> World:
    """The most likely segmentation: in each region the hypothesis maximising :func:`selection_objective`, ties
    to the higher weight (then the lower index). Turn it into masks with :func:`label_image`."""
    obj = selection_objective(belief)
    best = obj.max(-1, keepdims=True)
    tied = (obj >= best - 1e-6) & jnp.isfinite(obj)
    j = jnp.argmax(jnp.where(tied, jnp.maximum(belief.log_weight, -1e30), -jnp.inf), axis=-1)
    choice = jnp.where(belief.region_valid, j, -1).astype(jnp.int32)
    return _world(belief, choice, obj)


def top_k_worlds(belief: FactoredBelief, k: int) -> World:
    """The k whole-scene worlds of highest joint score Σ_r objective(h_r), best first (``k`` static).

    The joint score is additive over independent regions, so a beam of width k over the regions is exact: a
    world's prefix beaten by k other prefixes would be beaten by the k worlds that share its suffix.
    Scenes with fewer than k worlds pad with ``valid`` = False."""
    Hm = belief.members.shape[1]
    obj = selection_objective(belief)
    # An invalid region contributes nothing: one neutral option, recorded as choice -1.
    neutral = jnp.where(jnp.arange(Hm) == 0, 0.0, -jnp.inf)
    obj_or_neutral = jnp.where(belief.region_valid[:, None], obj, neutral)

    def extend(carry, xs):
        score, choice = carry
        r, row, valid = xs
        flat = (score[:, None] + row[None, :]).reshape(-1)
        new_score, idx = jax.lax.top_k(flat, k)
        parent, j = idx // Hm, idx % Hm
        choice = choice[parent].at[:, r].set(jnp.where(valid, j, -1))
        return (new_score, choice), None

    R = obj.shape[0]
    init = (jnp.where(jnp.arange(k) == 0, 0.0, -jnp.inf), jnp.full((k, R), -1, jnp.int32))
    (score, choice), _ = jax.lax.scan(extend, init, (jnp.arange(R), obj_or_neutral, belief.region_valid))
    worlds = jax.vmap(lambda c: _world(belief, c, obj))(choice)
    valid = jnp.isfinite(score)
    return dataclasses.replace(worlds, active=worlds.active & valid[:, None], valid=valid)


def labels(masks: jax.Array, active: jax.Array) -> jax.Array:
    """[H,W] int32 labels of a world's objects: label i+1 is object i of the belief's table (stable across steps),
    0 = background; where masks overlap the lower index wins. ``masks`` [O,H,W] bool (a belief's ``masks``),
    ``active`` [O] bool (e.g. ``most_likely_world(b).active``)."""
    hit = masks & active[:, None, None]
    return jnp.where(hit.any(0), jnp.argmax(hit, axis=0) + 1, 0).astype(jnp.int32)


def most_likely_labels(belief: FactoredBelief) -> jax.Array:
    """[H,W] int32 :func:`labels` of :func:`most_likely_world` (reads ``masks``, unlike the other scores)."""
    return labels(belief.masks, most_likely_world(belief).active)


# -- host-side helpers ----------------------------------------------------------------------------------------
def world_masks(belief: FactoredBelief, active) -> tuple[np.ndarray, np.ndarray]:
    """(object indices [n] int, masks [n,H,W] bool) of a world's objects."""
    idx = np.flatnonzero(np.asarray(active))
    return idx, np.asarray(belief.masks)[idx]


__all__ = ["World", "hypothesis_scores", "region_uncertainty", "entropy", "most_uncertain_region",
           "selection_objective", "active_objects", "most_likely_world", "top_k_worlds", "labels", "most_likely_labels",
           "world_masks"]
