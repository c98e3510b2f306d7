"""Task-specific information gathering: a target pixel, and the uncertainty that bears on the object under it.

A :class:`Task` names a pixel of the belief's image ("segment the object under this point correctly, to grasp it");
only a pixel reaches the planner, never a mask. What the planner then values is the uncertainty about the *answer*
at that pixel: in the region whose hypotheses hold an object under the pixel, each hypothesis answers with the
object it puts there (or none), and hypotheses that answer alike are one answer. Two readings of a region that
agree on the target's object and differ elsewhere (how a neighbour splits) are no uncertainty for the task.

The same measure serves without a task: every hypothesis of the region pushed is its own answer. Only one region
counts either way: the candidates push one region, and an imagined update that weighs a few likely worlds moves
the others too (a hypothesis of another region that no simulated world pairs with the observed reading of the
pushed one loses weight), which is no information. :func:`hypothesis_answers` builds the answers,
:func:`answer_entropy` measures them; both are traceable (a part of
:func:`~eos_pomdp.planner.inputs.plan_inputs` and of the lookahead's imagined updates).
"""

from __future__ import annotations

import dataclasses
import numbers

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief.state import FactoredBelief
from eos_pomdp.errors import InputError


@dataclasses.dataclass(frozen=True)
class Task:
    """A target given by one pixel: ``pixel`` = (u, v), column and row (0-based) of the belief's image (the
    full-resolution masks, camera frame)."""

    pixel: tuple[int, int]

    def __post_init__(self):
        p = self.pixel
        if (not isinstance(p, (tuple, list)) or len(p) != 2
                or not all(isinstance(c, numbers.Integral) and not isinstance(c, bool) and c >= 0 for c in p)):
            raise InputError(f"Task.pixel must be (u, v), two integers >= 0, got {p!r}")
        object.__setattr__(self, "pixel", (int(p[0]), int(p[1])))


def target_objects(belief: FactoredBelief, task: Task) -> np.ndarray:
    """[O] bool: the belief's valid objects whose masks hold the task's pixel (host side: reads ``masks``). Raises
    :class:`InputError` for a pixel outside the image."""
    h, w = belief.image_shape
    u, v = task.pixel
    if not (u < w and v < h):
        raise InputError(f"the task's pixel (u, v) = {task.pixel} lies outside the belief's {w}x{h} image")
    return np.asarray(belief.masks)[:, v, u] & np.asarray(belief.object_valid)


def task_region(belief: FactoredBelief, target: jax.Array) -> jax.Array:
    """[] int32: the first valid region one of whose valid hypotheses holds an object of ``target`` ([O] bool, the
    objects under the pixel); -1 when none does (the target is a confident object, or the table)."""
    held = (belief.members >= 0) & belief.hyp_valid[..., None] & belief.region_valid[:, None, None]
    hit = (held & target[jnp.clip(belief.members, 0)]).any(axis=(1, 2))
    return jnp.where(hit.any(), jnp.argmax(hit), -1).astype(jnp.int32)


def hypothesis_answers(belief: FactoredBelief, region: jax.Array, target: jax.Array | None = None) -> jax.Array:
    """[R,Hmax] int32: each hypothesis' answer, an index of its answer class (-1: not counted). Only the valid
    hypotheses of ``region`` ([] int; -1: none) count.

    Without ``target``: hypothesis j answers j. With ``target`` ([O] bool, the objects under the task's pixel):
    hypothesis j answers with its first object under the pixel (an object index in [0, O)), or O when it holds
    none there."""
    R, Hm, _ = belief.members.shape
    counted = belief.hyp_valid & belief.region_valid[:, None] & (jnp.arange(R) == region)[:, None]
    if target is None:
        return jnp.where(counted, jnp.arange(Hm, dtype=jnp.int32)[None], -1)
    O = belief.object_valid.shape[0]
    under = (belief.members >= 0) & target[jnp.clip(belief.members, 0)]  # [R,Hmax,K]
    first = jnp.take_along_axis(belief.members, jnp.argmax(under, axis=-1)[..., None], axis=-1)[..., 0]
    return jnp.where(counted, jnp.where(under.any(-1), first, O), -1).astype(jnp.int32)


def answer_entropy(log_weight: jax.Array, answers: jax.Array) -> jax.Array:
    """[] float32: Σ_r the entropy (nats) of region r's distribution over answer classes, the hypotheses' weights
    (``log_weight`` [R,Hmax], logsumexp 0 per valid region) summed per class of ``answers`` [R,Hmax]
    (:func:`hypothesis_answers`); uncounted hypotheses (-1) count for nothing. Computed as −Σ_j w_j·log p(class of
    j), which needs no count of the classes."""
    w = jnp.where(answers >= 0, jnp.exp(log_weight), 0.0)
    same = answers[..., :, None] == answers[..., None, :]  # [R,Hmax,Hmax]
    p = jnp.sum(jnp.where(same, w[..., None, :], 0.0), axis=-1)  # the mass of each hypothesis' class
    return -jnp.sum(jnp.where(w > 0, w * jnp.log(jnp.where(w > 0, p, 1.0)), 0.0))


__all__ = ["Task", "answer_entropy", "hypothesis_answers", "target_objects", "task_region"]
