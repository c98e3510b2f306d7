"""Planner benchmark: time ``plan`` on a belief with 2^R worlds and report physics throughput.

The scene (:func:`flush_boxes_belief`) has R uncertain regions, each "one box" versus "two flush boxes side by side
along x", seen by a camera above the table's front edge; its points and masks come from rendering the true boxes
(the two-box truth), so the belief is what a perfect segmenter unsure about each seam would give.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.camera import Intrinsics, backproject
from eos_pomdp.errors import ConfigError
from eos_pomdp.io import atomic_write_json
from eos_pomdp.models.reconstruction import box_object
from eos_pomdp.models.render import PartGeometry, camera_arrays, look_at, render_depth, table_depth, tile_size
from eos_pomdp.models.rollout import RolloutConfig
from eos_pomdp.models.scene import PhysicsConfig

HALF = np.array([0.025, 0.025, 0.025])  # half size of one of the two flush boxes (m)


def flush_boxes_belief(regions: int = 1, *, width: int = 160, height: int = 120, belief_config=None):
    """A belief with ``regions`` regions of hypotheses {one 10×5×5 cm box} vs {two 5 cm cubes flush along x}.

    Returns ``(belief, depth, boxes)``: the :class:`~eos_pomdp.belief.FactoredBelief`, the rendered depth
    (height×width metres) and the true boxes' centres (2·regions, 3) in the table frame. Object 3r is region r's
    single box, 3r+1 and 3r+2 its two halves (−x then +x).
    """
    from eos_pomdp.belief import BeliefConfig, make_belief

    if regions < 1:
        raise ConfigError(f"regions must be >= 1, got {regions}")
    K = Intrinsics(0.9 * width, 0.9 * width, (width - 1) / 2, (height - 1) / 2, width, height)
    cols = int(np.ceil(np.sqrt(regions)))
    centres = []
    for r in range(regions):
        x0, y0 = 0.16 * (r % cols - (cols - 1) / 2), 0.12 * (r // cols - (regions - 1) // cols / 2)
        centres += [[x0 - HALF[0], y0, HALF[2]], [x0 + HALF[0], y0, HALF[2]]]
    centres = np.array(centres)
    span = np.abs(centres[:, :2]).max() + 0.1
    T = look_at([0.0, -1.6 * span - 0.25, 1.4 * span + 0.3], [0.0, 0.0, 0.0])
    boxes = [box_object(c, HALF) for c in centres]
    geom = PartGeometry.from_parts([b.planes[0] for b in boxes], [b.parts[0] for b in boxes],
                                   list(range(len(boxes))), max_planes=6, max_vertices=8)
    poses = jnp.asarray([np.r_[b.position, 1.0, 0.0, 0.0, 0.0] for b in boxes], jnp.float32)
    tile = tile_size([b.vertices_table for b in boxes], T, K, margin=1.1)
    args = (jnp.asarray(T, jnp.float32), jnp.asarray(camera_arrays(K)))
    draw = jax.jit(render_depth, static_argnames=("width", "height", "tile"))
    kw = dict(width=width, height=height, tile=tile)
    depth = np.asarray(draw(poses, jnp.arange(len(boxes)), geom, *args, jnp.asarray(table_depth(T, K)), **kw))
    depth = depth.reshape(height, width)
    masks = []
    for i in range(len(boxes)):
        alone = np.asarray(draw(poses, jnp.array([i]), geom, *args, jnp.zeros(width * height), **kw))
        masks.append((np.abs(alone.reshape(height, width) - depth) < 1e-4) & (alone.reshape(height, width) > 0))
    Tinv = np.linalg.inv(T)
    to_table = lambda m: backproject(depth, K, m) @ Tinv[:3, :3].T + Tinv[:3, 3]  # noqa: E731
    points, obj_masks, hyps = [], [], []
    for r in range(regions):
        left, right = masks[2 * r], masks[2 * r + 1]
        for m in (left | right, left, right):
            obj_masks.append(m)
            points.append(to_table(m))
        hyps.append([[3 * r], [3 * r + 1, 3 * r + 2]])
    config = belief_config or BeliefConfig(max_objects=max(8, 3 * regions), max_regions=max(4, regions))
    belief = make_belief(config, points=points, masks=np.array(obj_masks), confident=[False] * len(points),
                         hypotheses=hyps, weights=[[0.5, 0.5]] * regions, intrinsics=K, table_from_camera=Tinv)
    return belief, depth, centres


def _device(engine: str) -> str:
    if engine == "native" or (engine == "auto" and jax.default_backend() == "cpu"):
        return f"cpu: {platform.processor() or platform.machine()}, {os.cpu_count()} threads (MuJoCo C engine)"
    d = jax.devices()[0]
    return f"{d.platform}: {getattr(d, 'device_kind', '')}"


def run_bench_planner(worlds: int = 16, actions: int = 32, engine: str = "native", json_out: str | Path | None = None,
                      *, repeats: int = 5, seed: int = 0, collision: str | None = None,
                      share: bool = True) -> dict:
    """Time :func:`~eos_pomdp.planner.plan` with ``worlds`` worlds (rounded up to a power of two: 2^R regions)
    and ``actions`` candidate pushes on ``engine``; the first call's extra time is the compile time. ``collision``:
    the physics shapes, ``"mesh"`` (hulls) or ``"box"`` (see :mod:`eos_pomdp.models.scene`); default ``"box"`` for
    MJX, which compiles one collision function per pair of distinct meshes, and ``"mesh"`` for native.
    ``share``: rows that differ only in objects out of a push's reach share one rollout
    (``PlannerConfig.interaction_gap``); ``False`` simulates all worlds × actions rows.

    Writes ``{"engine", "device", "worlds", "actions", "sim_steps", "compile_seconds", "plan_seconds_median",
    "physics_steps_per_second"}`` to ``json_out`` when given, and returns it (plus ``"collision"`` and the
    median ``"physics_seconds"``, ``"render_seconds"``, ``"simulated_rows"`` (rollouts run: rows that differ only
    in objects out of the push's reach share one), ``"rollouts_per_second"`` (simulated rows over the physics'
    median seconds) and ``"plan_cpu_seconds_median"`` (CPU time of all threads: on a shared machine, wall time /
    CPU time shows how much of the machine the plan got).
    """
    from eos_pomdp.planner import PlannerConfig, plan

    collision = collision or ("mesh" if engine == "native" else "box")
    regions = max(1, int(np.ceil(np.log2(max(worlds, 1)))))
    belief, _, _ = flush_boxes_belief(regions)
    rollout = RolloutConfig(worlds=worlds, engine=engine, physics=PhysicsConfig(collision=collision),
                            **({} if share else {"interaction_gap": None}))
    config = PlannerConfig(actions=actions, rollout=rollout)
    key = jax.random.key(seed)
    times, cpu, physics, render, steps = [], [], [], [], []
    for i in range(repeats + 1):
        t, c = time.perf_counter(), time.process_time()
        res = plan(belief, jax.random.fold_in(key, i), config)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        physics.append(res.timings.physics)
        render.append(res.timings.render)
        steps.append(res.simulated_rows * rollout.physics.steps / max(res.timings.physics, 1e-9))
    median = statistics.median(times[1:])
    out = {
        "engine": engine, "device": _device(engine), "worlds": int(len(res.worlds)),
        "actions": int(len(res.candidates)),
        "sim_steps": rollout.physics.steps, "compile_seconds": round(max(times[0] - median, 0.0), 3),
        "plan_seconds_median": round(median, 4),
        "physics_steps_per_second": round(statistics.median(steps[1:]), 1),
        "simulated_rows": int(res.simulated_rows),
        "rollouts_per_second": round(res.simulated_rows / max(statistics.median(physics[1:]), 1e-9), 1),
        "collision": collision, "physics_seconds": round(statistics.median(physics[1:]), 4),
        "render_seconds": round(statistics.median(render[1:]), 4),
        "plan_cpu_seconds_median": round(statistics.median(cpu[1:]), 4),
    }
    if json_out is not None:
        atomic_write_json(json_out, out)
    return out


def run_bench_planner_sweep(engines=("native",), actions=(32,), worlds: int = 16,
                            json_out: str | Path | None = None, *, repeats: int = 5, seed: int = 0,
                            collision: str | None = None, share: bool = True) -> dict:
    """:func:`run_bench_planner` for every engine of ``engines`` and every count of ``actions``, on the same scene,
    collision shapes (default ``"box"``, which every engine runs) and steps: the throughput curve of each engine
    against the batch (``simulated_rows``), and per engine the smallest batch from which it outruns every other
    engine at every larger measured batch (``faster_from_rows``; ``None`` where it never does). Prints a line per
    run as it ends."""
    engines, actions = list(dict.fromkeys(engines)), sorted({int(a) for a in actions})
    if not engines or not actions or actions[0] < 1:
        raise ConfigError(f"need at least one engine and action counts >= 1, got {engines} and {actions}")
    collision = collision or "box"
    runs = []
    for e in engines:
        for a in actions:
            r = run_bench_planner(worlds=worlds, actions=a, engine=e, repeats=repeats, seed=seed, collision=collision,
                                  share=share)
            runs.append(r)
            print(f"  {e:>9} {r['simulated_rows']:>6} rollouts: {r['rollouts_per_second']:10.0f} rollouts/s, plan "
                  f"{r['plan_seconds_median']:.3f} s, first call {r['compile_seconds']:.1f} s more ({r['device']})",
                  flush=True)
    rate = {(r["engine"], r["actions"]): r["rollouts_per_second"] for r in runs}
    faster = {}
    for e in engines:
        wins = [all(rate[e, a] > rate[o, a] for o in engines if o != e) for a in actions]
        first = next((i for i in range(len(actions)) if all(wins[i:])), None)
        faster[e] = None if first is None or len(engines) < 2 else next(
            r["simulated_rows"] for r in runs if r["engine"] == e and r["actions"] == actions[first])
    out = {"benchmark": "planner_engines", "worlds": runs[0]["worlds"], "collision": collision, "share": share,
           "sim_steps": runs[0]["sim_steps"], "repeats": repeats, "runs": runs, "faster_from_rows": faster,
           "devices": {e: next(r["device"] for r in runs if r["engine"] == e) for e in engines}}
    if json_out is not None:
        atomic_write_json(json_out, out)
    return out


def sweep_curves(result: dict) -> dict[str, tuple[list[int], list[float]]]:
    """Per engine of a :func:`run_bench_planner_sweep` result: (simulated rows, rollouts per second)."""
    curves: dict[str, tuple[list[int], list[float]]] = {}
    for r in result["runs"]:
        rows, rates = curves.setdefault(f"{r['engine']} ({r['device']})", ([], []))
        rows.append(r["simulated_rows"])
        rates.append(r["rollouts_per_second"])
    return curves


__all__ = ["flush_boxes_belief", "run_bench_planner", "run_bench_planner_sweep", "sweep_curves"]
