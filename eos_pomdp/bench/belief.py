"""Benchmark of the belief's compiled operations (``eos-pomdp bench belief --json OUT``), and their throughput over
batches of beliefs (``eos-pomdp bench belief --batch 1 4 16 64 256 --json OUT --plot PNG``).

One synthetic belief of 64 objects, 32 regions × 8 hypotheses (up to 8 objects each, objects shared between
hypotheses as flush neighbours are) at 640×480. Measured on the default JAX device after compilation:
one *step* = hypothesis scores S + κ + most uncertain region + most likely + reweight, through the public
(compiled) functions; the same step fused in one ``jax.jit``; ``top_k_worlds`` (k = 16); and the compile times
(trace + lower + XLA compile, persistent cache off).

Batched (:func:`run_bench_belief_batch`): B beliefs of that scene, each with its own wholeness and hypothesis
weights, stacked (:func:`~eos_pomdp.belief.stack_beliefs`) without their image fields — the step reads none, and
they are most of a belief's memory: ~28 MiB at 640×480 against ~0.22 MiB without, so B = 256 takes ~57 MiB
whatever the image size (both figures are in the JSON). One step is the fused step under ``jax.vmap``, jitted;
a warm-up call per B keeps compilation out of the timings.
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import eos_pomdp.belief as B
from eos_pomdp.belief import ops, scoring
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import InputError
from eos_pomdp.io import atomic_write_json

BENCH_CONFIG = B.BeliefConfig(max_objects=64, max_regions=32, max_hypotheses=8, max_parts=8, points_per_object=256,
                              selection="posterior")


def bench_belief_scene(config: B.BeliefConfig = BENCH_CONFIG, image_shape: tuple[int, int] = (480, 640),
                       seed: int = 0) -> B.FactoredBelief:
    """A full-capacity synthetic belief: every region holds max_hypotheses hypotheses drawn from its own pool of
    objects (box masks), wholeness and weights random. Deterministic given ``seed``."""
    rng = np.random.default_rng(seed)
    H, W = image_shape
    O, R = config.max_objects, config.max_regions
    masks = np.zeros((O, H, W), bool)
    for i in range(O):
        y, x = rng.integers(0, H - 40), rng.integers(0, W - 40)
        masks[i, y:y + rng.integers(10, 40), x:x + rng.integers(10, 40)] = True
    pool = np.array_split(np.arange(O), R)  # two objects per region at 64 / 32; hypotheses mix them with others
    hypotheses = []
    for r in range(R):
        rows = []
        for _ in range(config.max_hypotheses):
            k = int(rng.integers(1, config.max_parts + 1))
            extra = rng.choice(O, size=k, replace=False)
            rows.append(sorted(set(pool[r][: max(1, k // 2)].tolist()) | set(extra[: k - max(1, k // 2)].tolist())))
        hypotheses.append(rows)
    weights = [list(rng.random(config.max_hypotheses) + 0.05) for _ in range(R)]
    # exactly P points an object: none is subsampled (no Open3D needed, as on a GPU host); the step reads none
    points = [rng.normal(scale=0.03, size=(config.points_per_object, 3)) for _ in range(O)]
    K = Intrinsics(600.0, 600.0, W / 2 - 0.5, H / 2 - 0.5, W, H)
    belief = B.make_belief(config, points=points, masks=masks, confident=[False] * O, hypotheses=hypotheses,
                           weights=weights, intrinsics=K)
    return belief.replace(wholeness=jnp.asarray(rng.uniform(0.2, 0.9, O), jnp.float32))


def _benchmarked_step(scores, reweight):
    """The benchmarked step: S, κ, most uncertain region, most likely, reweight — with ``scores`` (a namespace of
    the scoring functions) and ``reweight`` either the public compiled ones or the traceable originals."""

    def step(belief, log_likelihood):
        S, kappa = scores.hypothesis_scores(belief), scores.region_uncertainty(belief)
        region, world = scores.most_uncertain_region(belief), scores.most_likely_world(belief)
        new, info = reweight(belief, log_likelihood)
        return S, kappa, region, world, new.log_weight, info

    return step


#: Through the public compiled functions.
_step = _benchmarked_step(B, B.reweight)
#: The same step traced as one function (what a caller jitting a larger loop gets).
_fused = _benchmarked_step(scoring, ops.reweight)
#: The fused step over a stacked batch of beliefs, compiled once per batch shape.
batched_step = jax.jit(jax.vmap(_fused))
#: The batch sizes of ``bench belief --batch`` without values.
DEFAULT_BATCHES = (1, 4, 16, 64, 256)


def _time(fn, repeats: int) -> dict:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    ms = np.array(times) * 1e3
    return {"median_ms": float(np.median(ms)), "p10_ms": float(np.percentile(ms, 10)),
            "p90_ms": float(np.percentile(ms, 90))}


def _setting(config: B.BeliefConfig, image_shape: tuple[int, int]) -> dict:
    """The scene and the machine of a run, for its JSON."""
    c = config
    return {"scene": {"objects": c.max_objects, "regions": c.max_regions, "hypotheses_per_region": c.max_hypotheses,
                      "max_parts": c.max_parts, "points_per_object": c.points_per_object,
                      "image": list(image_shape), "selection": c.selection},
            "device": str(jax.devices()[0]), "jax": jax.__version__, "cpu_count": os.cpu_count(),
            "machine": platform.machine()}


def _compile_seconds(jitted, *args, **kwargs) -> float:
    t = time.perf_counter()
    jitted.lower(*args, **kwargs).compile()
    return time.perf_counter() - t


def run_bench_belief(json_out: str | Path | None = None, *, repeats: int = 200, image_shape=(480, 640),
                     seed: int = 0, config: B.BeliefConfig = BENCH_CONFIG) -> dict:
    """Run the benchmark, print a summary, write JSON to ``json_out`` if given, return the figures (ms / s).
    ``config`` sets the scene's size (the default is the issue's 32 regions × 8 hypotheses × 64 objects)."""
    belief = bench_belief_scene(config, image_shape, seed)
    light = belief.without_images()
    ll = jnp.asarray(np.random.default_rng(seed + 1).normal(size=belief.log_weight.shape), jnp.float32)
    fused = jax.jit(_fused)

    cache_was = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        compile_s = {
            "hypothesis_scores": _compile_seconds(B.hypothesis_scores.compiled, light),
            "region_uncertainty": _compile_seconds(B.region_uncertainty.compiled, light),
            "most_uncertain_region": _compile_seconds(B.most_uncertain_region.compiled, light),
            "most_likely": _compile_seconds(B.most_likely_world.compiled, light),
            "reweight": _compile_seconds(B.reweight.compiled, light, ll),
            "top_k_worlds_k16": _compile_seconds(B.top_k_worlds.compiled, light, k=16),
            "fused_step": _compile_seconds(fused, light, ll),
        }
    finally:
        jax.config.update("jax_enable_compilation_cache", cache_was)

    # Warm up (first calls also fill the in-memory jit caches), then time.
    jax.block_until_ready((_step(belief, ll), fused(light, ll), B.top_k_worlds(belief, 16)))
    step = _time(lambda: _step(belief, ll), repeats)
    fused_t = _time(lambda: fused(light, ll), repeats)
    worlds = _time(lambda: B.top_k_worlds(belief, 16), repeats)
    batch = B.stack_beliefs(distinct_beliefs(light, 8, seed))
    lls = jnp.stack([ll] * 8)
    jax.block_until_ready(batched_step(batch, lls))
    batched_t = _time(lambda: batched_step(batch, lls), repeats)

    c = config
    result = {
        "benchmark": "belief", **_setting(config, image_shape), "repeats": repeats,
        "step_public": step, "step_fused_jit": fused_t, "step_vmap8_fused": batched_t, "top_k_worlds_k16": worlds,
        "compile_s": compile_s, "compile_total_public_s": sum(v for k, v in compile_s.items() if k != "fused_step"),
        "step": "hypothesis_scores + region_uncertainty + most_uncertain_region + most_likely + reweight",
    }
    print(f"belief bench on {result['device']} ({os.cpu_count()} CPUs; {c.max_regions} regions × "
          f"{c.max_hypotheses} hypotheses × {c.max_objects} objects, {image_shape[1]}×{image_shape[0]})")
    print(f"  step via public compiled functions: {step['median_ms']:.3f} ms median "
          f"(p10 {step['p10_ms']:.3f}, p90 {step['p90_ms']:.3f})")
    print(f"  step fused in one jit:              {fused_t['median_ms']:.3f} ms median")
    print(f"  step fused, vmap over 8 beliefs:    {batched_t['median_ms']:.3f} ms median")
    print(f"  top_k_worlds(k=16):                 {worlds['median_ms']:.3f} ms median")
    print("  compile (s): " + ", ".join(f"{k} {v:.3f}" for k, v in compile_s.items()))
    if json_out is not None:
        atomic_write_json(json_out, result)
    return result


def _nbytes(tree) -> int:
    return sum(leaf.nbytes for leaf in jax.tree.leaves(tree))


def distinct_beliefs(belief: B.FactoredBelief, n: int, seed: int = 0) -> list[B.FactoredBelief]:
    """``n`` beliefs of ``belief``'s structure, each with its own wholeness (uniform in [0.2, 0.9]) on the valid
    objects and its own hypothesis weights (uniform in [0.05, 1.05), normalised per region) on the valid slots."""
    rng = np.random.default_rng(seed)
    valid, hyp_valid = np.asarray(belief.object_valid), np.asarray(belief.hyp_valid & belief.region_valid[:, None])
    out = []
    for _ in range(n):
        w = np.where(hyp_valid, rng.random(hyp_valid.shape) + 0.05, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            log_w = np.log(w / w.sum(axis=1, keepdims=True))
        out.append(belief.replace(wholeness=jnp.asarray(np.where(valid, rng.uniform(0.2, 0.9, valid.shape), 0.0),
                                                        jnp.float32),
                                  log_weight=jnp.asarray(np.where(hyp_valid, log_w, -np.inf), jnp.float32)))
    return out


def run_bench_belief_batch(batches=DEFAULT_BATCHES, json_out: str | Path | None = None, *, repeats: int = 30,
                           image_shape=(480, 640), seed: int = 0, config: B.BeliefConfig = BENCH_CONFIG) -> dict:
    """Throughput of the fused step over batches of ``batches`` beliefs (see the module docstring): per batch size,
    the median of ``repeats`` timed calls after a warm-up call (``seconds_per_batch``, and ``beliefs_per_second`` =
    B / that); ``speedup_largest_vs_smallest`` = the largest batch's beliefs per second over the smallest's. Prints
    a summary, writes JSON to ``json_out`` if given, returns the figures."""
    batches = sorted({int(b) for b in batches})
    if not batches or batches[0] < 1:
        raise InputError(f"batch sizes must be integers >= 1, got {batches}")
    scene = bench_belief_scene(config, image_shape, seed)
    light = scene.without_images()
    largest = B.stack_beliefs(distinct_beliefs(light, batches[-1], seed))
    lls = jnp.asarray(np.random.default_rng(seed + 1).normal(size=(batches[-1], *light.log_weight.shape)),
                      jnp.float32)
    per_batch = {}
    for size in batches:
        batch, ll = jax.tree.map(lambda x: x[:size], largest), lls[:size]
        t = time.perf_counter()
        jax.block_until_ready(batched_step(batch, ll))
        first = time.perf_counter() - t
        timed = _time(lambda: batched_step(batch, ll), repeats)
        seconds = timed["median_ms"] / 1e3
        per_batch[str(size)] = {"seconds_per_batch": seconds, "beliefs_per_second": size / seconds,
                                "p10_ms": timed["p10_ms"], "p90_ms": timed["p90_ms"], "first_call_s": first}
    low, high = per_batch[str(batches[0])], per_batch[str(batches[-1])]
    result = {
        "benchmark": "belief_batch", **_setting(config, image_shape), "repeats": repeats,
        "step": "jit(vmap(hypothesis_scores + region_uncertainty + most_uncertain_region + most_likely + reweight))",
        "batch_fields": "the belief without its image fields (masks, region_area, rgb, depth)",
        "bytes_per_belief": _nbytes(light), "bytes_per_belief_with_images": _nbytes(scene),
        "batches": per_batch,
        "speedup_largest_vs_smallest": high["beliefs_per_second"] / low["beliefs_per_second"],
    }
    print(f"belief batch bench on {result['device']} ({os.cpu_count()} CPUs; {config.max_regions} regions × "
          f"{config.max_hypotheses} hypotheses × {config.max_objects} objects; "
          f"{_nbytes(light) / 2**20:.2f} MiB a belief without images, {_nbytes(scene) / 2**20:.1f} MiB with them "
          f"at {image_shape[1]}×{image_shape[0]})")
    for size, row in per_batch.items():
        print(f"  B={size:>4}: {row['seconds_per_batch'] * 1e3:9.3f} ms a batch, "
              f"{row['beliefs_per_second']:12.0f} beliefs/s")
    print(f"  speed-up B={batches[-1]} vs B={batches[0]}: {result['speedup_largest_vs_smallest']:.1f}×")
    if json_out is not None:
        atomic_write_json(json_out, result)
    return result


__all__ = ["run_bench_belief", "run_bench_belief_batch", "bench_belief_scene", "distinct_beliefs", "batched_step",
           "BENCH_CONFIG", "DEFAULT_BATCHES"]
