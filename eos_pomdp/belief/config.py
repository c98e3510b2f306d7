"""The belief's fixed capacities and the parameters of the paper's scores, in one frozen (hashable, static) config."""

from __future__ import annotations

import dataclasses

from eos_pomdp.errors import ConfigError

#: How the most likely hypothesis of a region is chosen (see :class:`BeliefConfig`).
SELECTIONS = ("score", "posterior")


@dataclasses.dataclass(frozen=True)
class BeliefConfig:
    """Capacities (padded array sizes) and score parameters of a :class:`~eos_pomdp.belief.FactoredBelief`.

    Capacities — every belief built with one config has the same array shapes, so one compiled function serves
    every scene and every step; a scene that does not fit raises :class:`~eos_pomdp.errors.CapacityError`
    naming the field to raise:

    - ``max_objects`` O: distinct objects (confident + every object of every hypothesis, de-duplicated).
    - ``max_regions`` R: uncertain regions.
    - ``max_hypotheses`` Hmax: hypotheses per region (the embodied loop may add splits: leave headroom).
    - ``max_parts`` K: objects per hypothesis.
    - ``points_per_object`` P: points kept per object (farthest-point subsampled, table frame).
    - ``history`` T: per-step wholeness scores kept for inspection (the running average itself is exact, whatever T).

    Scores (paper, Eq. 1–2): S(h) = mean_k s_k − ``lam``·(|h| − min_m |h_m|); κ(u) = #{h : S(h) > ``delta``};
    every object starts with wholeness ``p0``. The paper does not state its values in the text we could find, so:

    - ``p0`` = 0.5: an unobserved object is as likely whole as not (the rigidity score lies in [0, 1]).
    - ``lam`` = 0.1: one extra object costs a tenth of the score range — at equal wholeness the coarser
      hypothesis wins (Occam), but a wholeness gap of > 0.1 per extra object (one informative push) overturns it.
    - ``delta`` = 0.3: with p0 = 0.5 and lam = 0.1 a hypothesis is plausible until it has 2 more objects than the
      coarsest one or its objects' mean wholeness drops by 0.2, i.e. κ starts at the number of competitive
      hypotheses and falls as pushes refute them.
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

    max_objects: int = 32
    max_regions: int = 8
    max_hypotheses: int = 8
    max_parts: int = 8
    points_per_object: int = 256
    history: int = 16
    lam: float = 0.1
    delta: float = 0.3
    p0: float = 0.5
    prior_weight: float = 0.01
    selection: str = "posterior"
    weight_coef: float = 1.0
    dedup_iou: float = 1.0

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

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "BeliefConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"unknown BeliefConfig fields {sorted(unknown)}")
        return cls(**d)


__all__ = ["BeliefConfig", "SELECTIONS"]
