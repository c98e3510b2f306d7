"""The world-model API: simulate these pushes in these worlds, and return the predicted depth and motion.

One place runs the world models for both their users: the planner (:func:`eos_pomdp.planner.plan`, every candidate
push in every likely world) and the observation model of the update after a push (:func:`predict_push`, the push
that was executed). Two levels:

- :class:`WorldModel` / :func:`simulate` on plain arrays: reconstructed objects, a (W, n) world membership matrix
  and K pushes → one batched physics run of every (world, push) row, rendered from the camera at
  ``config.width``×``config.height`` (:class:`Rollout`: depth, each object's displacement, which rows went
  unstable).
- :func:`belief_worlds` and :func:`predict_push` on a :class:`~eos_pomdp.belief.FactoredBelief`: its top
  ``config.worlds`` worlds (confident objects plus one hypothesis per region), each object reconstructed from its
  points (support-aware), and the executed push simulated in them; :func:`hypothesis_log_likelihoods` turns
  per-world likelihoods of the observed depth into the per-hypothesis table that :func:`eos_pomdp.belief.reweight`
  takes (:func:`hypothesis_table`, traceable, is the same rule for the planner's imagined updates).

A lookahead composes pushes: :meth:`WorldModel.rollout` with ``keep_state`` returns every row's state after its
push, and :meth:`WorldModel.advance` runs one more push from chosen rows of it.

Frames: table frame (z up, metres).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from eos_pomdp import belief as B
from eos_pomdp.belief.config import bucket
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError, EmptySceneError, InputError
from eos_pomdp.models.reconstruction import (DepthView, ObjectModel, ReconstructionConfig, reconstruct_object,
                                             support_floor)
from eos_pomdp.models.scene import BatchedScene, PhysicsConfig
from eos_pomdp.models.simulate import PushBatch, PushSimulator, WorldState
from eos_pomdp.push import Push


@dataclasses.dataclass(frozen=True)
class RolloutConfig:
    """The world models' options.

    ``worlds``: top-K worlds of a belief simulated (8: on ``bench embodied --scenes 40 --methods eos``, 8 worlds
    against 16 gave ΔF_n +8.4 against +8.4 on seed 0 and +6.1 against +4.5 on seed 500, and 4.5 s per step against
    7.6 s); ``width``×``height``: render resolution (pixels); ``engine``: physics engine name (``native``,
    ``mjx``, ``mjx-warp``, ``auto``; ``None``: by hardware); ``smallest_bucket``: the renderer's parts per world
    are padded to powers of two from this one, so that scenes share a few compilations; ``interaction_gap``:
    objects within this gap (m) of an object a push may move may move too, and rows that differ only in objects out
    of reach share one simulation (``None``: every row simulated); ``contact_margin``: an object within the
    pusher's radius plus this (m) of its path may be moved; ``physics``/``reconstruction``: the physics and
    reconstruction configs."""

    worlds: int = 8
    width: int = 80
    height: int = 60
    engine: str | None = None
    smallest_bucket: int = 16
    interaction_gap: float | None = 0.05
    contact_margin: float = 0.005
    physics: PhysicsConfig = PhysicsConfig()
    reconstruction: ReconstructionConfig = ReconstructionConfig()

    def __post_init__(self):
        if self.worlds < 1 or self.width < 8 or self.height < 8 or self.smallest_bucket < 1:
            raise ConfigError("RolloutConfig needs worlds, smallest_bucket >= 1 and an image >= 8×8")
        if self.contact_margin < 0:
            raise ConfigError(f"RolloutConfig.contact_margin must be >= 0, got {self.contact_margin}")


@dataclasses.dataclass(frozen=True)
class Rollout:
    """The predicted outcome of K pushes in W worlds of n objects.

    ``depth`` (W, K, h, w) float32 metres, rendered after each push (0 = nothing); ``motion`` (W, K, n) metres,
    each object's displacement (0 for objects not in the world); ``transforms`` (W, K, n, 4, 4) each object's rigid
    motion by the push (table frame, its pose after ∘ its pose before⁻¹; identity for objects not in the world);
    ``unstable`` (W, K) bool: the row's physics went
    unstable (it is rendered at rest and moves nothing); ``simulated_rows``: physics rollouts run (fewer than W·K
    when rows share a simulation); ``build``/``physics``/``render``: seconds spent building the scene and engine,
    in the physics and rendering; ``buckets``: the renderer's shape buckets
    (:attr:`~eos_pomdp.models.simulate.PushSimulator.buckets`); ``state``: the W·K rows' physics state after the
    push (row w·K + k: world w, push k; an unstable row at rest), or ``None`` unless asked for."""

    depth: np.ndarray
    motion: np.ndarray
    unstable: np.ndarray
    simulated_rows: int
    build: float
    physics: float
    render: float
    buckets: tuple[int, ...] = ()
    transforms: np.ndarray | None = None
    state: WorldState | None = None


def pose_matrices(poses: np.ndarray) -> np.ndarray:
    """(…, 4, 4) float64 rigid transforms of poses (…, 7): position (m) and unit quaternion (w, x, y, z)."""
    poses = np.asarray(poses, np.float64)
    T = np.zeros(poses.shape[:-1] + (4, 4))
    q = poses[..., 3:].reshape(-1, 4)
    T[..., :3, :3] = Rotation.from_quat(q, scalar_first=True).as_matrix().reshape(poses.shape[:-1] + (3, 3))
    T[..., :3, 3] = poses[..., :3]
    T[..., 3, 3] = 1.0
    return T


def interaction_sets(objects: list[ObjectModel], pushes: PushBatch, active: np.ndarray, push_of_row: np.ndarray,
                     reach: float, gap: float) -> np.ndarray:
    """(B, n) bool: per row, the active objects a push may move — those within ``reach`` of the pusher's path and,
    transitively, those within ``gap`` of one of them (footprints in the table plane). Distances are lower bounds
    (max over a convex footprint's edge lines), so the sets err on the large side."""
    eq = [ConvexHull(o.vertices_table[:, :2]).equations for o in objects]
    verts = [o.vertices_table[:, :2] for o in objects]
    s = np.linspace(0.0, 1.0, 9)
    path = (pushes.start[:, None, :2]
            + (pushes.distance[:, None] * s)[..., None] * pushes.direction[:, None, :2])  # (K, 9, 2)
    seed = np.stack([(path @ e[:, :2].T + e[:, 2]).max(-1).min(-1) < reach for e in eq], axis=1)  # (K, n)
    lower = np.array([[(vi @ e[:, :2].T + e[:, 2]).max(-1).min() for e in eq] for vi in verts])  # (n, n)
    near = np.minimum(lower, lower.T) < gap
    rel = active & seed[push_of_row]
    while True:
        grown = active & (rel | (rel.astype(np.int32) @ near.astype(np.int32) > 0))
        if (grown == rel).all():
            return rel
        rel = grown


class WorldModel:
    """The static things of a batched simulation of W worlds: the scene of the n reconstructed ``objects`` with its
    (W, n) bool ``worlds`` membership, the physics engine, and the observing camera ``camera_from_table`` (4×4)
    with full-resolution intrinsics ``K`` (rendering at ``config.width``×``config.height``). :meth:`rollout` runs
    pushes in it; :meth:`close` (or a ``with`` block) releases the engine."""

    def __init__(self, objects: list[ObjectModel], worlds: np.ndarray, camera_from_table: np.ndarray,
                 K: Intrinsics, config: RolloutConfig = RolloutConfig()):
        t0 = time.perf_counter()
        worlds = np.asarray(worlds, bool)
        if worlds.ndim != 2 or worlds.shape[1] != len(objects):
            raise InputError(f"worlds must be (W, {len(objects)}) bool, got {worlds.shape}")
        self.objects, self.worlds, self.config = objects, worlds, config
        scene = BatchedScene(objects, worlds, config.physics)
        V = config.reconstruction.max_vertices
        self.sim = PushSimulator(scene, camera_from_table, K.scaled(config.width, config.height),
                                 engine=config.engine, max_planes=2 * V - 4, max_vertices=max(V, 8),
                                 smallest=config.smallest_bucket)
        self.build_seconds = time.perf_counter() - t0

    def rollout(self, pushes: PushBatch, *, keep_state: bool = False) -> Rollout:
        """Every push of ``pushes`` (K of them, table frame) in every world, one batched physics run, rendered;
        ``keep_state``: also return the rows' states (:attr:`Rollout.state`), for :meth:`advance`."""
        t1 = time.perf_counter()
        sim, config = self.sim, self.config
        Wn, Kn = len(self.worlds), len(pushes.distance)
        rows_world = np.repeat(np.arange(Wn), Kn)
        rows_push = np.tile(np.arange(Kn), Wn)
        batch = PushBatch(pushes.start[rows_push], pushes.direction[rows_push], pushes.distance[rows_push],
                          pushes.height[rows_push])
        state0 = sim.initial_state(sim.scene.worlds[rows_world])
        if config.interaction_gap is None:
            state, simulated = sim.advance(state0, batch), len(rows_push)
        else:
            state, simulated = _advance_shared(sim, state0, batch, pushes, rows_push, self.objects, config)
        return self._finish(state0, state, (Wn, Kn), simulated, t1, keep_state)

    def advance(self, state: WorldState, pushes: PushBatch, *, keep_state: bool = False) -> Rollout:
        """One more push per row: row i of ``state`` (B rows, each in its own world and state, e.g. rows of
        :attr:`Rollout.state`) pushed by push i of ``pushes`` (B of them, table frame); one batched physics run,
        every row simulated (rows off rest share nothing), rendered. A :class:`Rollout` of B rows × 1 push, its
        ``motion`` measured from ``state``."""
        t1 = time.perf_counter()
        if len(pushes.distance) != len(state.qpos):
            raise InputError(f"advance takes one push per row: {len(state.qpos)} rows, {len(pushes.distance)} pushes")
        return self._finish(state, self.sim.advance(state, pushes), (len(state.qpos), 1), len(state.qpos), t1,
                            keep_state)

    def positions(self, state: WorldState) -> np.ndarray:
        """(B, n, 3) every object's position (table frame, m) in each row of ``state`` (a parked object's is its
        parking place)."""
        return np.asarray(self.sim.scene.object_poses(np.asarray(state.qpos))[..., :3])

    def _finish(self, state0: WorldState, state: WorldState, shape: tuple[int, int], simulated: int, t1: float,
                keep_state: bool) -> Rollout:
        """The :class:`Rollout` of rows pushed from ``state0`` to ``state``, ``shape`` = (worlds, pushes)."""
        sim, scene, config = self.sim, self.sim.scene, self.config
        t2 = time.perf_counter()
        # A row whose physics went unstable (the engines return NaN) predicts nothing: it is rendered at rest.
        unstable = ~np.isfinite(state.qpos).all(axis=1)
        if unstable.any():
            state = WorldState(np.where(unstable[:, None], state0.qpos, state.qpos),
                               np.where(unstable[:, None], state0.qvel, state.qvel), state.active)
        depth = sim.render(state).reshape(*shape, config.height, config.width)
        after, before = scene.object_poses(np.asarray(state.qpos)), scene.object_poses(np.asarray(state0.qpos))
        full = np.asarray(state0.active, bool)
        shift = np.linalg.norm(after[..., :3] - before[..., :3], axis=-1)
        motion = np.where(full, shift, 0.0).reshape(*shape, len(self.objects))
        moved = pose_matrices(after) @ np.linalg.inv(pose_matrices(before))
        transforms = np.where(full[..., None, None], moved, np.eye(4)).reshape(*shape, len(self.objects), 4, 4)
        t3 = time.perf_counter()
        return Rollout(np.asarray(depth), motion, unstable.reshape(shape), simulated, self.build_seconds, t2 - t1,
                       t3 - t2, sim.buckets, transforms, state if keep_state else None)

    def close(self) -> None:
        self.sim.engine.close()

    def __enter__(self) -> WorldModel:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def simulate(objects: list[ObjectModel], worlds: np.ndarray, pushes: PushBatch, camera_from_table: np.ndarray,
             K: Intrinsics, config: RolloutConfig = RolloutConfig()) -> Rollout:
    """Every push of ``pushes`` (K of them, table frame) in every world of ``worlds`` ((W, n) bool membership over
    the n reconstructed ``objects``), one batched physics run, rendered from the camera ``camera_from_table``
    (4×4) with full-resolution intrinsics ``K`` at ``config.width``×``config.height``: :class:`WorldModel` built,
    run once and closed."""
    with WorldModel(objects, worlds, camera_from_table, K, config) as model:
        return model.rollout(pushes)


def _advance_shared(sim: PushSimulator, state0: WorldState, batch: PushBatch, pushes: PushBatch,
                    rows_push: np.ndarray, objects: list[ObjectModel], config: RolloutConfig) -> tuple[WorldState, int]:
    """:meth:`PushSimulator.advance` of every row, simulating once per distinct (push, interaction set) and
    leaving the objects outside a row's set at rest; also returns the number of rollouts run."""
    full = np.asarray(state0.active, bool)
    reach = config.physics.pusher_radius + config.contact_margin
    rel = interaction_sets(objects, pushes, full, rows_push, reach, config.interaction_gap)
    _, first, inverse = np.unique(np.concatenate([rows_push[:, None], rel], axis=1), axis=0, return_index=True,
                                  return_inverse=True)
    take = lambda a: a[first]  # noqa: E731
    sub = sim.advance(sim.initial_state(rel[first]), PushBatch(*(take(np.asarray(f)) for f in (
        batch.start, batch.direction, batch.distance, batch.height))))
    sc = sim.scene
    qpos, qvel = np.array(state0.qpos, np.float64), np.array(state0.qvel, np.float64)
    inverse = inverse.reshape(-1)
    for adr, width, src, dst in ((sc.object_qpos, 7, sub.qpos, qpos), (sc.object_qvel, 6, sub.qvel, qvel)):
        idx = adr[:, None] + np.arange(width)
        dst[:, idx] = np.where(rel[..., None], np.asarray(src)[inverse][:, idx], dst[:, idx])
    return WorldState(qpos, qvel, full), len(first)


@dataclasses.dataclass(frozen=True)
class BeliefWorlds:
    """A belief's top worlds with its objects reconstructed (R regions, O belief objects, n of them used).

    ``objects``: the n reconstructed objects, one per belief object some world holds; ``used`` (n,) their indices
    into the belief's objects; ``membership`` (W, n) bool; ``choice`` (W, R) int32 each world's hypothesis per
    region (-1: invalid region); ``active`` (W, O) bool; ``log_prob`` (W,) the worlds' log prior probabilities."""

    objects: list[ObjectModel]
    used: np.ndarray
    membership: np.ndarray
    choice: np.ndarray
    active: np.ndarray
    log_prob: np.ndarray


def _reconstruct_on_supports(points: list[np.ndarray], worlds: np.ndarray, obs: DepthView | None,
                             config: ReconstructionConfig) -> list[ObjectModel]:
    """Reconstruct each object, then again on the objects it shares a world with and lies on (the top box of a
    stack rests on the lower box instead of reaching through it to the table, which made the two overlap)."""
    plain = [reconstruct_object(p, obs, config) for p in points]
    together = (worlds.T.astype(np.int32) @ worlds.astype(np.int32)) > 0  # (n, n): in one world somewhere
    out = []
    for i, p in enumerate(points):
        below = [plain[j] for j in np.flatnonzero(together[i]) if j != i and plain[j].height < p[:, 2].max()]
        out.append(reconstruct_object(p, obs, config, supports=below)
                   if below and support_floor(p, below).any() else plain[i])
    return out


def belief_worlds(belief: B.FactoredBelief, config: RolloutConfig = RolloutConfig(),
                  depth: np.ndarray | None = None, *, top: B.World | None = None) -> BeliefWorlds:
    """The belief's top ``config.worlds`` worlds, every object they hold reconstructed from its points (host side).
    ``depth``: the observed depth image (H×W metres, the belief's camera) whose seen free space the reconstruction
    carves; ``None``: no carving. ``top``: those worlds when already computed (``top_k_worlds(belief,
    config.worlds)``, as the planner's inputs hold them). Raises :class:`EmptySceneError` when no world has an
    object."""
    top = B.top_k_worlds(belief, config.worlds) if top is None else top
    valid = np.asarray(top.valid)
    active = np.asarray(top.active)[valid]
    if len(active) == 0 or not active.any():
        raise EmptySceneError("the belief has no world with an object")
    used = np.flatnonzero(active.any(axis=0))
    points, pvalid = np.asarray(belief.points, np.float64), np.asarray(belief.point_valid)
    obs = None
    if depth is not None:
        obs = DepthView(np.asarray(depth, np.float32), belief.camera(), belief.camera_from_table)
    objects = _reconstruct_on_supports([points[o][pvalid[o]] for o in used], active[:, used], obs,
                                       config.reconstruction)
    return BeliefWorlds(objects, used, active[:, used], np.asarray(top.choice)[valid], active,
                        np.asarray(top.log_prob)[valid])


@dataclasses.dataclass(frozen=True)
class WorldPrediction:
    """The predicted outcome of one push in W worlds of a belief (R regions, O objects).

    ``choice`` (W, R) int32: each world's hypothesis per region (-1: invalid region); ``active`` (W, O) bool: its
    objects; ``log_prob`` (W,) the worlds' log prior probabilities; ``depth`` (W, h, w) float32 metres, the
    rendered depth after the push (0 = nothing); ``settled`` (W, h, w) the same worlds simulated without the push
    (what the models do on their own without the push); ``transforms`` (W, O, 4, 4) each object's rigid motion by
    the push (table frame; identity for objects not in the world; None where not simulated)."""

    choice: np.ndarray
    active: np.ndarray
    log_prob: np.ndarray
    depth: np.ndarray
    settled: np.ndarray
    transforms: np.ndarray | None = None

    def expected_observation(self, previous: np.ndarray, change: float) -> np.ndarray:
        """(W, h, w) the depth each world expects after the push: the previous observation ``previous`` (h×w
        metres, pooled to the render size) where the world predicts no change from its push (rendered depth moving
        less than ``change`` m against ``settled``), its rendered depth where it does. So only what the push
        changes is compared: the worlds' static reconstruction errors, and objects a hypothesis leaves out, were
        already judged when the hypotheses were weighed."""
        moved = np.abs(self.depth - self.settled) > change
        return np.where(moved, self.depth, np.asarray(previous, np.float32)[None])


def predict_push(belief: B.FactoredBelief, push: Push, config: RolloutConfig = RolloutConfig(), *,
                 depth: np.ndarray | None = None, worlds: BeliefWorlds | None = None) -> WorldPrediction:
    """Simulate ``push`` (frame ``"table"``) in the belief's top ``config.worlds`` worlds, and the same stick
    lowered without moving, and render each outcome at ``config.width``×``config.height``: the same world models
    as the planner's, so the prediction of a push equals the planner's prediction of the same candidate.
    ``depth``: the depth image the belief was built from (H×W metres; default the frame the belief carries), whose
    seen free space the reconstruction carves. ``worlds``: :func:`belief_worlds` of the same belief, config and
    depth when they are at hand (the planner's :attr:`~eos_pomdp.planner.PlanResult.belief_worlds`), so that they
    are not reconstructed again. Raises :class:`EmptySceneError` when no world has an object,
    :class:`InputError` when an object cannot be reconstructed."""
    if push.frame != "table":
        raise InputError(f"predict_push takes a table-frame push, got frame {push.frame!r}")
    if depth is None and belief.depth is not None:
        depth = np.asarray(belief.depth)
    if worlds is None:
        worlds = belief_worlds(belief, config, depth)
    start = np.array([push.start[0], push.start[1], 0.0])
    moved_and_still = PushBatch(np.stack([start, start]), np.stack([push.direction, push.direction]),
                                np.array([push.distance, 0.0]), np.full(2, push.height))
    out = simulate(worlds.objects, worlds.membership, moved_and_still, belief.camera_from_table, belief.camera(),
                   config)
    rendered = np.asarray(out.depth, np.float32)  # (W, 2, h, w)
    transforms = np.tile(np.eye(4), worlds.active.shape + (1, 1))
    transforms[:, worlds.used] = out.transforms[:, 0]
    return WorldPrediction(worlds.choice, worlds.active, worlds.log_prob, rendered[:, 0], rendered[:, 1], transforms)


def hypothesis_table(choice: jax.Array, world_valid: jax.Array, world_ll: jax.Array, hypotheses: int) -> jax.Array:
    """[R, Hmax] float32 log-likelihood of every hypothesis from the worlds' (W,) log-likelihoods ``world_ll``: the
    best valid world that contains it (a max-marginal over the other regions' choices). A hypothesis that no valid
    world holds gets its region's worst value (it was not among the likely, and is not rewarded for being unseen);
    a region whose valid worlds all chose the same hypothesis gets 0 everywhere (the observation does not tell its
    hypotheses apart). ``choice`` [W, R] int32 (-1: invalid region), ``world_valid`` [W] bool, ``hypotheses``
    (static) = Hmax. Traceable: the planner's imagined updates vmap it."""
    hit = (choice[:, :, None] == jnp.arange(hypotheses)) & world_valid[:, None, None]  # [W,R,Hmax]
    best = jnp.max(jnp.where(hit, jnp.asarray(world_ll, jnp.float32)[:, None, None], -jnp.inf), axis=0)
    seen = hit.any(axis=0)
    worst = jnp.min(jnp.where(seen, best, jnp.inf), axis=-1, keepdims=True)
    return jnp.where(seen.sum(-1, keepdims=True) >= 2, jnp.where(seen, best, worst), 0.0)


_hypothesis_table = jax.jit(hypothesis_table, static_argnames=("hypotheses",))


def hypothesis_log_likelihoods(belief: B.FactoredBelief, prediction: WorldPrediction,
                               world_log_likelihood: np.ndarray) -> np.ndarray:
    """[R, Hmax] float32 :func:`hypothesis_table` of the predicted worlds' (W,) log-likelihoods, the belief's
    valid regions only (compiled, the worlds padded to a power of two)."""
    W = len(world_log_likelihood)
    size = bucket(W, 8)
    choice = np.where(np.asarray(belief.region_valid)[None], np.asarray(prediction.choice, np.int32), -1)
    pad = ((0, size - W), (0, 0))
    table = _hypothesis_table(np.pad(choice, pad, constant_values=-1), np.arange(size) < W,
                              np.pad(np.asarray(world_log_likelihood, np.float32), (0, size - W)),
                              hypotheses=belief.capacity.hypotheses)
    return np.asarray(table, np.float32)


__all__ = ["BeliefWorlds", "Rollout", "RolloutConfig", "WorldPrediction", "belief_worlds", "hypothesis_log_likelihoods",
           "hypothesis_table", "WorldModel", "interaction_sets", "pose_matrices", "predict_push", "simulate"]
