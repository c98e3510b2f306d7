"""Soak: many loop steps on one scene, then new scenes — resident memory stays flat and, after the first scene of
each capacity bucket, nothing compiles again.

The step is the loop's own (``EOS.plan`` → the simulator pushes → ``EOS.update``: tracking, registration, the
rigidity scores, UncOS on the new frame, the structural steps), made cheap only in its sizes: 160×120 images, 2
candidate pushes in 2 worlds rendered at 40×30. Compilations are counted from JAX's compile events
(:class:`~eos_pomdp.bench.compiles.CompileCounter`); a scene's bucket is its belief's capacity before and after its
update.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from eos_pomdp.bench.compiles import CompileCounter
from eos_pomdp.bench.embodied import ambiguous_scenes
from eos_pomdp.loop import EOS
from eos_pomdp.models.rollout import RolloutConfig
from eos_pomdp.planner import PlannerConfig
from eos_pomdp.sim import CameraConfig, TabletopSim, two_flush_boxes

CAMERA = CameraConfig(160, 120)
PLANNER = PlannerConfig(actions=2, rollout=RolloutConfig(worlds=2, width=40, height=30, engine="native"))
STEPS, WARM_UP, SCENES = 50, 10, 10
#: Resident memory may grow this much from the end of the warm-up to the last step (allocator noise; a leak of one
#: belief's frame per step, 160×120×(3 + 4 + 32) bytes, is ~0.7 MiB a step: 29 MiB over the 40 steps).
RSS_MARGIN_MIB = 24


def resident_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def step(eos: EOS, sim: TabletopSim, t: int) -> None:
    """One loop step: plan a push (none when nothing can be pushed), make it, update the belief."""
    from eos_pomdp.errors import EmptySceneError

    try:
        push = eos.plan(t).push_camera
    except EmptySceneError:
        push = None
    obs = sim.push(push) if push is not None else sim.observe()
    eos.update(push, obs.rgb, obs.depth)


@pytest.mark.slow
def test_memory_stays_flat_and_new_scenes_of_a_seen_bucket_compile_nothing():
    eos = EOS(planner=PLANNER, seed=0)
    rss = []
    with TabletopSim(two_flush_boxes(), camera=CAMERA, seed=0) as sim:
        obs = sim.observe()
        eos.observe(obs.rgb, obs.depth, obs.K)
        for t in range(STEPS):
            step(eos, sim, t)
            rss.append(resident_mib())
    growth = rss[-1] - rss[WARM_UP - 1]
    assert growth < RSS_MARGIN_MIB, f"resident memory grew {growth:.1f} MiB over {STEPS - WARM_UP} steps: {rss}"

    seen, per_scene = {eos.belief.capacity}, []
    with CompileCounter() as counter:
        for j, spec in ambiguous_scenes(SCENES, 700, camera=CAMERA):
            counter.take()
            loop = EOS(planner=PLANNER, seed=j)
            with TabletopSim(spec, camera=CAMERA, seed=j) as sim:
                obs = sim.observe()
                loop.observe(obs.rgb, obs.depth, obs.K)
                buckets = {loop.belief.capacity}
                step(loop, sim, 0)
                buckets.add(loop.belief.capacity)
            count, _, names = counter.take()
            per_scene.append((j, sorted(buckets), count, names))
            new = buckets - seen
            seen |= buckets
            assert new or count == 0, f"scene {j} of seen buckets {sorted(buckets)} compiled {count}: {names}"
    assert len(per_scene) == SCENES
    assert len(seen) <= 4, per_scene  # few buckets: typical scenes share the smallest
