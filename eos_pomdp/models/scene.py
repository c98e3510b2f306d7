"""One physics model for every hypothesised world: all distinct objects, a kinematic pusher and the table.

Every object of every world is a free body of one ``MjSpec``-built model. A world activates its own objects,
which start at their reconstructed poses, and parks every other one in free fall far from the table (each at its own
spot, so parked objects never touch anything during a push). The worlds therefore differ only in their initial
``qpos``: one compiled model serves all of them, on either engine. Objects that share no world (alternative
hypotheses of one region overlap in space) get a contact exclusion, which spares the engines their collision tests;
so do objects of one world whose reconstructions interpenetrate at rest (``PhysicsConfig.overlap``), found by one
forward pass per world on the compiled model, which is then compiled again with those exclusions.

The pusher is a mocap capsule, a vertical stick of radius ``pusher_radius`` whose tip is ``Push.height`` above the
table (MJX has capsule–mesh and capsule–box collisions, but no cylinder–box ones).

Collision shapes: ``"mesh"`` uses each convex part as a mesh; ``"box"`` uses each part's oriented bounding box
(footprint rectangle of least area × height). MJX compiles one collision function per pair of distinct meshes
(its ``FunctionKey`` holds the mesh ids), so meshes make its compile time grow with the square of the object
count and change with every reconstruction; with boxes a single box–box function serves every pair.
"""

from __future__ import annotations

import dataclasses

import cv2
import mujoco
import numpy as np

import eos_pomdp.mujoco_log  # noqa: F401  (MuJoCo's warnings go to logging)
from eos_pomdp.errors import CapacityError, ConfigError, InputError
from eos_pomdp.models.reconstruction import ObjectModel, box_object, hull_planes

PARK_SPACING_M = 1.0
PARK_ORIGIN = np.array([20.0, 0.0, 10.0])


