"""What one push choice is worth: every candidate the planner weighed, executed (``eos-pomdp bench pushes``).

A closed-loop comparison of two planners is noisy: a different push sends the episode elsewhere, and a seed's ΔF_n
moves by a few points. This benchmark pairs the choice instead. In each ambiguous scene, ``eos`` runs its own
``step`` pushes; then, at push ``step``, each of the planner's candidates and ``randoms`` pushes of the ``random``
policy are executed in turn in the simulator, from that same state (the scene rebuilt and the earlier pushes made
again: the simulator and its depth noise are deterministic given the seed), and the belief is updated. The answer's
F_n after each tells how much the planner's choice gains against the best candidate, the average one and a random
push. Ground truth only scores; perception, belief and planner never read it.

``eos-pomdp bench oracle`` bounds what a better push choice could win: a closed loop in which, at every push, each
candidate of the planner (and, with ``randoms``, of the ``random`` policy) is executed this way and the one whose
answer then scores best is kept. It is the only place ground truth chooses anything, and only as a reference: no
policy of the loop reads it.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path

import jax
import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.bench.embodied import _summary, format_table
from eos_pomdp.bench.results import failed, ran, report
from eos_pomdp.bench.scenes import scene_rows, simulator
from eos_pomdp.errors import ConfigError, EmptySceneError, InputError
from eos_pomdp.eval.metrics import SegmentationMetrics, segmentation_metrics
from eos_pomdp.loop import EOS, run_episode, step_keys, update_context
from eos_pomdp.perception.base import DEFAULT_SEGMENTER
from eos_pomdp.planner import plan, random_push
from eos_pomdp.posterior import UpdateConfig
from eos_pomdp.push import Push


def _outcome(spec, seed: int, camera, made: tuple[Push | None, ...], push: Push | None, belief: B.FactoredBelief,
             chain) -> tuple[SegmentationMetrics, B.FactoredBelief]:
    """The scores of the belief's answer after ``made`` and then ``push`` (camera frame; None: no push, the scene
    observed again, as :func:`run_episode` does), executed in a freshly built simulator, and that belief."""
    with simulator(spec, camera, seed) as sim:
        sim.observe()
        for p in made + (push,):
            obs = sim.push(p) if p is not None else sim.observe()
    after = update_context(belief, push, obs.rgb, obs.depth, chain)[0].belief
    return segmentation_metrics(B.most_likely_labels(after), obs.label.astype(np.int32)), after


def _camera_pushes(result, belief: B.FactoredBelief) -> list[Push]:
    """Every candidate the planner weighed, in the camera frame."""
    return [result.candidates.as_push(k).transformed(belief.camera_from_table, "camera")
            for k in range(len(result.candidates))]


def _random_pushes(belief: B.FactoredBelief, config, key: jax.Array, count: int) -> list[Push]:
    """The ``random`` policy's pushes under keys ``fold_in(key, r)``, r < ``count`` (camera frame); draws that find
    no feasible push are left out."""
    pushes = []
    for r in range(count):
        try:
            pushes.append(random_push(belief, jax.random.fold_in(key, r), config).push_camera)
        except EmptySceneError:
            continue
    return pushes


def _scene(spec, seed: int, camera, step: int, randoms: int, *, perception: dict) -> dict:
    """One scene's row: F_n before push ``step`` and after each candidate and each random push."""
    eos = EOS(seed=seed, **perception)
    with simulator(spec, camera, seed) as sim:
        episode = run_episode(sim, "eos", step, seed, eos=eos)
    made = episode.pushes
    before = 100 * segmentation_metrics(episode.labels[-1], episode.gt[-1]).F_n
    belief = eos.belief
    k_plan, k_rand = step_keys(seed, step)
    result = eos.plan(k_plan)
    score = lambda push: 100 * _outcome(spec, seed, camera, made, push, belief, eos.chain)[0].F_n  # noqa: E731
    after = [score(push) for push in _camera_pushes(result, belief)]
    after_random = [score(push) for push in _random_pushes(belief, eos.planner_config, k_rand, randoms)]
    return {"F_n_before": before, "chosen": result.index, "objective": np.asarray(result.objective).tolist(),
            "F_n_after_candidate": after, "F_n_after_random": after_random}


