"""The simulated tabletop "real world": observe with an RGB-D camera, push with a kinematic stick.

Perception and belief must only read :class:`Observation`'s ``rgb``, ``depth``, ``K``, ``camera_pose`` and
``table_height`` (what a calibrated robot knows); ``label`` and :meth:`TabletopSim.object_poses` are ground
truth, for scoring and tests only.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import InputError
from eos_pomdp.push import Push
from eos_pomdp.sim.config import CameraConfig, NoiseConfig, PusherConfig
from eos_pomdp.sim.model import PUSHER_PARK, TIMESTEP, SceneModel
from eos_pomdp.sim.noise import apply_depth_noise, apply_outline_artefacts, apply_rgb_noise
from eos_pomdp.sim.spec import SceneSpec

MIN_PUSH_HEIGHT = 0.003  # m: lower stick tips would drag along the table


@dataclasses.dataclass(frozen=True, eq=False)  # arrays have no single truth value: compare fields explicitly
class Observation:
    """One RGB-D frame and its ground truth.

    ``rgb``: H×W×3 uint8. ``depth``: H×W float32 metres along the optical axis, 0 = missing.
    ``K``: intrinsics (OpenCV convention). ``label``: H×W uint16 ground-truth instance ids (object i of the
    spec -> i + 1; 0 = table, floor, background). ``camera_pose``: 4×4 camera->world (camera x right, y down,
    z forward; world z up). ``table_height``: metres, the table top is the world plane z = table_height.
    """

    rgb: np.ndarray
    depth: np.ndarray
    K: Intrinsics
    label: np.ndarray
    camera_pose: np.ndarray
    table_height: float


class TabletopSim:
    """A scene in MuJoCo with an RGB-D camera and a pusher. The constructor settles the scene.

    ``seed`` drives the sensor noise: the k-th observation of two sims with equal arguments is bit-identical.
    """

    def __init__(self, spec: SceneSpec, camera: CameraConfig = CameraConfig(), noise: NoiseConfig = NoiseConfig(),
                 seed: int = 0, pusher: PusherConfig = PusherConfig()):
        self.spec = spec
        self.camera = camera
        self.noise = noise
        self.pusher = pusher
        self._sm = SceneModel(spec, camera, pusher)
        self._sm.settle()
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5E45]))
        self._renderer = mujoco.Renderer(self._sm.model, camera.height, camera.width)
        self.K = camera.intrinsics
        self.camera_pose = spec.camera.matrix
        self.table_height = spec.table.height

    @property
    def physics(self) -> SceneModel:
        """The MuJoCo model, data and ids (ground truth: for tests and scoring only)."""
        return self._sm

    # --- sensing ------------------------------------------------------------------------------------------

    def _render(self, mode: str) -> np.ndarray:
        r = self._renderer
        r.disable_depth_rendering()
        r.disable_segmentation_rendering()
        if mode == "depth":
            r.enable_depth_rendering()
        elif mode == "segmentation":
            r.enable_segmentation_rendering()
        r.update_scene(self._sm.data, camera=self._sm.camera_id)
        return r.render()

    def render_clean(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact ``(rgb, depth, label)`` without sensor noise (depth 0 beyond the far plane)."""
        rgb = self._render("rgb")
        depth = self._render("depth").astype(np.float32)
        depth[depth >= 0.999 * self.camera.far] = 0.0
        seg = self._render("segmentation")
        is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
        label = np.where(is_geom, self._sm.geom_label[np.clip(seg[..., 0], 0, None)], 0).astype(np.uint16)
        return rgb, depth, label

    def observe(self) -> Observation:
        """The current RGB-D frame (with sensor noise unless ``noise.enabled`` is False) and its ground truth."""
        rgb, depth, label = self.render_clean()
        depth = apply_outline_artefacts(apply_depth_noise(depth, self.K, self.noise, self._rng), self.noise, self._rng)
        rgb = apply_rgb_noise(rgb, self.noise, self._rng)
        return Observation(rgb=rgb, depth=depth, K=self.K, label=label, camera_pose=self.camera_pose.copy(),
                           table_height=self.table_height)

    def object_poses(self) -> dict[int, np.ndarray]:
        """Ground truth, for tests and scoring only: label id -> 4×4 object->world pose."""
        out = {}
        for i, p in enumerate(self._sm.object_poses()):
            T = np.eye(4)
            mat = np.zeros(9)
            mujoco.mju_quat2Mat(mat, p[3:])
            T[:3, :3], T[:3, 3] = mat.reshape(3, 3), p[:3]
            out[i + 1] = T
        return out

    # --- acting -------------------------------------------------------------------------------------------

    def _to_world(self, push: Push) -> tuple[np.ndarray, np.ndarray]:
        """The push's start (x, y, tip z) and unit horizontal direction in the world frame."""
        if push.frame == "camera":
            push = push.transformed(self.camera_pose, "world")
        elif push.frame != "world":
            raise InputError(f"the simulator executes pushes in frame 'world' or 'camera', got {push.frame!r}; "
                             "convert a 'table'-frame push with the table frame your perception fitted")
        d = push.direction.copy()
        d[2] = 0.0
        if np.linalg.norm(d) < 0.5:
            raise InputError(f"push direction {push.direction} is not parallel to the table (world z up)")
        if push.height < MIN_PUSH_HEIGHT:
            raise InputError(f"push height {push.height} m is below the minimum {MIN_PUSH_HEIGHT} m")
        start = np.array([push.start[0], push.start[1], self.table_height + push.height])
        return start, d / np.linalg.norm(d)

    def _move_stick(self, target: np.ndarray, speed: float) -> None:
        mocap = self._sm.data.mocap_pos[self._sm.pusher_mocap]
        here = mocap.copy()
        n = max(1, int(np.ceil(np.linalg.norm(target - here) / (speed * TIMESTEP))))
        for k in range(1, n + 1):
            mocap[:] = here + (target - here) * (k / n)
            mujoco.mj_step(self._sm.model, self._sm.data)

    def push(self, push: Push) -> Observation:
        """Execute ``push`` (frame 'world' or 'camera'): the stick's tip descends to ``push.height`` above the
        table at the start (x, y), moves ``distance`` along the direction's horizontal part at ``pusher.speed``,
        retracts upwards and is parked out of view; the objects settle; returns the next observation.

        Like a real robot, the stick does not avoid objects: a start on top of an object presses it down.
        Labels keep their ids across pushes.
        """
        start, direction = self._to_world(push)
        up = np.array([0.0, 0.0, self.pusher.approach_height])
        self._sm.data.mocap_pos[self._sm.pusher_mocap] = start + up
        mujoco.mj_forward(self._sm.model, self._sm.data)
        self._move_stick(start, self.pusher.lift_speed)
        end = start + push.distance * direction
        self._move_stick(end, self.pusher.speed)
        self._move_stick(end + up, self.pusher.lift_speed)
        self._sm.data.mocap_pos[self._sm.pusher_mocap] = PUSHER_PARK
        self._sm.settle(self.pusher.settle_time)
        return self.observe()

    def close(self) -> None:
        """Free the renderer's GL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> "TabletopSim":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
