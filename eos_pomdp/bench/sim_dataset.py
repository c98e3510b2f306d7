"""``eos-pomdp sim-dataset``: render simulated scenes into this project's dataset layout."""

from __future__ import annotations

import time
from pathlib import Path

from tqdm import tqdm

from eos_pomdp.eval.datasets import DatasetWriter
from eos_pomdp.sim import CameraConfig, NoiseConfig, SceneConfig, TabletopSim, generate_scene


def write_sim_dataset(out_dir: str | Path, scenes: int, seed: int, *, width: int = 640, height: int = 480,
                      noise: bool = True, scene_config: SceneConfig = SceneConfig(), progress: bool = True) -> dict:
    """Generate ``scenes`` scenes with seeds ``seed, seed+1, …``, settle, render one noisy RGB-D frame each, and
    write them with ground-truth labels to ``out_dir``. Returns a summary: counts per ambiguity tag and timing."""
    camera = CameraConfig(width=width, height=height)
    noise_config = NoiseConfig(enabled=noise)
    tags: dict[str, int] = {}
    objects = 0
    start = time.perf_counter()
    with DatasetWriter(out_dir, camera.intrinsics) as writer:
        for i in tqdm(range(scenes), desc="sim-dataset", unit="scene", disable=not progress):
            spec = generate_scene(seed + i, scene_config, camera)
            with TabletopSim(spec, camera=camera, noise=noise_config, seed=seed + i) as sim:
                obs = sim.observe()
            writer.add(obs.rgb, obs.depth, obs.label, spec.to_dict())
            objects += len(spec.objects)
            for t in spec.tags:
                tags[t] = tags.get(t, 0) + 1
    seconds = time.perf_counter() - start
    return {"out": str(out_dir), "scenes": scenes, "seed": seed, "objects": objects, "tags": tags,
            "seconds": round(seconds, 2), "seconds_per_scene": round(seconds / max(scenes, 1), 3)}
