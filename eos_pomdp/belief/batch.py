"""Batches of beliefs: :func:`stack_beliefs` makes one :class:`FactoredBelief` whose array fields carry a leading
axis B, so that ``jax.vmap`` maps an operation over B beliefs in one call; :func:`unstack_beliefs` is its inverse.

Beliefs of different capacity buckets are grown to a common capacity first (:func:`~eos_pomdp.belief.grow`: the
largest bucket among them in each size, new slots invalid), which changes no score or selection. What cannot be
padded must agree: the config (static, one compiled function per config), the image size, and which optional fields
are present (a belief with its frame, one without; image fields kept or dropped by
:meth:`FactoredBelief.without_images`). The image-sized fields are most of a belief's memory (64 objects at
640×480: ~30 MB, against ~0.25 MB for the rest), and no scoring or reweighting reads them: stack
``belief.without_images()`` to batch many.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief.config import Capacity
from eos_pomdp.belief.ops import grow
from eos_pomdp.belief.state import FactoredBelief, check_belief
from eos_pomdp.errors import InputError


def batch_size(belief: FactoredBelief) -> int | None:
    """B of a stacked belief (the leading axis of its fields), ``None`` for one belief; :class:`InputError` for
    any other number of leading axes."""
    ndim = np.ndim(belief.object_valid)
    if ndim not in (1, 2):
        raise InputError(f"a belief has object_valid of shape [O], a batch [B,O]; got {belief.object_valid.shape}")
    return None if ndim == 1 else int(belief.object_valid.shape[0])


def _check_alike(beliefs: Sequence[FactoredBelief]) -> None:
    """Raise :class:`InputError` naming the first belief whose config, image size or present fields differ from
    belief 0's."""
    for i, b in enumerate(beliefs):
        if not isinstance(b, FactoredBelief):
            raise InputError(f"stack_beliefs takes FactoredBelief objects; item {i} is a {type(b).__name__}")
    first = beliefs[0]
    present = [f.name for f in dataclasses.fields(first) if getattr(first, f.name) is not None]
    shape = None if first.masks is None else first.image_shape
    for i, b in enumerate(beliefs):
        if batch_size(b) is not None:
            raise InputError(f"belief {i} is already a batch (object_valid {tuple(b.object_valid.shape)}); "
                             "unstack_beliefs it first")
        if b.config != first.config:
            differ = [f.name for f in dataclasses.fields(first.config)
                      if getattr(b.config, f.name) != getattr(first.config, f.name)]
            raise InputError(f"belief {i}'s config differs from belief 0's in {differ}: a batch has one config")
        mine = [f.name for f in dataclasses.fields(b) if getattr(b, f.name) is not None]
        if mine != present:
            extra, missing = sorted(set(mine) - set(present)), sorted(set(present) - set(mine))
            differ = [f"has {extra}, which belief 0 lacks"] * bool(extra) + [f"lacks {missing}"] * bool(missing)
            raise InputError(f"belief {i} {' and '.join(differ)}: stack beliefs all with or all without their frame "
                             "(rgb, depth) and their image fields (without_images)")
        if shape is not None and b.image_shape != shape:
            raise InputError(f"belief {i}'s images are {b.image_shape}, belief 0's {shape}: a batch has one image "
                             "size")


def stack_beliefs(beliefs: Sequence[FactoredBelief]) -> FactoredBelief:
    """One belief whose every array field has a leading axis B = ``len(beliefs)`` (belief i at index i), for
    ``jax.vmap``. Beliefs of different capacities are grown to their largest capacity in each size first; their
    configs, image sizes and present fields must agree (:class:`InputError` says which belief differs, and how)."""
    beliefs = list(beliefs)
    if not beliefs:
        raise InputError("stack_beliefs needs at least one belief")
    _check_alike(beliefs)
    common = Capacity(*np.max([b.capacity for b in beliefs], axis=0).tolist())
    grown = [grow(b, common) for b in beliefs]
    return jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *grown)


def unstack_beliefs(batch: FactoredBelief) -> list[FactoredBelief]:
    """The B beliefs of a stacked ``batch`` (:func:`stack_beliefs`, or a ``jax.vmap`` result), in order; each has
    the batch's capacity. :class:`InputError` for a belief that is not a batch."""
    size = batch_size(check_belief(batch, "unstack_beliefs"))
    if size is None:
        raise InputError(f"unstack_beliefs takes a batch of beliefs; this one is single (object_valid "
                         f"{tuple(batch.object_valid.shape)})")
    leaves, structure = jax.tree_util.tree_flatten(batch)
    columns = [jnp.unstack(leaf) for leaf in leaves]  # one operation a field, not one a field and belief
    return [jax.tree_util.tree_unflatten(structure, [column[i] for column in columns]) for i in range(size)]


__all__ = ["batch_size", "stack_beliefs", "unstack_beliefs"]
