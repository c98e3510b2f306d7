"""Greedy push selection (paper): simulate every candidate push in every likely world, render the depth, and pick

    a* = argmax_a (1/|W|) Σ_w mean_pixels |D_{w,a} − mean_w D_{w,a}|,

the push whose predicted outcomes differ most across the worlds. Pushes predicted to move something (by more than
``min_motion``) in every world rank first, since a push that moves nothing tells nothing (DESIGN.md).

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
from scipy.spatial import ConvexHull

from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError, EmptySceneError, InputError
from eos_pomdp.models.reconstruction import (ObjectModel, Observation, ReconstructionConfig, reconstruct_object,
                                             support_floor)
from eos_pomdp.models.scene import BatchedScene, SimConfig
from eos_pomdp.models.simulate import PushBatch, PushSimulator, WorldState
from eos_pomdp.planner.candidates import CandidateConfig, Candidates, sample_candidates
from eos_pomdp.push import Push

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """``worlds``: top-K worlds simulated (8: on ``bench embodied --scenes 40 --methods eos``, 8 worlds against 16
    gave ΔF_n +8.4 against +8.4 on seed 0 and +6.1 against +4.5 on seed 500, and 4.5 s per step against 7.6 s);
    ``actions``: candidate pushes (8: closed loop on five seeds, 198 scenes, eos ΔF_n paired against 32 candidates
    +0.8 ± 0.8, against 16 +0.6 and against 4 +0.8; 1 candidate — a random push on the target region — lost
    3.1 ± 1.8 on two seeds, and 64 lost on two seeds of an earlier version: the depth objective informs, but more
    candidates do not help it — likely, not examined push by push, because among many its largest value is more
    often a discrepancy the real scene does not bear out);
    ``width``×``height``: render resolution (pixels); ``min_motion``: displacement (m) that counts as moving an
    object; ``engine``: physics engine name (``None``: by hardware); ``parts_multiple``: the per-world part
    capacity is rounded up to this multiple (fewer distinct compilations); ``sim``/``candidates``/
    ``reconstruction``: the stages' configs."""

    worlds: int = 8
    actions: int = 8
    width: int = 80
    height: int = 60
    min_motion: float = 0.005
    interaction_gap: float | None = 0.05
    engine: str | None = None
    parts_multiple: int = 8
    sim: SimConfig = SimConfig()
    candidates: CandidateConfig = CandidateConfig()
    reconstruction: ReconstructionConfig = ReconstructionConfig()

    def __post_init__(self):
        if self.worlds < 1 or self.actions < 1 or self.width < 8 or self.height < 8 or self.parts_multiple < 1:
            raise ConfigError("PlannerConfig needs worlds, actions, parts_multiple >= 1 and an image >= 8×8")
        if self.candidates.pusher_radius != self.sim.pusher_radius:
            raise ConfigError("CandidateConfig.pusher_radius and SimConfig.pusher_radius must be equal")
        if self.candidates.longest > self.sim.max_distance + 1e-9:
            raise ConfigError(f"candidate pushes reach {self.candidates.longest:.3f} m, over "
                              f"SimConfig.max_distance={self.sim.max_distance}")


@dataclasses.dataclass(frozen=True)
class PlanTimings:
    """Seconds spent: reconstructing objects, building the scene and engine, sampling candidates, the physics of
    every (world, push) pair, rendering them and scoring, and in total."""

    reconstruct: float
    build: float
    sample: float
    physics: float
    render: float
    total: float


