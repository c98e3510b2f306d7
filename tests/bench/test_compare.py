"""bench compare: figures compared path by path, timings ignored, renamed keys named, per-scene rows compared."""

import json

from eos_pomdp.bench.compare import compare, format_comparison
from eos_pomdp.bench.results import SceneLog

SUMMARY = {"scenes": 2, "skipped": [], "methods": {"eos": {"F_n": [50.0, 60.0], "dF_n_se": 1.5,
                                                           "seconds_per_step": 3.2, "F_n_per_scene": [[1, 2], [3, 4]]}}}


def write(path, doc):
    path.write_text(json.dumps(doc))
    return path


def test_timings_are_ignored_and_a_changed_figure_is_reported(tmp_path):
    a = write(tmp_path / "a.json", SUMMARY)
    slower = json.loads(json.dumps(SUMMARY))
    slower["methods"]["eos"]["seconds_per_step"] = 9.9
    assert compare(a, write(tmp_path / "b.json", slower)).identical
    changed = json.loads(json.dumps(slower))
    changed["methods"]["eos"]["F_n_per_scene"][1][0] = 3.5
    result = compare(a, write(tmp_path / "c.json", changed))
    assert result.differences == ["summary.methods.eos.F_n_per_scene[1][0]: 3 vs 3.5"]
    assert "seconds_per_step" in result.ignored
    assert compare(a, tmp_path / "c.json", tolerance=0.5).identical
    assert "1 differ" in format_comparison(result, a, tmp_path / "c.json")


def test_a_renamed_key_with_the_same_value_is_named_and_not_a_difference(tmp_path):
    a = write(tmp_path / "a.json", SUMMARY)
    renamed = {("failed" if k == "skipped" else k): v for k, v in SUMMARY.items()}
    result = compare(a, write(tmp_path / "b.json", renamed))
    assert result.identical and result.renamed == [("summary.skipped", "summary.failed")]
    assert "renamed  summary.skipped (A) = summary.failed (B)" in format_comparison(result, "a", "b")


def test_per_scene_rows_are_compared_by_scene_when_both_files_have_them(tmp_path):
    for name, value in (("a", 0.5), ("b", 0.25)):
        log = SceneLog(tmp_path / f"{name}.json", {"benchmark": "fake"})
        log.add({"scene": 0, "F_n": [0.5], "seconds": [1.0]})
        log.add({"scene": 1, "F_n": [value], "seconds": [2.0]})
        write(tmp_path / f"{name}.json", {"scenes": 2})
    result = compare(tmp_path / "a.json", tmp_path / "b.json")
    assert result.differences == ["rows.scene 1.F_n[0]: 0.5 vs 0.25"]