def summarize_pushes(rows: list[dict]) -> dict:
    """Mean F_n gains (points) over scenes: the planner's choice, the average, best and worst candidate, a random
    push (average over its draws) and the best random draw; each candidate's gain by the objective's rank (1 = the
    largest objective, which the planner takes unless a stabler or moving push outranks it); and the share of the
    best candidate's lead over the average one that the choice wins (``captured``)."""
    if not rows:
        raise InputError("no scene to summarize")
    gain = lambda r, v: v - r["F_n_before"]  # noqa: E731
    chosen = np.array([gain(r, r["F_n_after_candidate"][r["chosen"]]) for r in rows])
    mean = np.array([gain(r, np.mean(r["F_n_after_candidate"])) for r in rows])
    best = np.array([gain(r, max(r["F_n_after_candidate"])) for r in rows])
    worst = np.array([gain(r, min(r["F_n_after_candidate"])) for r in rows])
    drawn = [i for i, r in enumerate(rows) if r["F_n_after_random"]]
    rand = np.array([gain(rows[i], np.mean(rows[i]["F_n_after_random"])) for i in drawn])
    rand_best = np.array([gain(rows[i], max(rows[i]["F_n_after_random"])) for i in drawn])
    K = min(len(r["objective"]) for r in rows)
    ranked = [np.asarray(r["F_n_after_candidate"])[np.argsort(r["objective"])[::-1][:K]] - r["F_n_before"]
              for r in rows]  # each scene's gains, largest objective first
    by_rank = np.mean(ranked, axis=0).tolist()
    se = lambda x: float(np.std(x, ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0  # noqa: E731
    lead = best.mean() - mean.mean()
    return {"scenes": len(rows), "chosen": float(chosen.mean()), "chosen_se": se(chosen),
            "candidate_mean": float(mean.mean()), "candidate_best": float(best.mean()),
            "candidate_worst": float(worst.mean()),
            "random_mean": float(rand.mean()) if drawn else None,
            "random_best": float(rand_best.mean()) if drawn else None,
            "chosen_minus_random": float((chosen[drawn] - rand).mean()) if drawn else None,
            "chosen_minus_random_se": se(chosen[drawn] - rand) if drawn else None,
            "by_rank": by_rank, "captured": float((chosen.mean() - mean.mean()) / lead) if lead > 0 else None}


def format_pushes(result: dict) -> str:
    """The benchmark's summary as text."""
    s = result["summary"]
    rnd = "n/a" if s["random_mean"] is None else (f"{s['random_mean']:+.1f} (best of draws {s['random_best']:+.1f}; "
                                                   f"choice − random {s['chosen_minus_random']:+.1f} ± "
                                                   f"{s['chosen_minus_random_se']:.1f})")
    return "\n".join([
        f"push choice at push {result['step']}: {s['scenes']} scenes, F_n gain of the push (points)",
        f"  planner's choice   {s['chosen']:+.1f} ± {s['chosen_se']:.1f}",
        f"  candidates         mean {s['candidate_mean']:+.1f}, best {s['candidate_best']:+.1f}, "
        f"worst {s['candidate_worst']:+.1f}",
        f"  random push        {rnd}",
        "  by objective rank  " + " ".join(f"{v:+.1f}" for v in s["by_rank"])])


def pushes_result(run: dict, rows: list[dict]) -> dict:
    """The result of :func:`run_bench_pushes` from its run line and scene rows, in scene order."""
    ok = ran(rows)
    return {"scenes": len(ok), "step": run["step"], "image": run["image"], "failed": failed(rows),
            "summary": summarize_pushes(ok), "rows": ok}


def run_bench_pushes(scenes: int = 40, seed: int = 0, step: int = 0, randoms: int = 8,
                     json_out: str | Path | None = None, progress: bool = True, width: int = 320,
                     height: int = 240, resume: bool = False, workers: int = 0, address: str | None = None,
                     segmenter=DEFAULT_SEGMENTER, topdown=DEFAULT_SEGMENTER) -> dict:
    """Run the benchmark on ``scenes`` ambiguous scenes of ``seed`` (the embodied benchmark's scenes and episode
    seeds) at push ``step`` (0: the first), with ``randoms`` random pushes per scene. Prints the summary; writes
    ``json_out`` and, scene by scene, its ``.jsonl`` (``resume``, ``workers``, ``address``, UncOS's ``segmenter`` /
    ``topdown``: as in :func:`~eos_pomdp.bench.scenes.scene_rows`). Returns ``{"scenes", "step", "image", "failed",
    "summary" (:func:`summarize_pushes`),
    "rows" (per scene: "scene", "F_n_before", "chosen", "objective", "F_n_after_candidate", "F_n_after_random")}``
    (:func:`pushes_result`)."""
    if scenes < 1 or step < 0 or randoms < 0:
        raise ConfigError("bench pushes needs scenes >= 1, step >= 0 and randoms >= 0")
    run, rows = scene_rows(scenes, seed, width, height, progress,
                            {"benchmark": "pushes", "step": step, "randoms": randoms},
                            functools.partial(_scene, step=step, randoms=randoms), json_out, resume, workers, address,
                            segmenter, topdown)
    result = pushes_result(run, rows)
    return report(result, format_pushes(result), json_out)


def _oracle_scene(spec, seed: int, camera, steps: int, randoms: int, *, perception: dict) -> dict:
    """One scene's oracle episode (F, F_n per step, seconds per push): at push t the planner's candidates under
    :func:`step_keys` and ``randoms`` random pushes are executed from the current state, and the first whose answer
    scores the best F_n is kept; no feasible push observes the scene again, as :func:`run_episode` does."""
    eos = EOS(seed=seed, **perception)
    with simulator(spec, camera, seed) as sim:
        obs = sim.observe()
    belief = eos.observe(obs.rgb, obs.depth, obs.K)
    first = segmentation_metrics(B.most_likely_labels(belief), obs.label.astype(np.int32))
    F, F_n, seconds, made = [first.F], [first.F_n], [], ()
    for t in range(steps):
        t0 = time.perf_counter()
        k_plan, k_rand = step_keys(seed, t)
        try:
            pushes = _camera_pushes(plan(belief, k_plan, eos.planner_config), belief)
        except EmptySceneError:
            pushes = []
        pushes = pushes + _random_pushes(belief, eos.planner_config, k_rand, randoms) or [None]
        outcomes = [_outcome(spec, seed, camera, made, push, belief, eos.chain) for push in pushes]
        best = max(range(len(pushes)), key=lambda i: outcomes[i][0].F_n)
        (scores, belief), made = outcomes[best], made + (pushes[best],)
        F.append(scores.F)
        F_n.append(scores.F_n)
        seconds.append(time.perf_counter() - t0)
    return {"F": F, "F_n": F_n, "seconds": seconds}


def run_bench_oracle(scenes: int = 40, seed: int = 0, steps: int = 3, randoms: int = 0,
                     json_out: str | Path | None = None, progress: bool = True, width: int = 320,
                     height: int = 240, resume: bool = False, workers: int = 0, address: str | None = None,
                     segmenter=DEFAULT_SEGMENTER, topdown=DEFAULT_SEGMENTER) -> dict:
    """The oracle's closed loop (:func:`_oracle_scene`) on the embodied benchmark's scenes and episode seeds: a
    reference for how far a better push choice among the same candidates could take the answer, not a policy.
    Prints the table; writes ``json_out`` (``resume``, ``workers``, ``address``, ``segmenter``, ``topdown``: as in
    :func:`~eos_pomdp.bench.scenes.scene_rows`). Returns
    the embodied benchmark's result shape (:func:`run_bench_embodied`) with one method, "oracle", and ``randoms``;
    "seconds_per_step" is the oracle's, every candidate executed (:func:`oracle_result`)."""
    if scenes < 1 or steps < 1 or randoms < 0:
        raise ConfigError("bench oracle needs scenes >= 1, steps >= 1 and randoms >= 0")
    run, rows = scene_rows(scenes, seed, width, height, progress,
                            {"benchmark": "oracle", "steps": steps, "randoms": randoms},
                            functools.partial(_oracle_scene, steps=steps, randoms=randoms), json_out, resume,
                            workers, address, segmenter, topdown)
    result = oracle_result(run, rows)
    return report(result, format_table(result), json_out)


def oracle_result(run: dict, rows: list[dict]) -> dict:
    """The result of :func:`run_bench_oracle` from its run line and scene rows, in scene order."""
    ok = ran(rows)
    return {"scenes": len(ok), "steps": run["steps"], "observation": UpdateConfig().observation,
            "image": run["image"], "randoms": run["randoms"], "failed": failed(rows),
            "methods": {"oracle": _summary(ok, run["steps"])}}


__all__ = ["format_pushes", "oracle_result", "pushes_result", "run_bench_oracle", "run_bench_pushes",
           "summarize_pushes"]