@dataclasses.dataclass(frozen=True)
class PlanResult:
    """The chosen push and its diagnostics.

    ``push``: table frame; ``push_camera``: camera frame (``None`` without a camera transform). ``index``: the chosen
    candidate. ``candidates``: the K candidates; ``objective`` (K,) mean absolute depth discrepancy (m), ``None`` for
    :func:`random_push`; ``moves_all`` (K,) bool, predicted to move an object in every world. ``worlds`` (W, n) bool
    membership over ``objects`` (n,), indices of the simulated objects (into the belief's objects, or the caller's
    list); ``region``: the target region (-1 if none). ``depth`` (W, K, H, W) float32 predicted depth, or ``None``.
    ``simulated_rows``: physics rollouts run (fewer than W·K when rows share a simulation). ``unstable`` (K,) bool:
    the push's simulation went unstable in some world (never chosen while another is stable), ``None`` for
    :func:`random_push`.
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


@jax.jit
def depth_discrepancy(depth: jax.Array) -> jax.Array:
    """(K,) the objective of each push from depth (W, K, H, W): mean over pixels and worlds of |D − mean_w D|."""
    return jnp.mean(jnp.abs(depth - depth.mean(axis=0, keepdims=True)), axis=(0, 2, 3))


def interaction_sets(objects: list[ObjectModel], cand: Candidates, active: np.ndarray, push_of_row: np.ndarray,
                     reach: float, gap: float) -> np.ndarray:
    """(B, n) bool: per row, the active objects a push may move — those within ``reach`` of the pusher's path and,
    transitively, those within ``gap`` of one of them (footprints in the table plane). Distances are lower bounds
    (max over a convex footprint's edge lines), so the sets err on the large side."""
    eq = [ConvexHull(o.vertices_table[:, :2]).equations for o in objects]
    verts = [o.vertices_table[:, :2] for o in objects]
    s = np.linspace(0.0, 1.0, 9)
    path = cand.start[:, None, :2] + (cand.distance[:, None] * s)[..., None] * cand.direction[:, None, :2]  # (K, 9, 2)
    seed = np.stack([(path @ e[:, :2].T + e[:, 2]).max(-1).min(-1) < reach for e in eq], axis=1)  # (K, n)
    lower = np.array([[(vi @ e[:, :2].T + e[:, 2]).max(-1).min() for e in eq] for vi in verts])  # (n, n)
    near = np.minimum(lower, lower.T) < gap
    rel = active & seed[push_of_row]
    while True:
        grown = active & (rel | (rel.astype(np.int32) @ near.astype(np.int32) > 0))
        if (grown == rel).all():
            return rel
        rel = grown


def plan_on_models(key: jax.Array, objects: list[ObjectModel], worlds: np.ndarray, targets: np.ndarray,
                   obstacles: np.ndarray, camera_from_table: np.ndarray, K: Intrinsics,
                   config: PlannerConfig = PlannerConfig(), *, candidates: Candidates | None = None,
                   keep_depth: bool = False) -> PlanResult:
    """Plan on plain arrays.

    ``objects``: n reconstructed objects; ``worlds``: (W, n) bool membership; ``targets``: indices of the objects
    candidates may push; ``obstacles``: (P, 3) observed points (table frame) the stick must avoid;
    ``camera_from_table`` (4×4) and ``K`` (full-resolution intrinsics; rendering uses ``config.width``×``height``).
    ``candidates``: pushes to evaluate instead of sampled ones; ``keep_depth``: return the predicted depth too.
    """
    t0 = time.perf_counter()
    worlds = np.asarray(worlds, bool)
    if worlds.ndim != 2 or worlds.shape[1] != len(objects):
        raise InputError(f"worlds must be (W, {len(objects)}) bool, got {worlds.shape}")
    scene = BatchedScene(objects, worlds, config.sim)
    V = config.reconstruction.max_vertices
    owner = np.asarray(scene.part_object)
    most = max(int(scene.worlds[w][owner].sum()) for w in range(len(worlds)))
    M = int(np.ceil(most / config.parts_multiple) * config.parts_multiple)
    sim = PushSimulator(scene, camera_from_table, K.scaled(config.width, config.height), engine=config.engine,
                        max_parts_per_world=M, max_planes=2 * V - 4, max_vertices=max(V, 8))
    t1 = time.perf_counter()
    if candidates is None:
        candidates = sample_candidates(key, objects, targets, obstacles, config.actions, config.candidates)
    cand = candidates
    t2 = time.perf_counter()
    Wn, Kn = len(worlds), len(cand)
    rows_world = np.repeat(np.arange(Wn), Kn)
    rows_push = np.tile(np.arange(Kn), Wn)
    batch = PushBatch(cand.start[rows_push], cand.direction[rows_push], cand.distance[rows_push],
                      cand.height[rows_push])
    full = scene.worlds[rows_world]
    state0 = sim.initial_state(full)
    if config.interaction_gap is None:
        state, simulated = sim.advance(state0, batch), len(rows_push)
    else:
        state, simulated = _advance_shared(sim, state0, batch, cand, rows_push, objects, config)
    t3 = time.perf_counter()
    # A row whose physics went unstable (the engines return NaN) predicts nothing: it is rendered at rest, and a
    # push unstable in any world is not chosen while a stable one exists.
    unstable_row = ~np.isfinite(state.qpos).all(axis=1)
    if unstable_row.any():
        state = WorldState(np.where(unstable_row[:, None], state0.qpos, state.qpos),
                           np.where(unstable_row[:, None], state0.qvel, state.qvel), state.active)
    unstable = unstable_row.reshape(Wn, Kn).any(axis=0)
    if unstable.any():
        log.info("plan: %d of %d candidate pushes went unstable in some world and are set aside", unstable.sum(), Kn)
    depth = sim.render(state).reshape(Wn, Kn, config.height, config.width)
    objective = np.asarray(depth_discrepancy(depth))
    shift = np.linalg.norm(scene.object_poses(state.qpos)[..., :3] - scene.object_poses(state0.qpos)[..., :3], axis=-1)
    moved = (np.where(full, shift, 0.0).max(axis=1) > config.min_motion).reshape(Wn, Kn)
    moves_all = moved.all(axis=0)  # an unstable push, rendered at rest in its unstable world, never moves all
    # lexicographic: stable first, then moving in every world, then the objective (objective << 1 m)
    index = int(np.argmax(objective + moves_all - 2.0 * unstable))
    t4 = time.perf_counter()
    sim.engine.close()
    timings = PlanTimings(0.0, t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0)
    return PlanResult(cand.as_push(index), None, index, cand, objective, moves_all, worlds,
                      np.arange(len(objects)), -1, timings, np.asarray(depth) if keep_depth else None, simulated,
                      unstable)


def _advance_shared(sim: PushSimulator, state0: WorldState, batch: PushBatch, cand: Candidates,
                    rows_push: np.ndarray, objects: list[ObjectModel], config: PlannerConfig) -> tuple[WorldState, int]:
    """:meth:`PushSimulator.advance` of every row, simulating once per distinct (push, interaction set) and
    leaving the objects outside a row's set at rest; also returns the number of rollouts run."""
    full = np.asarray(state0.active, bool)
    reach = config.sim.pusher_radius + config.candidates.clearance
    rel = interaction_sets(objects, cand, full, rows_push, reach, config.interaction_gap)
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


def _reconstruct_on_supports(points: list[np.ndarray], worlds: np.ndarray, obs: Observation | None,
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


def _belief_inputs(belief, config: PlannerConfig, depth: np.ndarray | None):
    """Objects, worlds, targets and obstacles of a belief, reconstructed (host side)."""
    from eos_pomdp import belief as B

    region, _ = B.most_uncertain_region(belief)
    region = int(region)
    top = B.top_k_worlds(belief, config.worlds)
    valid = np.asarray(top.valid)
    active = np.asarray(top.active)[valid]
    if len(active) == 0 or not active.any():
        raise EmptySceneError("the belief has no world with an object")
    used = np.flatnonzero(active.any(axis=0))
    if region >= 0:
        targets_b = sorted({o for h in belief.region_hypotheses(region) for o in h})
    else:
        targets_b = used.tolist()
    points, pvalid = np.asarray(belief.points, np.float64), np.asarray(belief.point_valid)
    obs = None
    if depth is not None:
        obs = Observation(np.asarray(depth, np.float32), belief.camera(), belief.camera_from_table)
    objects = _reconstruct_on_supports([points[o][pvalid[o]] for o in used], active[:, used], obs,
                                       config.reconstruction)
    local = {int(o): i for i, o in enumerate(used)}
    targets = np.array([local[o] for o in targets_b if o in local], np.int64)
    obstacles = points[np.asarray(belief.object_valid)][pvalid[np.asarray(belief.object_valid)]]
    return objects, active[:, used], targets, obstacles, used, region


def plan(belief, key: jax.Array, config: PlannerConfig = PlannerConfig(), *, depth: np.ndarray | None = None,
         candidates: Candidates | None = None, keep_depth: bool = False) -> PlanResult:
    """The push that best tells the belief's likely worlds apart (paper's greedy selection).

    ``belief``: a :class:`~eos_pomdp.belief.FactoredBelief`; ``key``: a ``jax.random`` key; ``depth``: the
    observed depth image (H×W metres, the belief's camera; default the frame the belief carries) so that
    reconstruction removes completions in seen free space; ``candidates``/``keep_depth`` as in
    :func:`plan_on_models`. Raises :class:`EmptySceneError` when nothing can be pushed.
    """
    t0 = time.perf_counter()
    if depth is None and belief.depth is not None:
        depth = np.asarray(belief.depth)
    objects, worlds, targets, obstacles, used, region = _belief_inputs(belief, config, depth)
    t1 = time.perf_counter()
    res = plan_on_models(key, objects, worlds, targets, obstacles, belief.camera_from_table, belief.camera(), config,
                         candidates=candidates, keep_depth=keep_depth)
    t = res.timings
    timings = dataclasses.replace(t, reconstruct=t1 - t0, total=time.perf_counter() - t0)
    return dataclasses.replace(res, push_camera=res.push.transformed(belief.camera_from_table, "camera"),
                               objects=used, region=region, timings=timings)


def random_push(belief, key: jax.Array, config: PlannerConfig = PlannerConfig()) -> PlanResult:
    """Baseline: one feasible candidate push on a random object the belief holds (any hypothesis of any region, or
    a confident object), drawn at random, not simulated: neither EOS's choice of region nor its choice of push.
    ``region`` is -1 (none targeted)."""
    t0 = time.perf_counter()
    objects, worlds, _, obstacles, used, _ = _belief_inputs(belief, config, None)
    t1 = time.perf_counter()
    cand = sample_candidates(key, objects, np.arange(len(objects)), obstacles, 1, config.candidates)
    t2 = time.perf_counter()
    push = cand.as_push(0)
    return PlanResult(push, push.transformed(belief.camera_from_table, "camera"), 0, cand, None, None, worlds, used,
                      -1, PlanTimings(t1 - t0, 0.0, t2 - t1, 0.0, 0.0, t2 - t0))


__all__ = ["PlanResult", "PlanTimings", "PlannerConfig", "depth_discrepancy", "interaction_sets", "plan",
           "plan_on_models", "random_push"]
