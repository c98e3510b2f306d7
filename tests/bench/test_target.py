"""bench embodied --task target: the target from the first look's uncertain regions, the pixel that names it, its F."""

import numpy as np
import pytest

from eos_pomdp.bench.embodied import run_bench_embodied
from eos_pomdp.bench.target import pick_target, target_f, target_task
from eos_pomdp.errors import ConfigError
from eos_pomdp.planner import Task
from toy_beliefs import toy_belief


def test_the_target_lies_most_in_an_uncertain_region_and_its_pixel_is_deepest_inside():
    b = toy_belief()  # the region covers rows 2:8, columns 2:10 of a 12×16 image
    label = np.zeros((12, 16), np.int32)
    label[2:8, 2:6], label[2:8, 6:12], label[2:8, 12:15] = 1, 2, 3  # 2 lies 2/3 inside, 3 outside
    assert pick_target(b, label) == 1
    label[2:8, 2:6] = 0
    assert pick_target(b, label) == 2
    label[2:8, 6:10] = 0
    assert pick_target(b, label) is None  # 2 is now mostly outside the region
    label = np.zeros((12, 16), np.int32)
    label[1:10, 3:8] = 4
    assert target_task(label, 4) == Task((5, 5)) and target_task(label, 7) is None


def test_target_f_scores_the_predicted_object_under_the_pixel():
    truth = np.zeros((6, 8), np.int32)
    truth[1:5, 1:5] = 9
    pred = np.zeros((6, 8), np.int32)
    pred[1:5, 1:3], pred[1:5, 3:7] = 1, 2  # the target in two pieces, one of them spilling over
    assert target_f(pred, truth, Task((1, 2)), 9) == pytest.approx(2 * 8 / (8 + 16))
    assert target_f(pred, truth, Task((4, 2)), 9) == pytest.approx(2 * 8 / (16 + 16))
    assert target_f(pred, truth, Task((7, 0)), 9) == 0.0  # background under the pixel
    assert np.isnan(target_f(pred, truth, None, 9))


def test_a_method_that_plans_for_a_task_needs_one():
    with pytest.raises(ConfigError, match="task"):
        run_bench_embodied(scenes=1, methods=("eos_task",), progress=False)


@pytest.mark.slow
def test_bench_reports_each_methods_target_f():
    r = run_bench_embodied(scenes=1, seed=0, steps=1, methods=("eos", "eos_task", "random"), task="target",
                           progress=False, width=160, height=120)
    for m in ("eos", "eos_task", "random"):
        row = r["methods"][m]
        assert row["target_scenes"] == 1 and len(row["target_F"]) == 2
        assert all(0 <= v <= 100 for v in row["target_F"])
    assert r["methods"]["eos"]["target_F"][0] == r["methods"]["eos_task"]["target_F"][0]  # before any push


def test_a_scene_without_a_target_runs_every_method_and_counts_in_no_target_f(monkeypatch):
    """The first look may find no object mostly inside an uncertain region: the scene is run (the task policy with
    nothing pointed at) and reported, with no target figures."""
    from eos_pomdp.bench import embodied

    monkeypatch.setattr(embodied, "pick_target", lambda belief, label: None)
    r = run_bench_embodied(scenes=1, seed=0, steps=1, methods=("eos", "eos_task"), task="target", progress=False,
                           width=160, height=120)
    assert r["scenes"] == 1 and not r["failed"]
    for m in ("eos", "eos_task"):
        assert "target_F" not in r["methods"][m] and len(r["methods"][m]["F_n"]) == 2
