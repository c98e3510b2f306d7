"""Updating a :class:`FactoredBelief`: the wholeness scores after a push, the Bayesian reweighting of hypotheses,
and the small structural hooks of the embodied loop (refresh a tracked object, add objects, hypotheses, regions).

``update_wholeness`` and ``reweight`` are pure and traceable, ``(belief, …) -> (belief, info)``;
:mod:`eos_pomdp.belief` exports their compiled versions. The structural hooks run on the host and return a belief
of the same capacity, or of the next capacity bucket (:func:`grow`) when what they add does not fit (raising
:class:`CapacityError` over the config's limits), so the compiled functions see one shape per bucket.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief.build import subsample_points
from eos_pomdp.belief.config import Capacity
from eos_pomdp.belief.scoring import hypothesis_scores, region_uncertainty
from eos_pomdp.belief.state import FactoredBelief
from eos_pomdp.errors import CapacityError, InputError


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WholenessInfo:
    """Diagnostics of :func:`update_wholeness`: ``change`` [O] float32 (new − old wholeness), and after the update
    ``scores`` S [R,Hmax] float32 and ``kappa`` κ [R] int32."""

    change: jax.Array
    scores: jax.Array
    kappa: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ReweightInfo:
    """Diagnostics of :func:`reweight`: ``log_evidence`` [R] float32, log Σ_h w(h)·L(h), the marginal likelihood
    of the observation per region (-inf: it ruled out every hypothesis, weights then kept; 0 for invalid regions);
    ``ess`` [R] float32, the effective number of hypotheses 1/Σ w² after the update."""

    log_evidence: jax.Array
    ess: jax.Array


def update_wholeness(belief: FactoredBelief, step_scores: jax.Array, weights: jax.Array
                     ) -> tuple[FactoredBelief, WholenessInfo]:
    """Record one step's per-object scores and update the wholeness (the paper's displacement-weighted average):
    s_o = (prior_weight·p0 + Σ_t w_t·s_t) / (prior_weight + Σ_t w_t).

    ``step_scores`` [O] float32 in [0, 1]: this step's rigidity/wholeness score of each object (e.g. the
    registration fitness of its tracked points); ``weights`` [O] float32 >= 0: how much the step says about it
    (the object's displacement in metres — an unmoved object keeps its score). Invalid objects are ignored."""
    c = belief.config
    valid = belief.object_valid
    s = jnp.where(valid, jnp.asarray(step_scores, jnp.float32), 0.0)
    w = jnp.where(valid, jnp.asarray(weights, jnp.float32), 0.0)
    slot = belief.step % c.history
    score_sum = belief.score_sum + w * s
    weight_sum = belief.weight_sum + w
    wholeness = jnp.where(valid, (c.prior_weight * c.p0 + score_sum) / (c.prior_weight + weight_sum), 0.0)
    new = belief.replace(
        score_sum=score_sum, weight_sum=weight_sum, wholeness=wholeness,
        score_history=belief.score_history.at[:, slot].set(s),
        weight_history=belief.weight_history.at[:, slot].set(w),
        step=belief.step + 1,
    )
    return new, WholenessInfo(wholeness - belief.wholeness, hypothesis_scores(new), region_uncertainty(new))


def reweight(belief: FactoredBelief, log_likelihood: jax.Array) -> tuple[FactoredBelief, ReweightInfo]:
    """Bayes' rule on the hypothesis weights, in log space and normalised per region:
    log w'(h) = log w(h) + log L(h) − log Σ_m w(m)·L(m).

    ``log_likelihood`` [R,Hmax] float32: log p(observation | hypothesis), up to a per-region constant (entries of
    invalid slots are ignored). A region whose every hypothesis gets -inf keeps its weights (see the info)."""
    valid = belief.hyp_valid & belief.region_valid[:, None]
    joint = jnp.where(valid, belief.log_weight + jnp.asarray(log_likelihood, jnp.float32), -jnp.inf)
    evidence = jax.nn.logsumexp(joint, axis=-1)
    ok = jnp.isfinite(evidence)[:, None]
    log_weight = jnp.where(valid & ok, joint - evidence[:, None], belief.log_weight)
    ess = 1.0 / jnp.maximum(jnp.sum(jnp.exp(2 * log_weight), axis=-1), 1e-30)
    info = ReweightInfo(jnp.where(belief.region_valid, evidence, 0.0), jnp.where(belief.region_valid, ess, 0.0))
    return belief.replace(log_weight=log_weight), info


# -- structural hooks (host side) -----------------------------------------------------------------------------
def _set(field: jax.Array, index, value) -> jax.Array:
    """``field.at[index].set(value)``, done on the host: a structural edit's index has a data-dependent shape, and
    an eager scatter compiles anew for every shape (seconds per update in a scene of 30 objects)."""
    out = np.array(field)
    out[index] = np.asarray(value)
    return jax.device_put(out)


#: Per field: its padding value and the capacity of each of its axes (None: not a capacity axis).
_PADDING = {
    "points": (0.0, ("objects", None, None)), "point_valid": (False, ("objects", None)),
    "masks": (False, ("objects", None, None)), "object_valid": (False, ("objects",)),
    "confident": (False, ("objects",)), "wholeness": (0.0, ("objects",)), "score_sum": (0.0, ("objects",)),
    "weight_sum": (0.0, ("objects",)), "score_history": (0.0, ("objects", None)),
    "weight_history": (0.0, ("objects", None)), "perceived": (np.nan, ("objects",)),
    "region_valid": (False, ("regions",)), "region_area": (False, ("regions", None, None)),
    "members": (-1, ("regions", "hypotheses", "parts")), "hyp_valid": (False, ("regions", "hypotheses")),
    "log_weight": (-np.inf, ("regions", "hypotheses")),
}


def grow(belief: FactoredBelief, capacity: Capacity) -> FactoredBelief:
    """The same belief padded to a capacity at least as large in every size (e.g. the next bucket, or a common
    capacity to stack beliefs of different buckets); new slots are invalid. Raises :class:`InputError` for a
    smaller capacity."""
    have = belief.capacity
    if any(c < h for c, h in zip(capacity, have)):
        raise InputError(f"cannot shrink a belief of capacity {have} to {capacity}")
    if capacity == have:
        return belief
    want = capacity._asdict()
    changes = {}
    for name, (fill, axes) in _PADDING.items():
        field = getattr(belief, name)
        if field is None:
            continue
        widths = [(0, 0 if axis is None else want[axis] - field.shape[k]) for k, axis in enumerate(axes)]
        if not any(w for _, w in widths):
            continue  # this field's sizes did not change: keep the array
        changes[name] = jax.device_put(np.pad(np.asarray(field), widths, constant_values=fill))
    return belief.replace(**changes)


def _grown(belief: FactoredBelief, **needed: int) -> FactoredBelief:
    """``belief`` grown (once) so that each named capacity (a :class:`Capacity` field) holds its ``needed`` count:
    the bucket of that count (raises :class:`CapacityError` over the config's limit)."""
    have = belief.capacity
    short = {field: n for field, n in needed.items() if n > getattr(have, field)}
    if not short:
        return belief
    sizes = {"objects": 0, "regions": 0, "hypotheses": 1, "parts": 1} | short
    fitted = belief.config.capacity(sizes["objects"], sizes["regions"], sizes["parts"], sizes["hypotheses"],
                                    image_shape=belief.image_shape)
    return grow(belief, have._replace(**{field: getattr(fitted, field) for field in short}))


def replace_object(belief: FactoredBelief, index: int, *, points=None, point_valid=None, mask=None) -> FactoredBelief:
    """A belief with object ``index``'s ``points`` [P,3] (table frame, metres), ``point_valid`` [P] and/or
    ``mask`` [H,W] replaced — e.g. after tracking it into the new frame (see :func:`~eos_pomdp.belief.lift_object`).
    Its scores are kept. To replace every object at once use ``belief.replace(points=…, masks=…)``."""
    if not 0 <= index < belief.capacity.objects or not bool(np.asarray(belief.object_valid)[index]):
        raise InputError(f"object {index} is not a valid object of the belief")
    changes = {}
    for name, value in (("points", points), ("point_valid", point_valid), ("masks", mask)):
        if value is not None:
            field = getattr(belief, name)
            value = np.asarray(value, field.dtype)
            if value.shape != field.shape[1:]:
                raise InputError(f"{name} of one object must have shape {field.shape[1:]}, got {value.shape}")
            changes[name] = _set(field, index, value)
    return belief.replace(**changes)


def add_objects(belief: FactoredBelief, points: Sequence[np.ndarray], masks: np.ndarray, confident: bool = False
                ) -> tuple[FactoredBelief, np.ndarray]:
    """Put n new objects in free slots: ``points`` n arrays N_i×3 (table frame, subsampled to P), ``masks`` n×H×W
    bool; ``confident``: confident objects (outside every region) rather than hypothesised ones. Wholeness starts at
    p0 with an empty history; ``perceived`` is NaN until a ``fresh`` update step looks at them.
    Returns the belief (grown to the next bucket if slots run out) and the new objects' indices [n]. Raises
    :class:`CapacityError` over ``max_objects``."""
    masks = np.asarray(masks, bool)
    if masks.ndim != 3 or len(masks) != len(points) or masks.shape[1:] != belief.image_shape:
        raise InputError(f"need one {belief.image_shape} mask per point set; got {len(points)} sets, masks {masks.shape}")
    belief = _grown(belief, objects=belief.num_objects + len(points))
    free = np.flatnonzero(~np.asarray(belief.object_valid))
    idx = free[: len(points)]
    pts, pvalid = zip(*(subsample_points(p, belief.config.points_per_object) for p in points)) if len(idx) else ((), ())
    new = belief.replace(
        points=_set(belief.points, idx, np.array(pts, np.float32).reshape(len(idx), -1, 3)),
        point_valid=_set(belief.point_valid, idx, np.array(pvalid, bool).reshape(len(idx), -1)),
        masks=_set(belief.masks, idx, masks),
        object_valid=_set(belief.object_valid, idx, True), confident=_set(belief.confident, idx, confident),
        wholeness=_set(belief.wholeness, idx, belief.config.p0), score_sum=_set(belief.score_sum, idx, 0.0),
        weight_sum=_set(belief.weight_sum, idx, 0.0), score_history=_set(belief.score_history, idx, 0.0),
        weight_history=_set(belief.weight_history, idx, 0.0), perceived=_set(belief.perceived, idx, np.nan),
    )
    return new, idx


def _check_members(belief: FactoredBelief, objects: Sequence[int]) -> list[int]:
    objects = [int(i) for i in objects]
    if not objects:
        raise InputError("a hypothesis needs at least one object")
    valid = np.asarray(belief.object_valid)
    if any(not (0 <= i < len(valid) and valid[i]) for i in objects):
        raise InputError(f"hypothesis names objects {objects} that are not valid objects of the belief")
    return objects


def add_hypothesis(belief: FactoredBelief, region: int, objects: Sequence[int], weight: float) -> FactoredBelief:
    """Add hypothesis ``objects`` (indices of valid objects, e.g. from :func:`add_objects`) to ``region`` with
    probability ``weight`` in (0, 1); the region's other hypotheses keep their ratios and share 1 − weight.
    The belief grows to the next parts bucket for a hypothesis of more objects than it holds; the hypotheses of a
    region do not grow here (the loop's splits fill the bucket the scene was built with, as headroom, and stop):
    raises :class:`CapacityError` when the region's slots are full (or over ``max_parts``)."""
    _valid_regions(belief, [region])
    if not 0 < weight < 1:
        raise InputError(f"the new hypothesis's weight must lie in (0, 1), got {weight}")
    objects = _check_members(belief, objects)
    free = np.flatnonzero(~np.asarray(belief.hyp_valid)[region])
    if not len(free):
        raise CapacityError(f"region {region} holds {belief.capacity.hypotheses} hypotheses, all the slots of its "
                            "bucket (a region's hypotheses grow only when a belief is built or a region added)")
    belief = _grown(belief, parts=len(objects))
    j = int(free[0])
    row = np.full(belief.capacity.parts, -1, np.int32)
    row[: len(objects)] = objects
    log_weight = np.where(np.asarray(belief.hyp_valid)[region],
                          np.asarray(belief.log_weight)[region] + np.float32(np.log1p(-weight)), -np.inf)
    area = np.asarray(belief.region_area)[region] | np.asarray(belief.masks)[objects].any(axis=0)
    log_weight[j] = np.log(weight)
    return belief.replace(
        members=_set(belief.members, (region, j), row),
        hyp_valid=_set(belief.hyp_valid, (region, j), True),
        log_weight=_set(belief.log_weight, region, log_weight),
        region_area=_set(belief.region_area, region, area),
    )


def add_region(belief: FactoredBelief, hypotheses: Sequence[Sequence[int]], weights: Sequence[float]
               ) -> tuple[FactoredBelief, int]:
    """Open a new uncertain region with ``hypotheses`` (object indices each) and ``weights`` (normalised here),
    e.g. when a confident object turns out not to move rigidly: ``[[whole], [part_a, part_b]]``. Its objects stop
    being confident. Returns the belief (grown to the next bucket of regions or parts where it must) and the
    region's index. Raises :class:`CapacityError` over the config's limits."""
    w = np.asarray(weights, np.float64)
    if len(w) != len(hypotheses) or not (np.all(w >= 0) and w.sum() > 0):
        raise InputError(f"need one weight >= 0 per hypothesis with a positive sum, got {list(weights)}")
    hypotheses = [_check_members(belief, objs) for objs in hypotheses]
    belief = _grown(belief, regions=belief.num_regions + 1, hypotheses=len(hypotheses),
                    parts=max(map(len, hypotheses), default=1))
    cap = belief.capacity
    r = int(np.flatnonzero(~np.asarray(belief.region_valid))[0])
    members = np.full((cap.hypotheses, cap.parts), -1, np.int32)
    for j, objs in enumerate(hypotheses):
        members[j, : len(objs)] = objs
    with np.errstate(divide="ignore"):
        lw = np.full(cap.hypotheses, -np.inf, np.float32)
        lw[: len(w)] = np.log(w / w.sum())
    used = np.unique(members[members >= 0])
    return belief.replace(
        region_valid=_set(belief.region_valid, r, True),
        members=_set(belief.members, r, members),
        hyp_valid=_set(belief.hyp_valid, r, np.arange(cap.hypotheses) < len(hypotheses)),
        log_weight=_set(belief.log_weight, r, lw),
        region_area=_set(belief.region_area, r, np.asarray(belief.masks)[used].any(axis=0)),
        confident=_set(belief.confident, used, False),
    ), r


def join_regions(belief: FactoredBelief, regions: Sequence[int], hypotheses: Sequence[Sequence[int]],
                 weights: Sequence[float]) -> tuple[FactoredBelief, int]:
    """A belief whose ``regions`` (valid regions, maybe none) are one new region holding ``hypotheses`` with
    ``weights`` (see :func:`add_region`), e.g. two units of the belief whose pieces a push moved as one: the
    products of their readings, and the readings that join the pieces. Objects that only the replaced regions held
    and no new hypothesis holds are removed. Returns the belief and the new region's index; raises like
    :func:`add_region`."""
    regions = _valid_regions(belief, regions)
    members = np.asarray(belief.members)[regions]
    old = set(np.unique(members[members >= 0]).tolist())
    joined, r = add_region(_without_regions(belief, regions), hypotheses, weights)
    gone = sorted(old - {int(o) for objs in hypotheses for o in objs})
    return (remove(joined, objects=gone) if gone else joined), r


def merge_hypotheses(belief: FactoredBelief, region: int, keep: int, drop: int) -> FactoredBelief:
    """A belief whose ``region`` holds hypothesis ``drop``'s probability in hypothesis ``keep`` (two readings that
    came to say the same): ``drop`` is removed, with every object no hypothesis or confident slot still holds. A
    region left with one hypothesis is resolved: its objects become confident and the region's slot frees."""
    _valid_regions(belief, [region])
    hyp_valid = np.array(belief.hyp_valid)
    if keep == drop or not all(0 <= j < hyp_valid.shape[1] and hyp_valid[region, j] for j in (keep, drop)):
        raise InputError(f"hypotheses {keep} and {drop} are not two valid hypotheses of region {region}")
    members, log_weight = np.array(belief.members), np.array(belief.log_weight)
    log_weight[region, keep] = np.logaddexp(log_weight[region, keep], log_weight[region, drop])
    log_weight[region, drop], hyp_valid[region, drop] = -np.inf, False
    dropped = members[region, drop][members[region, drop] >= 0]
    members[region, drop] = -1
    region_valid, confident = np.array(belief.region_valid), np.array(belief.confident)
    if hyp_valid[region].sum() == 1:
        confident[members[region, keep][members[region, keep] >= 0]] = True
        region_valid[region], hyp_valid[region], members[region] = False, False, -1
        log_weight[region] = -np.inf
    held = set(np.unique(members[region_valid][hyp_valid[region_valid]]).tolist()) | set(np.flatnonzero(confident))
    b = belief.replace(members=jax.device_put(members), hyp_valid=jax.device_put(hyp_valid),
                       log_weight=jax.device_put(log_weight), region_valid=jax.device_put(region_valid),
                       confident=jax.device_put(confident),
                       region_area=_set(belief.region_area, region, False) if not region_valid[region]
                       else belief.region_area)
    gone = [int(o) for o in dropped if int(o) not in held]
    return refresh_region_areas(remove(b, objects=gone) if gone else b)


def refresh_region_areas(belief: FactoredBelief) -> FactoredBelief:
    """A belief whose region areas are the unions of their hypotheses' current masks (after objects moved)."""
    members = np.asarray(belief.members)
    masks = np.asarray(belief.masks)
    area = np.array(belief.region_area)
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        objs = members[r][np.asarray(belief.hyp_valid)[r]]
        area[r] = masks[np.unique(objs[objs >= 0])].any(axis=0)
    return belief.replace(region_area=jax.device_put(area))


def remove(belief: FactoredBelief, *, objects: Sequence[int] = (), regions: Sequence[int] = ()) -> FactoredBelief:
    """A belief without ``regions`` (with every object only they held) and without ``objects`` (confident objects,
    or objects of removed regions): their slots become free. E.g. when tracking lost what a region described, so
    that a fresh segmentation can take its place. Raises :class:`InputError` for an object that a region kept
    still holds."""
    regions = _valid_regions(belief, regions)
    members = np.asarray(belief.members)
    region_valid = np.asarray(belief.region_valid).copy()
    region_valid[regions] = False
    kept = members[region_valid]
    still = set(np.unique(kept[kept >= 0]).tolist())
    freed = set(np.unique(members[regions][members[regions] >= 0]).tolist()) - still
    explicit = {int(i) for i in objects}
    if explicit & still:
        raise InputError(f"objects {sorted(explicit & still)} are still members of a kept region")
    gone = np.array(sorted(freed | explicit), np.int64)
    return _without_regions(belief, regions).replace(
        object_valid=_set(belief.object_valid, gone, False), confident=_set(belief.confident, gone, False),
        point_valid=_set(belief.point_valid, gone, False), masks=_set(belief.masks, gone, False),
        perceived=_set(belief.perceived, gone, np.nan),
    )


def _valid_regions(belief: FactoredBelief, regions: Sequence[int]) -> np.ndarray:
    """``regions`` as sorted distinct indices [n] int64; raises :class:`InputError` unless each is a valid region."""
    regions = np.array(sorted({int(r) for r in regions}), np.int64)
    valid = np.asarray(belief.region_valid)
    if any(not (0 <= r < len(valid) and valid[r]) for r in regions):
        raise InputError(f"regions {regions.tolist()} are not all valid regions of the belief")
    return regions


def _without_regions(belief: FactoredBelief, regions: np.ndarray) -> FactoredBelief:
    """A belief whose region slots ``regions`` are free; their objects stay as they are."""
    return belief.replace(
        region_valid=_set(belief.region_valid, regions, False), members=_set(belief.members, regions, -1),
        hyp_valid=_set(belief.hyp_valid, regions, False), log_weight=_set(belief.log_weight, regions, -np.inf),
        region_area=_set(belief.region_area, regions, False))


__all__ = ["WholenessInfo", "ReweightInfo", "update_wholeness", "reweight", "grow", "replace_object", "add_objects",
           "add_hypothesis", "add_region", "join_regions", "merge_hypotheses", "remove",
           "refresh_region_areas"]
