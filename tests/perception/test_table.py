"""The table plane fit and the object mask above it."""

import numpy as np
import pytest
import synth
from scipy.ndimage import binary_erosion

from eos_pomdp.camera import pixel_grid_points
from eos_pomdp.errors import ConfigError, NoTablePlaneError
from eos_pomdp.perception.table import TableConfig, fit_table, foreground_mask, object_mask


def test_plane_fit_is_accurate_under_noise():
    rgb, depth, label, K = synth.render([], 160, 120, noise=0.002, seed=1)
    plane = fit_table(depth, K)
    _, T = synth.camera(160, 120)
    up_cam = T[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # world z in the camera frame
    assert plane.normal @ up_cam > np.cos(np.deg2rad(0.5))
    cam_height = T[2, 3]  # the camera is this far above the table
    assert abs(plane.offset - cam_height) < 0.002


def test_plane_fit_is_the_same_from_busy_threads():
    # The fit must not depend on the machine's load (Open3D's own RANSAC samples on several threads and does).
    from concurrent.futures import ThreadPoolExecutor

    rgb, depth, label, K = synth.render([synth.box(0, 0, 0.08, 0.08, 0.08)], 160, 120, noise=0.004, seed=3)
    with ThreadPoolExecutor(4) as pool:
        planes = list(pool.map(lambda _: fit_table(depth, K), range(8)))
    assert all(np.array_equal(p.normal, planes[0].normal) and p.offset == planes[0].offset
               and np.array_equal(p.hull, planes[0].hull) for p in planes)


def test_object_mask_fills_missing_edges_and_drops_speckle():
    rgb, depth, label, K = synth.render([synth.box(0, 0, 0.08, 0.08, 0.08)], 160, 120)
    plane = fit_table(depth, K)
    holes = depth.copy()
    inner = binary_erosion(label == 1, iterations=3)
    holes[inner & (np.arange(160)[None] % 9 == 0)] = 0.0  # thin dropouts inside the box
    speck = np.zeros_like(label, bool)
    speck[100, 10] = True
    holes[speck] -= 0.02  # one pixel 2 cm above the table
    fg = foreground_mask(holes, K, plane)
    obj = object_mask(holes, K, plane, min_px=5)
    assert fg[speck].all() and not obj[speck].any()
    lost = inner & (holes == 0)
    assert lost.any() and not fg[lost].any() and obj[lost].all()


def test_no_plane_and_bad_config():
    depth = np.random.default_rng(0).uniform(0.4, 3.0, (120, 160)).astype(np.float32)
    _, _, _, K = synth.render([], 160, 120)
    with pytest.raises(NoTablePlaneError):
        fit_table(depth, K)
    with pytest.raises(ConfigError):
        TableConfig(fill_px=-1)


def test_a_coplanar_surface_beyond_a_gap_is_not_the_table():
    """A chair seat or a shelf at the table's height beyond it (here: the far rows of the plane, behind a band
    without depth) joins the table's hull unless the table is the largest connected part of the inliers."""
    _, depth, _, K = synth.render([], 160, 120)
    depth[20:34] = 0.0  # a band with no depth between the table and a surface at its height beyond it
    far = np.zeros_like(depth, bool)
    far[13:19, 40:120] = True
    everything = fit_table(depth, K, TableConfig(connected_gap=0.0))
    table = fit_table(depth, K, TableConfig(connected_gap=0.05))
    pts = pixel_grid_points(depth, K)[far]

    def inside(plane):
        return plane.inside_hull(plane.to_table(pts)[:, :2], 0.0)

    assert inside(everything).all() and not inside(table).any()
    assert np.allclose(table.normal, everything.normal) and table.offset == pytest.approx(everything.offset)
    with pytest.raises(ConfigError, match="connected_gap"):
        TableConfig(connected_gap=-0.01)


def test_a_large_low_box_top_is_not_taken_for_the_table():
    """A flat box 9 cm tall whose top holds over 30 % of the table's points is a nearer parallel plane, as a table
    is in front of the floor. It lies too little above the table to be one, so the table stays the table; where
    any rise would do, the box's top is taken."""
    boxes = [synth.box(0.0, 0.05, 0.5, 0.36, 0.09)]
    _, depth, label, K = synth.render(boxes, 160, 120)
    table = fit_table(depth, K)
    top = fit_table(depth, K, TableConfig(min_table_rise=1e-6))
    pts = pixel_grid_points(depth, K)
    assert np.median(np.abs(table.height(pts[label == 0]))) < 0.005
    assert np.median(table.height(pts[label == 1])) == pytest.approx(0.09, abs=0.005)
    assert np.median(np.abs(top.height(pts[label == 1]))) < 0.005
    with pytest.raises(ConfigError, match="min_table_rise"):
        TableConfig(min_table_rise=0.0)


def test_the_table_under_a_crowd_of_boxes_of_one_height_is_the_table():
    """99 boxes 4 cm tall cover 85 % of the image: their tops are the largest plane, and the table seen between them
    the plane 4 cm below, which is the one they stand on."""
    boxes = [synth.box(x, y, 0.08, 0.08, 0.04) for x in np.arange(-0.5, 0.51, 0.1) for y in np.arange(-0.4, 0.41, 0.1)]
    _, depth, label, K = synth.render(boxes, 160, 120)
    table = fit_table(depth, K)
    pts = pixel_grid_points(depth, K)
    assert (label > 0).mean() > 0.8
    tops = np.percentile(table.height(pts[label > 0]), 90)  # the boxes' pixels are their tops and their sides
    assert tops == pytest.approx(0.04, abs=0.005)  # not 0: the tops are no table


def test_an_object_at_the_near_border_hides_its_table_and_still_stands_on_it():
    """A long box across the table's near edge hides the table under and in front of it: its footprint lies outside
    the hull of the table's visible points, but between them and the camera. With ``near_side`` it is foreground;
    furniture beyond the far edge is not changed by it."""
    boxes = [synth.box(0.0, -0.3, 1.2, 0.2, 0.12), synth.box(0.0, 0.6, 0.6, 0.2, 0.8, z0=-0.7)]
    _, depth, label, K = synth.render(boxes, 160, 120)
    table = fit_table(depth, K)
    seen = object_mask(depth, K, table)
    hull_only = object_mask(depth, K, table, TableConfig(near_side=False))
    assert not (hull_only & (label == 1)).any()
    assert (seen & (label == 1)).sum() > 0.8 * (label == 1).sum()
    assert np.array_equal(seen & (label == 2), hull_only & (label == 2))
