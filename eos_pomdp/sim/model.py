"""Build a MuJoCo model of a :class:`~eos_pomdp.sim.spec.SceneSpec` with ``mujoco.MjSpec``, and the physics
helpers that act on it: settling, contact analysis, ground-truth poses and ray-cast visibility.

Every name is turned into an integer id once, in :class:`SceneModel`'s constructor.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

import eos_pomdp.mujoco_log  # noqa: F401  (MuJoCo's warnings go to logging)
from eos_pomdp.sim.config import CameraConfig, PusherConfig
from eos_pomdp.sim.spec import SceneSpec, TextureSpec

TIMESTEP = 0.002  # s
CAMERA_NAME = "rgbd"
PUSHER_NAME = "pusher"
# Where the pusher waits between pushes: far outside every camera's view and away from every object.
PUSHER_PARK = np.array([5.0, 5.0, 3.0])
# At rest: every object's linear and angular speed below these (m/s, rad/s).
REST_LINEAR = 2e-3
REST_ANGULAR = 2e-2
_GEOM = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER, "mesh": mujoco.mjtGeom.mjGEOM_MESH}
_BUILTIN = {"checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER, "gradient": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
            "flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT}


def _add_material(spec: mujoco.MjSpec, name: str, rgba, texture: TextureSpec | None, cube: bool,
                  specular: float = 0.3, shininess: float = 0.3) -> str:
    mat = spec.add_material(name=name, rgba=list(rgba), specular=specular, shininess=shininess)
    if texture is not None:
        spec.add_texture(
            name=f"{name}_tex", type=mujoco.mjtTexture.mjTEXTURE_CUBE if cube else mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=_BUILTIN[texture.builtin], rgb1=list(texture.rgb1), rgb2=list(texture.rgb2),
            mark=mujoco.mjtMark.mjMARK_RANDOM if texture.random > 0 else mujoco.mjtMark.mjMARK_NONE,
            random=texture.random, markrgb=list(texture.markrgb), width=128, height=128)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"{name}_tex"
        mat.texrepeat = list(texture.repeat)
        mat.rgba = [1.0, 1.0, 1.0, rgba[3]]  # the texture carries the colour
    return name


def _rotation_quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


def build_mjspec(scene: SceneSpec, camera: CameraConfig, pusher: PusherConfig) -> mujoco.MjSpec:
    """The MjSpec of a scene: floor, table, backdrop, free objects, lights, the RGB-D camera and the parked
    pusher."""
    s = mujoco.MjSpec()
    s.modelname = "tabletop"
    s.option.timestep = TIMESTEP
    s.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    s.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    s.option.noslip_iterations = 2  # stacks and flush pairs do not creep apart
    s.visual.global_.offwidth = max(camera.width, 64)
    s.visual.global_.offheight = max(camera.height, 64)
    # Clipping planes are fractions of the model extent; fix the extent so near/far are the sensor's metres.
    s.stat.extent = 1.0
    s.visual.map.znear = camera.near
    s.visual.map.zfar = camera.far
    s.visual.quality.shadowsize = 1024
    s.visual.headlight.ambient = list(scene.ambient)
    s.visual.headlight.diffuse = list(scene.headlight)
    s.visual.headlight.specular = [0.05, 0.05, 0.05]

    t = scene.table
    wb = s.worldbody
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[4.0, 4.0, 0.1],
                material=_add_material(s, "floor_mat", t.floor_rgba, None, cube=False))
    thick = 0.02
    tex = t.texture
    if t.round:
        top_type, top_size = mujoco.mjtGeom.mjGEOM_CYLINDER, [min(t.half_size), thick, 0.0]
    else:
        top_type, top_size = mujoco.mjtGeom.mjGEOM_BOX, [t.half_size[0], t.half_size[1], thick]
    wb.add_geom(name="table", type=top_type, size=top_size, pos=[0.0, 0.0, t.height - thick],
                friction=[0.6, 0.005, 0.0001], material=_add_material(s, "table_mat", t.rgba, tex, cube=False))
    leg_h = 0.5 * (t.height - 2 * thick)
    leg_xy = np.array(t.half_size) * (0.6 if t.round else 1.0) - 0.05
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        wb.add_geom(name=f"table_leg{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025, 0.025, leg_h],
                    pos=[sx * leg_xy[0], sy * leg_xy[1], leg_h], material="table_mat")

    for i, box in enumerate(scene.backdrop):
        wb.add_geom(name=f"backdrop{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(box.half_size),
                    pos=list(box.pos), quat=[np.cos(box.yaw / 2), 0.0, 0.0, np.sin(box.yaw / 2)],
                    material=_add_material(s, f"backdrop{i}_mat", box.rgba, box.texture, cube=True))

    for i, obj in enumerate(scene.objects):
        body = wb.add_body(name=obj.name, pos=list(obj.pos), quat=list(obj.quat))
        body.add_freejoint(name=f"{obj.name}_free")
        for j, part in enumerate(obj.parts):
            mat = _add_material(s, f"{obj.name}_p{j}_mat", part.rgba, part.texture, cube=True,
                                specular=part.specular, shininess=part.shininess)
            g = body.add_geom(name=f"{obj.name}_p{j}", type=_GEOM[part.shape], pos=list(part.pos),
                              quat=list(part.quat), material=mat, density=obj.density,
                              friction=[obj.friction, 0.005, 0.0001])
            if part.shape == "mesh":
                mesh = s.add_mesh(name=f"{obj.name}_p{j}_mesh", uservert=np.asarray(part.vertices).ravel().tolist())
                if part.faces:  # an open surface renders as given; mass and collision are its hull's
                    mesh.userface = np.asarray(part.faces).ravel().tolist()
                    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
                g.meshname = f"{obj.name}_p{j}_mesh"
            else:
                g.size = list(part.size) + [0.0] * (3 - len(part.size))
            if not part.collide:
                g.contype = 0
                g.conaffinity = 0
                g.density = 0.0

    for k, light in enumerate(scene.lights):
        wb.add_light(name=f"light{k}", pos=list(light.pos), dir=list(light.dir), diffuse=list(light.diffuse),
                     specular=list(light.specular), castshadow=light.castshadow, cutoff=60.0, exponent=1.0)

    T = scene.camera.matrix
    R_mujoco = T[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # MuJoCo cameras look along -z with y up
    wb.add_camera(name=CAMERA_NAME, pos=T[:3, 3].tolist(), quat=_rotation_quat(R_mujoco).tolist(),
                  fovy=camera.fovy_deg)

    stick = wb.add_body(name=PUSHER_NAME, mocap=True, pos=PUSHER_PARK.tolist())
    # Body origin at the stick's tip: the capsule's lowest point.
    stick.add_geom(name=f"{PUSHER_NAME}_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                   size=[pusher.radius, 0.5 * pusher.length, 0.0],
                   pos=[0.0, 0.0, pusher.radius + 0.5 * pusher.length], rgba=[0.2, 0.2, 0.2, 1.0])
    return s


class SceneModel:
    """A compiled scene: ``model``, ``data`` and the integer ids of everything the simulator addresses.

    ``geom_label``: (ngeom,) uint16, the ground-truth instance id of each geom (object i -> i + 1, else 0).
    """

    def __init__(self, scene: SceneSpec, camera: CameraConfig = CameraConfig(), pusher: PusherConfig = PusherConfig()):
        self.scene = scene
        self.model = build_mjspec(scene, camera, pusher).compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.camera_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME)
        self.pusher_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PUSHER_NAME)
        self.pusher_mocap = int(m.body_mocapid[self.pusher_body])
        self.body_ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, o.name) for o in scene.objects], int)
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{o.name}_free") for o in scene.objects]
        self.qpos_adr = np.array([m.jnt_qposadr[j] for j in joints], int)
        self.qvel_adr = np.array([m.jnt_dofadr[j] for j in joints], int)
        body_label = np.zeros(m.nbody, np.uint16)
        body_label[self.body_ids] = np.arange(1, len(self.body_ids) + 1)
        self.body_label = body_label
        self.geom_label = body_label[m.geom_bodyid]
        self.table_height = scene.table.height
        mujoco.mj_forward(m, self.data)

    def max_speed(self) -> tuple[float, float]:
        """The largest linear (m/s) and angular (rad/s) speed of any object."""
        if len(self.qvel_adr) == 0:
            return 0.0, 0.0
        v = self.data.qvel[self.qvel_adr[:, None] + np.arange(6)]
        return float(np.abs(v[:, :3]).max()), float(np.abs(v[:, 3:]).max())

    def settle(self, max_time: float = 3.0, min_time: float = 0.3, check_every: int = 25) -> float:
        """Step until every object is at rest (or ``max_time`` simulated seconds pass); returns the time taken.

        At rest means slow at two checks in a row after at least ``min_time`` s, so that an object at the top
        of a bounce, or just starting to tip, is not taken for resting.
        """
        steps, calm = 0, 0
        max_steps, min_steps = int(round(max_time / TIMESTEP)), int(round(min_time / TIMESTEP))
        while steps < max_steps:
            mujoco.mj_step(self.model, self.data, nstep=check_every)
            steps += check_every
            lin, ang = self.max_speed()
            calm = calm + 1 if (lin < REST_LINEAR and ang < REST_ANGULAR) else 0
            if calm >= 2 and steps >= min_steps:
                break
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        return steps * TIMESTEP

    def object_poses(self) -> np.ndarray:
        """(N, 7) world poses of the objects: position (m) then quaternion (w, x, y, z)."""
        return self.data.qpos[self.qpos_adr[:, None] + np.arange(7)].copy()

    def object_contacts(self) -> tuple[set[tuple[int, int]], float]:
        """Pairs of labels (a < b, 0 = table or floor) in contact, and the deepest penetration (m, >= 0)."""
        pairs, depth = set(), 0.0
        for c in self.data.contact[: self.data.ncon]:
            a, b = sorted((int(self.geom_label[c.geom1]), int(self.geom_label[c.geom2])))
            if b == 0:
                continue
            pairs.add((a, b))
            depth = max(depth, -float(c.dist))
        return pairs, depth

    def visible_counts(self, camera: CameraConfig, grid: tuple[int, int] = (80, 60)) -> np.ndarray:
        """(N + 1,) how many rays of a ``grid`` (columns, rows) through the image hit each label (0 = none)."""
        K = camera.intrinsics
        u = (np.arange(grid[0]) + 0.5) * K.width / grid[0] - 0.5
        v = (np.arange(grid[1]) + 0.5) * K.height / grid[1] - 0.5
        uu, vv = np.meshgrid(u, v)
        rays = np.stack([(uu - K.cx) / K.fx, (vv - K.cy) / K.fy, np.ones_like(uu)], -1).reshape(-1, 3)
        T = self.scene.camera.matrix
        vec = rays @ T[:3, :3].T
        vec /= np.linalg.norm(vec, axis=1, keepdims=True)
        n = len(vec)
        geomid = np.full(n, -1, np.int32)
        dist = np.zeros(n)
        mujoco.mj_multiRay(self.model, self.data, T[:3, 3].copy(), vec.reshape(-1).copy(), None, True,
                           self.pusher_body, geomid, dist, None, n, camera.far)
        labels = np.where(geomid >= 0, self.geom_label[np.maximum(geomid, 0)], 0)
        return np.bincount(labels, minlength=len(self.body_ids) + 1)

    def with_settled_poses(self) -> SceneSpec:
        """The scene spec with each object at its current pose, marked settled."""
        poses = self.object_poses()
        objs = tuple(dataclasses.replace(o, pos=tuple(p[:3]), quat=tuple(p[3:]))
                     for o, p in zip(self.scene.objects, poses))
        return dataclasses.replace(self.scene, objects=objs, settled=True)