def _compile(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """The compiled model, or :class:`InputError` naming what MuJoCo's compiler rejected (a reconstructed shape it
    cannot hull, say), so that a benchmark records the scene as failed instead of stopping."""
    try:
        return spec.compile()
    except ValueError as e:
        raise InputError(f"the world models do not compile in MuJoCo: {e}") from None


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
    """Physics and push-execution settings of the world models (SI units); the simulated "real world" of the
    benchmarks is configured in :mod:`eos_pomdp.sim`.

    ``timestep``: integration step (s). ``iterations``/``ls_iterations``: solver iterations (few suffice for
    quasi-static pushes, and both engines then run the same budget). ``push_speed``: pusher speed (m/s).
    ``max_distance``: longest push (m), which fixes the number of push steps; ``settle_steps``: steps after the
    pusher stops. ``pusher_radius``/``pusher_half_length``: capsule radius and half length of its cylinder (m).
    ``friction``: sliding friction of objects, table and pusher. ``density``: kg/m³ of the objects.
    ``collision``: ``"mesh"`` or ``"box"`` (module docstring). ``overlap``: two objects of a world whose shapes
    interpenetrate by more than this (m) at rest do not collide (``None``: every pair of a world collides);
    completed reconstructions can overlap by centimetres (a box read as its top and its side: each part's hidden
    volume fills the other's), and the contact solver would throw them apart in every simulated push. 5 mm: eos
    ΔF_n in closed loop (``bench embodied --scenes 40``) against every pair colliding, seeds 0 / 500 / 2500 / 1500:
    +11.1 / +8.3 / +6.4 / +11.4 against +7.5 / +6.8 / +8.0 / +11.3.
    The defaults (6 ms, 0.35 m/s: 40 steps for a 7 cm push) end within ~5 mm of a 1 ms, 100-iteration reference
    on the flush-boxes scene; fewer steps is what makes 16 worlds × 32 pushes fit a CPU budget.
    """

    timestep: float = 0.006
    iterations: int = 8
    ls_iterations: int = 8
    push_speed: float = 0.35
    max_distance: float = 0.07
    settle_steps: int = 6
    pusher_radius: float = 0.01
    pusher_half_length: float = 0.05
    friction: float = 0.5
    density: float = 400.0
    collision: str = "mesh"
    overlap: float | None = 0.005

    def __post_init__(self):
        for name in ("timestep", "push_speed", "max_distance", "pusher_radius", "pusher_half_length", "friction",
                     "density"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"PhysicsConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.collision not in ("mesh", "box"):
            raise ConfigError(f"PhysicsConfig.collision must be 'mesh' or 'box', got {self.collision!r}")
        if self.settle_steps < 0 or self.iterations < 1 or self.ls_iterations < 1:
            raise ConfigError("PhysicsConfig.settle_steps must be >= 0 and the iteration counts >= 1")

    @property
    def push_steps(self) -> int:
        return int(np.ceil(self.max_distance / (self.push_speed * self.timestep)))

    @property
    def steps(self) -> int:
        """Physics steps of one simulated push (fixed, so that every push has the same shape)."""
        return self.push_steps + self.settle_steps


def _box_of(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Oriented bounding box (centre, quaternion wxyz, half sizes) of vertices, rotated about z only."""
    (cx, cy), (w, h), angle = cv2.minAreaRect(vertices[:, :2].astype(np.float32))
    z0, z1 = vertices[:, 2].min(), vertices[:, 2].max()
    a = np.deg2rad(angle) / 2
    return (np.array([cx, cy, (z0 + z1) / 2]), np.array([np.cos(a), 0.0, 0.0, np.sin(a)]),
            np.maximum(np.array([w / 2, h / 2, (z1 - z0) / 2]), 1e-4))


def _box_vertices(centre, quat, half) -> np.ndarray:
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, quat)
    return corners @ R.reshape(3, 3).T + centre


class BatchedScene:
    """Static description of the worlds' physics: the model, ids, rest poses and render geometry.

    ``objects``: the distinct objects. ``worlds``: (W, len(objects)) bool membership (world w contains object n).
    ``capacity``: pad to this many object slots N with small parked boxes that no world contains, so that scenes of
    one capacity have the same shapes (default: no padding).
    Attributes: ``mj_model``; ``object_body`` (N,) body ids; ``object_qpos`` (N,) qpos addresses of the free joints;
    ``pusher_mocap`` mocap id; ``rest_qpos`` (N, 7) poses at rest (table frame); ``park_qpos`` (N, 7) parking poses;
    ``part_planes`` / ``part_vertices`` / ``part_object``: the collision shapes' face planes and vertices (body
    frame) and owners, for rendering; ``overlapping``: the pairs (i < j) excluded for overlapping at rest.
    """

    def __init__(self, objects: list[ObjectModel], worlds: np.ndarray, config: PhysicsConfig = PhysicsConfig(),
                 capacity: int | None = None):
        worlds = np.asarray(worlds, bool)
        if worlds.ndim != 2 or worlds.shape[1] != len(objects) or len(objects) == 0:
            raise InputError(f"worlds must be (W, N={len(objects)}) bool with N >= 1, got shape {worlds.shape}")
        if capacity is not None:
            if capacity < len(objects):
                raise CapacityError(f"{len(objects)} objects exceed the scene capacity {capacity}")
            pad = capacity - len(objects)
            objects = list(objects) + [box_object([0, 0, 0.005], [0.005] * 3, config.density)] * pad
            worlds = np.concatenate([worlds, np.zeros((len(worlds), pad), bool)], axis=1)
        self.config = config
        self.worlds = worlds
        self.objects = tuple(objects)
        spec = mujoco.MjSpec()
        spec.modelname = "eos_worlds"
        spec.option.timestep = config.timestep
        spec.option.iterations = config.iterations
        spec.option.ls_iterations = config.ls_iterations
        spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
                                friction=[config.friction, 0.005, 0.0001])
        pusher = spec.worldbody.add_body(name="pusher", mocap=True, pos=[0, -5, 1])
        pusher.add_geom(name="pusher", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                        size=[config.pusher_radius, config.pusher_half_length, 0],
                        friction=[config.friction, 0.005, 0.0001])
        self.part_planes, self.part_vertices, self.part_object = [], [], []
        for i, obj in enumerate(objects):
            body = spec.worldbody.add_body(name=f"object{i}", pos=obj.position.tolist())
            body.add_freejoint(name=f"object{i}")
            for k, part in enumerate(obj.parts):
                geom = dict(name=f"object{i}_part{k}", density=config.density,
                            friction=[config.friction, 0.005, 0.0001])
                if config.collision == "mesh":
                    spec.add_mesh(name=f"object{i}_part{k}", uservert=part.reshape(-1).tolist())
                    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"object{i}_part{k}", **geom)
                    self.part_planes.append(obj.planes[k])
                    self.part_vertices.append(part)
                else:
                    centre, quat, half = _box_of(part)
                    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=centre.tolist(), quat=quat.tolist(),
                                  size=half.tolist(), **geom)
                    self.part_vertices.append(_box_vertices(centre, quat, half))
                    self.part_planes.append(hull_planes(self.part_vertices[-1]))
                self.part_object.append(i)
        together = worlds.T.astype(int) @ worlds.astype(int)  # (N, N) worlds shared by each pair
        for i in range(len(objects)):
            for j in range(i + 1, len(objects)):
                if together[i, j] == 0:
                    spec.add_exclude(bodyname1=f"object{i}", bodyname2=f"object{j}")
        self.spec = spec
        self.mj_model = _compile(spec)
        m = self.mj_model
        self.object_body = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"object{i}")
                                     for i in range(len(objects))])
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"object{i}") for i in range(len(objects))]
        self.object_qpos = np.array([m.jnt_qposadr[j] for j in joints])
        self.object_qvel = np.array([m.jnt_dofadr[j] for j in joints])
        self.pusher_mocap = int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pusher")])
        self.rest_qpos = np.array([np.r_[o.position, 1.0, 0.0, 0.0, 0.0] for o in objects])
        park = PARK_ORIGIN + PARK_SPACING_M * np.arange(len(objects))[:, None] * np.array([1.0, 0.0, 0.0])
        self.park_qpos = np.concatenate([park, np.tile([1.0, 0.0, 0.0, 0.0], (len(objects), 1))], axis=1)
        self.overlapping = () if config.overlap is None else self._exclude_overlapping(config.overlap)

    def _exclude_overlapping(self, depth: float) -> tuple[tuple[int, int], ...]:
        """Exclude the contacts of every pair of objects that interpenetrate by more than ``depth`` (m) at rest in
        one of the worlds, recompile, and return the pairs."""
        m, data = self.mj_model, mujoco.MjData(self.mj_model)
        owner = {int(b): i for i, b in enumerate(self.object_body)}
        pairs = set()
        for qpos in self.world_qpos(self.worlds):
            data.qpos[:] = qpos
            mujoco.mj_forward(m, data)
            for c in data.contact[: data.ncon]:
                a, b = owner.get(int(m.geom_bodyid[c.geom1])), owner.get(int(m.geom_bodyid[c.geom2]))
                if a is not None and b is not None and c.dist < -depth:
                    pairs.add((min(a, b), max(a, b)))
        pairs = tuple(sorted(pairs))
        for a, b in pairs:
            self.spec.add_exclude(bodyname1=f"object{a}", bodyname2=f"object{b}")
        if pairs:
            self.mj_model = _compile(self.spec)
        return pairs

    @property
    def n_objects(self) -> int:
        return len(self.objects)

    def world_qpos(self, active: np.ndarray) -> np.ndarray:
        """(B, nq) initial qpos of B worlds given their (B, N) active-object masks."""
        active = np.asarray(active, bool)
        qpos = np.tile(self.mj_model.qpos0, (len(active), 1))
        poses = np.where(active[..., None], self.rest_qpos, self.park_qpos)  # (B, N, 7)
        idx = self.object_qpos[:, None] + np.arange(7)  # (N, 7)
        qpos[:, idx] = poses
        return qpos

    def object_poses(self, qpos):
        """(B, N, 7) object poses (table frame, position + wxyz quaternion) from (B, nq) qpos; numpy or JAX."""
        return qpos[:, self.object_qpos[:, None] + np.arange(7)]

    def pusher_path(self, start: np.ndarray, direction: np.ndarray, distance: np.ndarray,
                    height: np.ndarray) -> np.ndarray:
        """(B, T, 3) mocap positions of the pusher's centre for B pushes (table frame; T = ``config.steps``).

        The pusher moves from ``start`` along ``direction`` at ``push_speed`` until it has travelled ``distance``,
        then stays; its tip is ``height`` above the table. Raises :class:`InputError` for a push over
        ``max_distance``, whose last part the fixed step count would cut off.
        """
        c = self.config
        distance = np.asarray(distance, np.float64)
        if (distance > c.max_distance + 1e-9).any():
            raise InputError(f"push distance {distance.max():.3f} m exceeds "
                             f"PhysicsConfig.max_distance={c.max_distance}")
        travelled = np.minimum(c.push_speed * c.timestep * np.arange(1, c.steps + 1)[None, :], distance[:, None])
        centre = np.asarray(start, np.float64).copy()
        centre[:, 2] = np.asarray(height) + c.pusher_radius + c.pusher_half_length
        return centre[:, None, :] + travelled[..., None] * np.asarray(direction, np.float64)[:, None, :]


__all__ = ["BatchedScene", "PhysicsConfig"]
