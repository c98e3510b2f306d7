"""The episode loop (eos_pomdp.loop) on hand-built simulator scenes: bad input, determinism. The update's steps are
tested in tests/posterior, the world models' predictions in tests/models/test_rollout.py."""

from __future__ import annotations

import numpy as np
import pytest

from eos_pomdp.errors import InputError
from eos_pomdp.loop import EOS, run_episode
from eos_pomdp.posterior import UpdateConfig
from eos_pomdp.push import Push
from eos_pomdp.sim import TabletopSim, single_box, two_flush_boxes
from sim_pushes import CAMERA, pushed

RIGIDITY = UpdateConfig.for_observation("rigidity")


@pytest.fixture(scope="module")
def single():
    return pushed(single_box(), 0.0)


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


def test_policies_plan_with_their_horizon_and_task():
    """eos_ig ranks by information gain, eos_h2 also plans two pushes ahead, eos_task for the episode's task; eos
    does none of it; a task policy needs a task."""
    from types import SimpleNamespace

    import eos_pomdp.loop as loop
    from eos_pomdp.errors import ConfigError, EmptySceneError
    from eos_pomdp.planner import PlannerConfig, Task

    seen = []

    def recording_plan(key, *, task=None, config=None):
        seen.append((config.objective, config.horizon, task))
        raise EmptySceneError("recorded, not planned")

    eos = SimpleNamespace(planner_config=PlannerConfig(), plan=recording_plan)
    task = Task((3, 4))
    for name in ("eos", "eos_ig", "eos_h2", "eos_task"):
        assert loop._choose(eos, loop.get_policy(name), loop.step_keys(0, 0), task) is None
    assert seen == [("discrepancy", 1, None), ("info_gain", 1, None), ("info_gain", 2, None), ("info_gain", 1, task)]
    with pytest.raises(ConfigError, match="task="):
        run_episode(None, "eos_task")


def test_a_stopping_policy_makes_no_push_its_plan_says_is_not_worth_making():
    """With ``stops``, a plan that is not ``worth_pushing`` is not carried out: the environment is only looked at,
    the belief is not updated, and the step's answer is the belief's as it was; a plan worth making is pushed."""
    from types import SimpleNamespace

    import eos_pomdp.loop as loop
    from eos_pomdp.planner import PlannerConfig, Task

    frame = SimpleNamespace(rgb=np.zeros((4, 4, 3), np.uint8), depth=np.ones((4, 4), np.float32), K=None,
                            label=np.zeros((4, 4), np.int32))

    class Env:
        pushes = 0

        def observe(self):
            return frame

        def push(self, push):
            self.pushes += 1
            return frame

    class Loop:
        planner_config, last_plan, belief, updates = PlannerConfig(), None, SimpleNamespace(capacity=(1,)), 0

        def __init__(self, worth):
            self.worth = worth

        def observe(self, rgb, depth, K):
            pass

        def plan(self, key, *, task=None, config=None):
            self.last_plan = SimpleNamespace(worth_pushing=self.worth, push_camera="push", buckets=())
            return self.last_plan

        def update(self, push, rgb, depth):
            self.updates += 1

        def most_likely(self):
            return np.full((4, 4), self.updates, np.int32)

    policy = loop.get_policy("eos_task")
    assert policy.stops and not loop.get_policy("eos").stops
    for worth, pushed in ((False, 0), (True, 2)):
        env, eos = Env(), Loop(worth)
        episode = run_episode(env, policy, steps=2, eos=eos, task=lambda obs: Task((1, 1)))
        assert env.pushes == eos.updates == pushed
        assert episode.pushes == ((None, None) if not worth else ("push", "push"))
        assert [int(l[0, 0]) for l in episode.labels] == ([0, 0, 0] if not worth else [0, 1, 2])
