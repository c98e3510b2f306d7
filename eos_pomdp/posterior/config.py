"""The settings of the update after a push: one frozen config per step, and :class:`UpdateConfig`, their tree.

A step whose field in :class:`UpdateConfig` is ``None`` is switched off (the chain skips it and records
:class:`~eos_pomdp.posterior.context.Skipped`); that is the only way to switch one off. Units: metres, pixels of
the input image, nats for log-likelihood terms, fractions otherwise. Why each default is what it is:
``docs/tuning.md``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping

from eos_pomdp.errors import ConfigError
from eos_pomdp.tracking import LikelihoodConfig, MotionSplitConfig, RegistrationConfig
from eos_pomdp.validate import is_real

#: The observation models of the update (:meth:`UpdateConfig.for_observation`): which steps read the push's outcome.
OBSERVATIONS = ("rigidity", "likelihood", "both")


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


def _number(value) -> bool:
    """Whether ``value`` is a real number that is not NaN (a bool or a string is not)."""
    return is_real(value) and not math.isnan(value)


def _within(owner: str, name: str, value, low: float, high: float, *, open_low: bool = False,
            optional: bool = False) -> None:
    """Raise unless ``value`` is a number with ``low <= value <= high`` (``low < value`` with ``open_low``); None
    passes when ``optional``."""
    if optional and value is None:
        return
    inside = _number(value) and (low < value if open_low else low <= value) and value <= high
    bounds = f"{'(' if open_low else '['}{low}, {high}]"
    _check(inside, f"{owner}.{name} must lie in {bounds}{' or be None' if optional else ''}, got {value!r}")


def _positive(owner: str, *pairs) -> None:
    for name, value in pairs:
        _check(_number(value) and value > 0, f"{owner}.{name} must be a number > 0, got {value!r}")


def _non_negative(owner: str, *pairs) -> None:
    for name, value in pairs:
        _check(_number(value) and value >= 0, f"{owner}.{name} must be a number >= 0, got {value!r}")


@dataclasses.dataclass(frozen=True)
class RegisterConfig:
    """How a motion is fitted and scored (the ``register`` step; ``split``, ``join`` and ``coherence`` score motions
    the same way). ``registration``: the rigid registration of an object's points onto those under its tracked mask.
    ``seen_tolerance`` (m): the step score's depth tolerance (:func:`~eos_pomdp.tracking.seen_agreement`).
    ``min_displacement`` (m): an object whose flow correspondences moved less on average is unmoved (weight 0)."""

    registration: RegistrationConfig = RegistrationConfig(voxel_size=0.003, max_points=1500, icp_distance=0.008)
    seen_tolerance: float = 0.006
    min_displacement: float = 0.003

    def __post_init__(self):
        _check(isinstance(self.registration, RegistrationConfig),
               f"RegisterConfig.registration must be a RegistrationConfig, got {self.registration!r}")
        _positive("RegisterConfig", ("seen_tolerance", self.seen_tolerance),
                  ("min_displacement", self.min_displacement))


@dataclasses.dataclass(frozen=True)
class CoMotionConfig:
    """When two touching objects moved as one rigid body (``join`` and ``coherence``). Each moved ``min_move`` (m)
    or more, and their motions put their points ``tolerance`` (m) apart or less, or one's motion explains the
    other's points with a step score at most ``cross`` below the other's own (``None``: the gap alone)."""

    min_move: float = 0.01
    tolerance: float = 0.005
    cross: float | None = 0.0

    def __post_init__(self):
        _non_negative("CoMotionConfig", ("min_move", self.min_move))
        _positive("CoMotionConfig", ("tolerance", self.tolerance))
        _within("CoMotionConfig", "cross", self.cross, 0, 1, optional=True)


@dataclasses.dataclass(frozen=True)
class SplitConfig:
    """The ``split`` step. An object that moved with a flow rigidity below ``below`` is split by motion
    (``motion``: how); the split enters at prior odds ``odds`` against the reading it refines; a split whose parts
    each match a tracked object with IoU ``known_iou`` is already in the belief; a split is kept when one moved
    part's step score under its own motion beats its score under the whole's by ``gain`` (-1 keeps every split)."""

    below: float = 0.7
    odds: float = 0.3
    known_iou: float = 0.7
    gain: float = 0.1
    motion: MotionSplitConfig = MotionSplitConfig()

    def __post_init__(self):
        _within("SplitConfig", "below", self.below, 0, 1)
        _positive("SplitConfig", ("odds", self.odds))
        _within("SplitConfig", "known_iou", self.known_iou, 0, 1, open_low=True)
        _within("SplitConfig", "gain", self.gain, -1, 1)
        _check(isinstance(self.motion, MotionSplitConfig),
               f"SplitConfig.motion must be a MotionSplitConfig, got {self.motion!r}")


@dataclasses.dataclass(frozen=True)
class JoinConfig:
    """The ``join`` step: two pieces that moved as one (:class:`CoMotionConfig`) and whose masks' union has a
    :func:`~eos_pomdp.posterior.structure.convex_share` of ``convexity`` or more join, at prior odds ``odds``."""

    odds: float = 0.3
    convexity: float = 0.988

    def __post_init__(self):
        _positive("JoinConfig", ("odds", self.odds))
        _within("JoinConfig", "convexity", self.convexity, 0, 1)


@dataclasses.dataclass(frozen=True)
class WholenessConfig:
    """The ``wholeness`` step (the paper's displacement-weighted average of step scores) has no settings: this
    config switches it on."""


@dataclasses.dataclass(frozen=True)
class FuseConfig:
    """The ``fuse`` step (and the joined object of ``join``): point clouds are fused on a ``voxel`` (m) grid; an
    object that moved with a step score below ``rigid_score`` did not move as one body and keeps only its new
    points."""

    voxel: float = 0.003
    rigid_score: float = 0.7

    def __post_init__(self):
        _positive("FuseConfig", ("voxel", self.voxel))
        _within("FuseConfig", "rigid_score", self.rigid_score, 0, 1)


@dataclasses.dataclass(frozen=True)
class CoherenceConfig:
    """The ``coherence`` step: log L(h) = ``rigid_gain``·Σ_o a_o·log s_o, less ``comotion_cost`` (nats) per pair of
    its touching objects that moved as one, plus ``separation_gain`` (nats) times the lower step score of a pair
    that moved apart (their motions ``separation_gap`` (m) and ``separation_share`` of the larger displacement
    apart), once per hypothesis."""

    rigid_gain: float = 8.0
    comotion_cost: float = 1.0
    separation_gain: float = 1.0
    separation_gap: float = 0.01
    separation_share: float = 0.5

    def __post_init__(self):
        _non_negative("CoherenceConfig", ("rigid_gain", self.rigid_gain), ("comotion_cost", self.comotion_cost),
                      ("separation_gain", self.separation_gain))
        _positive("CoherenceConfig", ("separation_gap", self.separation_gap))
        _within("CoherenceConfig", "separation_share", self.separation_share, 0, 1, open_low=True)


@dataclasses.dataclass(frozen=True)
class LikelihoodStepConfig:
    """The ``likelihood`` step: ``depth``, the robust depth model; ``pool``, "median" or "min" pooling of the
    observed depth to the render size; ``change`` (m): a world predicts a change at a pixel where its push moves the
    rendered depth this much against the same world settled without the push."""

    depth: LikelihoodConfig = LikelihoodConfig()
    pool: str = "median"
    change: float = 0.01

    def __post_init__(self):
        _check(isinstance(self.depth, LikelihoodConfig),
               f"LikelihoodStepConfig.depth must be a LikelihoodConfig, got {self.depth!r}")
        _check(self.pool in ("median", "min"),
               f"LikelihoodStepConfig.pool must be 'median' or 'min', got {self.pool!r}")
        _positive("LikelihoodStepConfig", ("change", self.change))


@dataclasses.dataclass(frozen=True)
class PerceiveConfig:
    """The ``perceive`` step: a pixel at t is foreground when its point lies ``foreground_height`` (m) or more above
    the table (``refresh``, ``coverage``, ``forget`` and ``reveal`` read that foreground)."""

    foreground_height: float = 0.01

    def __post_init__(self):
        _positive("PerceiveConfig", ("foreground_height", self.foreground_height))


@dataclasses.dataclass(frozen=True)
class RefreshConfig:
    """The ``refresh`` step: a fresh mask replaces an object's at IoU ``iou`` or more (> 0.5: two disjoint objects
    never take one fresh mask), or when it covers ``cover`` of the object (``None``: IoU only) and leaves out no more
    than the rest of its own foreground; never one covering more than ``overlap`` of another object of its worlds."""

    iou: float = 0.6
    overlap: float = 0.3
    cover: float | None = 0.8

    def __post_init__(self):
        _within("RefreshConfig", "iou", self.iou, 0.5, 1, open_low=True)
        _within("RefreshConfig", "overlap", self.overlap, 0, 1)
        _within("RefreshConfig", "cover", self.cover, 0, 1, open_low=True, optional=True)


@dataclasses.dataclass(frozen=True)
class MergeConfig:
    """The ``merge`` step: two hypotheses of a region whose objects match one to one with mask IoU ``iou`` or more
    are one reading."""

    iou: float = 0.9

    def __post_init__(self):
        _within("MergeConfig", "iou", self.iou, 0.5, 1, open_low=True)


@dataclasses.dataclass(frozen=True)
class FreshConfig:
    """The ``fresh`` step: log L(h) = ``gain``·Σ_o a_o·(log q(p_o) − log q(p_o^before)), q(p) = ``floor`` +
    (1 − ``floor``)·p; a fresh mask is an object's at IoU ``iou`` or more."""

    gain: float = 0.5
    iou: float = 0.7
    floor: float = 0.1

    def __post_init__(self):
        _positive("FreshConfig", ("gain", self.gain))
        _within("FreshConfig", "iou", self.iou, 0, 1, open_low=True)
        _within("FreshConfig", "floor", self.floor, 0, 1, open_low=True)


