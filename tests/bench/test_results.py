"""Per-scene results: one JSON line per finished scene, resume, torn last lines, failures recorded."""

import json

import pytest

from eos_pomdp.bench.results import SceneLog, failed, jsonl_path, read_rows, succeeded
from eos_pomdp.errors import CapacityError, ConfigError, EmptySceneError, InputError

RUN = {"benchmark": "fake", "seed": 3}
SCENES = [(j, 10 * j) for j in range(5)]


def fake_scene(x):
    """A scene's figures; scene 2 (x = 20) fails as a real one can."""
    if x == 20:
        raise CapacityError("too many regions")
    return {"F_n": [x / 3, x / 7], "seconds": 0.1}


class Stop(Exception):
    pass


def test_resume_after_an_interruption_equals_the_uninterrupted_run(tmp_path):
    whole = SceneLog(tmp_path / "whole.json", RUN).rows(SCENES, fake_scene)
    calls = []

    def stopping(x):
        calls.append(x)
        if len(calls) == 4:
            raise Stop  # interrupted while the fourth scene runs
        return fake_scene(x)

    out = tmp_path / "part.json"
    with pytest.raises(Stop):
        SceneLog(out, RUN).rows(SCENES, stopping)
    calls.clear()
    resumed = SceneLog(out, RUN, resume=True).rows(SCENES, stopping)
    assert resumed == whole and calls == [30, 40]  # only the scenes not yet written ran again
    assert read_rows(jsonl_path(out))[1] == whole  # the file holds each scene once, in order


def test_a_torn_last_line_is_dropped_and_its_scene_runs_again(tmp_path):
    out = tmp_path / "r.json"
    SceneLog(out, RUN).rows(SCENES[:2], fake_scene)
    path = jsonl_path(out)
    with path.open("a") as f:
        f.write('{"scene": 2, "F_n": [0.5')  # the run stopped while writing
    run, rows, _ = read_rows(path)
    assert run == RUN and [r["scene"] for r in rows] == [0, 1]
    resumed = SceneLog(out, RUN, resume=True).rows(SCENES, fake_scene)
    assert [r["scene"] for r in resumed] == [0, 1, 2, 3, 4]
    assert [json.loads(line)["scene"] for line in path.read_text().splitlines()[1:]] == [0, 1, 2, 3, 4]


def test_a_bad_line_before_the_last_is_an_error_not_a_torn_line(tmp_path):
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps({"run": RUN}) + "\n{not json\n" + json.dumps({"scene": 0}) + "\n")
    with pytest.raises(InputError):
        read_rows(path)


def test_a_failed_scene_is_a_row_with_its_error_and_the_others_still_run(tmp_path):
    def empty_too(x):
        if x == 40:
            raise EmptySceneError("nothing on the table")
        return fake_scene(x)

    rows = SceneLog(tmp_path / "r.json", RUN).rows(SCENES, empty_too)
    assert [r["scene"] for r in succeeded(rows)] == [0, 1, 3]
    assert failed(rows) == [{"scene": 2, "error": "CapacityError: too many regions"},
                            {"scene": 4, "error": "EmptySceneError: nothing on the table"}]


def test_resume_refuses_a_run_with_other_arguments_and_a_config_error_is_not_a_scene_failure(tmp_path):
    out = tmp_path / "r.json"
    SceneLog(out, RUN).rows(SCENES[:1], fake_scene)
    with pytest.raises(ConfigError):
        SceneLog(out, RUN | {"seed": 4}, resume=True)

    def misconfigured(x):
        raise ConfigError("bad option")

    with pytest.raises(ConfigError):
        SceneLog(None, RUN).rows(SCENES, misconfigured)


def test_bench_segment_resumed_after_a_torn_line_equals_the_whole_run(tmp_path):
    from eos_pomdp.bench.compare import compare
    from eos_pomdp.bench.segment import run_bench_segment
    from eos_pomdp.bench.sim_dataset import write_sim_dataset

    write_sim_dataset(tmp_path / "D", scenes=3, seed=500, width=160, height=120, progress=False)
    kwargs = dict(methods=["cluster", "uncos"], progress=False)
    whole = run_bench_segment(tmp_path / "D", json_out=tmp_path / "whole.json", **kwargs)
    lines = jsonl_path(tmp_path / "whole.json").read_text().splitlines(keepends=True)
    assert len(lines) == 4  # the run line and one row per frame
    jsonl_path(tmp_path / "part.json").write_text(lines[0] + lines[1] + lines[2][:25])  # stopped in frame 2's row
    resumed = run_bench_segment(tmp_path / "D", json_out=tmp_path / "part.json", resume=True, **kwargs)
    assert resumed["images"] == whole["images"] == 3 and not resumed["failed"]
    assert compare(tmp_path / "whole.json", tmp_path / "part.json").identical  # every figure, summary and rows
    rows = [json.loads(line) for line in jsonl_path(tmp_path / "part.json").read_text().splitlines()]
    assert rows[1] == json.loads(lines[1])  # frame 0 was kept, not run again (its timing would differ)
