"""``eos-pomdp sim-dataset``: render simulated scenes into this project's dataset layout: the benchmark's scenes
(:func:`write_sim_dataset`) or domain-randomised views like the segmentation network's training views
(:func:`write_randomized_dataset`); or the training views themselves, in shards (:func:`write_training_data`), on Ray
workers as the benchmarks' scenes are (:func:`~eos_pomdp.bench.distributed.map_scenes`)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from tqdm import tqdm

from eos_pomdp.bench.distributed import map_scenes
from eos_pomdp.bench.results import SceneLog, failed, succeeded
from eos_pomdp.errors import ConfigError, EmptySceneError
from eos_pomdp.eval.datasets import DatasetWriter
from eos_pomdp.sim import CameraConfig, NoiseConfig, SceneConfig, TabletopSim, generate_scene
from eos_pomdp.sim.pushed import push_rng, pushed_frames
from eos_pomdp.sim.randomize import TrainingDataConfig, write_training_shard

log = logging.getLogger(__name__)


def write_sim_dataset(out_dir: str | Path, scenes: int, seed: int, *, width: int = 640, height: int = 480,
                      noise: bool = True, scene_config: SceneConfig = SceneConfig(), ambiguous: bool = False,
                      pushes: int = 0, progress: bool = True) -> dict:
    """Generate ``scenes`` scenes with seeds ``seed, seed+1, …``, settle, render one noisy RGB-D frame each, and
    write them with ground-truth labels to ``out_dir``. ``ambiguous``: instead, the scenes of ``bench embodied
    --seed seed`` (:func:`~eos_pomdp.bench.embodied.ambiguous_scenes`, the default scene config), each frame the
    first one of its episode. ``pushes``: each frame is the one after that many random pushes
    (:func:`~eos_pomdp.sim.pushed.pushed_frames`, a scene where no push can start ends early; ``scenes.json`` keeps
    the scene as drawn): scenes as a robot sees them after it pushed. Returns a summary: counts per ambiguity tag
    and timing."""
    if pushes < 0:
        raise ConfigError(f"pushes must be >= 0, got {pushes}")
    camera = CameraConfig(width=width, height=height)
    noise_config = NoiseConfig(enabled=noise)
    if ambiguous:
        from eos_pomdp.bench.embodied import ambiguous_scenes

        if scene_config != SceneConfig():
            raise ConfigError("ambiguous=True draws the embodied benchmark's scenes, of the default SceneConfig; "
                              "a scene_config of its own cannot apply")

        drawn = ((seed + j, spec) for j, spec in ambiguous_scenes(scenes, seed, camera=camera))
    else:
        drawn = ((seed + i, generate_scene(seed + i, scene_config, camera)) for i in range(scenes))
    tags: dict[str, int] = {}
    objects = written = 0
    start = time.perf_counter()
    with DatasetWriter(out_dir, camera.intrinsics) as writer:
        for scene_seed, spec in tqdm(drawn, total=scenes, desc="sim-dataset", unit="scene", disable=not progress):
            with TabletopSim(spec, camera=camera, noise=noise_config, seed=scene_seed) as sim:
                obs = pushed_frames(sim, pushes, push_rng(scene_seed))[-1]
            writer.add(obs.rgb, obs.depth, obs.label, spec.to_dict())
            written += 1
            objects += len(spec.objects)
            for t in spec.tags:
                tags[t] = tags.get(t, 0) + 1
    seconds = time.perf_counter() - start
    if written < scenes:  # ambiguous_scenes ran out of draws: say so, never skip scenes silently
        log.warning("only %d of %d ambiguous scenes were found from seed %d", written, scenes, seed)
    return {"out": str(out_dir), "scenes": written, "seed": seed, "pushes": pushes, "objects": objects, "tags": tags,
            "seconds": round(seconds, 2), "seconds_per_scene": round(seconds / max(written, 1), 3)}


def write_randomized_dataset(out_dir: str | Path, scenes: int, seed: int, *, width: int = 640, height: int = 480,
                             scene: SceneConfig | None = None, flying_px: int = 0, skirt_px: int = 0,
                             progress: bool = True) -> dict:
    """One domain-randomised view per scene (:func:`~eos_pomdp.sim.randomize.training_views` of
    :data:`~eos_pomdp.sim.randomize.RANDOMIZED_SCENES`: the training scenes' shapes, sizes, textures, lights,
    viewpoints and sensor artefacts, with the benchmark's mix of groups; no contact shadows, as the scenes of
    ``bench embodied`` have none) of the scenes ``seed, seed+1, …``, written
    with ground-truth labels to ``out_dir``; every view keeps the default focal length, so the dataset has one camera.
    A held-out set that looks like the network's training data (drawn from development seeds, it is never trained
    on): closer to real images than the benchmark's scenes. ``scene``: other scenes than those (the same with open
    containers, say); ``flying_px``, ``skirt_px``: every view's band of flying pixels and width of skirts, in pixels (0:
    none; ``NoiseConfig``). Seeds that
    yield no scene are listed and skipped."""
    from eos_pomdp.sim.randomize import RANDOMIZED_SCENES, TrainingDataConfig, training_views

    config = TrainingDataConfig(views=1, width=width, height=height, focal_scale=(1.0, 1.0), p_contact_shadow=0.0,
                                scene=RANDOMIZED_SCENES if scene is None else scene,
                                flying_px=(flying_px, flying_px), flying_share=(1.0, 1.0),
                                skirt_px=(skirt_px, skirt_px))
    camera = CameraConfig(width=width, height=height)
    objects, empty = 0, []
    start = time.perf_counter()
    with DatasetWriter(out_dir, camera.intrinsics) as writer:
        for i in tqdm(range(scenes), desc="sim-dataset (randomised)", unit="scene", disable=not progress):
            try:
                (view,) = training_views(seed + i, config)
            except EmptySceneError:
                empty.append(seed + i)
                continue
            writer.add(view.rgb, view.depth, view.label.astype(np.int32), {"seed": seed + i})
            objects += len(np.unique(view.label)) - 1
    seconds = time.perf_counter() - start
    return {"out": str(out_dir), "scenes": scenes - len(empty), "seed": seed, "visible_objects": objects,
            "empty_seeds": empty, "seconds": round(seconds, 2)}


def _training_shard(job: tuple[str, range, TrainingDataConfig]) -> dict:
    """One shard's task: its file written (:func:`~eos_pomdp.sim.randomize.write_training_shard`)."""
    path, seeds, config = job
    return write_training_shard(path, seeds, config)


