"""A pushed simulated scene with its ground-truth motion, shared by the loop's and the update's tests."""

import numpy as np

from eos_pomdp.push import Push
from eos_pomdp.sim import CameraConfig, TabletopSim

CAMERA = CameraConfig(320, 240)


def pushed(spec, x: float, seed: int = 0):
    """(before, after, push in the camera frame, GT camera-frame motion of label 1 or 2 at x): a push along world
    +y, 9 cm, of the object at world x."""
    with TabletopSim(spec, camera=CAMERA, seed=seed) as sim:
        before, poses0 = sim.observe(), sim.object_poses()
        push = Push((x, -0.09, 0.0), (0.0, 1.0, 0.0), 0.09, 0.02, frame="world")
        push_cam = push.transformed(np.linalg.inv(before.camera_pose), "camera")
        after, poses1 = sim.push(push_cam), sim.object_poses()
    cam, world = np.linalg.inv(before.camera_pose), before.camera_pose
    truth = {i: cam @ poses1[i] @ np.linalg.inv(poses0[i]) @ world for i in poses0}
    return before, after, push_cam, truth
