"""The weight-free mask tracker on rendered RGB-D pairs with known motions."""

import numpy as np
import pytest

from eos_pomdp.camera import backproject
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.tracking import TRACKERS, FlowTracker, FlowTrackerConfig, TrackResult, make_tracker

from tracking_scenes import iou, moved, transform_error


def _track(scene, poses, tracker=None):
    rgb0, d0, m0 = scene.render()
    rgb1, d1, m1 = scene.render(poses)
    result = (tracker or FlowTracker()).track(rgb0, d0, rgb1, d1, scene.K, m0)
    return result, (rgb0, d0, m0), (rgb1, d1, m1)


def test_pushed_box_transform_within_5mm_5deg(three_boxes):
    s = three_boxes
    poses = list(s.rest_poses)
    poses[0] = moved(poses[0], dx=0.03, dy=0.01, yaw_deg=12.0)
    r, (_, d0, m0), (_, _, m1) = _track(s, poses)
    assert isinstance(r, TrackResult)
    true = s.camera_motion(s.rest_poses[0], poses[0])
    dist, rot = transform_error(r.transforms[0], true, backproject(d0, s.K, m0[0]))
    assert dist < 0.005 and rot < 5.0, (dist, rot)
    assert r.moved.tolist() == [True, False, False]
    assert r.tracked.all() and (r.agreement > 0.9).all()
    assert iou(r.masks_next[0], m1[0]) > 0.85
    assert r.masks_next.shape == m0.shape and r.masks_next.dtype == bool
    assert r.flow.shape == d0.shape + (2,)


def test_objects_that_did_not_move_keep_their_masks(three_boxes):
    s = three_boxes
    poses = list(s.rest_poses)
    poses[0] = moved(poses[0], dx=-0.02, dy=0.02, yaw_deg=-8.0)
    r, (_, _, m0), _ = _track(s, poses)
    for i in (1, 2):
        assert not r.moved[i]
        np.testing.assert_array_equal(r.transforms[i], np.eye(4))
        assert iou(r.masks_next[i], m0[i]) > 0.95
    still, _, _ = _track(s, list(s.rest_poses))
    assert not still.moved.any()
    np.testing.assert_array_equal(still.masks_next, m0)


def test_partial_occlusion_by_a_neighbour(three_boxes):
    """The wide box slides behind the tall one: it is tracked from what stays visible, its mask loses the
    hidden pixels (nearer surface wins), and the tall one keeps its mask."""
    s = three_boxes
    poses = list(s.rest_poses)
    poses[0] = moved(poses[0], dx=-0.07, dy=0.03, yaw_deg=5.0)
    r, (_, d0, m0), (_, _, m1) = _track(s, poses)
    assert m1[0].sum() < 0.9 * m0[0].sum()  # the scene really hides part of the wide box
    true = s.camera_motion(s.rest_poses[0], poses[0])
    dist, rot = transform_error(r.transforms[0], true, backproject(d0, s.K, m0[0]))
    assert dist < 0.005 and rot < 5.0, (dist, rot)
    assert iou(r.masks_next[0], m1[0]) > 0.85
    assert iou(r.masks_next[1], m1[1]) > 0.95 and not r.moved[1]
    assert not (r.masks_next[0] & r.masks_next[1]).any()


def test_a_moved_neighbour_hides_part_of_a_static_object(three_boxes):
    s = three_boxes
    poses = list(s.rest_poses)
    poses[1] = moved(poses[1], dx=0.07, dy=0.0)  # the tall box slides in front of the wide one
    r, _, (_, _, m1) = _track(s, poses)
    assert r.moved.tolist() == [False, True, False]
    assert iou(r.masks_next[0], m1[0]) > 0.9
    assert iou(r.masks_next[1], m1[1]) > 0.85
    assert not (r.masks_next[0] & r.masks_next[1]).any()


def test_tracking_is_deterministic(three_boxes):
    s = three_boxes
    poses = list(s.rest_poses)
    poses[2] = moved(poses[2], dx=0.02, dy=0.03, yaw_deg=20.0)
    a, _, _ = _track(s, poses)
    b, _, _ = _track(s, poses)
    np.testing.assert_array_equal(a.transforms, b.transforms)
    np.testing.assert_array_equal(a.masks_next, b.masks_next)
    np.testing.assert_array_equal(a.inlier_fraction, b.inlier_fraction)


def test_registry_and_input_errors(three_boxes):
    assert isinstance(make_tracker("flow"), FlowTracker) and TRACKERS["flow"] is FlowTracker
    with pytest.raises(ConfigError):
        make_tracker("xmem")
    with pytest.raises(ConfigError):
        FlowTrackerConfig(depth_tolerance=0.0)
    rgb, d, m = three_boxes.render()
    with pytest.raises(InputError):
        FlowTracker().track(rgb, d, rgb, d, three_boxes.K, m.astype(np.uint8))
    with pytest.raises(InputError):
        FlowTracker().track(rgb, d, rgb, d, three_boxes.K, m[:, :-1])


def test_agreement_reports_hidden_objects(three_boxes):
    s = three_boxes
    poses = list(s.rest_poses)
    poses[0] = moved(poses[0], dx=-0.07, dy=0.03, yaw_deg=5.0)  # partly behind the tall box
    r, _, _ = _track(s, poses)
    assert r.agreement.shape == (3,) and r.agreement[1] > 0.95 and r.agreement[2] > 0.95
    assert 0.3 < r.agreement[0] < 0.9


def test_empty_mask_is_carried_untracked(three_boxes):
    s = three_boxes
    rgb, d, m = s.render()
    masks = np.concatenate([m, np.zeros_like(m[:1])])
    r = FlowTracker().track(rgb, d, rgb, d, s.K, masks)
    assert not r.tracked[3] and not r.moved[3] and not r.masks_next[3].any()
    assert r.tracked[:3].all()


def test_a_look_alike_in_depth_of_another_colour_does_not_confirm_an_object():
    """Two boxes of one shape trade places: the depth images are identical, so depth alone would confirm each box
    where it stood; their colours say that neither is there any more."""
    from tracking_scenes import BoxSpec, TabletopRenderer

    scene = TabletopRenderer([BoxSpec((0.03, 0.03, 0.03), (0.0, 0.0), 0.0, (0.8, 0.3, 0.2), (0.4, 0.2, 0.1)),
                              BoxSpec((0.03, 0.03, 0.03), (-0.065, 0.0), 0.0, (0.2, 0.3, 0.8), (0.1, 0.1, 0.4))])
    try:
        rgb0, d0, m0 = scene.render()
        rgb1, d1, _ = scene.render([scene.rest_poses[1], scene.rest_poses[0]])
    finally:
        scene.close()
    assert np.array_equal(d0, d1)
    depth_only = FlowTracker(FlowTrackerConfig(colour_tolerance=None)).track(rgb0, d0, rgb1, d1, scene.K, m0)
    assert (depth_only.agreement > 0.9).all()
    r = FlowTracker().track(rgb0, d0, rgb1, d1, scene.K, m0)
    assert (r.agreement < 0.3).all(), r.agreement
    with pytest.raises(ConfigError):
        FlowTrackerConfig(colour_tolerance=0.0)
