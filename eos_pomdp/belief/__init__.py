"""The factored 3-D belief (paper: B = (C⁺, U⁺)) as a JAX pytree of bucketed capacity, with compiled operations.

Build one with :func:`from_segmentation` (or :func:`make_belief`), query it with :func:`hypothesis_scores`,
:func:`region_uncertainty`, :func:`most_uncertain_region`, :func:`most_likely_world` (its labels:
:func:`most_likely_labels`, which ``eos.most_likely`` is), :func:`top_k_worlds`, update it with
:func:`update_wholeness` and :func:`reweight`; :func:`object_confidence` says how sure it is of each most likely
object. Every operation works under ``jax.vmap`` over a batch of beliefs made by :func:`stack_beliefs` (beliefs of
different capacity buckets grown to a common one; :func:`unstack_beliefs` splits a batch again)::

    batch = stack_beliefs([b.without_images() for b in beliefs])   # every field gains a leading axis B
    S = jax.vmap(hypothesis_scores)(batch)                         # [B,R,Hmax]
    labels = jax.vmap(scoring.most_likely_labels)(stack_beliefs(beliefs))  # [B,H,W], reads the masks

(:func:`most_likely_labels` returns a numpy image for one belief; its traceable original vmaps.)

This module is the one place where the operations are compiled. The image-sized fields (``masks``,
``region_area``) bypass the compiled call — no scoring or reweighting math reads them, and XLA would copy them into
every belief it returns (~4 ms for 64 objects at 640×480) — so the compiled code also does not depend on the image
size. The traceable originals live in :mod:`eos_pomdp.belief.scoring` and :mod:`eos_pomdp.belief.ops`, for
callers that jit a larger function around them. Each compiled function exposes ``.compiled`` (the ``jax.jit``
object) so tests can count its compilations.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief import confidence as _confidence
from eos_pomdp.belief import ops as _ops
from eos_pomdp.belief import scoring as _scoring
from eos_pomdp.belief.batch import batch_size, stack_beliefs, unstack_beliefs
from eos_pomdp.belief.build import check_capacity, from_segmentation, lift_object, make_belief, subsample_points
from eos_pomdp.belief.config import BeliefConfig, Capacity, bucket
from eos_pomdp.belief.ops import (ReweightInfo, WholenessInfo, add_hypothesis, add_objects, add_region, grow,
                                  join_regions, merge_hypotheses, refresh_region_areas, remove, replace_object)
from eos_pomdp.belief.scoring import World, world_masks
from eos_pomdp.belief.state import FactoredBelief, check_belief
from eos_pomdp.errors import InputError


def _compile(fn, *, returns_belief: bool = False, static_argnames: tuple[str, ...] = ()):
    """``jax.jit(fn)`` called on the belief without its image fields; for an operation returning
    ``(belief, info)`` the input's image fields are put back on the returned belief."""
    compiled = jax.jit(fn, static_argnames=static_argnames)

    @functools.wraps(fn)
    def call(belief: FactoredBelief, *args, **kwargs):
        out = compiled(check_belief(belief, fn.__name__).without_images(), *args, **kwargs)
        if returns_belief:
            new, info = out
            return new.with_images_of(belief), info
        return out

    call.compiled = compiled
    return call


hypothesis_scores = _compile(_scoring.hypothesis_scores)
region_uncertainty = _compile(_scoring.region_uncertainty)
most_uncertain_region = _compile(_scoring.most_uncertain_region)
selection_objective = _compile(_scoring.selection_objective)
most_likely_world = _compile(_scoring.most_likely_world)
top_k_worlds = _compile(_scoring.top_k_worlds, static_argnames=("k",))
whole_and_alone = _compile(_confidence.whole_and_alone)
update_wholeness = _compile(_ops.update_wholeness, returns_belief=True)
reweight = _compile(_ops.reweight, returns_belief=True)


_labels = jax.jit(_scoring.labels)


def _single(belief, where: str) -> None:
    """Raise :class:`InputError` for anything but one belief (a batch included)."""
    if batch_size(check_belief(belief, where)) is not None:
        raise InputError(f"{where} takes one belief; this one is a batch (object_valid "
                         f"{tuple(belief.object_valid.shape)}): vmap eos_pomdp.belief.scoring's functions over it, "
                         "or take each of eos.unstack_beliefs(batch)")


def label_image(belief: FactoredBelief, active) -> np.ndarray:
    """H×W int32 labels of a world's objects (:func:`~eos_pomdp.belief.scoring.labels`): label i+1 is object i of
    the belief's table (stable across steps), 0 = background; where masks overlap the lower index wins.
    ``active``: [O] bool (e.g. ``most_likely_world(b).active``)."""
    return np.array(_labels(check_belief(belief, "label_image").masks, jnp.asarray(active, bool)))


def most_likely_labels(belief: FactoredBelief) -> np.ndarray:
    """H×W int32 labels of the most likely segmentation (confident objects plus the selected hypothesis of every
    region); label i+1 is object i of the belief, 0 is background. One belief; under ``jax.vmap`` use
    :func:`eos_pomdp.belief.scoring.most_likely_labels`."""
    _single(belief, "most_likely")
    return label_image(belief, most_likely_world(belief).active)


def object_confidence(belief: FactoredBelief) -> dict[int, float]:
    """{label: probability} for the objects of :func:`most_likely_labels` (label i+1 = object i): the probability
    that the object is whole and alone, the posterior mass of the hypotheses holding its mask as one object (see
    :func:`~eos_pomdp.belief.confidence.whole_and_alone`)."""
    _single(belief, "object_confidence")
    active = np.asarray(most_likely_world(belief).active)
    mass = np.asarray(whole_and_alone(belief))
    return {int(i) + 1: float(mass[i]) for i in np.flatnonzero(active)}


__all__ = [
    "BeliefConfig", "Capacity", "bucket", "grow", "FactoredBelief", "World", "WholenessInfo", "ReweightInfo",
    "from_segmentation", "make_belief", "lift_object", "subsample_points", "check_capacity",
    "hypothesis_scores", "region_uncertainty", "most_uncertain_region", "selection_objective", "most_likely_world",
    "top_k_worlds", "update_wholeness", "reweight", "most_likely_labels", "whole_and_alone", "object_confidence",
    "label_image", "world_masks", "replace_object", "add_objects", "add_hypothesis", "add_region",
    "join_regions", "merge_hypotheses", "remove",
    "refresh_region_areas", "stack_beliefs", "unstack_beliefs", "batch_size",
]
