"""The world-model API: the planner and the update's observation model see the same predicted outcomes."""

import jax
import numpy as np
import pytest
from toy_beliefs import toy_belief

from eos_pomdp import belief as B
from eos_pomdp.bench.planner import flush_boxes_belief
from eos_pomdp.errors import InputError
from eos_pomdp.models.rollout import (RolloutConfig, WorldModel, WorldPrediction, belief_worlds,
                                      hypothesis_log_likelihoods, predict_push, simulate)
from eos_pomdp.models.simulate import PushBatch
from eos_pomdp.planner import PlannerConfig, plan
from eos_pomdp.push import Push

ROLLOUT = RolloutConfig(worlds=4, engine="native")


@pytest.fixture(scope="module")
def scene():
    return flush_boxes_belief(1)


def test_predict_push_equals_the_planners_prediction_of_the_same_candidate(scene):
    belief, _, _ = scene
    res = plan(belief, jax.random.key(0), PlannerConfig(actions=3, rollout=ROLLOUT), keep_depth=True)
    push = res.candidates.as_push(res.index)
    pred = predict_push(belief, push, ROLLOUT)
    np.testing.assert_allclose(pred.depth, res.depth[:, res.index], atol=1e-6)
    assert pred.choice.shape[0] == pred.active.shape[0] == len(pred.log_prob) == len(res.worlds)
    assert (pred.depth != pred.settled).any()  # the push changes what the camera sees; standing still does not
    assert pred.transforms.shape == pred.active.shape + (4, 4)
    still = pred.transforms[~pred.active]
    np.testing.assert_array_equal(still, np.broadcast_to(np.eye(4), still.shape))  # objects a world lacks stay
    assert not np.allclose(pred.transforms[pred.active], np.eye(4))  # the pushed ones do
    again = predict_push(belief, push, ROLLOUT, worlds=res.belief_worlds)  # the planner's worlds, not rebuilt
    np.testing.assert_array_equal(again.depth, pred.depth)
    np.testing.assert_array_equal(again.transforms, pred.transforms)


def test_rollout_shapes_motion_and_one_call_equals_the_model(scene):
    belief, depth, _ = scene
    worlds = belief_worlds(belief, ROLLOUT, depth)
    n = len(worlds.objects)
    assert worlds.membership.shape == (len(worlds.log_prob), n) and len(worlds.used) == n
    c = worlds.objects[0].vertices_table.mean(axis=0)
    pushes = PushBatch(np.array([[c[0] - 0.07, c[1], 0.0]] * 2), np.array([[1.0, 0.0, 0.0]] * 2),
                       np.array([0.06, 0.0]), np.full(2, 0.02))
    with WorldModel(worlds.objects, worlds.membership, belief.camera_from_table, belief.camera(), ROLLOUT) as model:
        out = model.rollout(pushes)
    W = len(worlds.membership)
    assert out.depth.shape == (W, 2, ROLLOUT.height, ROLLOUT.width) and out.motion.shape == (W, 2, n)
    assert not out.unstable.any()
    assert (out.motion[~np.repeat(worlds.membership[:, None], 2, axis=1)] == 0).all()  # absent objects stay put
    assert out.motion[:, 0].max(axis=-1).min() > 0.005 and out.motion[:, 1].max() < 0.005  # moved vs stood still
    # each object's rigid motion takes its body origin to where it ended: as far as its displacement
    assert out.transforms.shape == (W, 2, n, 4, 4)
    origin = np.array([o.position for o in worlds.objects])
    moved = np.einsum("wknij,nj->wkni", out.transforms[..., :3, :3], origin) + out.transforms[..., :3, 3]
    np.testing.assert_allclose(np.linalg.norm(moved - origin, axis=-1), out.motion, atol=1e-6)
    R = out.transforms[..., :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    again = simulate(worlds.objects, worlds.membership, pushes, belief.camera_from_table, belief.camera(), ROLLOUT)
    np.testing.assert_array_equal(again.depth, out.depth)


def test_rollout_rejects_a_membership_of_the_wrong_shape_and_a_camera_frame_push(scene):
    belief, _, _ = scene
    worlds = belief_worlds(belief, ROLLOUT)
    with pytest.raises(InputError):
        WorldModel(worlds.objects, worlds.membership[:, :1], belief.camera_from_table, belief.camera(), ROLLOUT)
    with pytest.raises(InputError):
        predict_push(belief, Push(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.03, 0.02, "camera"), ROLLOUT)


def test_hypothesis_likelihoods_are_max_marginals_and_reweight_towards_the_better_world():
    b = toy_belief()
    choice = np.array([[0, -1], [1, -1]], np.int32)
    pred = WorldPrediction(choice, np.zeros((2, 8), bool), np.log([0.5, 0.5]), np.zeros((2, 3, 4)),
                           np.zeros((2, 3, 4)))
    table = hypothesis_log_likelihoods(b, pred, np.array([-1.0, 3.0]))
    assert table[0, 0] == -1.0 and table[0, 1] == 3.0 and table[0, 2] == -1.0  # unseen: the region's worst
    assert (table[1] == 0).all()  # invalid region
    new, _ = B.reweight(b, table)
    assert np.exp(float(new.log_weight[0, 1])) == pytest.approx(np.exp(3) / (np.exp(3) + np.exp(-1)), rel=1e-5)


def test_expected_observation_changes_only_where_the_world_predicts_a_change():
    settled = np.full((1, 3, 4), 0.7, np.float32)
    after = settled.copy()
    after[0, 1, 1] = 0.65
    after[0, 2, 2] = 0.705  # below the change threshold: the previous observation is expected there
    pred = WorldPrediction(np.zeros((1, 1), np.int32), np.zeros((1, 8), bool), np.zeros(1), after, settled)
    previous = np.full((3, 4), 0.8, np.float32)
    exp = pred.expected_observation(previous, 0.01)
    assert exp[0, 1, 1] == pytest.approx(0.65)
    assert exp[0, 2, 2] == pytest.approx(0.8) and exp[0, 0, 0] == pytest.approx(0.8)
