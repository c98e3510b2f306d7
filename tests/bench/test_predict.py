"""bench predict: the summary of hand-made rows, the command line, and one scene run end to end with the same pushes as
the embodied benchmark's episode."""

import json

import numpy as np
import pytest

from eos_pomdp.bench.predict import RANKINGS, format_predict, run_bench_predict, summarize_predict
from eos_pomdp.errors import ConfigError, InputError


def _depth(pixels, median, mean, within):
    return {"pixels": pixels, "median": median, "mean": mean, "within": within}


ROWS = [
    {"scene": 0, "tags": ["flush"], "steps": [{
        "t": 0, "region": 1, "worlds": 2,
        "depth": _depth([10, 0], [0.01, None], [0.02, None], [0.5, None]),
        "depth_before": _depth([10, 10], [0.001, 0.003], [0.002, 0.004], [1.0, 0.8]),
        "motion": {"world": [0, 1], "object": [3, 3], "translation_cm": [1.0, 3.0], "rotation_deg": [2.0, 4.0],
                   "predicted_cm": [4.0, 0.1], "observed_cm": [5.0, 3.0], "predicted_moved": [True, False],
                   "observed_moved": [True, True]},
        "identification": {"readings": [0, 1], "closeness": [0.9, 0.1], "chance": 0.5,
                           "credit": {"likelihood": 1.0, "likelihood_posterior": 1.0, "rigidity": 0.0,
                                      "prior": 0.5}},
        "closest": [True, False]}]},
    {"scene": 3, "tags": ["stack", "two_part"], "steps": [
        {"t": 0, "region": -1, "worlds": 1, "depth": _depth([5], [0.03], [0.03], [0.0]),
         "depth_before": _depth([5], [0.002], [0.002], [1.0]),
         "motion": {k: [] for k in ("world", "object", "translation_cm", "rotation_deg", "predicted_cm",
                                    "observed_cm", "predicted_moved", "observed_moved")},
         "identification": None, "closest": None},
        {"t": 1, "error": "InputError: an object too thin to reconstruct"}]},
]


def test_summary_pools_pushes_and_worlds_and_splits_by_tag_and_by_closeness():
    s = summarize_predict(ROWS)
    assert s["scenes"] == 2 and s["pushes"] == 2  # the push that failed to simulate is left out
    # (push, world) pairs with pixels: (0.01, 0.02, 0.5) and (0.03, 0.03, 0.0)
    assert s["depth"] == {"median_abs_error_m": pytest.approx(0.02), "mean_abs_error_m": pytest.approx(0.025),
                          "within_1cm": pytest.approx(0.25), "pairs": 2}
    assert s["depth_before"]["pairs"] == 3 and s["depth_before"]["median_abs_error_m"] == pytest.approx(0.002)
    assert s["motion"]["translation_error_cm"] == 2.0 and s["motion"]["rotation_error_deg"] == 3.0
    assert s["motion"]["parts"] == 2 and s["motion"]["displacement_ratio"] == pytest.approx(0.8)  # world 0 only
    assert (s["motion"]["moved_in_both"], s["motion"]["moved_in_observation_only"]) == (1, 1)
    assert s["motion"]["moved_in_prediction_only"] == 0
    ident = s["identification"]
    assert ident["pushes"] == 1 and ident["chance"] == 0.5
    assert [ident[k] for k in RANKINGS] == [1.0, 1.0, 0.0, 0.5] and ident["rates"]["prior"] == 0.5
    # on that push, world 0 holds the closest hypothesis
    assert s["closest"]["depth"]["median_abs_error_m"] == 0.01 and s["others"]["depth"]["pairs"] == 0
    assert s["closest"]["motion"]["translation_error_cm"] == 1.0 and s["others"]["motion"]["rotation_error_deg"] == 4
    assert sorted(s["by_tag"]) == ["flush", "stack", "two_part"]
    assert s["by_tag"]["flush"]["identification"]["pushes"] == 1 and s["by_tag"]["flush"]["pushes"] == 1
    stack = s["by_tag"]["stack"]
    assert stack["scenes"] == 1 and stack["identification"]["rates"]["likelihood"] is None
    assert stack["depth"]["median_abs_error_m"] == pytest.approx(0.03) and stack["motion"]["parts"] == 0
    assert stack["motion"]["translation_error_cm"] is None and stack["motion"]["displacement_ratio"] is None
    assert sorted(s["by_step"]) == ["t=0"] and s["by_step"]["t=0"]["pushes"] == 2  # the push t=1 failed
    assert s["by_step"]["t=0"]["identification"] == ident
    table = format_predict({"scenes": 2, "steps": 2, "image": "160x120", "failed": []} | s)
    assert "two_part" in table and "t=0" in table and "100%" in table
    with pytest.raises(InputError):
        summarize_predict([])
    with pytest.raises(ConfigError):
        run_bench_predict(scenes=0)


