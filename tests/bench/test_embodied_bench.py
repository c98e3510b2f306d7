"""bench embodied: the table's JSON, its per-step panels, a recorded episode replayed push for push."""

import json

import pytest

from eos_pomdp.bench.embodied import replay_episodes, run_bench_embodied
from eos_pomdp.errors import InputError


@pytest.mark.slow
def test_bench_writes_the_table_json(tmp_path):
    out = tmp_path / "bench.json"
    r = run_bench_embodied(scenes=1, seed=0, steps=1, methods=("random", "final_frame"), json_out=out,
                           observation="rigidity", progress=False, panels_dir=tmp_path / "panels", panels=1,
                           record_dir=tmp_path / "frames")
    assert json.loads(out.read_text()) == json.loads(json.dumps(r))
    assert r["scenes"] == 1 and r["steps"] == 1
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
