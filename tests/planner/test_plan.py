"""The planner on "one box" versus "two flush boxes along x": discrepancy of x and y pushes, the chosen push,
feasibility of candidates, the random baseline, no recompilation between calls."""

import dataclasses

import jax
import numpy as np
import pytest

import jax.numpy as jnp

from eos_pomdp.bench.compiles import CompileCounter
from eos_pomdp.belief import stack_beliefs
from eos_pomdp.bench.planner import flush_boxes_belief
from eos_pomdp.errors import ConfigError, EmptySceneError, InputError
from eos_pomdp.models import box_object
from eos_pomdp.models.rollout import RolloutConfig
from eos_pomdp.planner import CandidateConfig, PlannerConfig, plan, plan_on_models, random_push, sample_candidates
from toy_beliefs import line_candidates

CONFIG = PlannerConfig(actions=16, rollout=RolloutConfig(worlds=4, engine="native"))


@pytest.fixture(scope="module")
def scene():
    return flush_boxes_belief(1)


def test_x_push_through_both_agrees_and_y_push_on_one_box_shears(scene):
    belief, _, centres = scene
    x0, y0 = centres[0, :2]  # the −x half
    lines = [((centres[:, 0].min() - 0.05, y0), (1.0, 0.0)), ((x0, y0 - 0.05), (0.0, 1.0))]
    # At 160×120 the two box edges cover enough pixels that a sub-pixel shift of the sampling (aliasing at 80×60)
    # does not decide the comparison; the physics does.
    config = dataclasses.replace(CONFIG, rollout=dataclasses.replace(CONFIG.rollout, width=160, height=120))
    res = plan(belief, jax.random.key(0), config, candidates=line_candidates(lines), keep_depth=True)
    along_x, along_y = res.objective
    assert res.moves_all.all()
    assert along_y > 3 * along_x
    assert res.index == 1 and res.depth.shape == (2, 2, config.rollout.height, config.rollout.width)


def test_plan_picks_a_direction_nearer_y_than_x(scene):
    belief, depth, _ = scene
    res = plan(belief, jax.random.key(1), CONFIG, depth=depth)
    d = res.push.direction
    assert abs(d[1]) > abs(d[0])
    assert res.region == 0 and len(res.worlds) == 2 and res.worlds.sum(1).tolist() == [1, 2]
    assert res.objective[res.index] == res.objective.max()
    assert res.push.frame == "table" and res.push_camera.frame == "camera"
    np.testing.assert_allclose(res.push_camera.transformed(np.asarray(belief.table_from_camera), "table").start,
                               res.push.start, atol=1e-6)
    assert res.timings.total > 0


def test_second_plan_and_another_scene_of_the_bucket_do_not_recompile(scene):
    belief, _, _ = scene
    plan(belief, jax.random.key(2), CONFIG)
    with CompileCounter() as counter:
        res = plan(belief, jax.random.key(3), CONFIG)
    assert counter.count == 0, counter.by_name
    assert res.timings.total < 20.0
    other, _, _ = flush_boxes_belief(2)  # other boxes, more objects and worlds: the same belief bucket
    assert other.capacity == belief.capacity and other.num_objects != belief.num_objects
    with CompileCounter() as counter:
        plan(other, jax.random.key(4), CONFIG)
    # another camera: the boxes look smaller, and only the renderer compiles, for its smaller tile bucket
    assert set(counter.by_name) <= {"jit(_render_batch)"} and counter.count <= 1, counter.by_name


def test_an_int_key_is_its_jax_key_and_other_keys_are_typed_errors(scene):
    belief, _, _ = scene
    by_int, by_key = plan(belief, 7, CONFIG), plan(belief, jax.random.key(7), CONFIG)
    np.testing.assert_array_equal(by_int.objective, by_key.objective)
    assert by_int.index == by_key.index
    np.testing.assert_array_equal(random_push(belief, 7, CONFIG).push.start,
                                  random_push(belief, jax.random.key(7), CONFIG).push.start)
    for bad in ("7", 7.0, None, jnp.zeros(3)):
        with pytest.raises(InputError, match="jax.random key"):
            plan(belief, bad, CONFIG)


def test_a_batched_belief_is_a_typed_error_naming_vmap(scene):
    belief, _, _ = scene
    stacked = stack_beliefs([belief, belief])
    for fn in (plan, random_push):
        with pytest.raises(InputError, match=r"batched.*unstack_beliefs\(batch\).*jax.vmap\(.*plan_inputs"):
            fn(stacked, jax.random.key(0), CONFIG)


