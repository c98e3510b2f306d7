"""Lookahead: horizon 1 is the greedy planner's choice; horizon 2 values a push by its best follow-up, simulated from
the worlds' states after it; the imagined updates compile once."""

import dataclasses

import jax
import numpy as np
import pytest

from eos_pomdp.bench.compiles import CompileCounter
from eos_pomdp.bench.planner import flush_boxes_belief
from eos_pomdp.errors import ConfigError
from eos_pomdp.models.rollout import RolloutConfig
from eos_pomdp.planner import LookaheadConfig, PlannerConfig, depth_discrepancy, plan, plan_on_models
from toy_beliefs import line_candidates

CONFIG = PlannerConfig(actions=16, rollout=RolloutConfig(worlds=4, engine="native"))
#: The greedy planner's chosen candidates before lookahead existed (``CONFIG``; flush boxes with 1 or 2 regions,
#: keys 0 and 1): the cases whose best and second best objectives differ by more than 5 %.
GREEDY = {(1, 0): 12, (2, 0): 12, (2, 1): 8}


@pytest.mark.parametrize("regions", [1, 2])
def test_horizon_one_chooses_as_the_greedy_planner(regions):
    belief, _, _ = flush_boxes_belief(regions)
    for key in (0, 1):
        res = plan(belief, jax.random.key(key), CONFIG, keep_depth=True)
        assert res.lookahead is None and CONFIG.horizon == 1 and not CONFIG.imagines
        np.testing.assert_array_equal(res.objective, depth_discrepancy(res.depth))
        greedy = np.argmax(np.where(res.feasible, res.objective + res.moves_all - 2.0 * res.unstable, -np.inf))
        assert res.index == greedy
        if (regions, key) in GREEDY:
            assert res.index == GREEDY[regions, key]
        same = plan(belief, jax.random.key(key), dataclasses.replace(CONFIG, horizon=1, objective="discrepancy"))
        np.testing.assert_array_equal(same.push.start, res.push.start)
        np.testing.assert_array_equal(same.push.direction, res.push.direction)


def test_horizon_two_values_a_push_by_the_follow_up_it_leaves():
    """Two flush boxes, "one box" or "two halves": a push along x moves both readings alike (it tells little), a
    push along y on the −x half shears the halves apart (it tells). After the x push the y push still tells, so
    the x push's value is its gain plus the y push's, discounted; the y push still wins."""
    belief, _, centres = flush_boxes_belief(1)
    x0, y0 = centres[0, :2]
    lines = [((centres[:, 0].min() - 0.05, y0), (1.0, 0.0)), ((x0, y0 - 0.05), (0.0, 1.0))]
    config = PlannerConfig(actions=2, rollout=CONFIG.rollout, horizon=2, objective="info_gain",
                           lookahead=LookaheadConfig(follow_ups=2))
    res = plan(belief, jax.random.key(0), config, candidates=line_candidates(lines, [0, 1]))
    info = res.lookahead
    along_x, along_y = info.gain
    assert along_y > 0.6 > 0.5 > along_x  # log 2 = 0.69 nats: the y push all but settles the region
    assert res.index == 1 and sorted(info.follow_ups) == [0, 1]
    assert (info.best[0] == 1).all() and info.follow_value[0] > 0.2  # after x, push along y
    np.testing.assert_allclose(res.objective, info.one_step + config.lookahead.discount * info.follow_value)
    assert (info.one_step > info.gain).all() and (info.one_step < info.gain + 1e-2).all()  # millimetres break ties
    first = len(res.worlds) * 2 * 2  # the candidates and their still sticks in every world
    assert info.simulated_rows + info.reused_rows == len(res.worlds) * 2 * 2
    assert 0 < info.simulated_rows and res.simulated_rows <= first + info.simulated_rows


def test_a_second_horizon_two_plan_compiles_nothing():
    belief, _, _ = flush_boxes_belief(1)
    config = dataclasses.replace(CONFIG, actions=4, horizon=2, lookahead=LookaheadConfig(follow_ups=2))
    first = plan(belief, jax.random.key(0), config)
    assert first.lookahead.follow_ups.shape == (2,) and first.feasible[first.index]
    with CompileCounter() as counter:
        res = plan(belief, jax.random.key(1), config)
    assert counter.count == 0, counter.by_name
    assert res.push.frame == "table" and np.isfinite(res.objective).all()
    assert res.lookahead.best.shape == (len(res.candidates), len(res.worlds))
    assert set(res.lookahead.best.ravel()) <= set(res.lookahead.follow_ups) | {-1}


def test_imagining_needs_hypotheses_and_configs_are_checked():
    belief, _, _ = flush_boxes_belief(1)
    from eos_pomdp.models import box_object

    box = box_object([0.0, 0.0, 0.025], [0.05, 0.025, 0.025])
    with pytest.raises(ConfigError, match="hypotheses="):
        plan_on_models(jax.random.key(0), [box], np.ones((1, 1), bool), np.array([0]), box.vertices_table,
                       belief.camera_from_table, belief.camera(), dataclasses.replace(CONFIG, horizon=2))
    for bad in (dict(horizon=3), dict(objective="entropy")):
        with pytest.raises(ConfigError):
            PlannerConfig(**bad)
    with pytest.raises(ConfigError):
        LookaheadConfig(discount=0.0)