@dataclasses.dataclass(frozen=True)
class CoverageConfig:
    """The ``coverage`` step: log L(h) = −``cost`` (nats) · (the share of its region's foreground that h leaves
    uncovered, less ``tolerance``)."""

    cost: float = 5.0
    tolerance: float = 0.15

    def __post_init__(self):
        _positive("CoverageConfig", ("cost", self.cost))
        _within("CoverageConfig", "tolerance", self.tolerance, 0, 1)


@dataclasses.dataclass(frozen=True)
class ForgetConfig:
    """The ``forget`` step: an object of the most likely world is lost when it moved with a step score below
    ``score``; when its mask lies less than ``foreground`` on foreground that no other object of that world claims;
    when it moved and the mean chromaticity under its mask changed by more than ``colour``
    (:func:`~eos_pomdp.perception.hierarchy.colour_features` units); or when the largest 8-connected piece of its
    mask holds less than ``whole`` of it (tracking scattered it over its neighbours). ``None`` switches a test off."""

    score: float = 0.5
    foreground: float | None = 0.5
    colour: float | None = 20.0
    whole: float | None = None

    def __post_init__(self):
        _within("ForgetConfig", "score", self.score, 0, 1, open_low=True)
        _within("ForgetConfig", "foreground", self.foreground, 0, 1, open_low=True, optional=True)
        _within("ForgetConfig", "whole", self.whole, 0, 1, open_low=True, optional=True)
        if self.colour is not None:
            _positive("ForgetConfig", ("colour", self.colour))