def write_training_data(out_dir: str | Path, scenes: int, seed: int, *, workers: int = 0, address: str | None = None,
                        scenes_per_shard: int = 8, config: TrainingDataConfig = TrainingDataConfig(),
                        progress: bool = True) -> dict:
    """Shards ``out_dir/shard_SSSSSSSS.npz`` of the scenes ``seed … seed + scenes - 1`` (``scenes_per_shard``
    each, named by their first seed), each shard a task: in this process (``workers`` 0), on N local Ray workers, or
    on the Ray cluster at ``address`` (whose workers write where ``out_dir`` is on their machine: a shared folder).
    A shard depends on its seeds alone, so any number of workers writes the same files. Shards already present are
    kept, so an interrupted run continues where it stopped. Returns a summary; a shard that failed is named in
    ``failed_shards``."""
    if scenes < 1 or scenes_per_shard < 1:
        raise ConfigError(f"scenes and scenes_per_shard must be >= 1, got {scenes} and {scenes_per_shard}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = []
    for first in range(seed, seed + scenes, scenes_per_shard):
        path = out / f"shard_{first:08d}.npz"
        if not path.exists():
            jobs.append((path.name, (str(path), range(first, min(first + scenes_per_shard, seed + scenes)), config)))
    start = time.perf_counter()
    rows = map_scenes(_training_shard, jobs, SceneLog(None, {"benchmark": "training data"}), workers=workers,
                      address=address, progress="training views" if progress else None)
    done = succeeded(rows)
    return {"out": str(out), "shards_written": len(done), "images_written": sum(r["images"] for r in done),
            "failed_seeds": [s for r in done for s in r["failed_seeds"]], "failed_shards": failed(rows),
            "seconds": round(time.perf_counter() - start, 1)}