def test_candidates_are_feasible_and_deterministic():
    boxes = [box_object([0.0, 0.0, 0.03], [0.03, 0.02, 0.03]), box_object([0.1, 0.0, 0.03], [0.02, 0.02, 0.03])]
    obstacles = np.concatenate([b.vertices_table for b in boxes])
    cfg = CandidateConfig()
    cand = sample_candidates(jax.random.key(0), boxes, np.array([0]), obstacles, 24, cfg)
    again = sample_candidates(jax.random.key(0), boxes, np.array([0]), obstacles, 24, cfg)
    np.testing.assert_array_equal(cand.start, again.start)
    assert len(cand) == 24 and (cand.object == 0).all()
    assert ((cand.push >= cfg.min_push) & (cand.push <= cfg.max_push)).all()
    np.testing.assert_allclose(cand.height, cfg.height_fraction * 0.06)
    for b in boxes:  # the stick starts outside every footprint
        lo, hi = b.vertices_table[:, :2].min(0), b.vertices_table[:, :2].max(0)
        gap = np.maximum(np.maximum(lo - cand.start[:, :2], cand.start[:, :2] - hi), 0.0)
        assert (np.linalg.norm(gap, axis=1) > cfg.pusher_radius).all()
    # Every line passes through the pushed object's centroid.
    c = boxes[0].vertices_table[:, :2].mean(0)
    rel = c - cand.start[:, :2]
    cross = rel[:, 0] * cand.direction[:, 1] - rel[:, 1] * cand.direction[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    with pytest.raises(EmptySceneError):
        sample_candidates(jax.random.key(0), boxes, np.array([], int), obstacles, 4)
    flat = [box_object([0.0, 0.0, 0.002], [0.03, 0.03, 0.002])]  # 4 mm tall: 40 % of it would scrape the table
    low = sample_candidates(jax.random.key(0), flat, np.array([0]), flat[0].vertices_table, 4, cfg)
    np.testing.assert_allclose(low.height, cfg.min_height)


def test_plain_array_core_and_random_baseline(scene):
    belief, _, _ = scene
    one = box_object([0.0, 0.0, 0.025], [0.05, 0.025, 0.025])
    left, right = box_object([-0.025, 0, 0.025], [0.025] * 3), box_object([0.025, 0, 0.025], [0.025] * 3)
    res = plan_on_models(jax.random.key(0), [one, left, right], np.array([[1, 0, 0], [0, 1, 1]], bool),
                         np.array([0, 1, 2]), one.vertices_table, belief.camera_from_table, belief.camera(), CONFIG)
    assert res.push_camera is None and res.objective.shape == (len(res.candidates),)
    base = random_push(belief, jax.random.key(0))
    assert base.objective is None and base.push.frame == "table"
    assert 0.02 <= base.candidates.push[0] <= 0.05
    with pytest.raises(ConfigError):
        PlannerConfig(candidates=CandidateConfig(max_push=0.2))


def test_random_baseline_pushes_objects_of_every_region():
    """The baseline takes no part of EOS's choice: its pushes fall on a random object of the belief, not only on the
    most uncertain region's."""
    belief, _, _ = flush_boxes_belief(2)  # objects 0–2: region 0, 3–5: region 1
    results = [random_push(belief, jax.random.key(k)) for k in range(12)]
    pushed = [int(r.objects[r.candidates.object[0]]) for r in results]
    assert {o // 3 for o in pushed} == {0, 1}
    assert all(r.region == -1 for r in results)


def test_rows_out_of_reach_share_simulations_without_changing_the_choice():
    belief, _, _ = flush_boxes_belief(2)  # 4 worlds: two regions far apart
    rollout = RolloutConfig(worlds=4, engine="native")
    shared = plan(belief, jax.random.key(4), PlannerConfig(actions=6, rollout=rollout))
    full = plan(belief, jax.random.key(4),
                PlannerConfig(actions=6, rollout=dataclasses.replace(rollout, interaction_gap=None)))
    assert len(shared.worlds) == 4 and shared.simulated_rows <= 2 * 6 < full.simulated_rows == 4 * 6
    np.testing.assert_allclose(shared.objective, full.objective, rtol=0.1, atol=2e-5)
    assert shared.index == full.index


def test_a_push_that_goes_unstable_in_a_world_is_set_aside(scene, monkeypatch):
    """The engine contract: an unstable row comes back NaN (tests/models/test_engines.py); here the y push's rows
    are made to, and the planner must take the x push however large the y push's predicted discrepancy."""
    from eos_pomdp.models import ENGINES, NativeEngine

    class UnstableY(NativeEngine):
        def rollout(self, qpos, qvel, path):
            q, v = super().rollout(qpos, qvel, path)
            ry = np.abs(path[:, -1, 1] - path[:, 0, 1]) > 0.01  # rows whose pusher travels along y
            q[ry], v[ry] = np.nan, np.nan
            return q, v

    monkeypatch.setitem(ENGINES, "unstable_y", UnstableY)
    belief, _, centres = scene
    x0, y0 = centres[0, :2]
    lines = [((centres[:, 0].min() - 0.05, y0), (1.0, 0.0)), ((x0, y0 - 0.05), (0.0, 1.0))]
    unstable = dataclasses.replace(CONFIG, rollout=dataclasses.replace(CONFIG.rollout, engine="unstable_y"))
    res = plan(belief, jax.random.key(0), unstable, candidates=line_candidates(lines))
    assert res.unstable.tolist() == [False, True] and res.index == 0 and not res.moves_all[1]
    assert np.isfinite(res.objective).all()


def test_worlds_models_rest_on_objects_of_the_same_world_only():
    """A stack: "one object" (world 0) or "low box + top box" (world 1). The top box rests on the low box; the
    one-object reading, which never shares a world with the low box, still reaches the table."""
    from eos_pomdp.models.rollout import _reconstruct_on_supports

    rng = np.random.default_rng(0)
    low = rng.uniform([-0.05, -0.04, 0.0], [0.05, 0.04, 0.04], (400, 3))
    top = rng.uniform([-0.025, -0.02, 0.045], [0.025, 0.02, 0.07], (200, 3))
    models = _reconstruct_on_supports([np.concatenate([low, top]), low, top], np.array([[1, 0, 0], [0, 1, 1]], bool),
                                      None, CONFIG.rollout.reconstruction)
    lowest = [m.vertices_table[:, 2].min() for m in models]
    assert lowest[0] == pytest.approx(0.0, abs=1e-6) and lowest[1] == pytest.approx(0.0, abs=1e-6)
    assert lowest[2] > 0.035  # on the low box's top (0.04), not through it
