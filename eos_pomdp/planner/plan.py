"""Push selection: simulate every candidate push in every likely world, render the depth, and pick (paper, greedy)

    a* = argmax_a (1/|W|) Σ_w mean_pixels |D_{w,a} − mean_w D_{w,a}|,

the push whose predicted outcomes differ most across the worlds. Pushes predicted to move something (by more than
``min_motion``) in every world rank first, since a push that moves nothing tells nothing (DESIGN.md).
``PlannerConfig.objective="info_gain"`` ranks by the expected entropy reduction of the hypotheses instead, and
``horizon=2`` adds the best follow-up push's value (:mod:`eos_pomdp.planner.lookahead`); a
:class:`~eos_pomdp.planner.task.Task` makes the target's region the one pushed and its answer what is uncertain.

:func:`plan_on_models` is the core on plain arrays (reconstructed objects, a world membership matrix, target objects,
obstacle points); :func:`plan` adapts a :class:`~eos_pomdp.belief.FactoredBelief` to it: the most uncertain region
is the target, the top-K worlds by joint score are the worlds. :func:`random_push` is the baseline (a random push
on a random object of the belief).
"""

from __future__ import annotations

import dataclasses
import logging
import time

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief.batch import batch_size
from eos_pomdp.belief.state import check_belief
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.frames import Extrinsics
from eos_pomdp.validate import depth_image, is_real, prng_key
from eos_pomdp.models.reconstruction import ObjectModel
from eos_pomdp.models.rollout import BeliefWorlds, RolloutConfig, WorldModel, belief_worlds
from eos_pomdp.models.simulate import PushBatch
from eos_pomdp.planner.candidates import CandidateConfig, Candidates, sample_candidates
from eos_pomdp.planner.constraints import InfeasiblePushError, PushConstraints
from eos_pomdp.planner.inputs import plan_inputs
from eos_pomdp.planner.lookahead import OBJECTIVES, Hypotheses, LookaheadConfig, LookaheadInfo, evaluate
from eos_pomdp.planner.stopping import MIN_ENTROPY_NATS, MIN_GAIN_M
from eos_pomdp.planner.task import Task, target_objects
from eos_pomdp.push import Push

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """``actions``: candidate pushes (8: closed loop on five seeds, 198 scenes, eos ΔF_n paired against 32 candidates
    +0.8 ± 0.8, against 16 +0.6 and against 4 +0.8; 1 candidate — a random push on the target region — lost
    3.1 ± 1.8 on two seeds, and 64 lost on two seeds of an earlier version: the depth objective informs, but more
    candidates do not help it — likely, not examined push by push, because among many its largest value is more
    often a discrepancy the real scene does not bear out);
    ``min_motion``: displacement (m) that counts as moving an object; ``candidates``: how candidates are drawn;
    ``rollout``: the world models that predict each candidate's outcome (worlds, render size, physics engine,
    reconstruction), the same ones the update's observation model uses; ``constraints``: what a push must satisfy
    (workspace, table edge, clearance; off by default, see :mod:`eos_pomdp.planner.constraints`); ``min_gain`` and
    ``min_entropy``: the stopping rule (:mod:`eos_pomdp.planner.stopping`), the expected gain (m of depth
    discrepancy, or nats of information with ``objective="info_gain"``) a push must exceed and the uncertainty
    (nats) that must be left for a push to be worth making.
    ``horizon``: pushes looked ahead, 1 (greedy, the paper's) or 2 (each candidate's best follow-up counts too);
    ``objective``: what a push is worth, ``"discrepancy"`` (the paper's expected depth discrepancy, m) or
    ``"info_gain"`` (the expected entropy reduction of the hypotheses' answers, nats, the discrepancy breaking ties:
    :data:`~eos_pomdp.planner.lookahead.TIE_BREAK`); ``lookahead``: the imagined
    updates and follow-ups (:class:`~eos_pomdp.planner.lookahead.LookaheadConfig`). Horizon 1 with the
    discrepancy simulates and chooses as the paper's planner; the others also simulate each candidate's stick left
    still (to see what a push changes), and horizon 2 ``lookahead.follow_ups`` follow-ups after every candidate."""

    actions: int = 8
    min_motion: float = 0.005
    candidates: CandidateConfig = CandidateConfig()
    rollout: RolloutConfig = RolloutConfig()
    constraints: PushConstraints = PushConstraints()
    min_gain: float = MIN_GAIN_M
    min_entropy: float = MIN_ENTROPY_NATS
    horizon: int = 1
    objective: str = "discrepancy"
    lookahead: LookaheadConfig = LookaheadConfig()

    def __post_init__(self):
        for name, kind in (("candidates", CandidateConfig), ("rollout", RolloutConfig),
                           ("constraints", PushConstraints), ("lookahead", LookaheadConfig)):
            if not isinstance(getattr(self, name), kind):
                raise ConfigError(f"PlannerConfig.{name} must be a {kind.__name__}, got "
                                  f"{type(getattr(self, name)).__name__}")
        if not (is_real(self.actions) and self.actions == int(self.actions) and self.actions >= 1):
            raise ConfigError(f"PlannerConfig.actions must be a whole number >= 1, got {self.actions!r}")
        if not (is_real(self.min_motion) and np.isfinite(self.min_motion) and self.min_motion >= 0):
            raise ConfigError(f"PlannerConfig.min_motion must be a finite displacement >= 0 m, got {self.min_motion!r}")
        if self.horizon not in (1, 2):
            raise ConfigError(f"PlannerConfig.horizon must be 1 or 2, got {self.horizon}")
        if self.objective not in OBJECTIVES:
            raise ConfigError(f"PlannerConfig.objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if not (np.isfinite(self.min_gain) and self.min_gain >= 0):
            raise ConfigError(f"PlannerConfig.min_gain must be a finite depth discrepancy >= 0 m, got {self.min_gain}")
        if not (np.isfinite(self.min_entropy) and self.min_entropy >= 0):
            raise ConfigError(f"PlannerConfig.min_entropy must be a finite entropy >= 0 nats, got {self.min_entropy}")
        physics = self.rollout.physics
        if self.candidates.pusher_radius != physics.pusher_radius:
            raise ConfigError("CandidateConfig.pusher_radius and PhysicsConfig.pusher_radius must be equal")
        if self.candidates.longest > physics.max_distance + 1e-9:
            raise ConfigError(f"candidate pushes reach {self.candidates.longest:.3f} m, over "
                              f"PhysicsConfig.max_distance={physics.max_distance}")

    @property
    def imagines(self) -> bool:
        """Whether a plan imagines updates (horizon 2, or the information gain): the greedy discrepancy does not."""
        return self.horizon > 1 or self.objective == "info_gain"


@dataclasses.dataclass(frozen=True)
class PlanTimings:
    """Seconds spent: reconstructing objects, building the scene and engine, sampling candidates, the physics of
    every (world, push) pair, rendering them and scoring, imagining updates and follow-ups (their physics
    included), and in total."""

    reconstruct: float
    build: float
    sample: float
    physics: float
    render: float
    total: float
    lookahead: float = 0.0


@dataclasses.dataclass(frozen=True)
class PlanResult:
    """The chosen push and its diagnostics.

    ``push``: table frame; ``push_camera``: camera frame (``None`` without a camera transform). ``index``: the chosen
    candidate. ``candidates``: the K candidates; ``objective`` (K,) what was ranked, each candidate's value over the
    horizon (by default its mean absolute depth discrepancy, m; nats with ``objective="info_gain"``, see
    :mod:`~eos_pomdp.planner.lookahead`), ``None`` for
    :func:`random_push`; ``moves_all`` (K,) bool, predicted to move an object in every world. ``worlds`` (W, n) bool
    membership over ``objects`` (n,), indices of the simulated objects (into the belief's objects, or the caller's
    list); ``region``: the target region (-1 if none). ``depth`` (W, K, H, W) float32 predicted depth, or ``None``.
    ``simulated_rows``: physics rollouts run (fewer than W·K when rows share a simulation). ``unstable`` (K,) bool:
    the push's simulation went unstable in some world (never chosen while another is stable), ``None`` for
    :func:`random_push`. ``feasible`` (K,) bool: the candidate satisfies ``PlannerConfig.constraints`` (an
    infeasible one is never chosen). ``push_base``: the push in the robot's base frame (``None`` unless ``plan``
    was given extrinsics). ``entropy``: the largest entropy (nats) of a region's hypothesis weights (0 without a
    region; NaN from :func:`plan_on_models`, which has no belief). ``worth_pushing``: the stopping rule,
    :attr:`gain` > ``PlannerConfig.min_gain`` and (from :func:`plan`) ``entropy`` > ``PlannerConfig.min_entropy``;
    always True for :func:`random_push`, which does not judge.
    ``buckets``: the shape buckets its compiled code ran with, the belief's capacity then the renderer's
    (:attr:`~eos_pomdp.models.rollout.Rollout.buckets`), so that a caller can tell a new bucket.
    ``belief_worlds``: the belief's worlds the push was simulated in, reconstructed (from :func:`plan`; ``None``
    from the others), for a caller that simulates in them again (:func:`~eos_pomdp.models.rollout.predict_push`).
    ``lookahead``: the imagination's diagnostics (one-step information gains, follow-ups; ``None`` when the plan
    imagined nothing, :attr:`PlannerConfig.imagines`). ``passed_over``: the more uncertain regions that
    :func:`plan` found no feasible push on, in the order tried (``region`` is the first that had one).
    """

    push: Push
    push_camera: Push | None
    index: int
    candidates: Candidates
    objective: np.ndarray | None
    moves_all: np.ndarray | None
    worlds: np.ndarray
    objects: np.ndarray
    region: int
    timings: PlanTimings
    depth: np.ndarray | None = None
    simulated_rows: int = 0
    unstable: np.ndarray | None = None
    feasible: np.ndarray | None = None
    push_base: Push | None = None
    entropy: float = float("nan")
    worth_pushing: bool = True
    buckets: tuple[int, ...] = ()
    belief_worlds: BeliefWorlds | None = None
    lookahead: LookaheadInfo | None = None
    passed_over: tuple[int, ...] = ()

    @property
    def gain(self) -> float:
        """The expected gain of the chosen push: its objective, by default the predicted depth discrepancy across
        the worlds (m, what the planner maximises); NaN for :func:`random_push`."""
        return float("nan") if self.objective is None else float(self.objective[self.index])


def depth_discrepancy(depth: np.ndarray) -> np.ndarray:
    """(K,) the objective of each push from depth (W, K, H, W): mean over pixels and worlds of |D − mean_w D|
    (numpy: W varies with the belief, and a compiled version would compile once per number of worlds)."""
    depth = np.asarray(depth, np.float32)
    return np.mean(np.abs(depth - depth.mean(axis=0, keepdims=True)), axis=(0, 2, 3))


def _best(objective: np.ndarray, moves_all: np.ndarray, unstable: np.ndarray, feasible: np.ndarray) -> int:
    """The chosen candidate, lexicographically: feasible only, stable first, then moving in every world, then the
    larger objective (ties to the lower index)."""
    tier = np.where(feasible, moves_all.astype(np.int64) - 2 * unstable.astype(np.int64), np.iinfo(np.int64).min)
    return int(np.argmax(np.where(tier == tier.max(), objective, -np.inf)))


def plan_on_models(key: jax.Array, objects: list[ObjectModel], worlds: np.ndarray, targets: np.ndarray,
                   obstacles: np.ndarray, camera_from_table: np.ndarray, K: Intrinsics,
                   config: PlannerConfig = PlannerConfig(), *, candidates: Candidates | None = None,
                   keep_depth: bool = False, base_from_table: np.ndarray | None = None,
                   table_hull: np.ndarray | None = None, hypotheses: Hypotheses | None = None,
                   depth: np.ndarray | None = None) -> PlanResult:
    """Plan on plain arrays.

    ``objects``: n reconstructed objects; ``worlds``: (W, n) bool membership; ``targets``: indices of the objects
    candidates may push; ``obstacles``: (P, 3) observed points (table frame) the stick must avoid;
    ``camera_from_table`` (4×4) and ``K`` (full-resolution intrinsics; rendering at the size of ``config.rollout``).
    ``candidates``: pushes to evaluate instead of sampled ones; ``keep_depth``: return the predicted depth too. The
    outcomes come from :class:`~eos_pomdp.models.rollout.WorldModel`, the world models the update also uses.
    ``base_from_table`` (4×4) and ``table_hull`` (M×2 table-frame xy) serve ``config.constraints``; raises
    :class:`~eos_pomdp.planner.constraints.InfeasiblePushError` when they reject every candidate.
    ``hypotheses``: the worlds' :class:`~eos_pomdp.planner.lookahead.Hypotheses`, which a configuration that
    imagines updates (:attr:`PlannerConfig.imagines`) needs (:class:`ConfigError` without); ``depth``: the observed
    depth (H×W metres, ``K``'s resolution) the imagined observations keep where a push changes nothing.
    """
    if config.imagines and hypotheses is None:
        raise ConfigError(f"horizon {config.horizon} with objective {config.objective!r} imagines updates of the "
                          "worlds' hypotheses: pass hypotheses= (plan does)")
    t0 = time.perf_counter()
    cand = candidates if candidates is not None else sample_candidates(key, objects, targets, obstacles,
                                                                        config.actions, config.candidates)
    feasibility = config.constraints.check(cand, objects, targets, pusher_radius=config.candidates.pusher_radius,
                                           base_from_table=base_from_table, table_hull=table_hull)
    feasible = feasibility.feasible
    if not feasible.any():  # before any physics is spent on them
        raise InfeasiblePushError(f"no candidate push satisfies the planner's constraints: {feasibility.explain()}")
    t1 = time.perf_counter()
    with WorldModel(objects, worlds, camera_from_table, K, config.rollout) as model:
        t2 = time.perf_counter()
        pushes = PushBatch(cand.start, cand.direction, cand.distance, cand.height)
        if config.imagines:  # and each stick lowered without moving: what each world shows without the push
            pushes = PushBatch(*(np.concatenate([f, f]) for f in (cand.start, cand.direction)),
                               np.r_[cand.distance, np.zeros(len(cand))], np.r_[cand.height, cand.height])
        out = model.rollout(pushes, keep_state=config.horizon > 1)
        t3 = time.perf_counter()
        n = len(cand)
        # A push unstable in any world is not chosen while a stable one exists (its unstable rows move nothing).
        unstable = out.unstable[:, :n].any(axis=0)
        if unstable.any():
            log.info("plan: %d of %d candidate pushes went unstable in some world and are set aside",
                     unstable.sum(), n)
        objective = np.asarray(depth_discrepancy(out.depth[:, :n]))
        moves_all = (out.motion[:, :n].max(axis=-1) > config.min_motion).all(axis=0)
        info = None
        if config.imagines:
            objective, info = evaluate(model, out, cand, hypotheses, depth, K, objective, feasible & ~unstable,
                                       objective=config.objective, horizon=config.horizon,
                                       min_motion=config.min_motion, worlds=max(config.rollout.worlds, len(worlds)),
                                       actions=max(config.actions, n), config=config.lookahead)
        t4 = time.perf_counter()
    index = _best(objective, moves_all, unstable, feasible)
    t5 = time.perf_counter()
    timings = PlanTimings(0.0, t2 - t1, t1 - t0, out.physics, out.render + (t5 - t4), t5 - t0, t4 - t3)
    simulated = out.simulated_rows + (info.simulated_rows if info is not None else 0)
    return PlanResult(cand.as_push(index), None, index, cand, objective, moves_all, np.asarray(worlds, bool),
                      np.arange(len(objects)), -1, timings, out.depth[:, :n] if keep_depth else None, simulated,
                      unstable, feasible, worth_pushing=bool(objective[index] > config.min_gain),
                      buckets=out.buckets, lookahead=info)


def _one_belief(belief) -> None:
    """Raise :class:`InputError` for a batch of beliefs (leading axes, as ``stack_beliefs`` makes): the planner
    reconstructs and simulates one scene at a time."""
    check_belief(belief, "plan")
    if batch_size(belief) is not None:
        raise InputError(f"plan takes one belief; this one is batched (object_valid has shape "
                         f"{tuple(belief.object_valid.shape)}): plan each of eos.unstack_beliefs(batch) on its own. "
                         "What the planner reads from the beliefs vmaps over the batch: "
                         "jax.vmap(functools.partial(eos_pomdp.planner.plan_inputs, k=config.rollout.worlds))(batch)")


def _check_arguments(where: str, config, task=None) -> None:
    """Raise :class:`InputError` for a ``config`` that is no :class:`PlannerConfig` or a ``task`` that is no
    :class:`~eos_pomdp.planner.task.Task`."""
    if not isinstance(config, PlannerConfig):
        raise InputError(f"{where}'s config is a PlannerConfig (eos.PlannerConfig(horizon=2, ...)), got "
                         f"{type(config).__name__}")
    if task is not None and not isinstance(task, Task):
        raise InputError(f"{where}'s task is an eos.Task (eos.Task(pixel=(u, v))) or None, got {type(task).__name__}")


#: :func:`plan_inputs` compiled (the belief without its image fields, which it does not read).
_plan_inputs = jax.jit(plan_inputs, static_argnames=("k",))


def _region_inputs(belief, config: PlannerConfig, target: np.ndarray | None = None, skip: np.ndarray | None = None):
    """The belief's :class:`~eos_pomdp.planner.inputs.PlanInputs` (``target``: the objects under a task's pixel, or
    ``None``; ``skip``: regions not to push, default none). ``skip`` is always an array, so that every plan and
    random push of a bucket shares one compiled function."""
    skip = np.zeros(np.shape(belief.region_valid), bool) if skip is None else skip
    return _plan_inputs(belief.without_images(), k=config.rollout.worlds,
                        target=None if target is None else jnp.asarray(target), skip=jnp.asarray(skip))


def _belief_inputs(belief, config: PlannerConfig, depth: np.ndarray | None, target: np.ndarray | None = None):
    """The reconstructed worlds (:class:`~eos_pomdp.models.rollout.BeliefWorlds`) and obstacles of a belief (host
    side), and its :func:`_region_inputs`. The worlds are the belief's top worlds, whichever region is pushed."""
    inputs = _region_inputs(belief, config, target)
    worlds = belief_worlds(belief, config.rollout, depth, top=inputs.worlds)
    points, pvalid = np.asarray(belief.points, np.float64), np.asarray(belief.point_valid)
    obstacles = points[np.asarray(belief.object_valid)][pvalid[np.asarray(belief.object_valid)]]
    return worlds, obstacles, inputs


def plan(belief, key: jax.Array | int, config: PlannerConfig = PlannerConfig(), *, task: Task | None = None,
         depth: np.ndarray | None = None, candidates: Candidates | None = None, keep_depth: bool = False,
         extrinsics: Extrinsics | None = None) -> PlanResult:
    """The push that best tells the belief's likely worlds apart (by default the paper's greedy selection; see
    :class:`PlannerConfig` for the horizon and the objective).

    ``belief``: one :class:`~eos_pomdp.belief.FactoredBelief` (not a batch of them: :class:`InputError`); ``key``:
    a ``jax.random`` key, or an int seed meaning ``jax.random.key(seed)`` (:func:`eos_pomdp.validate.prng_key`);
    ``depth``: the observed depth image (H×W metres, the belief's camera; default the frame the belief carries) so
    that reconstruction removes completions in seen free space; ``candidates``/``keep_depth`` as in
    :func:`plan_on_models`; ``extrinsics``: the robot's :class:`~eos_pomdp.frames.Extrinsics`, for
    ``push_base`` and a base-frame workspace. ``task``: a :class:`~eos_pomdp.planner.task.Task`, a target pixel;
    the region holding the object under it is the one pushed, and with ``objective="info_gain"`` only the
    uncertainty about that object counts (the stopping rule's ``entropy`` is the target's). When the constraints
    reject every candidate on the most uncertain region, the next most uncertain region is tried, and so on
    (``result.passed_over``; the stopping rule's entropy is then that of the regions left). Raises
    :class:`EmptySceneError` when nothing can be pushed (its subclass
    :class:`~eos_pomdp.planner.constraints.InfeasiblePushError` when no region has a feasible candidate, or the
    task's region, or given ``candidates``, none is feasible). ``result.worth_pushing`` is the stopping rule.
    """
    t0 = time.perf_counter()
    _one_belief(belief)
    _check_arguments("plan", config, task)
    key = prng_key(key)
    if depth is not None:
        depth = depth_image(depth, None if belief.masks is None else belief.image_shape)
    elif belief.depth is not None:
        depth = np.asarray(belief.depth)
    target = None if task is None else target_objects(belief, task)
    hull = config.constraints.table_hull_of(belief, depth)
    base_from_table = None if extrinsics is None else extrinsics.base_from_table(belief.camera_from_table)
    skip = np.zeros(np.shape(belief.region_valid), bool)
    passed_over = []  # (region, why): regions with no feasible push, in the order they were tried
    worlds, obstacles, inputs = _belief_inputs(belief, config, depth, target)
    while True:
        targets = np.flatnonzero(np.asarray(inputs.targets)[worlds.used])
        hypotheses = None
        if config.imagines:
            hypotheses = Hypotheses(belief.without_images(), jnp.asarray(worlds.choice, jnp.int32),
                                    jnp.ones(len(worlds.choice), bool), inputs.answers)
        t1 = time.perf_counter()
        try:
            res = plan_on_models(key, worlds.objects, worlds.membership, targets, obstacles,
                                 belief.camera_from_table, belief.camera(), config, candidates=candidates,
                                 keep_depth=keep_depth, base_from_table=base_from_table, table_hull=hull,
                                 hypotheses=hypotheses, depth=depth)
            break
        except InfeasiblePushError as e:
            region = int(inputs.region)
            # a task's region, the caller's own candidates or a belief without regions: nothing else to try
            if task is not None or candidates is not None or region < 0:
                raise
            passed_over.append((region, str(e)))
            skip[region] = True
            if not (np.asarray(belief.region_valid) & ~skip).any():
                raise InfeasiblePushError("no uncertain region has a feasible push: " + "; ".join(
                    f"region {r}: {why}" for r, why in passed_over)) from None
            log.info("plan: region %d has no feasible push (%s); trying the next most uncertain", region, e)
            inputs = _region_inputs(belief, config, target, skip)  # the same worlds: only the region changes
    t = res.timings
    timings = dataclasses.replace(t, reconstruct=t1 - t0, total=time.perf_counter() - t0)
    push_camera = res.push.transformed(belief.camera_from_table, "camera")
    entropy = float(inputs.entropy)
    return dataclasses.replace(res, push_camera=push_camera, objects=worlds.used, region=int(inputs.region),
                               timings=timings,
                               push_base=None if extrinsics is None else extrinsics.to_base(push_camera),
                               entropy=entropy, worth_pushing=res.worth_pushing and entropy > config.min_entropy,
                               buckets=tuple(belief.capacity) + res.buckets, belief_worlds=worlds,
                               passed_over=tuple(r for r, _ in passed_over))



def random_push(belief, key: jax.Array | int, config: PlannerConfig = PlannerConfig()) -> PlanResult:
    """Baseline: one feasible candidate push on a random object the belief holds (any hypothesis of any region, or
    a confident object), drawn at random, not simulated: neither EOS's choice of region nor its choice of push.
    ``region`` is -1 (none targeted). ``belief`` and ``key`` as in :func:`plan`."""
    t0 = time.perf_counter()
    _one_belief(belief)
    _check_arguments("random_push", config)
    key = prng_key(key)
    worlds, obstacles, _ = _belief_inputs(belief, config, None)
    t1 = time.perf_counter()
    cand = sample_candidates(key, worlds.objects, np.arange(len(worlds.objects)), obstacles, 1, config.candidates)
    t2 = time.perf_counter()
    push = cand.as_push(0)
    return PlanResult(push, push.transformed(belief.camera_from_table, "camera"), 0, cand, None, None,
                      worlds.membership, worlds.used, -1, PlanTimings(t1 - t0, 0.0, t2 - t1, 0.0, 0.0, t2 - t0),
                      buckets=tuple(belief.capacity))


__all__ = ["PlanResult", "PlanTimings", "PlannerConfig", "depth_discrepancy", "plan", "plan_on_models",
           "random_push"]
