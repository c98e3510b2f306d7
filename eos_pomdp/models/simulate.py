"""One simulated push as a pure function: (batched world state, pushes) -> (world state, rendered depth).

A batch row is one (world, push) pair. :class:`WorldState` holds its physics state and which world it is;
:class:`PushBatch` holds one push per row. :meth:`PushSimulator.step` runs the engine over the pusher's path,
re-parks the objects that are not in a row's world (parked objects fall freely while a push runs), and renders
every row's depth from the observing camera. A lookahead over several pushes composes ``step``.

The rendering's ``jax.vmap`` over rows is here, in :data:`_render_batch`; the physics' own batching is in the engine.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np

from eos_pomdp.belief.config import bucket
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import CapacityError, InputError
from eos_pomdp.models.engines import PhysicsEngine, make_engine
from eos_pomdp.models.render import PartGeometry, camera_arrays, render_depth, table_depth, tile_size
from eos_pomdp.models.scene import BatchedScene

#: Rows rendered per compiled call: a batch of any size is cut into chunks of this many (the last one padded).
RENDER_ROWS = 16
#: The smallest bucket of the renderer's object slots and parts (gathered from, not rendered: padding is cheap).
CHEAP_SLOTS = 32

@functools.partial(jax.jit, static_argnames=("width", "height", "tile"))
def _render_batch(poses, parts, geometry, camera_from_table, intrinsics, background, *, width, height, tile):
    """:func:`render_depth` over rows: ``poses`` (B, N, 7) and ``parts`` (B, M) batched, the rest shared."""
    one = functools.partial(render_depth, width=width, height=height, tile=tile)
    return jax.vmap(one, in_axes=(0, 0, None, None, None, None))(poses, parts, geometry, camera_from_table,
                                                                   intrinsics, background)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WorldState:
    """B rows of (world, push) state. ``qpos`` (B, nq), ``qvel`` (B, nv): physics state (table frame, SI);
    ``active`` (B, N) bool: the objects present in each row's world (the others are parked)."""

    qpos: jax.Array
    qvel: jax.Array
    active: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PushBatch:
    """B pushes in the table frame: ``start`` (B, 3) tip start, ``direction`` (B, 3) unit, parallel to the table;
    ``distance`` (B,) metres travelled; ``height`` (B,) tip height above the table (metres)."""

    start: np.ndarray
    direction: np.ndarray
    distance: np.ndarray
    height: np.ndarray


