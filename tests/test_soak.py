"""Soak: many loop steps on one scene, then new scenes — resident memory stays flat and, after the first scene of
each capacity bucket, nothing compiles again.

The step is the loop's own (``EOS.plan`` → the simulator pushes → ``EOS.update``: tracking, registration, the
rigidity scores, UncOS on the new frame, the structural steps), made cheap only in its sizes: 160×120 images, 2
candidate pushes in 2 worlds rendered at 40×30. Compilations are counted from JAX's compile events
(:class:`~eos_pomdp.bench.compiles.CompileCounter`); a scene's buckets are the shape buckets its episode ran with
(:attr:`~eos_pomdp.loop.Episode.buckets`: the beliefs' capacities and the planner's renderer buckets). About 100 s
on two CPU cores, hence ``slow``.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from eos_pomdp.bench.compiles import CompileCounter
from eos_pomdp.bench.embodied import ambiguous_scenes
from eos_pomdp.errors import EmptySceneError
from eos_pomdp.loop import EOS, run_episode
from eos_pomdp.models.rollout import RolloutConfig
from eos_pomdp.planner import PlannerConfig
from eos_pomdp.sim import CameraConfig, TabletopSim, two_flush_boxes

CAMERA = CameraConfig(160, 120)
PLANNER = PlannerConfig(actions=2, rollout=RolloutConfig(worlds=2, width=40, height=30, engine="native"))
STEPS, WARM_UP, SCENES = 50, 10, 10
#: Resident memory after the warm-up: its trend (median step growth × steps) stays under TREND_MARGIN_MIB — a leak of
#: one belief's frame and masks per step, 160×120×(3 + 4 + 32) bytes, would be 29 MiB over the 40 steps — and its
#: total growth, one-off jumps included (~20 MiB measured once in a run), under TOTAL_MARGIN_MIB.
TREND_MARGIN_MIB, TOTAL_MARGIN_MIB = 8, 48


def resident_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def step(eos: EOS, sim: TabletopSim, t: int) -> None:
    """One loop step: plan a push (none when nothing can be pushed), make it, update the belief."""
    try:
        push = eos.plan(t).push_camera
    except EmptySceneError:
        push = None
    obs = sim.push(push) if push is not None else sim.observe()
    eos.update(push, obs.rgb, obs.depth)


@pytest.mark.slow
def test_memory_stays_flat_and_new_scenes_of_a_seen_bucket_compile_nothing():
    eos = EOS(planner=PLANNER, seed=0)
    rss, compiled = [], []
    with TabletopSim(two_flush_boxes(), camera=CAMERA, seed=0) as sim, CompileCounter() as counter:
        obs = sim.observe()
        eos.observe(obs.rgb, obs.depth, obs.K)
        for t in range(STEPS):
            counter.take()
            step(eos, sim, t)
            rss.append(resident_mib())
            compiled.append(counter.take()[0])
    # The trend (the median step's growth, over the steps after the warm-up) must be flat; a one-off jump (a lazy
    # buffer, a new allocator arena, a compilation) does not move the median, a leak of every step does.
    deltas = np.diff(rss[WARM_UP - 1:])
    trend, total = float(np.median(deltas)) * len(deltas), rss[-1] - rss[WARM_UP - 1]
    report = f"MiB per step {np.round(rss, 1).tolist()}, compilations per step {compiled}"
    assert trend < TREND_MARGIN_MIB and total < TOTAL_MARGIN_MIB, report

    seen, per_scene = set(), []
    with CompileCounter() as counter:
        for j, spec in ambiguous_scenes(SCENES, 700, camera=CAMERA):
            counter.take()
            with TabletopSim(spec, camera=CAMERA, seed=j) as sim:
                episode = run_episode(sim, "eos", steps=1, seed=j, eos=EOS(planner=PLANNER, seed=j))
            count, _, names = counter.take()
            new = episode.buckets - seen
            seen |= episode.buckets
            per_scene.append((j, count, bool(new)))
            assert new or count == 0, f"scene {j} of seen buckets {sorted(episode.buckets)} compiled {count}: {names}"
    assert len(per_scene) == SCENES
    assert sum(new for _, _, new in per_scene) <= 4, per_scene  # few buckets: typical scenes share the smallest
