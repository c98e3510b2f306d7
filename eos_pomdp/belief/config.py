"""The belief's capacities and the parameters of the paper's scores, in one frozen (hashable, static) config."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

from eos_pomdp.errors import CapacityError, ConfigError

#: How the most likely hypothesis of a region is chosen (see :class:`BeliefConfig`).
SELECTIONS = ("score", "posterior")
#: The smallest bucket of each capacity (objects, regions, hypotheses per region, parts per hypothesis): enough for most
#: tabletop scenes, so that they share one set of compilations (a set costs ~10 s on a CPU, while the compiled
#: operations on 32 objects run in well under a millisecond, as on 8).
SMALLEST_BUCKET = {"max_objects": 32, "max_regions": 8, "max_hypotheses": 8, "max_parts": 8}
#: Rough cost of one object slot beyond its image mask (points, flags, scores, history; bytes, P = 256, T = 16).
_SLOT_BYTES = 256 * 13 + 16 * 8 + 64


def bucket(n: int, smallest: int = 1, largest: int | None = None) -> int:
    """The capacity bucket of ``n``: the smallest power of two >= max(n, ``smallest``), capped at ``largest``
    (the caller checks ``n`` against ``largest``)."""
    size = max(int(smallest), 1)
    while size < n:
        size *= 2
    return size if largest is None else min(size, largest)


class Capacity(NamedTuple):
    """The padded sizes of one belief's arrays: O objects, R regions, Hmax hypotheses per region, K parts per
    hypothesis (a belief's capacity is read from its array shapes, :attr:`FactoredBelief.capacity`)."""

    objects: int
    regions: int
    hypotheses: int
    parts: int


@dataclasses.dataclass(frozen=True)
class BeliefConfig:
    """Capacities (padded array sizes) and score parameters of a :class:`~eos_pomdp.belief.FactoredBelief`.

    Capacities — a belief's arrays are padded to a few fixed sizes (buckets), chosen from the scene when the belief
    is built and grown to the next bucket when the embodied loop adds objects or regions beyond them, so the
    compiled functions see few distinct shapes (one compilation per bucket, then none for new scenes of that
    bucket). Every capacity is bucketed in powers of two from :data:`SMALLEST_BUCKET` up to the limits below
    (objects 32/64/128, regions 8/16/32, hypotheses 8/16/32, parts 8/16); with ``buckets=False`` every belief
    has the limits as its sizes (one shape for every scene). A scene over a limit raises
    :class:`~eos_pomdp.errors.CapacityError` naming the field, the value needed and the cost of raising it:

    - ``max_objects`` O: distinct objects (confident + every object of every hypothesis, de-duplicated).
    - ``max_regions`` R: uncertain regions.
    - ``max_hypotheses`` Hmax: hypotheses per region (the embodied loop's splits fill the bucket the scene was
      built with, and do not grow it).
    - ``max_parts`` K: objects per hypothesis.
    - ``points_per_object`` P: points kept per object (farthest-point subsampled, table frame).
    - ``history`` T: per-step wholeness scores kept for inspection (the running average itself is exact, whatever T).

    Scores (paper, Eq. 1–2): S(h) = mean_k s_k − ``lam``·(|h| − min_m |h_m|); κ(u) = #{h : S(h) > ``delta``};
    every object starts with wholeness ``p0``. The paper does not state its values in the text we could find, so:

    - ``p0`` = 0.5: an unobserved object is as likely whole as not (the rigidity score lies in [0, 1]).
    - ``lam`` = 0: no cost per extra object. UncOS's bootstrap weights already rank a region's readings, and a
      penalty made the belief's first answer coarser than UncOS's own most likely reading. With 0.1 (one extra
      object costing a tenth of the score range), closed loop on the development shards 110000 and 112000, F_n was
      lower or equal at every step (docs/history.md).
    - ``delta`` = 0.3: with p0 = 0.5 a hypothesis is plausible until its objects' mean wholeness drops by 0.2 (or,
      with ``lam`` > 0, until it has enough more objects than the coarsest one), i.e. κ starts at the number of
      competitive hypotheses and falls as pushes refute them.
    - ``prior_weight`` = 0.01 (metres of displacement): the weight of p0 in the displacement-weighted average of
      step scores, s = (prior_weight·p0 + Σ_t w_t s_t)/(prior_weight + Σ_t w_t); a push that moves an object 1 cm
      counts as much as the prior, so pushes that barely move it barely change its score.

    ``selection`` chooses the most likely hypothesis of a region: ``"score"`` (paper) takes argmax S(h), ties
    broken by the higher weight; ``"posterior"`` (the default) takes argmax S(h) + ``weight_coef``·log w(h), so
    UncOS's weights and the Bayesian updates of :func:`~eos_pomdp.belief.reweight` count too (beyond the paper:
    before any push every wholeness is p0, and "score" then picks the coarsest hypothesis of every region whatever
    the weights say — on 10 simulated scenes F_n 46 against UncOS's 66). The selection also decides which region
    the planner pushes (:func:`~eos_pomdp.belief.most_uncertain_region`): the largest κ under "score", the least
    settled posterior under "posterior".
    ``dedup_iou``: two masks with at least this IoU are one object (1.0 = identical masks only).
    """

    max_objects: int = 128
    max_regions: int = 32
    max_hypotheses: int = 32
    max_parts: int = 16
    points_per_object: int = 256
    history: int = 16
    lam: float = 0.0
    delta: float = 0.3
    p0: float = 0.5
    prior_weight: float = 0.01
    selection: str = "posterior"
    weight_coef: float = 1.0
    dedup_iou: float = 1.0
    buckets: bool = True

    def __post_init__(self):
        for name in ("max_objects", "max_regions", "max_hypotheses", "max_parts", "points_per_object", "history"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"BeliefConfig.{name} must be an int >= 1, got {value!r}")
        if not self.lam >= 0:
            raise ConfigError(f"BeliefConfig.lam must be >= 0, got {self.lam}")
        if not 0 <= self.p0 <= 1:
            raise ConfigError(f"BeliefConfig.p0 must lie in [0, 1], got {self.p0}")
        if not self.prior_weight > 0:
            raise ConfigError(f"BeliefConfig.prior_weight must be > 0, got {self.prior_weight}")
        if self.selection not in SELECTIONS:
            raise ConfigError(f"BeliefConfig.selection must be one of {SELECTIONS}, got {self.selection!r}")
        if not self.weight_coef >= 0:
            raise ConfigError(f"BeliefConfig.weight_coef must be >= 0, got {self.weight_coef}")
        if not 0 < self.dedup_iou <= 1:
            raise ConfigError(f"BeliefConfig.dedup_iou must lie in (0, 1], got {self.dedup_iou}")
        if not isinstance(self.buckets, bool):
            raise ConfigError(f"BeliefConfig.buckets must be True or False, got {self.buckets!r}")

    def capacity(self, objects: int, regions: int, parts: int, hypotheses: int = 1,
                 image_shape: tuple[int, int] = (480, 640)) -> Capacity:
        """The capacity of a belief of ``objects`` objects, ``regions`` regions, at most ``parts`` objects per
        hypothesis and ``hypotheses`` per region: their buckets (the limits with ``buckets=False``). Raises
        :class:`CapacityError` over a limit (:func:`capacity_error`, its cost at ``image_shape``)."""
        needed = {"max_objects": objects, "max_regions": regions, "max_hypotheses": hypotheses, "max_parts": parts}
        for field, n in needed.items():
            if n > getattr(self, field):
                raise capacity_error(self, field, n, image_shape)
        size = {field: bucket(n, SMALLEST_BUCKET[field], getattr(self, field)) if self.buckets else getattr(self, field)
                for field, n in needed.items()}
        return Capacity(size["max_objects"], size["max_regions"], size["max_hypotheses"], size["max_parts"])

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "BeliefConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"unknown BeliefConfig fields {sorted(unknown)}")
        return cls(**d)


_WHAT = {"max_objects": "distinct objects", "max_regions": "uncertain regions",
         "max_hypotheses": "hypotheses in one region", "max_parts": "objects in one hypothesis"}


def capacity_error(config: BeliefConfig, field: str, needed: int, image_shape: tuple[int, int] = (480, 640)
                   ) -> CapacityError:
    """The :class:`CapacityError` of a scene that needs ``needed`` of ``field``, over ``config``'s limit: it names
    the field, the value to raise it to, and what raising it costs (memory per slot at ``image_shape``; one more
    compilation of the belief operations and the planner per new bucket)."""
    limit, to = getattr(config, field), bucket(needed, SMALLEST_BUCKET.get(field, 1))
    h, w = image_shape
    per = {"max_objects": _SLOT_BYTES + h * w, "max_regions": h * w + 16 * config.max_hypotheses * config.max_parts,
           "max_hypotheses": 8 * config.max_regions * config.max_parts,
           "max_parts": 4 * config.max_regions * config.max_hypotheses}[field]
    return CapacityError(
        f"the scene has {needed} {_WHAT[field]}, over BeliefConfig.{field}={limit}; raise {field} to {to} "
        f"(about {per * (to - limit) / 2**20:.1f} MiB more per belief at {w}x{h}, and a first scene of the new "
        f"bucket compiles the belief operations and the planner once more: about 10 s on a CPU)")


__all__ = ["BeliefConfig", "Capacity", "SELECTIONS", "SMALLEST_BUCKET", "bucket", "capacity_error"]
