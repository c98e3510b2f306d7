"""Reconstruction: a box seen from one side, completion towards the table or onto a support, free-space carving into
parts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eos_pomdp.camera import Intrinsics, backproject
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.models import (BatchedScene, DepthView, ObjectModel, PartGeometry, ReconstructionConfig, box_object,
                              camera_arrays, hull_vertices, look_at, reconstruct_object, render_depth, support_floor,
                              table_depth, tile_size)

render = jax.jit(render_depth, static_argnames=("width", "height", "tile"))

K = Intrinsics(240, 240, 79.5, 59.5, 160, 120)
CAMERA = look_at([0.1, -0.45, 0.4], [0.03, 0.0, 0.03])


def observe(boxes):
    """Depth of boxes on the table, and each box's visible points in the table frame."""
    geom = PartGeometry.from_parts([b.planes[0] for b in boxes], [b.parts[0] for b in boxes], list(range(len(boxes))),
                                   max_planes=6, max_vertices=8)
    poses = jnp.asarray([np.r_[b.position, 1, 0, 0, 0] for b in boxes], jnp.float32)
    kw = dict(width=K.width, height=K.height, tile=tile_size([b.vertices_table for b in boxes], CAMERA, K))
    cam = (jnp.asarray(CAMERA, jnp.float32), jnp.asarray(camera_arrays(K)))
    depth = np.asarray(render(poses, jnp.arange(len(boxes)), geom, *cam, jnp.asarray(table_depth(CAMERA, K)),
                                    **kw)).reshape(K.height, K.width)
    inv = np.linalg.inv(CAMERA)
    clouds = []
    for i in range(len(boxes)):
        alone = np.asarray(render(poses, jnp.array([i]), geom, *cam, jnp.zeros(K.width * K.height), **kw))
        mask = (np.abs(alone.reshape(depth.shape) - depth) < 1e-5) & (depth > 0)
        clouds.append(backproject(depth, K, mask) @ inv[:3, :3].T + inv[:3, 3])
    return depth, clouds


def test_box_seen_from_one_side_has_the_true_volume():
    box = box_object([0.0, 0.0, 0.035], [0.04, 0.03, 0.035])
    depth, (points,) = observe([box])
    assert points[:, 1].max() < 0.03 - 1e-3 or points[:, 0].max() < 0.04  # only some faces are visible
    model = reconstruct_object(points, DepthView(depth, K, CAMERA))
    assert abs(model.volume - box.volume) / box.volume < 0.3
    assert len(model.parts) == 1 and all(len(p) <= ReconstructionConfig().max_vertices for p in model.parts)
    assert model.mass == pytest.approx(model.volume * ReconstructionConfig().density)
    assert model.height == pytest.approx(0.07, abs=0.003)


def test_top_box_of_a_stack_rests_on_the_lower_box():
    low, top = box_object([0.0, 0.0, 0.02], [0.05, 0.04, 0.02]), box_object([0.0, 0.0, 0.055], [0.025, 0.02, 0.015])
    depth, (low_pts, top_pts) = observe([low, top])
    obs = DepthView(depth, K, CAMERA)
    base = reconstruct_object(low_pts, obs)
    through = reconstruct_object(top_pts, obs)
    rests = reconstruct_object(top_pts, obs, supports=[base])
    assert through.vertices_table[:, 2].min() < 0.005  # completed down to the table, through the lower box
    assert rests.vertices_table[:, 2].min() == pytest.approx(0.04, abs=0.004)  # on the lower box's top
    assert abs(rests.volume - top.volume) / top.volume < 0.3
    # A support beside the object (no part under its points) changes nothing; points far below a top stay put.
    aside = box_object([0.3, 0.0, 0.02], [0.05, 0.04, 0.02])
    assert not support_floor(top_pts, [aside]).any()
    assert support_floor(np.array([[0.0, 0.0, 0.01], [0.0, 0.0, 0.038]]), [low]).tolist() == pytest.approx([0, 0.038])


def test_hull_bridging_a_seen_gap_is_split_into_parts():
    a, b = box_object([0.0, 0.0, 0.035], [0.03, 0.03, 0.035]), box_object([0.12, 0.0, 0.035], [0.03, 0.03, 0.035])
    depth, clouds = observe([a, b])
    merged = np.concatenate(clouds)  # a wrong "one object" hypothesis of both boxes
    carved = reconstruct_object(merged, DepthView(depth, K, CAMERA))
    blind = reconstruct_object(merged)
    assert len(carved.parts) == 2 and len(blind.parts) == 1
    assert abs(carved.volume - (a.volume + b.volume)) / (a.volume + b.volume) < 0.3
    assert blind.volume > 1.3 * (a.volume + b.volume)  # the single hull fills the gap the camera saw


def test_hull_vertex_budget_and_bad_input():
    rng = np.random.default_rng(0)
    sphere = rng.normal(size=(2000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    assert len(hull_vertices(sphere, 20)) <= 20
    with pytest.raises(InputError):
        reconstruct_object(np.zeros((3, 3)))
    with pytest.raises(InputError):
        hull_vertices(np.c_[rng.normal(size=(50, 2)), np.zeros(50)], 16)  # coplanar
    with pytest.raises(ConfigError):
        ReconstructionConfig(max_vertices=65)
    # a thin plate seen from its base: its extreme corners (the first picked) lie in one plane, which has no hull;
    # the budget still gives a solid one that reaches the plate's top
    grid = np.stack(np.meshgrid(np.linspace(0, 0.06, 13), np.linspace(0, 0.04, 9)), -1).reshape(-1, 2)
    plate = np.r_[np.c_[grid, np.zeros(len(grid))], [[0.03, 0.02, 0.004]]]
    v = hull_vertices(plate, 4)
    assert len(v) == 4 and v[:, 2].max() == pytest.approx(0.004)


def test_points_in_one_plane_but_for_rounding_are_no_solid_and_a_vertical_face_becomes_a_plate():
    rng = np.random.default_rng(1)
    # a face in one plane but for rounding: qhull in double precision would accept it, MuJoCo's compiler would not
    flat = np.c_[rng.uniform(-0.03, 0.03, (40, 2)), np.full(40, 0.02) + rng.normal(scale=1e-15, size=40)]
    with pytest.raises(InputError, match="one plane"):
        hull_vertices(flat, 16)
    # a box's front face seen head-on: its points and their completion down to the table lie in one vertical plane
    xz = np.stack(np.meshgrid(np.linspace(0.0, 0.05, 11), np.linspace(0.005, 0.04, 8)), -1).reshape(-1, 2)
    face = np.c_[xz[:, 0], np.zeros(len(xz)), xz[:, 1]]
    model = reconstruct_object(face)
    thickness = ReconstructionConfig().min_thickness
    assert model.volume == pytest.approx(0.05 * 0.04 * thickness, rel=0.05)  # down to the table: 4 cm tall
    BatchedScene([model], np.ones((1, 1), bool))  # compiles: the part is a solid
    with pytest.raises(InputError, match="one line"):  # a vertical line: its completion stays on it
        reconstruct_object(np.c_[np.zeros(20), np.zeros(20), np.linspace(0.01, 0.05, 20)])


def test_a_shape_mujoco_cannot_hull_is_a_typed_error():
    square = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.02, 0.02, 0.0], [0.0, 0.02, 0.0]])
    flat = ObjectModel(np.array([0.0, 0.0, 0.01]), (square,), (np.zeros((1, 4)),), 0.0, 0.0)
    with pytest.raises(InputError, match="do not compile"):
        BatchedScene([flat], np.ones((1, 1), bool))
