"""How much pushes could gain on the embodied benchmark at most (``eos-pomdp bench headroom``).

A push can fix an object that the first look reads wrong (merged with a neighbour, split, missed or partial:
:data:`~eos_pomdp.eval.sizes.OUTCOMES`); it cannot sharpen the outline of one that the look reads whole, which at the
benchmark's 320×240 with depth noise costs a few points of F_n by itself. On each ambiguous scene this benchmark reads
the first frame as the loop does (UncOS with the loop's perception), scores its most likely segmentation and its
oracle (the best reading of every region), and counts how each ground-truth object comes out. The mean F_n of the
scenes whose every object the look reads whole is the *ceiling*: what a scene scores once every object is whole. The
*headroom* is the mean over all scenes of how far each scene with an object read wrong lies below the ceiling (0 for
a scene read whole, or above the ceiling): the largest ΔF_n that the benchmark's scenes leave to any policy, eos or
random, if every push fixed what the first look got wrong and spoiled nothing. ``headroom_in_regions`` is the part
of it that the oracle reaches (the readings already hold the right answer; a push must pick it); the rest lies
outside every reading (confident mistakes: no push is aimed at them). The same for the task's target (``bench
embodied --task target``): the target's F where its object is read whole, and how far the targets read wrong lie
below it. Ground truth only scores.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.bench.results import failed, ran, report
from eos_pomdp.bench.scenes import scene_rows, simulator
from eos_pomdp.bench.target import pick_target, target_f, target_task
from eos_pomdp.errors import ConfigError, EmptySceneError
from eos_pomdp.eval.metrics import segmentation_metrics
from eos_pomdp.eval.sizes import OUTCOMES, object_outcomes
from eos_pomdp.perception.base import DEFAULT_SEGMENTER


def _scene(spec, seed: int, camera, *, perception: dict) -> dict:
    """One scene's first look: F_n of the belief's most likely segmentation and of UncOS's oracle, its objects'
    outcomes, and the task's target as ``bench embodied --task target`` picks it (``target_F``, None without a
    target; ``target_whole``: its object read whole)."""
    from eos_pomdp.loop import EOS

    with simulator(spec, camera, seed) as sim:
        obs = sim.observe()
    eos = EOS(seed=seed, **perception)
    seg = eos.uncos(obs.rgb, obs.depth, obs.K, seed=seed)
    belief = B.from_segmentation(seg, obs.rgb, obs.depth, obs.K, eos.belief_config)
    gt = obs.label.astype(np.int32)
    look = B.most_likely_labels(belief)
    out = {"regions": len(seg.regions)}
    outcomes = {}
    for name, labels in (("", look), ("_oracle", seg.label_image(seg.oracle(gt)))):
        outcomes[name] = object_outcomes(labels, gt)
        out["F_n" + name] = segmentation_metrics(labels, gt).F_n
        out["outcomes" + name] = dict(Counter(outcomes[name].values()))
    target = pick_target(belief, gt)
    out["target_F"] = None if target is None else target_f(look, gt, target_task(gt, target), target)
    out["target_whole"] = target is not None and outcomes[""][target] == "whole"
    return out


def _whole(outcomes: dict) -> bool:
    return sum(outcomes.values()) == outcomes.get("whole", 0)


def _shortfall(values: np.ndarray, read_whole: np.ndarray, ceiling: float) -> float:
    """The mean over all entries of how far each one not ``read_whole`` lies below ``ceiling`` (0 for the others,
    and for one above it)."""
    return float(np.where(read_whole, 0.0, np.maximum(ceiling - values, 0.0)).mean())


def headroom_result(run: dict, rows: list[dict]) -> dict:
    """The result of :func:`run_bench_headroom` from its run line and scene rows, in scene order (the module
    docstring): ``scenes``, ``image``, ``failed``, ``F_n`` and ``F_n_oracle`` (%, means), ``scenes_read_whole``,
    ``ceiling`` (%), ``headroom`` and ``headroom_in_regions`` (F_n points), ``outcomes`` / ``outcomes_oracle``
    (objects by :data:`~eos_pomdp.eval.sizes.OUTCOMES`), and the target's (:func:`_target_headroom`). Raises
    :class:`EmptySceneError` when no scene ran, or none was read whole (no ceiling to measure)."""
    ok = ran(rows)
    Fn = np.array([r["F_n"] for r in ok]) * 100
    Fn_oracle = np.array([r["F_n_oracle"] for r in ok]) * 100
    whole = np.array([_whole(r["outcomes"]) for r in ok])
    whole_oracle = np.array([_whole(r["outcomes_oracle"]) for r in ok])
    if not whole.any():
        raise EmptySceneError(f"no scene of {len(ok)} has every object read whole: the ceiling is not measured")
    ceiling = float(Fn[whole].mean())
    headroom = _shortfall(Fn, whole, ceiling)

    def totals(key):
        return {o: int(sum(r[key].get(o, 0) for r in ok)) for o in OUTCOMES}

    result = {"scenes": len(ok), "image": run["image"], "failed": failed(rows), "F_n": float(Fn.mean()),
              "F_n_oracle": float(Fn_oracle.mean()), "scenes_read_whole": int(whole.sum()), "ceiling": ceiling,
              "headroom": headroom, "headroom_in_regions": headroom - _shortfall(Fn_oracle, whole_oracle, ceiling),
              "outcomes": totals("outcomes"), "outcomes_oracle": totals("outcomes_oracle")}
    return result | _target_headroom([r for r in ok if r["target_F"] is not None])


def _target_headroom(rows: list[dict]) -> dict:
    """The task's figures over the scenes with a target: ``target_scenes``, ``target_F`` (%, the first look's),
    ``target_ceiling`` (its mean where the target's object is read whole) and ``target_headroom`` (how far the
    others lie below it, as the scenes' ``headroom``); None where no scene has a target read whole."""
    if not rows:
        return {"target_scenes": 0, "target_F": None, "target_ceiling": None, "target_headroom": None}
    F = np.array([r["target_F"] for r in rows]) * 100
    whole = np.array([r["target_whole"] for r in rows])
    ceiling = float(F[whole].mean()) if whole.any() else None
    return {"target_scenes": len(rows), "target_F": float(F.mean()), "target_ceiling": ceiling,
            "target_headroom": None if ceiling is None else _shortfall(F, whole, ceiling)}


def format_headroom(result: dict) -> str:
    """The benchmark's summary as text."""
    lines = [f"headroom of the embodied benchmark: {result['scenes']} scenes ({len(result['failed'])} failed), "
             f"{result['image']}",
             f"first look F_n {result['F_n']:.1f}, its oracle {result['F_n_oracle']:.1f}",
             f"scenes read whole {result['scenes_read_whole']}, at F_n {result['ceiling']:.1f} (the ceiling)",
             f"headroom: ΔF_n at most {result['headroom']:+.2f}, of which {result['headroom_in_regions']:+.2f} "
             "within the readings",
             f"{'objects':<10} " + " ".join(f"{o:>8}" for o in OUTCOMES)]
    for key, name in (("outcomes", "look"), ("outcomes_oracle", "oracle")):
        lines.append(f"{name:<10} " + " ".join(f"{result[key][o]:>8}" for o in OUTCOMES))
    if result["target_headroom"] is not None:
        lines.append(f"target ({result['target_scenes']} scenes): F {result['target_F']:.1f}, "
                     f"{result['target_ceiling']:.1f} where read whole; headroom {result['target_headroom']:+.2f}")
    for f in result["failed"]:
        lines.append(f"failed: scene {f['scene']}: {f['error']}")
    return "\n".join(lines)


def run_bench_headroom(scenes: int = 40, seed: int = 0, json_out: str | Path | None = None, progress: bool = True,
                       width: int = 320, height: int = 240, resume: bool = False, workers: int = 0,
                       address: str | None = None, segmenter=DEFAULT_SEGMENTER, topdown=DEFAULT_SEGMENTER) -> dict:
    """The first looks of ``scenes`` ambiguous scenes of ``seed`` (the embodied benchmark's scenes and episode
    seeds): prints the summary, writes ``json_out`` and, scene by scene, its ``.jsonl`` (``resume``, ``workers``,
    ``address``, ``segmenter``, ``topdown``: as in :func:`~eos_pomdp.bench.scenes.scene_rows`). Returns
    :func:`headroom_result`."""
    if scenes < 1:
        raise ConfigError("bench headroom needs scenes >= 1")
    run, rows = scene_rows(scenes, seed, width, height, progress, {"benchmark": "headroom"}, _scene, json_out,
                           resume, workers, address, segmenter, topdown)
    result = headroom_result(run, rows)
    return report(result, format_headroom(result), json_out)


__all__ = ["format_headroom", "headroom_result", "run_bench_headroom"]
