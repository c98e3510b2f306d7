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
