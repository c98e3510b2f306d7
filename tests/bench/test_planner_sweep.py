"""``bench planner`` over several engines and batch sizes: one run each on the same scene, the throughput curves,
and the batch from which an engine outruns the others."""

import json

import pytest

from eos_pomdp.bench import planner
from eos_pomdp.cli.main import main
from eos_pomdp.errors import ConfigError


def test_sweep_names_the_batch_from_which_an_engine_stays_fastest(monkeypatch):
    rates = {("native", 32): 4000, ("native", 64): 4100, ("native", 256): 4000,
             ("mjx-warp", 32): 3000, ("mjx-warp", 64): 6000, ("mjx-warp", 256): 20000}
    calls = []

    def fake(*, worlds, actions, engine, repeats, seed, collision, share):
        calls.append((engine, actions, collision, share))
        return {"engine": engine, "actions": actions, "worlds": worlds, "sim_steps": 100, "device": engine,
                "simulated_rows": worlds * actions, "rollouts_per_second": rates[engine, actions],
                "plan_seconds_median": 0.1, "compile_seconds": 0.0}

    monkeypatch.setattr(planner, "run_bench_planner", fake)
    out = planner.run_bench_planner_sweep(engines=("native", "mjx-warp"), actions=(256, 32, 64), worlds=16,
                                          share=False)
    assert out["faster_from_rows"] == {"native": None, "mjx-warp": 16 * 64}
    assert {c[2:] for c in calls} == {("box", False)} and len(calls) == 6  # same shapes and rows for every run
    rows, per_second = planner.sweep_curves(out)["mjx-warp (mjx-warp)"]
    assert rows == [512, 1024, 4096] and per_second == [3000, 6000, 20000]
    with pytest.raises(ConfigError):
        planner.run_bench_planner_sweep(engines=(), actions=(32,))


def test_cli_runs_one_plan_per_batch_size_and_draws_the_curve(tmp_path, capsys):
    out, png = tmp_path / "sweep.json", tmp_path / "sweep.png"
    assert main(["bench", "planner", "--engine", "native", "--actions", "2", "4", "--worlds", "2", "--repeats", "1",
                 "--no-share", "--json", str(out), "--plot", str(png)]) == 0
    result = json.loads(out.read_text())
    assert [r["simulated_rows"] for r in result["runs"]] == [4, 8]  # 2 worlds × 2 and × 4 pushes, none shared
    assert all(r["rollouts_per_second"] > 0 and r["collision"] == "box" for r in result["runs"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    assert main(["bench", "planner", "--plot", str(tmp_path / "one.png")]) == 2
    assert "--plot draws throughput against the batch" in capsys.readouterr().err
    assert not (tmp_path / "one.png").exists()
