"""The update chain: its steps in order, the chain against its steps applied one by one, switched-off steps, and
the public function ``eos.update`` against the loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from posterior_helpers import TRACKED, belief_arrays, run_update, start, updated

from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.loop import EOS
from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses
from eos_pomdp.posterior import EvidenceInfo, Skipped, UpdateConfig, UpdateInfo, UpdateStep, chain, make_update
from eos_pomdp.push import Push
from eos_pomdp.tracking import FlowTracker

STEPS = ("track", "register", "split", "join", "wholeness", "fuse", "coherence", "likelihood", "perceive", "refresh",
         "merge", "fresh", "coverage", "forget", "reveal", "rebase")


def _leaves(x) -> list:
    """The arrays and plain values in an info record, depth first (dataclass fields, tuples, arrays)."""
    if dataclasses.is_dataclass(x):
        return [type(x).__name__] + [leaf for f in dataclasses.fields(x) for leaf in _leaves(getattr(x, f.name))]
    if isinstance(x, (tuple, list)):
        return [leaf for item in x for leaf in _leaves(item)]
    return [x if x is None or isinstance(x, (int, float, str)) else np.asarray(x)]


def _assert_same_infos(a: UpdateInfo, b: UpdateInfo):
    assert a.names == b.names
    for (name, x), (_, y) in zip(a.items(), b.items()):
        lx, ly = _leaves(x), _leaves(y)
        assert len(lx) == len(ly), name
        for u, v in zip(lx, ly):
            if isinstance(u, np.ndarray):
                np.testing.assert_array_equal(u, v, err_msg=name)
            else:
                assert u == v, name


def test_chain_equals_its_steps_one_by_one_and_is_deterministic(flush):
    before, after, push, _ = flush
    eos = EOS(update=UpdateConfig.for_observation("both"), seed=0)
    eos.observe(before.rgb, before.depth, before.K)
    b = eos.belief
    ctx0 = start(flush, b).replace(push=push.transformed(np.asarray(b.table_from_camera, np.float64), "table"))
    assert eos.chain.names == eos.chain.enabled == STEPS
    by_chain, info = eos.chain(ctx0)
    by_hand, infos = ctx0, []
    for step in eos.chain.steps:
        by_hand, step_info = step(by_hand)
        infos.append(step_info)
    a, h = belief_arrays(by_chain.belief), belief_arrays(by_hand.belief)
    assert a.keys() == h.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], h[name], err_msg=name)
    np.testing.assert_array_equal(by_chain.scores, by_hand.scores)
    assert by_chain.splits == by_hand.splits
    _assert_same_infos(info, UpdateInfo(STEPS, tuple(infos)))
    assert info["likelihood"] == EvidenceInfo()  # one confident object at t−1: no region to tell apart
    again, info_again = eos.chain(ctx0)
    for name, value in belief_arrays(again.belief).items():
        np.testing.assert_array_equal(value, a[name], err_msg=name)
    _assert_same_infos(info, info_again)


def test_the_likelihood_step_reads_the_simulated_push_in_each_reading_s_world(flush):
    """The flush boxes read as one object or as two (0.5 each): both worlds simulate the push (told as 6 cm: the
    world models simulate pushes of at most 7 cm), and the depth at t tells the readings apart."""
    label = flush[0].label
    seg = SegmentationHypotheses(np.zeros((0,) + label.shape, bool), [Region(label > 0, (
        Hypothesis((label > 0)[None], 0.5), Hypothesis(np.stack([label == 1, label == 2]), 0.5)))], label.shape)
    before, after, push, truth = flush
    short = Push(push.start, push.direction, 0.06, push.height, frame=push.frame)
    both = EOS(update=UpdateConfig.for_observation("both"), seed=0).chain
    _, info = updated((before, after, short, truth), seg, both)
    table = info["likelihood"].table
    assert table is not None and table[0, 0] != table[0, 1] and info["likelihood"].reweight is not None


def test_a_step_switched_off_is_skipped_and_its_info_says_so(single):
    """With ``merge`` and ``join`` None the chain still names every step, in order; the two leave the context as it
    was and record :class:`Skipped`. The default chain skips only the likelihood (rigidity reads no simulation)."""
    config = TRACKED.with_settings({"merge": None, "join": None})
    update = make_update(config, segment=None)
    assert update.names == STEPS
    assert update.enabled == tuple(n for n in STEPS if n not in ("merge", "join", "likelihood", "rebase"))
    assert make_update(TRACKED, segment=None).enabled == tuple(n for n in STEPS if n not in ("likelihood", "rebase"))
    assert make_update(UpdateConfig(), segment=None).enabled == tuple(n for n in STEPS if n != "likelihood")
    _, _, _, info = run_update(single, config)
    assert info["merge"] == info["join"] == info["likelihood"] == Skipped()
    assert all(not isinstance(info[n], Skipped) for n in update.enabled)
    ctx = start(single, EOS(seed=0).observe(single[0].rgb, single[0].depth, single[0].K))
    merge_step = update.steps[STEPS.index("merge")]
    assert not merge_step.enabled and merge_step(ctx) == (ctx, Skipped())
    assert merge_step(ctx)[0] is ctx


def test_chain_names_must_be_distinct_and_infos_are_found_by_name():
    step = UpdateStep("same", lambda ctx: (ctx, None))
    with pytest.raises(ConfigError, match="distinct"):
        chain(step, step)
    info = UpdateInfo(("a", "b"), (1, 2))
    assert info["b"] == 2 and "a" in info and dict(info.items()) == {"a": 1, "b": 2}
    with pytest.raises(KeyError, match="no update step"):
        info["c"]


def test_functional_update_matches_the_loop_and_leaves_its_input_alone(single):
    import eos_pomdp as eos
    from eos_pomdp.loop import EMBODIED_UNCOS

    before, after, push, _ = single
    uncos = eos.UncOS(EMBODIED_UNCOS)  # as EOS runs it
    belief = eos.belief_from(uncos(before.rgb, before.depth, before.K, seed=0), before.rgb, before.depth, before.K)
    np.testing.assert_array_equal(np.asarray(belief.depth), before.depth)
    update = make_update(TRACKED, segment=uncos, tracker=FlowTracker())
    new = eos.update(belief, push, after.rgb, after.depth, chain=update)
    np.testing.assert_array_equal(np.asarray(belief.depth), before.depth)  # the input is unchanged
    np.testing.assert_array_equal(np.asarray(new.depth), after.depth)  # the result carries the new frame
    loop, _, _, _ = run_update(single)
    a, h = belief_arrays(new), belief_arrays(loop.belief)
    for name in a:
        np.testing.assert_array_equal(a[name], h[name], err_msg=name)
    with pytest.raises(InputError, match="carries no frame"):
        eos.update(belief.replace(rgb=None), push, after.rgb, after.depth, chain=update)


def test_the_update_reaches_the_world_models_without_the_planner():
    """posterior/ reads the world models through models.rollout; no module of it imports planner/."""
    import ast
    from pathlib import Path

    import eos_pomdp.posterior as P

    for path in Path(P.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not [n for n in names if n.startswith("eos_pomdp.planner")], path.name