@dataclasses.dataclass(frozen=True)
class RevealConfig:
    """The ``reveal`` step: tracked masks are dilated by ``margin_px`` before looking for unexplained foreground;
    the smallest unexplained part worth segmenting is ``min_area`` of the image; a fresh mask joins the belief when
    at most ``overlap`` of it lies on tracked objects."""

    margin_px: int = 3
    min_area: float = 0.002
    overlap: float = 0.3

    def __post_init__(self):
        _non_negative("RevealConfig", ("margin_px", self.margin_px), ("min_area", self.min_area))
        _within("RevealConfig", "overlap", self.overlap, 0, 1)


@dataclasses.dataclass(frozen=True)
class RebaseConfig:
    """The ``rebase`` step: the belief is rebuilt on UncOS's look at t; a fresh mask is a tracked object's at IoU
    ``iou`` or more and takes over its points and rigidity record; a fresh reading h gains
    log L(h) = ``gain``·Σ_o a_o·log q(p_o), p_o the tracked belief's probability that o's tracked object is one
    object, q(p) = ``floor`` + (1 − ``floor``)·p. The default ``gain`` lets the tracked belief only break near-ties
    between the look's readings: with the network, stronger gains lost in replays of development episodes
    (docs/tuning.md#rebase). The push's motion is evidence the look at t has not seen: a fresh reading also gains
    ``motion`` times the ``coherence`` step's log-likelihood of it (0: none), each fresh object moved as the moved
    tracked object it overlaps best (IoU) among those covering ``cover`` or more of its pixels. Where the push
    moved nothing (no moved tracked object covers ``cover`` of a fresh object), the look at t is another look at
    what the tracked belief has seen, and its opinion counts at ``still_gain`` instead of ``gain``. Both were
    chosen in closed loop on development shards (docs/tuning.md#rebase)."""

    iou: float = 0.7
    gain: float = 0.001
    floor: float = 0.1
    motion: float = 1.0
    cover: float = 0.5
    still_gain: float = 1.0

    def __post_init__(self):
        _within("RebaseConfig", "iou", self.iou, 0.5, 1, open_low=True)
        _positive("RebaseConfig", ("gain", self.gain))
        _within("RebaseConfig", "floor", self.floor, 0, 1, open_low=True)
        _non_negative("RebaseConfig", ("motion", self.motion), ("still_gain", self.still_gain))
        _within("RebaseConfig", "cover", self.cover, 0, 1, open_low=True)


