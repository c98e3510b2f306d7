"""Task-specific planning: the answers at a target pixel and their entropy, the target's region pushed, and the
information gain counted only for the target."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eos_pomdp import belief as B
from eos_pomdp.bench.planner import flush_boxes_belief
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import InputError
from eos_pomdp.models.rollout import RolloutConfig
from eos_pomdp.planner import PlannerConfig, Task, plan
from eos_pomdp.planner.task import answer_entropy, hypothesis_answers, target_objects, task_region
from toy_beliefs import line_candidates

CONFIG = PlannerConfig(actions=8, rollout=RolloutConfig(worlds=4, engine="native"))


def split_neighbour_belief():
    """Left box L (object 0) beside right box R (1), or R in two pieces (2, 3): one region [[0, 1], [0, 2, 3]]."""
    masks = np.zeros((4, 10, 20), bool)
    masks[0, 2:8, 2:8] = masks[1, 2:8, 10:18] = masks[2, 2:5, 10:18] = masks[3, 5:8, 10:18] = True
    rng = np.random.default_rng(0)
    return B.make_belief(B.BeliefConfig(max_objects=8, max_regions=2, max_hypotheses=4, max_parts=4,
                                        points_per_object=16),
                         points=[rng.normal(size=(20, 3)) * 0.01 for _ in range(4)], masks=masks,
                         confident=[False] * 4, hypotheses=[[[0, 1], [0, 2, 3]]], weights=[[0.5, 0.5]],
                         intrinsics=Intrinsics(20, 20, 10, 5, 20, 10))


def test_answers_that_agree_on_the_target_are_no_uncertainty():
    b = split_neighbour_belief()
    log_w = b.log_weight
    assert float(answer_entropy(log_w, hypothesis_answers(b, 0))) == pytest.approx(np.log(2), rel=1e-5)
    assert float(answer_entropy(log_w, hypothesis_answers(b, -1))) == 0.0
    on_left = jnp.asarray(target_objects(b, Task((4, 4))))
    assert int(task_region(b, on_left)) == 0
    answers = np.asarray(hypothesis_answers(b, 0, on_left))
    assert answers[0, :2].tolist() == [0, 0] and (answers[1] == -1).all()
    assert float(answer_entropy(log_w, answers)) == pytest.approx(0.0, abs=1e-6)
    on_right = jnp.asarray(target_objects(b, Task((12, 3))))  # R, or its upper piece
    assert np.asarray(hypothesis_answers(b, 0, on_right))[0, :2].tolist() == [1, 2]
    assert float(answer_entropy(log_w, hypothesis_answers(b, 0, on_right))) == pytest.approx(np.log(2), rel=1e-5)
    table = jnp.asarray(target_objects(b, Task((9, 0))))  # on no object: no region holds the target
    assert int(task_region(b, table)) == -1


def test_a_task_is_a_pixel_inside_the_image():
    b = split_neighbour_belief()
    for bad in ((1.5, 2), (-1, 2), (1,), "12"):
        with pytest.raises(InputError, match="Task.pixel"):
            Task(bad)
    with pytest.raises(InputError, match="outside"):
        target_objects(b, Task((20, 3)))


def pixel_of(belief, obj: int) -> tuple[int, int]:
    """A pixel (u, v) of object ``obj``'s mask, the one nearest its centroid."""
    vu = np.argwhere(np.asarray(belief.masks)[obj])
    v, u = vu[np.argmin(((vu - vu.mean(0)) ** 2).sum(1))]
    return int(u), int(v)


def test_a_task_pushes_the_target_region():
    belief, _, _ = flush_boxes_belief(2)  # objects 0–2: region 0, 3–5: region 1
    free = plan(belief, jax.random.key(0), CONFIG)
    task = Task(pixel_of(belief, 3))
    aimed = plan(belief, jax.random.key(0), CONFIG, task=task)
    assert free.region == 0 and aimed.region == 1
    assert set(aimed.objects[aimed.candidates.object].tolist()) <= {3, 4, 5}
    assert aimed.entropy == pytest.approx(np.log(2), rel=1e-4) and aimed.worth_pushing
    table = plan(belief, jax.random.key(0), CONFIG, task=Task((0, 0)))  # the image's corner: no object
    assert table.entropy == 0.0 and not table.worth_pushing


def test_information_counts_only_for_the_target():
    """Two regions alike, one shearing push on each. Without a task only the region pushed, the most uncertain (0),
    counts; with the target in region 1 only region 1 does."""
    belief, _, centres = flush_boxes_belief(2)
    lines = [((c[0], c[1] - 0.05), (0.0, 1.0)) for c in centres[[0, 2], :2]]  # the −x half of each region
    config = dataclasses.replace(CONFIG, objective="info_gain")
    cand = line_candidates(lines, [1, 4])
    free = plan(belief, jax.random.key(0), config, candidates=cand)
    aimed = plan(belief, jax.random.key(0), config, candidates=cand, task=Task(pixel_of(belief, 3)))
    assert free.region == 0 and aimed.region == 1
    assert free.lookahead.gain[0] > 0.4 and abs(free.lookahead.gain[1]) < 1e-3  # of log 2 = 0.69 nats
    assert aimed.lookahead.gain[1] > 0.4
    assert abs(aimed.lookahead.gain[0]) < 1e-3 and (free.index, aimed.index) == (0, 1)
