"""Rigid registration (the rigidity score), point fusion and the motion split."""

import numpy as np
import pytest

from eos_pomdp.camera import backproject
from eos_pomdp.errors import InputError
from eos_pomdp.tracking import (
    FlowTracker, RegistrationConfig, apply_transform, fuse_points, kabsch, ransac_rigid, register, seen_agreement,
    split_by_motion, split_mask_by_motion,
)

from tracking_scenes import box_surface_points, iou, moved, rigid, transform_error


def _l_shape(rng, n=3000):
    """An L-shaped rigid object (two boxes), camera-frame metres around z = 0.6 m; part labels 0/1."""
    a = box_surface_points((0.05, 0.02, 0.02), n // 2, rng, (0.0, 0.0, 0.6))
    b = box_surface_points((0.02, 0.04, 0.02), n - n // 2, rng, (-0.03, 0.06, 0.6))
    return np.concatenate([a, b]), np.repeat([0, 1], [len(a), len(b)])


def test_register_rigid_object_without_init():
    rng = np.random.default_rng(0)
    prev, _ = _l_shape(rng)
    true = rigid(25.0, (0.04, -0.01, 0.005))
    other, _ = _l_shape(rng)  # a different sampling of the same surface
    nxt = apply_transform(true, other) + rng.normal(0, 0.0005, other.shape)
    r = register(prev, nxt)
    dist, rot = transform_error(r.transform, true, prev)
    assert dist < 0.003 and rot < 2.0, (dist, rot)
    assert r.inlier_fraction > 0.95
    assert abs(r.displacement - np.linalg.norm(apply_transform(true, prev) - prev, axis=1).mean()) < 0.003
    assert 0.9 < r.fitness <= 1.0 and r.rmse < 0.005


def test_register_runs_on_an_open3d_without_a_thread_setting(monkeypatch):
    """Open3D before 0.20 has no ``utility.set_max_threads``: registration runs and gives the same transform."""
    import open3d

    rng = np.random.default_rng(1)
    prev, _ = _l_shape(rng)
    nxt = apply_transform(rigid(10.0, (0.02, 0.0, 0.0)), prev)
    expected = register(prev, nxt).transform
    for name in ("set_max_threads", "get_max_threads"):
        monkeypatch.delattr(open3d.utility, name, raising=False)
    np.testing.assert_allclose(register(prev, nxt).transform, expected, atol=1e-9)


def test_register_rendered_box_from_tracker_init(three_boxes):
    s = three_boxes
    poses = list(s.rest_poses)
    poses[0] = moved(poses[0], dx=0.02, dy=0.02, yaw_deg=10.0)
    rgb0, d0, m0 = s.render()
    rgb1, d1, m1 = s.render(poses)
    track = FlowTracker().track(rgb0, d0, rgb1, d1, s.K, m0)
    prev, nxt = backproject(d0, s.K, m0[0]), backproject(d1, s.K, track.masks_next[0])
    true = s.camera_motion(s.rest_poses[0], poses[0])
    for init in (track.transforms[0], None):
        r = register(prev, nxt, init=init)
        dist, rot = transform_error(r.transform, true, prev)
        assert dist < 0.005 and rot < 5.0, (init is None, dist, rot)
        assert r.inlier_fraction > 0.9


def test_two_parts_moved_differently_score_low_and_split_by_motion():
    rng = np.random.default_rng(1)
    prev, part = _l_shape(rng)
    t_a, t_b = rigid(0.0, (0.04, 0.0, 0.0)), rigid(10.0, (-0.02, 0.04, 0.0))  # a push that separates them
    nxt = np.where((part == 0)[:, None], apply_transform(t_a, prev), apply_transform(t_b, prev))
    nxt = nxt + rng.normal(0, 0.0005, nxt.shape)
    assert register(prev, nxt).inlier_fraction < 0.7
    rigid_next = apply_transform(t_a, prev) + rng.normal(0, 0.0005, prev.shape)
    assert register(prev, rigid_next).inlier_fraction > 0.95

    T, _ = ransac_rigid(prev, nxt, threshold=0.005, iterations=300, seed=0)
    split = split_by_motion(prev, nxt, T)
    assert split is not None
    truth = part == 0 if split.follows[part == 0].mean() > 0.5 else part == 1
    assert (split.follows == truth).mean() > 0.98 and not (split.follows & split.rest).any()
    assert split_by_motion(prev, rigid_next, t_a) is None  # nothing to split in a rigid object


def test_split_mask_by_motion_separates_flush_boxes(flush_pair):
    s = flush_pair
    poses = list(s.rest_poses)
    poses[0] = moved(poses[0], dx=-0.03, dy=0.02, yaw_deg=8.0)  # only the larger box moves
    rgb0, d0, m0 = s.render()
    rgb1, d1, _ = s.render(poses)
    union = m0.any(axis=0)
    track = FlowTracker().track(rgb0, d0, rgb1, d1, s.K, union[None])
    assert track.inlier_fraction[0] < 0.8
    split = split_mask_by_motion(union, d0, d1, s.K, track.flow, track.transforms[0])
    assert split is not None
    np.testing.assert_array_equal(split.follows | split.rest, union)
    pairs = max((iou(split.follows, m0[0]), iou(split.rest, m0[1])),
                (iou(split.follows, m0[1]), iou(split.rest, m0[0])), key=sum)
    assert min(pairs) > 0.85, pairs


def test_fuse_points_capacity_and_seed():
    rng = np.random.default_rng(2)
    a = box_surface_points((0.05, 0.03, 0.02), 4000, rng, (0, 0, 0.6))
    b = box_surface_points((0.05, 0.03, 0.02), 4000, rng, (0.01, 0, 0.6))
    fused = fuse_points(a, b, capacity=1000, seed=3)
    assert fused.shape == (1000, 3)
    np.testing.assert_array_equal(fused, fuse_points(a, b, capacity=1000, seed=3))
    assert not np.array_equal(fused, fuse_points(a, b, capacity=1000, seed=4))
    roomy = fuse_points(a, b, capacity=100000, seed=3, voxel_size=0.004)
    assert 1000 < len(roomy) < len(a) + len(b)
    d = np.min(np.linalg.norm(roomy[:, None] - np.concatenate([a, b])[None, ::7], axis=-1), axis=1)
    assert np.percentile(d, 95) < 0.01  # every fused point stands for input points nearby
    assert len(fuse_points(a, np.zeros((0, 3)), capacity=50, seed=0)) == 50


def test_kabsch_and_seeded_ransac():
    rng = np.random.default_rng(3)
    src = rng.uniform(-0.05, 0.05, (400, 3)) + [0, 0, 0.6]
    true = rigid(30.0, (0.02, 0.01, -0.01), axis="y")
    dst = apply_transform(true, src)
    np.testing.assert_allclose(kabsch(src, dst), true, atol=1e-9)
    bad = rng.random(len(src)) < 0.4
    dst[bad] += rng.normal(0, 0.05, (bad.sum(), 3))
    T, inliers = ransac_rigid(src, dst, threshold=0.005, iterations=300, seed=0)
    np.testing.assert_allclose(T, true, atol=1e-6)
    assert (inliers == ~bad).mean() > 0.99
    T2, _ = ransac_rigid(src, dst, threshold=0.005, iterations=300, seed=0)
    np.testing.assert_array_equal(T, T2)


def test_register_is_deterministic_and_validates():
    rng = np.random.default_rng(4)
    prev, part = _l_shape(rng)
    nxt = apply_transform(rigid(15.0, (0.02, 0.0, 0.0)), prev)
    a, b = register(prev, nxt), register(prev, nxt)
    np.testing.assert_array_equal(a.transform, b.transform)
    assert a.inlier_fraction == b.inlier_fraction
    with pytest.raises(InputError):
        register(prev[:2], nxt)
    with pytest.raises(InputError):
        register(prev[:, :2], nxt)
    with pytest.raises(InputError):
        register(prev, nxt, init=np.eye(3))
    with pytest.raises(ValueError):
        RegistrationConfig(inlier_distance=-1.0)


def test_seen_agreement_confirms_a_rigid_motion_and_contradicts_a_whole_whose_parts_moved_apart(flush_pair):
    s = flush_pair
    poses = list(s.rest_poses)
    poses[1] = moved(poses[1], dx=0.03, yaw_deg=15.0)  # the small box pushed away and turned; the large one stays
    _, d0, m0 = s.render()
    _, d1, _ = s.render(poses)
    big, small = backproject(d0, s.K, m0[0]), backproject(d0, s.K, m0[1])
    T_small = s.camera_motion(s.rest_poses[1], poses[1])
    assert seen_agreement(big, np.eye(4), d1, s.K, 0.006) > 0.95
    assert seen_agreement(small, T_small, d1, s.K, 0.006) > 0.95  # its turned-away face is hidden, not wrong
    whole = np.concatenate([big, small])
    for T in (np.eye(4), T_small):  # one rigid motion for both: the camera sees through where one part should be
        assert seen_agreement(whole, T, d1, s.K, 0.006) < 0.85
    assert seen_agreement(small, np.eye(4), np.zeros_like(d1), s.K, 0.006) == 0.0  # nothing seen, no evidence
