"""Scenes on Ray workers: an interrupted benchmark resumed on 2 workers gives the serial run's rows, and two partial
files merged give the whole run; without workers Ray is not needed. The benchmark is bench segment with the
weight-free segmenter on three small frames, so that a worker's start costs imports, not compilations (the
embodied benchmark's scene functions go through the same :func:`map_scenes`)."""

import sys

import pytest

from eos_pomdp.bench.compare import compare
from eos_pomdp.bench.distributed import map_scenes
from eos_pomdp.bench.segment import run_bench_segment
from eos_pomdp.bench.sim_dataset import write_sim_dataset
from eos_pomdp.bench.merge import merge_results
from eos_pomdp.bench.results import SceneLog, jsonl_path, read_rows
from eos_pomdp.errors import BackendUnavailableError, ConfigError

#: Two methods of the single-image benchmark with the weight-free segmenter.
SEGMENT = dict(methods=("cluster", "uncos"), segmenter="embedded", topdown="embedded", progress=False)
SCENES = [(j, {"x": j}) for j in range(3)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The serial run of :data:`SEGMENT` on three simulated frames (``serial.json``), and a run stopped while its
    second frame was being written (the first frame's line, then a torn one) and resumed on 2 workers, which run the
    other two frames at once (``workers.json``)."""
    out = tmp_path_factory.mktemp("runs")
    write_sim_dataset(out / "data", scenes=3, seed=500, width=160, height=120, progress=False)
    run_bench_segment(out / "data", json_out=out / "serial.json", **SEGMENT)
    lines = jsonl_path(out / "serial.json").read_text().splitlines(keepends=True)
    jsonl_path(out / "workers.json").write_text(lines[0] + lines[1] + lines[2][:30])
    run_bench_segment(out / "data", json_out=out / "workers.json", resume=True, workers=2, **SEGMENT)
    return out


@pytest.mark.slow
def test_a_run_resumed_on_two_workers_gives_the_serial_rows_scene_by_scene(runs):
    result = compare(runs / "serial.json", runs / "workers.json")
    assert result.identical and result.compared > 30, result.differences
    serial = jsonl_path(runs / "serial.json").read_text().splitlines(keepends=True)
    resumed = jsonl_path(runs / "workers.json").read_text().splitlines(keepends=True)
    assert resumed[:2] == serial[:2]  # the scene written before the stop was kept, not run again
    scenes = [sorted(r["scene"] for r in read_rows(jsonl_path(runs / name))[1])
              for name in ("serial.json", "workers.json")]
    assert scenes[0] == scenes[1] and len(scenes[1]) == 3  # each scene once


@pytest.mark.slow
def test_two_partial_files_merge_into_the_whole_run(runs):
    lines = jsonl_path(runs / "workers.json").read_text().splitlines(keepends=True)
    jsonl_path(runs / "a.json").write_text(lines[0] + lines[3] + lines[1])
    jsonl_path(runs / "b.json").write_text(lines[0] + lines[2] + lines[3])  # one scene in both
    merge_results([runs / "a.json", runs / "b.json"], json_out=runs / "merged.json")
    result = compare(runs / "serial.json", runs / "merged.json")
    assert result.identical and not result.only_a and not result.only_b


def test_without_workers_the_scenes_run_here_and_ray_is_not_imported(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # importing it would fail
    rows = map_scenes(dict, SCENES, SceneLog(tmp_path / "r.json", {"benchmark": "fake"}))
    assert rows == [{"scene": j, "x": j} for j in range(3)]
    with pytest.raises(BackendUnavailableError, match=r"pip install 'eos_pomdp\[distributed\]'"):
        map_scenes(dict, SCENES, SceneLog(None, {"benchmark": "fake"}), workers=2)
    with pytest.raises(ConfigError):
        map_scenes(dict, SCENES, SceneLog(None, {"benchmark": "fake"}), workers=-1)


@pytest.mark.slow
def test_training_shards_written_on_two_workers_are_the_serial_ones(tmp_path):
    import numpy as np

    from eos_pomdp.bench.sim_dataset import write_training_data
    from eos_pomdp.sim.randomize import TrainingDataConfig

    config = TrainingDataConfig(views=2, width=96, height=72)
    serial = write_training_data(tmp_path / "serial", 2, 1_000_000, scenes_per_shard=1, config=config,
                                 progress=False)
    spread = write_training_data(tmp_path / "ray", 2, 1_000_000, scenes_per_shard=1, config=config, workers=2,
                                 progress=False)
    assert serial["shards_written"] == spread["shards_written"] == 2 and not spread["failed_shards"]
    for path in sorted((tmp_path / "serial").glob("shard_*.npz")):
        a, b = np.load(path), np.load(tmp_path / "ray" / path.name)
        assert sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