class PushSimulator:
    """Static things of the simulation: the scene, the engine, the render geometry and the camera.

    ``camera_from_table`` (4×4) and ``K`` (the low-resolution intrinsics, e.g. ``Intrinsics.scaled(80, 60)``)
    describe the observing camera. ``max_parts_per_world``: render capacity M (parts drawn per row; default the
    most any world has). ``max_planes``/``max_vertices``: per-part capacities (default: the reconstruction's).
    The renderer sees the objects and the parts padded to power-of-two buckets of at least :data:`CHEAP_SLOTS`
    (padding them costs next to nothing), the parts per world (what rendering costs) to powers of two of at least
    ``smallest``, a bucketed tile (:func:`~eos_pomdp.models.render.tile_size`) and the rows in chunks of
    :data:`RENDER_ROWS`, so that one compiled renderer serves every scene of a bucket whatever its numbers of
    worlds, pushes and objects.
    """

    def __init__(self, scene: BatchedScene, camera_from_table: np.ndarray, K: Intrinsics, *,
                 engine: str | PhysicsEngine | None = None, max_parts_per_world: int | None = None,
                 max_planes: int = 28, max_vertices: int = 16, tile: int | None = None, smallest: int = 16):
        self.scene = scene
        self.engine = engine if hasattr(engine, "rollout") else make_engine(engine, scene)
        self.K = K
        self.camera_from_table = np.asarray(camera_from_table, np.float64)
        self.geometry = PartGeometry.from_parts(scene.part_planes, scene.part_vertices, scene.part_object,
                                                max_planes=max_planes, max_vertices=max_vertices,
                                                max_parts=bucket(len(scene.part_object), CHEAP_SLOTS))
        self._owner = np.asarray(scene.part_object)
        most = int(scene.worlds[:, self._owner].sum(axis=1).max())
        self.max_parts_per_world = bucket(most if max_parts_per_world is None else max_parts_per_world, smallest)
        rest = [scene.part_vertices[i] + scene.objects[o].position for i, o in enumerate(scene.part_object)]
        self.tile = tile or tile_size(rest, self.camera_from_table, K)
        self._object_slots = bucket(scene.n_objects, CHEAP_SLOTS)
        self._background = jax.device_put(table_depth(self.camera_from_table, K))
        self._camera = jax.device_put(self.camera_from_table.astype(np.float32))
        self._intrinsics = jax.device_put(camera_arrays(K))

    @property
    def buckets(self) -> tuple[int, int, int, int]:
        """The renderer's shape buckets (object slots, parts, parts per world, tile): what its compilation
        depends on besides the render size."""
        return self._object_slots, int(self.geometry.planes.shape[0]), self.max_parts_per_world, self.tile

    def initial_state(self, active: np.ndarray) -> WorldState:
        """Rows at rest: the objects ``active`` (B, N) bool of each row at their reconstructed poses, others parked
        (``scene.worlds[w]`` is world w's row)."""
        active = np.asarray(active, bool)
        if active.ndim != 2 or active.shape[1] != self.scene.n_objects:
            raise InputError(f"active must be (B, {self.scene.n_objects}) bool, got {active.shape}")
        qpos = self.scene.world_qpos(active)
        return WorldState(qpos, np.zeros((len(active), self.scene.mj_model.nv)), active)

    def step(self, state: WorldState, push: PushBatch) -> tuple[WorldState, np.ndarray]:
        """Simulate one push per row; returns the new state and the depth images (B, H, W) float32 metres."""
        state = self.advance(state, push)
        return state, self.render(state)

    def advance(self, state: WorldState, push: PushBatch) -> WorldState:
        """The physics half of :meth:`step`: the state after one push per row (objects outside a row's world
        re-parked)."""
        sc = self.scene
        path = sc.pusher_path(push.start, push.direction, push.distance, push.height)
        qpos, qvel = self.engine.rollout(state.qpos, state.qvel, path)
        qpos, qvel = np.asarray(qpos, np.float64), np.asarray(qvel, np.float64)
        active = np.asarray(state.active, bool)
        parked = sc.world_qpos(active)
        idx = sc.object_qpos[:, None] + np.arange(7)
        qpos[:, idx] = np.where(active[..., None], qpos[:, idx], parked[:, idx])
        vidx = sc.object_qvel[:, None] + np.arange(6)
        qvel[:, vidx] = np.where(active[..., None], qvel[:, vidx], 0.0)
        return WorldState(qpos, qvel, active)

    def render(self, state: WorldState) -> np.ndarray:
        """(B, H, W) float32 depth of every row from the observing camera (0 = nothing, not even the table),
        rendered :data:`RENDER_ROWS` rows at a time (the last chunk padded with empty rows)."""
        poses = self.scene.object_poses(np.asarray(state.qpos))
        B = len(poses)
        pad = -B % RENDER_ROWS
        poses = np.concatenate([poses, np.zeros((B, self._object_slots - poses.shape[1], 7))], axis=1)
        poses = np.concatenate([poses, np.zeros((pad, *poses.shape[1:]))])
        poses[..., 3] += poses[..., 3:].sum(-1) == 0  # padding slots and rows: identity quaternions
        parts = np.concatenate([self.row_parts(np.asarray(state.active, bool)),
                                np.full((pad, self.max_parts_per_world), -1, np.int32)])
        chunks = [_render_batch(*jax.device_put((poses[i:i + RENDER_ROWS].astype(np.float32),
                                                 parts[i:i + RENDER_ROWS])),
                                self.geometry, self._camera, self._intrinsics, self._background,
                                width=self.K.width, height=self.K.height, tile=self.tile)
                  for i in range(0, B + pad, RENDER_ROWS)]
        depth = np.concatenate([np.asarray(c) for c in chunks] or [np.zeros((0, self.K.height * self.K.width))])
        return depth[:B].reshape(B, self.K.height, self.K.width)

    def row_parts(self, active: np.ndarray) -> np.ndarray:
        """(B, M) int32 indices of the parts of each row's active objects, ``-1``-padded (raises
        :class:`CapacityError` over ``max_parts_per_world``)."""
        has = active[:, self._owner]  # (B, P)
        M = self.max_parts_per_world
        if has.sum(axis=1).max(initial=0) > M:
            raise CapacityError(f"a row has {has.sum(axis=1).max()} convex parts, over max_parts_per_world={M}")
        order = np.argsort(~has, axis=1, kind="stable")[:, :M]  # present parts first, in index order
        picked = np.take_along_axis(has, order, axis=1)
        out = np.where(picked, order, -1).astype(np.int32)
        return np.pad(out, ((0, 0), (0, M - out.shape[1])), constant_values=-1)


__all__ = ["CHEAP_SLOTS", "RENDER_ROWS", "PushBatch", "PushSimulator", "WorldState"]
