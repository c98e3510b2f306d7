"""Training views with the benchmark's look, before and after random pushes.

A robot sees a scene first as it was set down and then after each of its pushes: objects apart that stood flush, a
stack toppled, a box turned. :func:`pushed_views` draws a scene as ``bench embodied`` draws its scenes (the
default :class:`~eos_pomdp.sim.config.SceneConfig`, the benchmark's camera, table, lights and sensor noise) and
renders it before and after each of ``pushes`` random pushes. The pushes are drawn from the simulator's ground truth
(an object's pose and extent), which training data may read; the method never sees them.
"""

from __future__ import annotations

import numpy as np

from eos_pomdp.errors import EmptySceneError
from eos_pomdp.push import Push
from eos_pomdp.sim.config import CameraConfig, NoiseConfig, SceneConfig
from eos_pomdp.sim.generate import _xy_radius, generate_scene
from eos_pomdp.sim.world import MIN_PUSH_HEIGHT, Observation, TabletopSim

PUSH_TRAVEL = (0.02, 0.05)  # m past the bounding circle: the planner's candidates' range past first contact
PUSH_GAP = 0.015  # m between the stick and the pushed object's bounding circle at the start
PUSH_TRIES = 8  # draws of an object and a direction before a push is given up


def table_plane(camera_pose: np.ndarray, table_height: float) -> np.ndarray:
    """The table plane ``n·p + d = 0`` in the frame of a camera at ``camera_pose`` (camera -> world, world z
    up), n towards the camera: float32 (4,)."""
    R, t = camera_pose[:3, :3], camera_pose[:3, 3]
    n = R.T @ np.array([0.0, 0.0, 1.0])
    p = R.T @ (np.array([0.0, 0.0, table_height]) - t)
    return np.array([*n, -n @ p], np.float32)


def random_push(sim: TabletopSim, rng: np.random.Generator) -> Push | None:
    """A push of a random object in a random direction, in the world frame, from the simulator's ground truth:
    the stick's axis starts ``PUSH_GAP`` outside the object's bounding circle, on the line through its centre, its
    tip at 0.8 of the centre's height above the table (the planner's 0.4 of an object's height, for an object whose
    centre is half-way up), and its surface travels ``PUSH_TRAVEL`` past the circle. ``None`` when the scene has no
    object or every draw starts inside another object's circle."""
    poses = sim.object_poses()
    ids = sorted(poses)
    if not ids:
        return None
    centres = np.array([poses[i][:3, 3] for i in ids])
    radii = np.array([max(_xy_radius(p) for p in sim.spec.objects[i - 1].parts) for i in ids])
    for _ in range(PUSH_TRIES):
        k = int(rng.integers(len(ids)))
        theta = rng.uniform(0.0, 2 * np.pi)
        d = np.array([np.cos(theta), np.sin(theta), 0.0])
        reach = radii[k] + PUSH_GAP
        start = centres[k] - reach * d
        others = np.arange(len(ids)) != k
        if (np.hypot(*(centres[others, :2] - start[:2]).T) > radii[others] + PUSH_GAP).all():
            height = max(0.8 * (centres[k, 2] - sim.table_height), MIN_PUSH_HEIGHT)
            travel = PUSH_GAP - sim.pusher.radius + rng.uniform(*PUSH_TRAVEL)  # to the circle, then past it
            return Push(start, d, travel, height, frame="world")
    return None


def pushed_frames(sim: TabletopSim, pushes: int, rng: np.random.Generator) -> list[Observation]:
    """``sim``'s current observation, then one after each of ``pushes`` random pushes (:func:`random_push`; a scene
    where no push can start ends early): at most ``pushes + 1`` observations."""
    frames = [sim.observe()]
    for _ in range(pushes):
        push = random_push(sim, rng)
        if push is None:
            break
        frames.append(sim.push(push))
    return frames


def push_rng(seed: int) -> np.random.Generator:
    """The generator of the random pushes of scene ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0x9054]))


def pushed_views(seed: int, pushes: int, camera: CameraConfig) -> list[Observation]:
    """The benchmark's scene of seed ``seed`` observed as ``bench embodied`` observes it, then after each of
    ``pushes`` random pushes (:func:`pushed_frames`). Raises :class:`EmptySceneError` when the seed yields no
    scene."""
    spec = generate_scene(seed, SceneConfig(), camera)
    if not spec.objects:
        raise EmptySceneError(f"scene {seed} has no objects")
    with TabletopSim(spec, camera=camera, noise=NoiseConfig(), seed=seed) as sim:
        return pushed_frames(sim, pushes, push_rng(seed))


__all__ = ["random_push", "push_rng", "pushed_frames", "pushed_views", "table_plane"]
