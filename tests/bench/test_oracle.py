"""bench pushes and bench oracle: every candidate of one push choice executed, its summary, and the oracle loop."""

import json

import pytest

from eos_pomdp.bench.oracle import format_pushes, run_bench_oracle, run_bench_pushes, summarize_pushes
from eos_pomdp.errors import ConfigError, InputError


def test_summary_ranks_candidates_by_objective_and_compares_the_choice():
    rows = [
        # the choice (index 1) has the largest objective and the best outcome
        {"F_n_before": 50.0, "chosen": 1, "objective": [0.1, 0.3, 0.2], "F_n_after_candidate": [50.0, 90.0, 60.0],
         "F_n_after_random": [50.0, 70.0]},
        # the choice (index 0) is the worst candidate; no random draw was feasible
        {"F_n_before": 80.0, "chosen": 0, "objective": [0.5, 0.1, 0.2], "F_n_after_candidate": [70.0, 80.0, 90.0],
         "F_n_after_random": []},
    ]
    s = summarize_pushes(rows)
    assert s["scenes"] == 2
    assert s["chosen"] == pytest.approx((40 - 10) / 2)
    assert s["candidate_mean"] == pytest.approx((50 / 3 + 0) / 2)
    assert s["candidate_best"] == pytest.approx((40 + 10) / 2) and s["candidate_worst"] == pytest.approx((0 - 10) / 2)
    # by rank of the objective: first = the largest objective of each scene
    assert s["by_rank"] == pytest.approx([(40 - 10) / 2, (10 + 10) / 2, (0 + 0) / 2])
    # the random push is judged only where it was drawn: scene 0, average of its draws
    assert s["random_mean"] == pytest.approx(10.0) and s["random_best"] == pytest.approx(20.0)
    assert s["chosen_minus_random"] == pytest.approx(30.0)
    assert s["captured"] == pytest.approx((s["chosen"] - s["candidate_mean"]) / (s["candidate_best"] - s["candidate_mean"]))
    with pytest.raises(InputError):
        summarize_pushes([])
    with pytest.raises(ConfigError):
        run_bench_pushes(scenes=0)
    with pytest.raises(ConfigError):
        run_bench_oracle(steps=0)


@pytest.mark.slow
def test_bench_pushes_reproduces_the_push_the_episode_made_and_the_oracle_keeps_the_best(tmp_path):
    """The planner's chosen candidate, executed from a rebuilt simulator, must give what the embodied benchmark's
    own eos episode gave after that push: the re-simulation is the same scene, noise and update. The oracle's first
    push, from the same state with the same keys, must score the best of those candidates and random pushes."""
    from eos_pomdp.bench.embodied import run_bench_embodied

    out = tmp_path / "pushes.json"
    r = run_bench_pushes(scenes=1, seed=0, step=0, randoms=1, json_out=out, progress=False, width=160, height=120)
    assert json.loads(out.read_text()) == json.loads(json.dumps(r))
    row = r["rows"][0]
    assert r["scenes"] == 1 and r["step"] == 0 and len(row["F_n_after_candidate"]) == len(row["objective"]) >= 2
    assert 0 <= row["chosen"] < len(row["objective"]) and len(row["F_n_after_random"]) <= 1
    episode = run_bench_embodied(scenes=1, seed=0, steps=1, methods=("eos",), progress=False, width=160,
                                 height=120)["methods"]["eos"]
    assert episode["scene_ids"] == [row["scene"]]
    before, after = episode["F_n_per_scene"][0]
    assert row["F_n_before"] == pytest.approx(before, abs=0.01)
    assert row["F_n_after_candidate"][row["chosen"]] == pytest.approx(after, abs=0.01)
    assert "planner's choice" in format_pushes(r)
    oracle = run_bench_oracle(scenes=1, seed=0, steps=1, randoms=1, progress=False, width=160,
                              height=120)["methods"]["oracle"]
    best = max(row["F_n_after_candidate"] + row["F_n_after_random"])
    assert oracle["scene_ids"] == [row["scene"]]
    assert oracle["F_n_per_scene"][0] == pytest.approx([row["F_n_before"], best], abs=0.01)
