"""The embodied loop on hand-built simulator scenes: bad input, determinism, the prediction of a push in the
belief's worlds, the benchmark's table and panels. The update's steps are tested in tests/posterior."""

from __future__ import annotations

import numpy as np
import pytest

from embodied_helpers import toy_belief

from eos_pomdp import belief as B
from eos_pomdp.errors import InputError
from eos_pomdp.loop import EOS, run_episode
from eos_pomdp.posterior import UpdateConfig
from eos_pomdp.push import Push
from eos_pomdp.sim import CameraConfig, TabletopSim, single_box, two_flush_boxes

CAMERA = CameraConfig(320, 240)
RIGIDITY = UpdateConfig.for_observation("rigidity")


def _pushed(spec, x: float, seed: int = 0):
    """(before, after, push in the camera frame, GT camera-frame motion of label 1 or 2 at x): a push along world
    +y, 9 cm, of the object at world x."""
    with TabletopSim(spec, camera=CAMERA, seed=seed) as sim:
        before, poses0 = sim.observe(), sim.object_poses()
        push = Push((x, -0.09, 0.0), (0.0, 1.0, 0.0), 0.09, 0.02, frame="world")
        push_cam = push.transformed(np.linalg.inv(before.camera_pose), "camera")
        after, poses1 = sim.push(push_cam), sim.object_poses()
    cam, world = np.linalg.inv(before.camera_pose), before.camera_pose
    truth = {i: cam @ poses1[i] @ np.linalg.inv(poses0[i]) @ world for i in poses0}
    return before, after, push_cam, truth


@pytest.fixture(scope="module")
def single():
    return _pushed(single_box(), 0.0)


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


def test_hypothesis_likelihoods_are_max_marginals_and_reweight_towards_the_better_world():
    from eos_pomdp.models.rollout import WorldPrediction, hypothesis_log_likelihoods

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
    from eos_pomdp.models.rollout import WorldPrediction

    settled = np.full((1, 3, 4), 0.7, np.float32)
    after = settled.copy()
    after[0, 1, 1] = 0.65
    after[0, 2, 2] = 0.705  # below the change threshold: the previous observation is expected there
    pred = WorldPrediction(np.zeros((1, 1), np.int32), np.zeros((1, 8), bool), np.zeros(1), after, settled)
    previous = np.full((3, 4), 0.8, np.float32)
    exp = pred.expected_observation(previous, 0.01)
    assert exp[0, 1, 1] == pytest.approx(0.65) and exp[0, 2, 2] == pytest.approx(0.8) and exp[0, 0, 0] == pytest.approx(0.8)


@pytest.mark.slow
def test_bench_writes_the_table_json(tmp_path):
    import json

    from eos_pomdp.bench.embodied import replay_episodes, run_bench_embodied

    out = tmp_path / "bench.json"
    r = run_bench_embodied(scenes=1, seed=0, steps=1, methods=("random", "final_frame"), json_out=out,
                           observation="rigidity", progress=False, panels_dir=tmp_path / "panels", panels=1,
                           record_dir=tmp_path / "frames")
    assert json.loads(out.read_text()) == json.loads(json.dumps(r))
    assert r["scenes"] == 1 and r["steps"] == 1
    for m in ("random", "final_frame"):
        row = r["methods"][m]
        assert len(row["F"]) == len(row["F_n"]) == 2 and all(0 <= v <= 100 for v in row["F"] + row["F_n"])
        assert row["dF_n_mean"] == pytest.approx(row["F_n"][1] - row["F_n"][0], abs=0.02)
        assert len(row["scene_ids"]) == 1 and row["F_n_per_scene"][0] == pytest.approx(row["F_n"], abs=0.01)
    assert len(list((tmp_path / "panels").glob("*.png"))) == 4
    # Replaying the recorded episode through the same update gives the same answers, push for push.
    again = replay_episodes(tmp_path / "frames", json_out=tmp_path / "replay.json", progress=False)
    assert again["episodes"] == 1
    assert again["F_n_per_scene"][0] == pytest.approx(r["methods"]["random"]["F_n_per_scene"][0])
    with pytest.raises(InputError):
        replay_episodes(tmp_path / "panels", progress=False)


def test_step_panel_draws_the_most_likely_reading_of_a_region_whose_first_slot_was_freed(monkeypatch):
    """Region 0 of the toy belief reads [[0], [1, 2]]; adding [1] (weight 0.6) in slot 2 and merging slot 0 into
    slot 1 leaves valid slots 1 and 2. The panel must draw slot 2's reading, found by slot index, not by position
    in the list of valid readings."""
    import eos_pomdp.viz.embodied as V

    b = B.add_hypothesis(toy_belief(), 0, [1], 0.6)
    b = B.merge_hypotheses(b, 0, keep=1, drop=0)
    assert [j for j, _ in b.hypothesis_slots(0)] == [1, 2]
    drawn = []
    real = V.overlay_masks
    monkeypatch.setattr(V, "overlay_masks", lambda rgb, masks, **kw: drawn.append(masks) or real(rgb, masks, **kw))
    label = np.zeros((12, 16), np.int32)
    panel = V.step_panel(np.zeros((12, 16, 3), np.uint8), b, label, label)
    assert panel.dtype == np.uint8
    np.testing.assert_array_equal(np.stack(drawn[0]), np.asarray(b.masks)[[1]])