@dataclasses.dataclass(frozen=True)
class UpdateConfig:
    """The update chain's settings: one config per step, in chain order (``None``: the step is off), plus the
    settings several steps share (``register``: how motions are fitted and scored; ``comotion``: when two objects
    moved as one; ``fuse``: point fusion, also of a joined object) and ``seed`` (point subsampling and UncOS at t).

    The default reads rigidity (``wholeness`` and ``coherence``), simulates nothing, and rebases the belief on UncOS's
    look at t (``rebase``; ``None``: the tracked belief is the answer, as before the step existed); see
    :meth:`for_observation` for the depth likelihood. ``track`` has no config (the tracker is an argument of
    :func:`~eos_pomdp.posterior.make_update`)."""

    register: RegisterConfig = RegisterConfig()
    comotion: CoMotionConfig = CoMotionConfig()
    split: SplitConfig | None = SplitConfig()
    join: JoinConfig | None = JoinConfig()
    wholeness: WholenessConfig | None = WholenessConfig()
    fuse: FuseConfig = FuseConfig()
    coherence: CoherenceConfig | None = CoherenceConfig()
    likelihood: LikelihoodStepConfig | None = None
    perceive: PerceiveConfig = PerceiveConfig()
    refresh: RefreshConfig | None = RefreshConfig()
    merge: MergeConfig | None = MergeConfig()
    fresh: FreshConfig | None = FreshConfig()
    coverage: CoverageConfig | None = CoverageConfig()
    forget: ForgetConfig | None = ForgetConfig()
    reveal: RevealConfig | None = RevealConfig()
    rebase: RebaseConfig | None = RebaseConfig()
    seed: int = 0

    def __post_init__(self):
        for name, (cls, optional) in _step_types().items():
            value = getattr(self, name)
            _check(isinstance(value, cls) or (optional and value is None),
                   f"UpdateConfig.{name} must be a {cls.__name__}{' or None' if optional else ''}, got {value!r}")
        _check(isinstance(self.seed, int), f"UpdateConfig.seed must be an int, got {self.seed!r}")

    @classmethod
    def for_observation(cls, observation: str, **fields) -> UpdateConfig:
        """The config of an observation model (:data:`OBSERVATIONS`): "rigidity" (the default config: ``wholeness``
        and ``coherence``), "likelihood" (Bayesian reweighting from simulated depth; ``wholeness`` and
        ``coherence`` off, so scores stay at p0 and the weights decide) or "both". ``fields`` override the rest."""
        _check(observation in OBSERVATIONS, f"observation must be one of {OBSERVATIONS}, got {observation!r}")
        steps = {"rigidity": {}, "both": {"likelihood": LikelihoodStepConfig()},
                 "likelihood": {"likelihood": LikelihoodStepConfig(), "wholeness": None, "coherence": None}}
        return cls(**(steps[observation] | fields))

    @property
    def observation(self) -> str:
        """The observation model this config reads: "rigidity", "likelihood", "both", or "none"."""
        rigidity = self.wholeness is not None or self.coherence is not None
        likelihood = self.likelihood is not None
        return {(True, False): "rigidity", (False, True): "likelihood", (True, True): "both",
                (False, False): "none"}[rigidity, likelihood]

    @property
    def uses_likelihood(self) -> bool:
        return self.likelihood is not None

    def with_settings(self, settings: Mapping[str, object]) -> UpdateConfig:
        """This config with dotted fields replaced, in order: ``{"split.odds": 0.5, "join": None,
        "likelihood": {}, "likelihood.depth.temperature": 0.2}``. A mapping given for a config field builds that
        config from it (``{}``: its defaults; this is how a step that is off is switched on); a field inside a
        step that is off is an error. Raises :class:`ConfigError` for unknown fields or bad values."""
        config = self
        for path, value in settings.items():
            config = _replace_path(config, path.split("."), value, path)
        return config


