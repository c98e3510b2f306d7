"""sim-dataset --ambiguous: the embodied benchmark's scenes as a single-image dataset, each its episode's first
frame."""

import numpy as np

from eos_pomdp.bench.embodied import AMBIGUOUS, ambiguous_scenes
from eos_pomdp.bench.scenes import simulator
from eos_pomdp.bench.sim_dataset import write_sim_dataset
from eos_pomdp.eval.datasets import open_dataset
from eos_pomdp.sim import CameraConfig


def test_the_ambiguous_dataset_holds_the_first_frames_of_bench_embodied(tmp_path):
    summary = write_sim_dataset(tmp_path, scenes=2, seed=618, width=160, height=120, ambiguous=True, progress=False)
    assert summary["scenes"] == 2 and set(summary["tags"]) & set(AMBIGUOUS)
    camera = CameraConfig(160, 120)
    frames = list(open_dataset(tmp_path))
    scenes = ambiguous_scenes(2, 618, camera=camera)
    assert len(frames) == 2 and scenes[-1][0] > 1  # some seeds were passed over
    for frame, (j, spec) in zip(frames, scenes):
        with simulator(spec, camera, 618 + j) as sim:
            first = sim.observe()
        assert np.array_equal(frame.rgb, first.rgb) and np.array_equal(frame.label, first.label)
        assert np.allclose(frame.depth, first.depth, atol=1e-3)  # 16-bit millimetres on disk


def test_with_pushes_each_frame_is_the_scene_after_that_many_random_pushes(tmp_path):
    """``pushes=K``: the frame after K random pushes of the same scenes, the pushes of ``pushed_frames``; objects
    moved, labels kept; a negative count is a typed error."""
    import pytest

    from eos_pomdp.errors import ConfigError
    from eos_pomdp.sim.pushed import push_rng, pushed_frames

    summary = write_sim_dataset(tmp_path, scenes=2, seed=618, width=160, height=120, ambiguous=True, pushes=2,
                                progress=False)
    assert summary["scenes"] == 2 and summary["pushes"] == 2
    camera = CameraConfig(160, 120)
    for frame, (j, spec) in zip(open_dataset(tmp_path), ambiguous_scenes(2, 618, camera=camera)):
        with simulator(spec, camera, 618 + j) as sim:
            frames = pushed_frames(sim, 2, push_rng(618 + j))
        assert np.array_equal(frame.rgb, frames[-1].rgb) and np.array_equal(frame.label, frames[-1].label)
        assert not np.array_equal(frames[-1].label, frames[0].label)
    with pytest.raises(ConfigError, match="pushes"):
        write_sim_dataset(tmp_path / "x", scenes=1, seed=618, pushes=-1, progress=False)
