"""bench embodied: the table's JSON, its per-step panels, a recorded episode replayed push for push."""

import json

import pytest

from eos_pomdp.belief import BeliefConfig
from eos_pomdp.bench.embodied import compilations_summary, format_table, replay_episodes, run_bench_embodied
from eos_pomdp.bench.results import jsonl_path, read_rows
from eos_pomdp.errors import CapacityError, InputError


@pytest.mark.slow
def test_bench_writes_the_table_json(tmp_path):
    out = tmp_path / "bench.json"
    r = run_bench_embodied(scenes=1, seed=0, steps=1, methods=("random", "final_frame"), json_out=out,
                           observation="rigidity", progress=False, panels_dir=tmp_path / "panels", panels=1,
                           record_dir=tmp_path / "frames")
    assert json.loads(out.read_text()) == json.loads(json.dumps(r))
    assert r["scenes"] == 1 and r["steps"] == 1
    # the run line names the belief's configuration even by default: runs of another λ never merge or resume
    assert f"lam={BeliefConfig().lam}" in read_rows(jsonl_path(out))[0]["belief"]
    for m in ("random", "final_frame"):
        row = r["methods"][m]
        assert len(row["F"]) == len(row["F_n"]) == 2 and all(0 <= v <= 100 for v in row["F"] + row["F_n"])
        assert row["dF_n_mean"] == pytest.approx(row["F_n"][1] - row["F_n"][0], abs=0.02)
        assert len(row["scene_ids"]) == 1 and row["F_n_per_scene"][0] == pytest.approx(row["F_n"], abs=0.01)
    assert len(list((tmp_path / "panels").glob("*.png"))) == 4
    # Replaying the recorded episode through the same update gives the same answers, push for push.
    again = replay_episodes(tmp_path / "frames", json_out=tmp_path / "replay.json", progress=False)
    assert again["episodes"] == 1
    assert again["F_n_per_scene"][0] == pytest.approx(r["methods"]["random"]["F_n_per_scene"][0])
    with pytest.raises(InputError):
        replay_episodes(tmp_path / "panels", progress=False)


def test_compilations_summary_counts_the_scenes_of_buckets_seen_before():
    a, b = [32, 8, 8, 8], [64, 8, 8, 8]
    rows = [{"scene": s, "compilations": n, "compile_seconds": n / 10, "buckets": k}
            for s, n, k in ((0, 90, [a]), (1, 0, [a]), (2, 12, [a, b]), (3, 2, [b]))]
    summary = compilations_summary(rows)
    assert summary["new_bucket"] == [True, False, True, False]
    assert (summary["total"], summary["in_seen_buckets"]) == (104, 2)
    table = format_table({"scenes": 4, "steps": 1, "observation": "rigidity", "methods": {}, "failed": [],
                          "compilations": summary})
    assert "90* 0 12* 2; total 104 (10.4 s), 2 in scenes of buckets seen before" in table


def test_a_scene_that_fails_is_a_failure_row_counted_in_the_summary(monkeypatch, tmp_path):
    import eos_pomdp.bench.embodied as embodied

    def fails(*args, **kwargs):
        raise CapacityError("the scene has 300 distinct objects, over BeliefConfig.max_objects=128")

    monkeypatch.setattr(embodied, "run_episode", fails)
    r = run_bench_embodied(scenes=2, seed=0, steps=1, methods=("eos",), progress=False, width=160, height=120,
                           json_out=tmp_path / "bench.json")
    assert r["scenes"] == 0 and len(r["failed"]) == 2 and r["compilations"]["per_scene"] == []
    assert all(f["error"].startswith("CapacityError: the scene has 300") for f in r["failed"])
    assert "(2 failed)" in format_table(r) and "failed: scene" in format_table(r)


@pytest.mark.slow
def test_the_loop_runs_on_the_backends_named_and_its_run_line_says_so(tmp_path):
    out = tmp_path / "embedded.json"
    args = dict(scenes=1, seed=0, steps=1, methods=("final_frame",), progress=False)
    r = run_bench_embodied(json_out=out, segmenter="embedded", topdown="embedded", **args)
    run = read_rows(jsonl_path(out))[0]
    assert (run["segmenter"], run["topdown"]) == ("embedded", "embedded")
    default = run_bench_embodied(json_out=tmp_path / "net.json", **args)
    assert "segmenter" not in read_rows(jsonl_path(tmp_path / "net.json"))[0]  # the default keeps its run line
    # the weight-free segmenter reads the scene otherwise than the network (UncOS's first look differs)
    assert r["methods"]["final_frame"]["F_n"] != default["methods"]["final_frame"]["F_n"]


@pytest.mark.parametrize("bench, module, function", [("embodied", "embodied", "run_bench_embodied"),
                                                     ("pushes", "oracle", "run_bench_pushes"),
                                                     ("oracle", "oracle", "run_bench_oracle"),
                                                     ("predict", "predict", "run_bench_predict")])
def test_the_commands_hand_their_perception_options_to_the_benchmark(monkeypatch, bench, module, function):
    import importlib

    from eos_pomdp.cli.main import main

    seen = {}
    monkeypatch.setattr(importlib.import_module(f"eos_pomdp.bench.{module}"), function,
                        lambda **kw: seen.update(kw) or {"methods": {}})
    assert main(["bench", bench, "--scenes", "1", "--segmenter", "embedded", "--topdown", "embedded", "--quiet"]) == 0
    assert (seen["segmenter"], seen["topdown"]) == ("embedded", "embedded")
    assert main(["bench", bench, "--scenes", "1", "--segmenter", "embedded", "--mask-quality", "q.json"]) == 2
