"""``bench scaling``: one timed run of the embodied benchmark per worker count, the speed-up against the fewest
workers, and whether every run's rows equal the reference's. A stand-in for the benchmark (a run of N workers
sleeps 0.2 / N s and writes its rows) keeps the test fast; the real benchmark on Ray is tested in
``test_distributed.py``."""

import json
import time

import numpy as np
import pytest

from eos_pomdp.bench import embodied, scaling
from eos_pomdp.bench.results import SceneLog, write_json
from eos_pomdp.cli.main import main
from eos_pomdp.errors import ConfigError


def _stand_in(calls, differ_at=None):
    def run(*, scenes, seed, steps, methods, json_out, progress, width, height, workers):
        calls.append(workers)
        time.sleep(0.2 / max(workers, 1))
        log = SceneLog(json_out, {"benchmark": "embodied", "scenes": scenes, "seed": seed})
        for j in range(scenes):
            log.add({"scene": j, "F_n": 0.5 + j / 10 + (0.01 if workers == differ_at else 0.0), "seconds": workers})
        result = {"scenes": scenes, "failed": [], "compilations": {"total": 3}}
        write_json(json_out, result)
        return result

    return run


@pytest.fixture
def fixed_capacity(monkeypatch):
    """The machine's ceilings stand in as N and N / 2 for N processes (their own test is below)."""
    monkeypatch.setattr(scaling, "cpu_capacity", lambda counts: {n: float(n) for n in counts})
    monkeypatch.setattr(scaling, "memory_capacity", lambda counts: {n: n / 2 for n in counts})


def test_speedup_is_against_the_fewest_workers_and_rows_are_compared(monkeypatch, tmp_path, fixed_capacity):
    calls = []
    monkeypatch.setattr(embodied, "run_bench_embodied", _stand_in(calls))
    out = scaling.run_bench_scaling((4, 1), scenes=3, runs_dir=tmp_path)
    assert calls == [4, 4, 1]  # the warm-up with the most workers, then the counts in the order given
    runs = {r["workers"]: r for r in out["runs"]}
    assert out["reference_workers"] == 1 and runs[1]["speedup"] == 1.0
    assert runs[4]["speedup"] > 2 and runs[4]["efficiency"] == pytest.approx(runs[4]["speedup"] / 4)
    assert out["identical"] and runs[4]["differ"] == 0  # timings ("seconds") are not compared
    workers, _, ceilings = scaling.speedup_curve(out)
    assert workers == [1, 4] and list(ceilings.values()) == [[1.0, 4.0], [0.5, 2.0]]
    assert "memory ceiling" in scaling.format_scaling(out) and " 2.0×" in scaling.format_scaling(out)
    del runs[1]["memory_capacity"]  # a file written before the memory ceiling was measured plots the CPU's alone
    assert list(scaling.speedup_curve(out)[2].values()) == [[1.0, 4.0]]
    assert sorted(p.name for p in tmp_path.glob("*.json")) == ["warmup.json", "workers1.json", "workers4.json"]


def test_rows_that_differ_between_worker_counts_are_named(monkeypatch, tmp_path, fixed_capacity):
    monkeypatch.setattr(embodied, "run_bench_embodied", _stand_in([], differ_at=2))
    out = scaling.run_bench_scaling((1, 2), scenes=2, warmup=False, runs_dir=tmp_path)
    runs = {r["workers"]: r for r in out["runs"]}
    assert not out["identical"] and runs[1]["identical"] and runs[2]["differ"] == 2
    assert "F_n" in runs[2]["differences"][0]
    for bad in ((), (1, 1), (-1, 2)):
        with pytest.raises(ConfigError):
            scaling.run_bench_scaling(bad)


def test_cli_writes_the_summary_and_the_plot_and_refuses_a_plot_of_one_count(monkeypatch, tmp_path, capsys,
                                                                             fixed_capacity):
    monkeypatch.setattr(embodied, "run_bench_embodied", _stand_in([]))
    out, png = tmp_path / "scaling.json", tmp_path / "scaling.png"
    assert main(["bench", "scaling", "--workers", "1", "2", "--scenes", "2", "--json", str(out), "--plot",
                 str(png), "--quiet"]) == 0
    runs = json.loads(out.read_text())["runs"]
    assert [r["workers"] for r in runs] == [1, 2] and [r["cpu_capacity"] for r in runs] == [1.0, 2.0]
    assert [r["memory_capacity"] for r in runs] == [0.5, 1.0]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    assert main(["bench", "scaling", "--workers", "0", "4", "--plot", str(tmp_path / "one.png")]) == 2
    assert "two or more --workers counts >= 1" in capsys.readouterr().err
    assert not (tmp_path / "one.png").exists()


@pytest.mark.parametrize("capacity", [lambda: scaling.cpu_capacity([1, 2], rounds=1_000_000),
                                      lambda: scaling.memory_capacity([1, 2], passes=3)], ids=["cpu", "memory"])
def test_capacities_run_the_work_in_as_many_processes_at_once(capacity):
    """Each count gets a finite, positive speed-up. How large is the machine's business (and a benchmark's): under
    other load the same work alone twice can differ threefold, so no timing bound is asserted here."""
    measured = capacity()
    assert sorted(measured) == [1, 2]
    assert all(np.isfinite(v) and v > 0 for v in measured.values())


def test_schedule_capacity_hands_scenes_to_the_worker_free_first_and_every_first_scene_is_cold():
    durations = [5.0, 2.0, 2.0, 2.0, 2.0, 2.0]  # the first scene 3 s over the others' median: its compilations
    assert scaling.schedule_capacity(durations, 4.0, 1) == pytest.approx(1.0)
    # two workers: 5 | 2 + 3, then the four others two by two: the last ends at 9
    assert scaling.schedule_capacity(durations, 4.0, 2) == pytest.approx(19 / 13)
    assert scaling.schedule_capacity(durations, 4.0, 6) == pytest.approx(19 / 9)  # every worker's one scene cold
    assert scaling.schedule_capacity(durations, 0.0, 6) == pytest.approx(15 / 5)
    with pytest.raises(ConfigError):
        scaling.schedule_capacity([], 1.0, 2)


def test_runs_report_their_start_up_and_the_schedule_ceiling_from_the_rows_times(monkeypatch, tmp_path,
                                                                                  fixed_capacity):
    def run(*, scenes, seed, steps, methods, json_out, progress, width, height, workers):
        log = SceneLog(json_out, {"benchmark": "embodied", "scenes": scenes, "seed": seed})
        time.sleep(0.05)  # the start-up
        for j in range(scenes):
            start, seconds = time.time(), 0.3 if j == 0 else 0.1
            time.sleep(seconds)
            log.add({"scene": j, "F_n": 0.5, "start_time": start, "scene_seconds": seconds})
        result = {"scenes": scenes, "failed": [], "compilations": {"total": 3}}
        write_json(json_out, result)
        return result

    monkeypatch.setattr(embodied, "run_bench_embodied", run)
    out = scaling.run_bench_scaling((1, 2), scenes=4, warmup=False, runs_dir=tmp_path)
    runs = {r["workers"]: r for r in out["runs"]}
    assert runs[1]["startup_seconds"] == pytest.approx(0.05, abs=0.04)
    assert runs[1]["scene_seconds_total"] == pytest.approx(0.6)
    assert runs[1]["schedule_capacity"] == pytest.approx(1.0)
    assert 1.0 < runs[2]["schedule_capacity"] < 2.0  # the second worker's first scene is cold too
    assert "schedule ceiling" in scaling.format_scaling(out) and len(scaling.speedup_curve(out)[2]) == 3
