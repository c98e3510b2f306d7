"""What the planner reads from a belief before its host-side physics: the region to push, the likely worlds, the
objects a candidate push may target, what its uncertainty is measured on, and the uncertainty left for the stopping
rule — with a task (:mod:`eos_pomdp.planner.task`), all of it about the target's region.

:func:`plan_inputs` is traceable and reads no image field, so it maps over a batch of beliefs::

    batch = eos.stack_beliefs([b.without_images() for b in beliefs])
    inputs = jax.jit(jax.vmap(functools.partial(plan_inputs, k=16)))(batch)  # inputs.region [B], .worlds.active [B,k,O]

:func:`~eos_pomdp.planner.plan` runs it compiled on one belief, then reconstructs the worlds' objects, simulates
every candidate push and renders the outcomes on the host, one belief at a time.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from eos_pomdp.belief import scoring
from eos_pomdp.belief.state import FactoredBelief
from eos_pomdp.planner.stopping import largest_entropy
from eos_pomdp.planner.task import answer_entropy, hypothesis_answers, task_region


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PlanInputs:
    """The belief-only inputs of one plan (O objects, k worlds).

    ``region`` [] int32: the region to push (:func:`~eos_pomdp.belief.scoring.most_uncertain_region`, or with a task
    the :func:`~eos_pomdp.planner.task.task_region` when the target lies in one; -1: the belief has none) and
    ``kappa`` [] int32 its κ; ``worlds``: the top k :class:`~eos_pomdp.belief.World` (leading axis k, best first),
    the worlds every candidate is simulated in; ``targets`` [O] bool: the objects a candidate push may target, every
    object of the region's valid hypotheses (without a region: every object of a valid world); ``answers``
    [R,Hmax] int32: :func:`~eos_pomdp.planner.task.hypothesis_answers` of the region (with a task: of the target,
    none when no region holds it), what the information gain is measured on;
    ``entropy`` [] float32, for the stopping rule: the largest entropy (nats) of a region's hypothesis weights, or
    with a task the entropy of the target's answer (0 when no region holds it)."""

    region: jax.Array
    kappa: jax.Array
    worlds: scoring.World
    targets: jax.Array
    answers: jax.Array
    entropy: jax.Array


def plan_inputs(belief: FactoredBelief, k: int, target: jax.Array | None = None,
                skip: jax.Array | None = None) -> PlanInputs:
    """The :class:`PlanInputs` of ``belief`` with its top ``k`` worlds (``k`` static: ``RolloutConfig.worlds``);
    ``target`` [O] bool: the objects under a task's pixel (:func:`~eos_pomdp.planner.task.target_objects`), or
    ``None`` without a task; ``skip`` [R] bool: regions not to push (where :func:`~eos_pomdp.planner.plan` found no
    feasible push), so that the region and the stopping rule's entropy are those of the other regions."""
    chooser = belief if skip is None else belief.replace(region_valid=belief.region_valid & ~skip)
    region, kappa = scoring.most_uncertain_region(chooser)
    if target is None:
        answers, entropy = hypothesis_answers(belief, region), largest_entropy(chooser)
    else:  # the target's region, if one holds it; if none does, nothing is uncertain about the target
        held = task_region(belief, target)
        answers = hypothesis_answers(belief, held, target)
        entropy = answer_entropy(belief.log_weight, answers)
        region = jnp.where(held >= 0, held, region)
        kappa = jnp.where(held >= 0, scoring.region_uncertainty(belief)[jnp.clip(held, 0)], kappa)
    worlds = scoring.top_k_worlds(belief, k)
    r = jnp.clip(region, 0)
    held = (belief.members[r] >= 0) & belief.hyp_valid[r][:, None]  # [Hmax,K]
    O = belief.object_valid.shape[0]
    in_region = jnp.zeros(O, bool).at[jnp.where(held, belief.members[r], O)].set(True, mode="drop")
    targets = jnp.where(region >= 0, in_region, worlds.active.any(axis=0))
    return PlanInputs(region, kappa, worlds, targets, answers, entropy)


__all__ = ["PlanInputs", "plan_inputs"]
