"""Per-object confidence for grasping: the probability that an object of the belief is whole and alone.

An object of the belief's table is one mask. Its probability of being an object — neither a piece of a larger one
nor several objects merged — is the posterior mass of the hypotheses in which that mask appears as one object:
1 for a confident object (in C⁺, part of no region), Σ_j w(h_j) over its region's hypotheses h_j that hold it. A
grasp planner can then pick among the most likely segmentation's objects those it is sure of.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from eos_pomdp.belief.state import FactoredBelief


def whole_and_alone(belief: FactoredBelief) -> jax.Array:
    """[O] float32 in [0, 1]: for each object, the posterior mass of the hypotheses that hold it as one object
    (the weights ``exp(log_weight)`` of its region's valid hypotheses holding it; 1 for a confident object, 0 for an
    invalid slot). Traceable; :func:`eos_pomdp.belief.object_confidence` reads it for the most likely objects."""
    O = belief.object_valid.shape[0]
    held = (belief.members >= 0) & (belief.hyp_valid & belief.region_valid[:, None])[..., None]  # [R,Hmax,K]
    weight = jnp.broadcast_to(jnp.exp(belief.log_weight)[..., None], held.shape)
    mass = jnp.zeros(O, jnp.float32).at[jnp.where(held, belief.members, O)].add(
        jnp.where(held, weight, 0.0), mode="drop")
    mass = jnp.where(belief.confident, 1.0, jnp.clip(mass, 0.0, 1.0))
    return jnp.where(belief.object_valid, mass, 0.0)


__all__ = ["whole_and_alone"]
