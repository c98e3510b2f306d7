"""The embodied benchmark's ambiguous scenes, one row each, for the benchmarks that run their own episodes on them
(``bench pushes``, ``bench oracle``, ``bench predict``): the simulator of a scene and the scene loop."""

from __future__ import annotations

import functools
from pathlib import Path

from eos_pomdp.bench.distributed import map_scenes
from eos_pomdp.bench.embodied import ambiguous_scenes, perception_run_line
from eos_pomdp.bench.results import SceneLog
from eos_pomdp.perception.base import DEFAULT_SEGMENTER


def simulator(spec, camera, seed: int):
    """The embodied benchmark's simulator of ``spec`` (depth noise on), fresh: the same seed gives the same frames."""
    from eos_pomdp.sim import NoiseConfig, TabletopSim

    return TabletopSim(spec, camera=camera, noise=NoiseConfig(), seed=seed)


def _on_scene(row, scene: tuple) -> dict:
    """``row(spec, episode seed, camera)`` of ``scene`` = (spec, episode seed, camera)."""
    return row(*scene)


def scene_rows(scenes: int, seed: int, width: int, height: int, progress: bool, run: dict, row,
                json_out: str | Path | None, resume: bool, workers: int, address: str | None,
                segmenter=DEFAULT_SEGMENTER, topdown=DEFAULT_SEGMENTER) -> tuple[dict, list]:
    """``row(spec, episode seed, camera, perception=...)`` (picklable: a module-level function, with plain arguments
    bound; ``perception``: the keywords ``segmenter`` / ``topdown`` for its :class:`~eos_pomdp.loop.EOS`) on each
    of the embodied benchmark's ``scenes`` ambiguous scenes of ``seed``, seen at ``width``×``height``, each written
    as it finishes to ``json_out``'s ``.jsonl`` under the ``run`` line (:mod:`eos_pomdp.bench.results`; ``resume``:
    scenes already there are not run again; ``workers`` / ``address``: on Ray workers,
    :func:`~eos_pomdp.bench.distributed.map_scenes`): the run line as recorded and every scene's row, in order."""
    from eos_pomdp.jax_cache import enable_compilation_cache
    from eos_pomdp.sim import CameraConfig

    enable_compilation_cache()
    camera = CameraConfig(width, height)
    run = run | {"scenes": scenes, "seed": seed, "image": f"{width}x{height}"} | perception_run_line(segmenter, topdown)
    log = SceneLog(json_out, run, resume=resume)
    scene_list = [(j, (spec, seed + j, camera)) for j, spec in ambiguous_scenes(scenes, seed, camera=camera)]
    row = functools.partial(row, perception={"segmenter": segmenter, "topdown": topdown})
    rows = map_scenes(functools.partial(_on_scene, row), scene_list, log, workers=workers, address=address,
                      progress=run["benchmark"] if progress else None)
    return log.run, rows


__all__ = ["scene_rows", "simulator"]
