"""The episode loop (eos_pomdp.loop) on hand-built simulator scenes: bad input, determinism. The update's steps are
tested in tests/posterior, the world models' predictions in tests/models/test_rollout.py."""

from __future__ import annotations

import numpy as np
import pytest

from eos_pomdp.errors import InputError
from eos_pomdp.loop import EOS, run_episode
from eos_pomdp.posterior import UpdateConfig
from eos_pomdp.push import Push
from eos_pomdp.sim import CameraConfig, TabletopSim, single_box, two_flush_boxes

CAMERA = CameraConfig(320, 240)
RIGIDITY = UpdateConfig.for_observation("rigidity")


def _pushed(spec, x: float, seed: int = 0):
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


@pytest.fixture(scope="module")
def single():
    return _pushed(single_box(), 0.0)


def test_update_rejects_bad_input(single):
    before, after, push, _ = single
    eos = EOS(update=RIGIDITY)
    with pytest.raises(InputError):
        eos.most_likely()  # no frame yet
    eos.observe(before.rgb, before.depth, before.K)
    with pytest.raises(InputError):
        eos.update(Push(push.start, push.direction, 0.05, 0.02, frame="world"), after.rgb, after.depth)
    with pytest.raises(InputError):
        eos.update(push, after.rgb[:100], after.depth[:100])


@pytest.mark.slow
def test_random_episode_is_deterministic():
    runs = []
    for _ in range(2):
        with TabletopSim(two_flush_boxes(), camera=CAMERA, seed=3) as sim:
            runs.append(run_episode(sim, "random", steps=1, seed=3, eos=EOS(update=RIGIDITY, seed=3)))
    a, b = runs
    assert a.pushes[0] is not None
    np.testing.assert_array_equal(a.pushes[0].start, b.pushes[0].start)
    for la, lb in zip(a.labels, b.labels):
        np.testing.assert_array_equal(la, lb)
