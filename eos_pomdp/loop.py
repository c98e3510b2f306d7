"""The embodied loop: observe → plan → act → update, for a robot script or the simulator.

:class:`EOS` holds the belief and the last frame; a robot script calls::

    import jax
    import eos_pomdp as eos

    loop = eos.EOS(seed=0)
    loop.observe(rgb, depth, K)                   # first frame: UncOS → belief
    for t in range(3):
        result = loop.plan(jax.random.key(t))     # result.push_camera: the push in the camera frame
        rgb, depth = robot.execute(result.push_camera)
        loop.update(result.push_camera, rgb, depth)
    labels = loop.most_likely()                   # H×W int32 instance labels

:func:`run_episode` runs that loop against the simulator with a policy from :data:`POLICIES`: ``eos`` (the planner),
``eos_ig`` (the planner ranking by information gain), ``eos_h2`` (that, looking two pushes ahead), ``eos_task``
(the planner valuing only the information about the episode's task, a target pixel, and making no push that its
plan says is not worth making: ``Policy.stops``), ``random`` (the same belief and updates, a random feasible push
on a random object of the belief) and ``final_frame`` (random pushes; the answer is UncOS's most likely hypothesis
on the latest image alone).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.belief.reading_confidence import reading_confidence, shipped
from eos_pomdp.camera import pixel_grid_points, validate_rgbd
from eos_pomdp.errors import ConfigError, EmptySceneError, InputError
from eos_pomdp.perception import DEFAULT_SEGMENTER, UncOS, UncOSConfig
from eos_pomdp.perception.base import backend_label
from eos_pomdp.planner import PlannerConfig, PlanResult, Task, plan, random_push
from eos_pomdp.posterior import UpdateChain, UpdateConfig, UpdateContext, UpdateInfo, make_update
from eos_pomdp.push import Push
from eos_pomdp.tracking import FlowTracker
from eos_pomdp.validate import seed as check_seed


#: UncOS as the embodied loop runs it: with ``part_doubt``, so that pushes can test seams the prompts never voiced
#: (embodied benchmark, 40 scenes of seed 0, measured with the weight-free segmenter and an earlier update: eos ΔF_n
#: +2.6 without, +4.5 with). With the network it changes no row (80 scenes of development shards 112000 and 114000,
#: docs/segmenter.md): a confident mask is one that every bandwidth finds whole, so no prompt answer cuts it (finer
#: clusters as the answer were measured and not kept: docs/history.md).
EMBODIED_UNCOS = UncOSConfig(part_doubt=0.2)


class EOS:
    """Embodied uncertainty-aware segmentation: a belief over segmentations, updated after each push.

    ``belief``: capacities and scores (selection ``"posterior"`` by default, see
    :class:`~eos_pomdp.belief.BeliefConfig`).
    With an ``update`` that uses the likelihood, ``"score"`` is turned into ``"posterior"`` (the
    Bayesian weights must count, or the likelihood would only break ties).
    ``uncos``/``segmenter``/``topdown``: perception (default :data:`EMBODIED_UNCOS`); ``planner``: push selection
    and the world models of the likelihood; ``update``: the update chain; ``tracker``: a mask tracker (default the
    flow tracker); ``seed``: UncOS's seed, on the first frame and every later one (it replaces ``update.seed``).
    """

    def __init__(self, *, belief: B.BeliefConfig = B.BeliefConfig(),
                 uncos: UncOSConfig = EMBODIED_UNCOS,
                 planner: PlannerConfig = PlannerConfig(), update: UpdateConfig = UpdateConfig(),
                 segmenter=DEFAULT_SEGMENTER, topdown=DEFAULT_SEGMENTER, tracker=None, seed: int = 0):
        for name, value, kind in (("belief", belief, B.BeliefConfig), ("uncos", uncos, UncOSConfig),
                                  ("planner", planner, PlannerConfig), ("update", update, UpdateConfig)):
            if not isinstance(value, kind):
                raise InputError(f"EOS's {name} is a {kind.__name__}, got {type(value).__name__}")
        if update.uses_likelihood and belief.selection == "score":
            belief = dataclasses.replace(belief, selection="posterior")
        self.seed = check_seed(seed)
        update = dataclasses.replace(update, seed=self.seed)
        self.belief_config, self.planner_config, self.update_config = belief, planner, update
        self.uncos = UncOS(uncos, segmenter=segmenter, topdown=topdown)
        self._segmenter_name = backend_label(segmenter)
        self.chain = make_update(update, segment=self.uncos, tracker=tracker or FlowTracker(), world=planner.rollout)
        self._belief: B.FactoredBelief | None = None
        self.last_plan: PlanResult | None = None
        self.last_update: UpdateContext | None = None
        self.last_info: UpdateInfo | None = None

    @property
    def belief(self) -> B.FactoredBelief:
        if self._belief is None:
            raise InputError("EOS has no belief yet: call observe(rgb, depth, K) with the first frame")
        return self._belief

    @property
    def frame(self):
        """(rgb, depth, K) of the current step (the belief carries them)."""
        b = self.belief
        return np.asarray(b.rgb), np.asarray(b.depth), b.camera()

    def observe(self, rgb, depth, K) -> B.FactoredBelief:
        """Start from the first frame (rgb H×W×3 uint8, depth H×W float32 m, K intrinsics): UncOS → belief."""
        rgb, depth, K = validate_rgbd(rgb, depth, K)
        seg = self.uncos(rgb, depth, K, seed=self.seed)
        self._belief = B.from_segmentation(seg, rgb, depth, K, self.belief_config)
        return self._belief

    def plan(self, key: jax.Array | int, *, task: Task | None = None, config: PlannerConfig | None = None
             ) -> PlanResult:
        """The planner's push for the current belief (``.push`` table frame, ``.push_camera`` camera frame);
        ``key``: a ``jax.random`` key, or an int seed (``jax.random.key(seed)``); ``task``: a target pixel
        (:class:`~eos_pomdp.planner.Task`); ``config``: this plan's planner configuration instead of
        ``planner_config`` (e.g. another horizon; the update's world models stay). Also kept as ``last_plan``."""
        self.last_plan = plan(self.belief, key, config or self.planner_config, task=task)
        return self.last_plan

    def random_push(self, key: jax.Array | int) -> PlanResult:
        """The baseline: a random feasible push on a random object of the belief (not only the uncertain region).
        Also kept as ``last_plan``."""
        self.last_plan = random_push(self.belief, key, self.planner_config)
        return self.last_plan

    def update(self, push: Push | None, rgb, depth) -> tuple[UpdateContext, UpdateInfo]:
        """Update the belief after ``push`` (frame "table" or "camera"; None if unknown) from the new frame (same
        camera as the first). Returns the chain's final context and every step's info (also ``last_update`` and
        ``last_info``)."""
        ctx, info = update_context(self.belief, push, rgb, depth, self.chain)
        self._belief, self.last_update, self.last_info = ctx.belief, ctx, info
        return ctx, info

    def confidence(self) -> np.ndarray:
        """[R] float32: per uncertain region, the probability that its most likely reading is right (NaN for a
        region slot that is not uncertain): :func:`~eos_pomdp.belief.reading_confidence.reading_confidence` through
        the shipped calibration of this EOS's segmenter. Raises :class:`InputError` for a segmenter without one."""
        return np.asarray(reading_confidence(self.belief, shipped(self._segmenter_name)))

    def most_likely(self) -> np.ndarray:
        """H×W int32 labels of the most likely segmentation (label i+1 = object i of the belief, 0 = background)."""
        return B.most_likely_labels(self.belief)


# -- the functional form: belief in, belief out -------------------------------------------------------------------
def update_context(belief: B.FactoredBelief, push: Push | None, rgb, depth, chain: UpdateChain
                   ) -> tuple[UpdateContext, UpdateInfo]:
    """Run ``chain`` from the frame ``belief`` carries to the new one; the chain's final context and every step's
    info."""
    B.check_belief(belief, "update")
    if push is not None and not isinstance(push, Push):
        raise InputError(f"update takes the executed push as an eos.Push (Push.from_dict(d) reads a saved one) or "
                         f"None, got {type(push).__name__}")
    if belief.rgb is None or belief.depth is None:
        raise InputError("the belief carries no frame to track from: build it with belief_from(seg, rgb, depth, K)")
    prev_rgb, prev_depth, K = np.asarray(belief.rgb), np.asarray(belief.depth), belief.camera()
    rgb, depth, _ = validate_rgbd(rgb, depth, K)
    if rgb.shape[:2] != prev_rgb.shape[:2]:
        raise InputError(f"the new frame is {rgb.shape[1]}x{rgb.shape[0]}, the belief's is "
                         f"{prev_rgb.shape[1]}x{prev_rgb.shape[0]}")
    before, now = (_on_table_share(d, K, np.asarray(belief.table_from_camera, np.float64))
                   for d in (prev_depth, depth))
    if now < MIN_TABLE_KEPT * before:
        raise InputError(f"the new frame does not show the belief's table: {100 * now:.1f} % of its pixels lie on "
                         f"the table's plane against {100 * before:.1f} % in the belief's frame (did the camera "
                         "move, or is it another camera's frame?)")
    if push is not None:
        if push.frame == "camera":
            push = push.transformed(np.asarray(belief.table_from_camera, np.float64), "table")
        elif push.frame != "table":
            raise InputError(f"an update takes a push in frame 'table' or 'camera', got {push.frame!r}")
    ctx, info = chain(UpdateContext(belief, belief, prev_rgb, prev_depth, rgb, depth, K, push))
    return ctx.replace(belief=ctx.belief.replace(rgb=jnp.asarray(rgb), depth=jnp.asarray(depth))), info


#: The share of the belief's table that a frame after a push must still show: a push moves objects over a part of the
#: table, never most of it away.
MIN_TABLE_KEPT = 0.5
#: Distance from the table's plane (m) within which a pixel counts as on it.
ON_TABLE_M = 0.01


def _on_table_share(depth: np.ndarray, K, table_from_camera: np.ndarray) -> float:
    """The share of the image's pixels whose depth lies within :data:`ON_TABLE_M` of the table's plane."""
    heights = pixel_grid_points(depth, K) @ table_from_camera[2, :3] + table_from_camera[2, 3]
    return float(np.mean((depth > 0) & (np.abs(heights) < ON_TABLE_M)))


@functools.lru_cache(maxsize=8)
def default_chain(config: UpdateConfig = UpdateConfig()) -> UpdateChain:
    """The update chain with the weight-free perception (:data:`EMBODIED_UNCOS`) and tracker (built once per
    config)."""
    return make_update(config, segment=UncOS(EMBODIED_UNCOS), tracker=FlowTracker())


def update(belief: B.FactoredBelief, push: Push | None, rgb, depth, *, chain: UpdateChain | None = None
           ) -> B.FactoredBelief:
    """The belief after ``push`` (the executed push, frame "camera" or "table"; None if unknown), given the new
    frame (rgb H×W×3 uint8, depth H×W float32 metres, the belief's camera). ``chain``: the update chain (default
    :func:`default_chain`: weight-free UncOS and the flow tracker). Pure in the belief: the input is not changed;
    the result carries the new frame, ready for the next push."""
    return update_context(belief, push, rgb, depth, chain or default_chain())[0].belief


# -- policies ---------------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Policy:
    """How an episode chooses pushes (``push``: "plan" or "random") and what it answers (``answer``: "belief" —
    the belief's most likely segmentation — or "final_frame" — UncOS's most likely on the latest image alone).
    A planning policy may set ``planner`` fields of the loop's :class:`~eos_pomdp.planner.PlannerConfig`
    (``(name, value)`` pairs, e.g. ``(("horizon", 2),)``), plan for the episode's task (``task``) and stop
    (``stops``): a planned push that its plan says is not worth making (``PlanResult.worth_pushing`` false) is not
    made, and the belief stays as it was (the robot stood still; the step is scored on the same scene)."""

    name: str
    push: str
    answer: str
    planner: tuple[tuple[str, object], ...] = ()
    task: bool = False
    stops: bool = False

    @property
    def chooser(self) -> tuple:
        """What decides the pushes (policies alike here push alike, whatever they answer)."""
        return self.push, self.planner, self.task, self.stops


#: The policies of the embodied benchmark, by name. The lookahead and the task value information
#: (``objective="info_gain"``): a depth discrepancy summed over two pushes is no value of a pair (a push that tells
#: nothing leaves its follow-up the most to tell), and a task counts only what bears on its target.
POLICIES: dict[str, Policy] = {
    "eos": Policy("eos", "plan", "belief"),
    "eos_ig": Policy("eos_ig", "plan", "belief", planner=(("objective", "info_gain"),)),
    "eos_h2": Policy("eos_h2", "plan", "belief", planner=(("objective", "info_gain"), ("horizon", 2))),
    "eos_task": Policy("eos_task", "plan", "belief", planner=(("objective", "info_gain"),), task=True, stops=True),
    "random": Policy("random", "random", "belief"),
    "final_frame": Policy("final_frame", "random", "final_frame"),
}


def get_policy(policy: str | Policy) -> Policy:
    if isinstance(policy, Policy):
        return policy
    if policy not in POLICIES:
        raise ConfigError(f"unknown policy {policy!r}; known: {sorted(POLICIES)}")
    return POLICIES[policy]


@dataclasses.dataclass(frozen=True)
class Episode:
    """One episode of ``steps`` pushes. Per step t = 0..steps (t = 0 before any push): ``labels[t]`` H×W int32 (the
    policy's answer), ``gt[t]`` H×W ground-truth labels from the simulator; per push: ``pushes`` (camera frame, None
    when no feasible push was found), ``seconds`` (update + plan of that step, s), ``rgb`` (frames t = 0..steps)
    and ``beliefs`` (the belief at each t) for panels; ``buckets``: the shape buckets the episode's compiled code
    ran with (each belief's capacity, each plan's :attr:`~eos_pomdp.planner.PlanResult.buckets`); ``tasks``: the
    task at each t = 0..steps (empty without one)."""

    policy: str
    labels: tuple[np.ndarray, ...]
    gt: tuple[np.ndarray, ...]
    pushes: tuple[Push | None, ...]
    seconds: tuple[float, ...]
    rgb: tuple[np.ndarray, ...]
    beliefs: tuple[B.FactoredBelief, ...]
    buckets: frozenset[tuple[int, ...]] = frozenset()
    tasks: tuple[Task | None, ...] = ()


def _answer(eos: EOS, policy: Policy) -> np.ndarray:
    if policy.answer == "belief":
        return eos.most_likely()
    rgb, depth, K = eos.frame
    fresh = eos.last_update.fresh if eos.last_update is not None else None  # UncOS on this frame, if run
    seg = fresh if fresh is not None else eos.uncos(rgb, depth, K, seed=eos.seed)
    return seg.most_likely().astype(np.int32)


def step_keys(seed: int, t: int) -> tuple[jax.Array, jax.Array]:
    """(planner key, random-push key) of push ``t`` in an episode of ``seed``: both split from
    ``fold_in(key(seed), t)``."""
    k_plan, k_rand = jax.random.split(jax.random.fold_in(jax.random.key(seed), t))
    return k_plan, k_rand


def _choose(eos: EOS, policy: Policy, keys: tuple[jax.Array, jax.Array], task: Task | None) -> Push | None:
    """The push in the camera frame, or None when no feasible push exists."""
    k_plan, k_rand = keys
    try:
        if policy.push == "plan":
            config = dataclasses.replace(eos.planner_config, **dict(policy.planner))
            result = eos.plan(k_plan, task=task if policy.task else None, config=config)
        else:
            result = eos.random_push(k_rand)
    except EmptySceneError:
        return None
    return result.push_camera


def run_episode(env, policy: str | Policy, steps: int = 3, seed: int = 0, *, eos: EOS | None = None,
                answers: tuple[str, ...] = (), pushes: tuple[Push | None, ...] | None = None,
                task: Callable[[object], Task | None] | None = None,
                on_step: Callable[[int, EOS, object], None] | None = None) -> Episode | dict[str, Episode]:
    """Run ``steps`` pushes in ``env`` (a :class:`~eos_pomdp.sim.TabletopSim`, or anything with ``observe()`` and
    ``push(Push in frame "camera")`` returning frames with rgb, depth, K and label) under ``policy``.

    ``eos``: the loop to use (default ``EOS(seed=seed)``). The jax keys of step t are :func:`step_keys`, so the
    same seed gives the same pushes. ``answers``: more answer kinds ("belief", "final_frame") scored on the
    same pushes; then a dict answer name → :class:`Episode` is returned (the benchmark's ``random`` and
    ``final_frame`` share one run). ``pushes``: make these (camera frame, None = no push) instead of choosing
    them — a recorded episode played back; ``steps`` is then their number. ``task``: the task of each frame,
    ``task(frame) -> Task | None`` (a pixel the environment's user points at; a policy with ``task`` plans for it,
    and every episode records it). One step's ``seconds`` times choosing the push and updating the belief.
    ``on_step(t, eos, obs)``: called after push t's update, with the loop (its ``last_plan``, ``last_update``) and
    the frame after the push, e.g. for a benchmark that judges each push (not where a stopping policy made none);
    it must not change ``eos``.
    """
    policy = get_policy(policy)
    if policy.task and task is None:
        raise ConfigError(f"policy {policy.name!r} plans for a task: run_episode needs task=")
    kinds = (policy.answer,) + tuple(a for a in answers if a != policy.answer)
    eos = eos or EOS(seed=seed)
    obs = env.observe()
    eos.observe(obs.rgb, obs.depth, obs.K)
    labels = {a: [_answer(eos, dataclasses.replace(policy, answer=a))] for a in kinds}
    gt, made, seconds, rgbs, beliefs = [obs.label.astype(np.int32)], [], [], [obs.rgb], [eos.belief]
    tasks = [task(obs)] if task is not None else []
    buckets: set[tuple[int, ...]] = set()
    for t in range(steps if pushes is None else len(pushes)):
        t0 = time.perf_counter()
        eos.last_plan = None
        push = _choose(eos, policy, step_keys(seed, t), tasks[-1] if tasks else None) if pushes is None else pushes[t]
        t_plan = time.perf_counter() - t0
        if policy.stops and pushes is None and eos.last_plan is not None and not eos.last_plan.worth_pushing:
            push, obs = None, env.observe()  # stopped: nothing pushed, nothing to update
            seconds.append(t_plan)
        else:
            obs = env.push(push) if push is not None else env.observe()
            t1 = time.perf_counter()
            eos.update(push, obs.rgb, obs.depth)
            seconds.append(t_plan + time.perf_counter() - t1)
            if on_step is not None:
                on_step(t, eos, obs)
        made.append(push)
        for a in kinds:
            labels[a].append(_answer(eos, dataclasses.replace(policy, answer=a)))
        gt.append(obs.label.astype(np.int32))
        if task is not None:
            tasks.append(task(obs))
        rgbs.append(obs.rgb)
        beliefs.append(eos.belief)
        if eos.last_plan is not None:
            buckets.add(eos.last_plan.buckets)
    name = {policy.answer: policy.name}
    buckets |= {tuple(b.capacity) for b in beliefs}
    episodes = {a: Episode(name.get(a, f"{policy.name}+{a}"), tuple(labels[a]), tuple(gt), tuple(made),
                           tuple(seconds), tuple(rgbs), tuple(beliefs), frozenset(buckets), tuple(tasks))
                for a in kinds}
    return episodes if answers else episodes[policy.answer]


__all__ = ["EMBODIED_UNCOS", "EOS", "Policy", "POLICIES", "get_policy", "Episode", "run_episode", "update",
           "update_context", "default_chain"]
