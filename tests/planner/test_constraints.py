"""What a robot program needs around ``plan``: pushes in the base frame, feasibility constraints that mask candidates
before the choice, and the stopping rule; on "one box" versus "two flush boxes along x"."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eos_pomdp import belief as B
from eos_pomdp.bench.planner import flush_boxes_belief
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.frames import Extrinsics
from eos_pomdp.models import box_object
from eos_pomdp.models.rollout import RolloutConfig
from eos_pomdp.planner import (MIN_ENTROPY_NATS, MIN_GAIN_M, InfeasiblePushError, PlannerConfig, PushConstraints,
                               Workspace, plan, table_hull)
from eos_pomdp.planner.candidates import Candidates
from eos_pomdp.push import Push

CONFIG = PlannerConfig(actions=8, rollout=RolloutConfig(worlds=4, engine="native"))


@pytest.fixture(scope="module")
def scene():
    return flush_boxes_belief(1)


def lines_candidates(lines, height=0.02, distance=0.055):
    """Candidates for (start xy, direction xy) lines (table frame)."""
    n = len(lines)
    start = np.array([[x, y, 0.0] for (x, y), _ in lines])
    direction = np.array([[dx, dy, 0.0] for _, (dx, dy) in lines])
    return Candidates(start, direction, np.full(n, distance), np.full(n, height), np.zeros(n, int), np.full(n, 0.04))


def xy_lines(centres):
    """An x push through both halves, and a y push on the −x half (the more informative one)."""
    x0, y0 = centres[0, :2]
    return [((centres[:, 0].min() - 0.05, y0), (1.0, 0.0)), ((x0, y0 - 0.05), (0.0, 1.0))]


def rotation_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# -- extrinsics ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("matrix", [
    np.eye(3),                                          # not 4×4
    np.diag([1.0, 1.0, 1.0, 2.0]),                      # last row
    np.diag([1000.0, 1000.0, 1000.0, 1.0]),             # scaled (millimetres)
    np.diag([1.0, 1.0, -1.0, 1.0]),                     # a reflection
    np.where(np.eye(4) > 0, np.nan, 0.0),               # NaN
    [["a"] * 4] * 4,                                    # not numbers
])
def test_extrinsics_reject_what_is_not_a_rigid_transform(matrix):
    with pytest.raises(InputError):
        Extrinsics(matrix)


def test_extrinsics_transform_points_and_pushes_and_round_trip(tmp_path):
    extr = Extrinsics.from_rotation_translation(rotation_z(0.3), [0.5, -0.1, 0.8])
    p = np.array([[0.1, 0.2, 0.3]])
    np.testing.assert_allclose(extr.points_to_base(p), p @ rotation_z(0.3).T + [0.5, -0.1, 0.8])
    np.testing.assert_allclose(extr.camera_from_base @ extr.base_from_camera, np.eye(4), atol=1e-12)
    push = Push([0.1, 0.2, 0.3], [1.0, 0.0, 0.0], 0.05, 0.02, "camera")
    base = extr.to_base(push)
    assert base.frame == "base" and base.distance == push.distance and base.height == push.height
    np.testing.assert_allclose(base.end, extr.points_to_base(push.end[None])[0], atol=1e-12)
    extr.save(tmp_path / "x.json")
    np.testing.assert_array_equal(Extrinsics.load(tmp_path / "x.json").base_from_camera, extr.base_from_camera)
    with pytest.raises(InputError):
        Extrinsics.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{\"base_from_camera\": ")
    with pytest.raises(InputError):
        Extrinsics.load(tmp_path / "bad.json")
    with pytest.raises(InputError):  # a table-frame push needs camera_from_table
        extr.to_base(Push([0, 0, 0], [1, 0, 0], 0.05, 0.02, "table"))


def test_plan_gives_the_push_in_the_base_frame(scene):
    belief, _, centres = scene
    extr = Extrinsics.from_rotation_translation(rotation_z(np.pi / 2) @ np.diag([1.0, -1.0, -1.0]), [0.6, 0.0, 0.7])
    res = plan(belief, jax.random.key(0), CONFIG, candidates=lines_candidates(xy_lines(centres)), extrinsics=extr)
    T = extr.base_from_camera @ belief.camera_from_table
    np.testing.assert_allclose(res.push_base.start, T[:3, :3] @ res.push.start + T[:3, 3], atol=1e-9)
    np.testing.assert_allclose(res.push_base.direction, T[:3, :3] @ res.push.direction, atol=1e-9)
    assert res.push_base.frame == "base"
    assert plan(belief, jax.random.key(0), CONFIG, candidates=lines_candidates(xy_lines(centres))).push_base is None


# -- feasibility --------------------------------------------------------------------------------------------------
def test_constraints_check_workspace_table_edge_and_clearance():
    target, other = box_object([0.0, 0.0, 0.03], [0.02, 0.02, 0.03]), box_object([0.0, 0.09, 0.03], [0.02, 0.02, 0.03])
    low = box_object([0.1, 0.0, 0.005], [0.02, 0.02, 0.005])  # 1 cm high: the tip at 2 cm passes over it
    objects = [target, other, low]
    # 0: +x from the left of the target; 1: +y, towards the other box; 2: −x across the low box
    cand = lines_candidates([((-0.06, 0.0), (1.0, 0.0)), ((0.0, -0.06), (0.0, 1.0)), ((0.16, 0.0), (-1.0, 0.0))],
                            distance=0.12)
    c = PushConstraints(workspace=Workspace([-0.07, -0.07, 0.0], [0.07, 0.05, 0.1], frame="table"))
    f = c.check(cand, objects, np.array([0]), pusher_radius=0.01)
    assert f.workspace.tolist() == [True, False, False] and f.clear.all() and f.table.all()
    f = PushConstraints(clearance=0.01).check(cand, objects, np.array([0]), pusher_radius=0.01)
    assert f.clear.tolist() == [True, False, True]  # the +y path reaches the other box; the low box is passed over
    assert PushConstraints(clearance=0.01).check(cand, objects, np.array([0, 1]), pusher_radius=0.01).clear.all()
    hull = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.07], [-0.1, 0.07]])
    f = PushConstraints(table_margin=0.02).check(cand, objects, np.array([0]), pusher_radius=0.01, table_hull=hull)
    assert f.table.tolist() == [True, False, False]  # 1 ends 1 cm, 2 starts 6 cm from the edge
    assert "the table edge rejects 2 of 3" in f.explain()
    with pytest.raises(InputError):  # a base-frame workspace needs extrinsics
        PushConstraints(workspace=Workspace([-1, -1, -1], [1, 1, 1])).check(cand, objects, [0], pusher_radius=0.01)
    for bad in (dict(table_margin=-0.01), dict(clearance=float("nan")), dict(workspace=([0, 0, 0], [1, 1, 1]))):
        with pytest.raises(ConfigError):
            PushConstraints(**bad)
    with pytest.raises(ConfigError):
        Workspace([0, 0, 0], [1, -1, 1])


def test_infeasible_candidates_are_never_chosen(scene):
    belief, _, centres = scene
    lines = xy_lines(centres)
    free = plan(belief, jax.random.key(0), CONFIG, candidates=lines_candidates(lines))
    assert free.index == 1 and free.feasible.all()  # the y push tells the worlds apart best
    # a workspace that holds the x push's path but not the y push's start
    ys = [lines[0][0][1] - 0.03, lines[0][0][1] + 0.03]
    box = Workspace([-0.5, ys[0], -0.1], [0.5, ys[1], 0.5], frame="table")
    config = dataclasses.replace(CONFIG, constraints=PushConstraints(workspace=box))
    res = plan(belief, jax.random.key(0), config, candidates=lines_candidates(lines))
    assert res.feasible.tolist() == [True, False] and res.index == 0
    assert res.objective[1] > res.objective[0]  # chosen despite the lower objective
    nowhere = dataclasses.replace(CONFIG, constraints=PushConstraints(
        workspace=Workspace([5.0, 5.0, 0.0], [6.0, 6.0, 1.0], frame="table")))
    with pytest.raises(InfeasiblePushError, match="the workspace rejects 2 of 2"):
        plan(belief, jax.random.key(0), nowhere, candidates=lines_candidates(lines))


def test_a_region_with_no_feasible_push_is_passed_over_for_the_next():
    belief, depth, centres = flush_boxes_belief(2)  # two equally uncertain regions at x < 0 and x > 0
    assert int(B.most_uncertain_region(belief)[0]) == 0
    assert plan(belief, jax.random.key(0), CONFIG, depth=depth).region == 0
    right = Workspace([0.0, -0.5, -0.1], [0.5, 0.5, 0.5], frame="table")  # holds region 1 only
    res = plan(belief, jax.random.key(0), dataclasses.replace(CONFIG, constraints=PushConstraints(workspace=right)),
               depth=depth)
    assert res.region == 1 and res.passed_over == (0,) and res.feasible.any()
    assert res.push.start[0] >= 0.0 and res.push.end[0] >= 0.0 and res.entropy == pytest.approx(np.log(2), abs=1e-5)
    nowhere = dataclasses.replace(CONFIG, constraints=PushConstraints(
        workspace=Workspace([5.0, 5.0, 0.0], [6.0, 6.0, 1.0], frame="table")))
    with pytest.raises(InfeasiblePushError, match="no uncertain region.*region 0: .*region 1: "):
        plan(belief, jax.random.key(0), nowhere, depth=depth)


def test_the_table_hull_comes_from_the_depth_and_bounds_the_pushes(scene):
    belief, depth, centres = scene
    hull = table_hull(depth, belief.camera(), np.asarray(belief.table_from_camera))
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    assert (lo < centres[:, :2].min(axis=0)).all() and (hi > centres[:, :2].max(axis=0)).all()
    config = dataclasses.replace(CONFIG, constraints=PushConstraints(table_margin=0.0))
    res = plan(belief, jax.random.key(1), config, depth=depth)
    assert res.feasible.all()  # every sampled push starts near the boxes, well inside the visible table
    far = dataclasses.replace(CONFIG, constraints=PushConstraints(table_margin=float(np.ptp(hull, axis=0).max())))
    with pytest.raises(InfeasiblePushError):
        plan(belief, jax.random.key(1), far, depth=depth)
    with pytest.raises(InputError):
        table_hull(np.zeros_like(depth), belief.camera(), np.asarray(belief.table_from_camera))


# -- stopping rule ------------------------------------------------------------------------------------------------
def test_the_stopping_rule_says_when_nothing_is_worth_pushing(scene):
    belief, depth, _ = scene  # one region, weights 0.5 / 0.5: log 2 nats
    res = plan(belief, jax.random.key(2), CONFIG, depth=depth)
    assert res.gain == res.objective[res.index] > MIN_GAIN_M and res.worth_pushing
    assert res.entropy == pytest.approx(np.log(2), abs=1e-5) and np.log(2) > MIN_ENTROPY_NATS
    strict = dataclasses.replace(CONFIG, min_gain=float(res.objective.max()))
    assert not plan(belief, jax.random.key(2), strict, depth=depth).worth_pushing
    # evidence for the two cubes: 99 % sure, the worlds still differ but the region is settled
    sure, _ = B.reweight(belief, jnp.zeros(belief.log_weight.shape).at[0, 1].set(np.log(99.0)))
    settled = plan(sure, jax.random.key(2), CONFIG, depth=depth)
    assert settled.gain > MIN_GAIN_M and settled.entropy < MIN_ENTROPY_NATS and not settled.worth_pushing
    resolved = B.merge_hypotheses(belief, 0, 0, 1)  # one reading left: no uncertain region
    assert resolved.num_regions == 0
    done = plan(resolved, jax.random.key(2), CONFIG, depth=depth)
    assert done.gain == 0.0 and done.entropy == 0.0 and not done.worth_pushing
    for bad in (dict(min_gain=-1.0), dict(min_entropy=float("inf"))):
        with pytest.raises(ConfigError):
            PlannerConfig(**bad)