def test_the_command_line_passes_its_arguments(monkeypatch, tmp_path):
    import eos_pomdp.bench.predict as predict
    from eos_pomdp.cli.main import main

    seen = {}
    monkeypatch.setattr(predict, "run_bench_predict", lambda **kwargs: seen.update(kwargs))
    out = tmp_path / "p.json"
    assert main(["bench", "predict", "--scenes", "2", "--seed", "7", "--steps", "1", "--width", "160", "--height",
                 "120", "--json", str(out), "--resume", "--quiet"]) == 0
    assert seen == {"scenes": 2, "seed": 7, "steps": 1, "json_out": str(out), "progress": False, "width": 160,
                    "height": 120, "resume": True, "workers": 0, "address": None, "record_dir": None,
                    "segmenter": "net", "topdown": "net"}


@pytest.mark.slow
def test_one_scene_pushes_as_the_embodied_benchmark_does_and_its_figures_are_sane(tmp_path):
    from eos_pomdp.bench.embodied import run_bench_embodied
    from eos_pomdp.bench.results import jsonl_path, read_rows

    out = tmp_path / "predict.json"
    r = run_bench_predict(scenes=1, seed=0, steps=1, json_out=out, progress=False, width=160, height=120,
                          record_dir=tmp_path / "records")
    assert json.loads(out.read_text()) == json.loads(json.dumps(r))
    assert read_rows(jsonl_path(out))[1] == r["rows"]
    row = r["rows"][0]
    assert r["scenes"] == 1 and not r["failed"] and set(row["tags"]) and len(row["steps"]) == r["pushes"] == 1
    step = row["steps"][0]
    W = step["worlds"]
    assert W >= 2 and all(len(step["depth"][k]) == W for k in ("pixels", "median", "mean", "within"))
    for name in ("depth", "depth_before"):
        d = r[name]
        assert d["pairs"] >= 1 and 0 <= d["median_abs_error_m"] <= d["mean_abs_error_m"] + 0.05
        assert np.isfinite(d["mean_abs_error_m"]) and 0.0 <= d["within_1cm"] <= 1.0
    m = r["motion"]
    assert m["parts"] >= 1 and m["translation_error_cm"] >= 0 and 0 <= m["rotation_error_deg"] <= 180
    ident = r["identification"]
    assert ident["pushes"] <= r["pushes"]
    assert all(0 <= ident[k] <= ident["pushes"] for k in RANKINGS + ("chance",))
    # a record per push with something to identify, in the form the fit reads
    identified = [s for s in row["steps"] if s["identification"] is not None]
    assert len(list((tmp_path / "records").glob("*.npz"))) == len(identified)
    if identified:
        from eos_pomdp.posterior.fit import load_pushes

        pushes = load_pushes(tmp_path / "records")
        assert len(pushes) == len(identified) and pushes.predicted.shape[1] == W
        readings = identified[0]["identification"]["readings"]
        assert pushes.closest[0].sum() >= 1 and pushes.valid[0].sum() == len(readings)
    # the method's choices are untouched: the embodied benchmark's eos episode of the same scene pushes alike
    run_bench_embodied(scenes=1, seed=0, steps=1, methods=("eos",), progress=False, width=160, height=120,
                       record_dir=tmp_path / "episodes")
    with np.load(tmp_path / "episodes" / f"scene{row['scene']:03d}.npz") as z:
        assert json.loads(str(z["pushes"])) == row["pushes"]