def _step_types() -> dict[str, tuple[type, bool]]:
    """UpdateConfig's config fields: name -> (config class, whether None is allowed)."""
    return {name: _config_type(hint) for name, hint in typing.get_type_hints(UpdateConfig).items() if name != "seed"}


def _config_type(hint) -> tuple[type, bool]:
    """(the dataclass of a field's type hint, whether it allows None); (hint, False) for a plain type."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return (args[0] if len(args) == 1 else hint), type(None) in typing.get_args(hint)
    return hint, False


def _replace_path(config, names: list[str], value, path: str):
    """``config`` with the field at ``names`` set to ``value`` (see :meth:`UpdateConfig.with_settings`)."""
    fields = {f.name for f in dataclasses.fields(config)}
    name = names[0]
    _check(name in fields, f"{path!r}: {type(config).__name__} has no field {name!r}; its fields: "
                           f"{', '.join(sorted(fields))}")
    if len(names) > 1:
        inner = getattr(config, name)
        _check(dataclasses.is_dataclass(inner),
               f"{path!r}: {name} is {inner!r}" + (f"; switch it on first with {name}={{}}" if inner is None else ""))
        value = _replace_path(inner, names[1:], value, path)
    elif isinstance(value, Mapping):
        cls, _ = _config_type(typing.get_type_hints(type(config))[name])
        _check(dataclasses.is_dataclass(cls), f"{path!r}: {name} is not a config, it takes no mapping")
        try:
            value = cls(**value)
        except TypeError as err:
            raise ConfigError(f"{path!r}: {err}") from None
    return dataclasses.replace(config, **{name: value})


__all__ = ["OBSERVATIONS", "UpdateConfig", "RegisterConfig", "CoMotionConfig", "SplitConfig", "JoinConfig",
           "WholenessConfig", "FuseConfig", "CoherenceConfig", "LikelihoodStepConfig", "PerceiveConfig",
           "RefreshConfig", "MergeConfig", "FreshConfig", "CoverageConfig", "ForgetConfig", "RevealConfig",
           "RebaseConfig"]
