"""The tracker against the simulator's ground truth: pushes executed by the pusher, depth noise on."""

import numpy as np

from eos_pomdp.camera import backproject
from eos_pomdp.push import Push
from eos_pomdp.sim import CameraConfig, TabletopSim, two_separate_boxes
from eos_pomdp.tracking import FlowTracker, register

from tracking_scenes import iou, transform_error


def test_tracking_a_pushed_box_matches_the_simulator():
    """Box 1 of two is pushed ~5 cm; its tracked transform is within 5 mm / 5 degrees of the simulator's, the other
    box keeps its mask, and registering its points under the tracked mask scores it as rigid."""
    with TabletopSim(two_separate_boxes(), camera=CameraConfig(320, 240), seed=0) as sim:
        before, poses_before = sim.observe(), sim.object_poses()
        after = sim.push(Push((-0.075, -0.1, 0.0), (0.2, 1.0, 0.0), 0.12, 0.02, frame="world"))
        poses_after = sim.object_poses()
    masks = np.stack([before.label == i for i in (1, 2)])
    result = FlowTracker().track(before.rgb, before.depth, after.rgb, after.depth, before.K, masks)
    cam, world = np.linalg.inv(before.camera_pose), before.camera_pose
    true = cam @ poses_after[1] @ np.linalg.inv(poses_before[1]) @ world
    points = backproject(before.depth, before.K, masks[0])
    assert np.linalg.norm(points @ true[:3, :3].T + true[:3, 3] - points, axis=1).mean() > 0.03  # it really moved
    dist, rot = transform_error(result.transforms[0], true, points)
    assert dist < 0.005 and rot < 5.0, (dist, rot)
    assert result.moved.tolist() == [True, False]
    assert iou(result.masks_next[1], masks[1]) > 0.95
    assert iou(result.masks_next[0], after.label == 1) > 0.8
    reg = register(points, backproject(after.depth, after.K, result.masks_next[0]), init=result.transforms[0])
    assert reg.inlier_fraction > 0.9 and reg.displacement > 0.03


def test_tracking_bench_smoke():
    from eos_pomdp.bench.tracking import run_tracking_bench

    out = run_tracking_bench(scenes=1, seed=0, width=320, height=240, min_objects=2, max_objects=3)
    assert out["pairs"] == 1 and 2 <= out["objects_per_pair"] <= 3
    assert out["seconds_per_pair"]["mean"] > 0 and out["moved"]["count"] + out["static"]["count"] >= 2


def test_revealed_faces_join_a_turned_box():
    """An off-centre push turns the box and shows a side it hid: growing into revealed surfaces recovers it."""
    from eos_pomdp.sim import single_box
    from eos_pomdp.tracking import FlowTrackerConfig

    with TabletopSim(single_box(), camera=CameraConfig(320, 240), seed=0) as sim:
        before = sim.observe()
        after = sim.push(Push((0.02, -0.1, 0.0), (0.0, 1.0, 0.0), 0.12, 0.02, frame="world"))
    mask, truth = before.label == 1, after.label == 1
    grown = FlowTracker().track(before.rgb, before.depth, after.rgb, after.depth, before.K, mask[None])
    plain = FlowTracker(FlowTrackerConfig(grow_distance=0.0)).track(
        before.rgb, before.depth, after.rgb, after.depth, before.K, mask[None])
    assert iou(grown.masks_next[0], truth) > iou(plain.masks_next[0], truth) + 0.03
    assert (grown.masks_next[0] & ~truth).sum() < 0.02 * truth.sum()
