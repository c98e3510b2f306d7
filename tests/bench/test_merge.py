"""bench merge: partial runs of the same arguments merged into one run; conflicts are typed errors."""

import json

import pytest

from eos_pomdp.bench.compare import figures
from eos_pomdp.bench.merge import merge_results, merge_rows
from eos_pomdp.bench.results import SceneLog, jsonl_path, read_rows
from eos_pomdp.errors import InputError

RUN = {"benchmark": "pushes", "step": 0, "randoms": 1, "scenes": 3, "seed": 0, "image": "160x120"}


def row(scene, gain=1.0, seconds=0.5):
    return {"scene": scene, "F_n_before": 40.0, "chosen": 0, "objective": [2.0, 1.0],
            "F_n_after_candidate": [40.0 + gain, 40.0], "F_n_after_random": [40.5], "seconds": seconds}


def part(tmp_path, name, rows, run=RUN):
    log = SceneLog(tmp_path / f"{name}.json", run)
    for r in rows:
        log.add(r)
    return jsonl_path(tmp_path / f"{name}.json")


def test_parts_merge_into_the_whole_sorted_by_scene_with_identical_duplicates_kept_once(tmp_path):
    a = part(tmp_path, "a", [row(2, 3.0), row(0)])
    b = part(tmp_path, "b", [row(0, seconds=9.0), row(1, 2.0)])  # scene 0 again, only its timing differs
    run, rows = merge_rows([a, b])
    assert run == RUN and [r["scene"] for r in rows] == [0, 1, 2]
    assert rows[0]["seconds"] == 0.5  # the first file's row is kept
    result = merge_results([a, tmp_path / "b.json"], json_out=tmp_path / "m.json")  # A.json names A.jsonl too
    assert result["scenes"] == 3 and result["summary"]["chosen"] == pytest.approx(2.0)
    assert json.loads((tmp_path / "m.json").read_text()) == json.loads(json.dumps(result))
    assert read_rows(jsonl_path(tmp_path / "m.json"))[:2] == (RUN, rows)


def test_other_arguments_or_other_figures_of_one_scene_do_not_merge(tmp_path):
    a = part(tmp_path, "a", [row(0)])
    with pytest.raises(InputError, match="other arguments"):
        merge_rows([a, part(tmp_path, "b", [row(1)], RUN | {"seed": 1})])
    with pytest.raises(InputError, match=r"scene 0 has other figures .*F_n_after_candidate\[0\]"):
        merge_rows([a, part(tmp_path, "c", [row(0, gain=5.0)])])
    with pytest.raises(InputError, match="no merge for benchmark"):
        merge_results([part(tmp_path, "d", [row(0)], RUN | {"benchmark": "unknown"})])


def test_figures_leave_out_timings_and_compilation_counts():
    assert figures({"scene": 1, "compilations": 85, "compile_seconds": 1.2, "methods": {"eos": {"F": [0.5],
                                                                                                 "seconds": [3]}}}) \
        == {"scene": 1, "methods.eos.F[0]": 0.5}


def test_the_merge_command_writes_the_summary_and_a_conflict_is_one_error_line(tmp_path, capsys):
    from eos_pomdp.cli.main import main

    a, b = part(tmp_path, "a", [row(0)]), part(tmp_path, "b", [row(1, 3.0)])
    assert main(["bench", "merge", str(a), str(b), "--json", str(tmp_path / "m.json")]) == 0
    assert json.loads((tmp_path / "m.json").read_text())["summary"]["chosen"] == pytest.approx(2.0)
    assert not (tmp_path / "m.reliability.png").exists()  # no region posteriors in these rows
    capsys.readouterr()
    assert main(["bench", "merge", str(a), str(part(tmp_path, "c", [row(0, gain=5.0)]))]) == 2  # an InputError
    assert capsys.readouterr().err.startswith("error: InputError: scene 0 has other figures")


def test_shards_of_other_seeds_pool_with_scenes_named_by_seed(tmp_path):
    a = part(tmp_path, "a", [row(0), row(1, 2.0)])
    b = part(tmp_path, "b", [row(0, 5.0)], run=RUN | {"seed": 2000, "scenes": 1})
    with pytest.raises(InputError, match="--shards"):
        merge_rows([a, b])
    run, rows = merge_rows([b, a], shards=True)
    assert [r["scene"] for r in rows] == [[0, 0], [0, 1], [2000, 0]]
    assert run == {k: v for k, v in RUN.items() if k != "seed"} | {"seeds": [0, 2000], "scenes": 3}
    result = merge_results([a, b], json_out=tmp_path / "pooled.json", shards=True)
    assert result["scenes"] == 3 and result["summary"]["chosen"] == pytest.approx((1.0 + 2.0 + 5.0) / 3)
    c = part(tmp_path, "c", [row(0)], run=RUN | {"seed": 4000, "step": 1})  # another argument than the seed
    with pytest.raises(InputError, match="other arguments"):
        merge_rows([a, c], shards=True)


def test_merged_embodied_runs_get_their_reliability_diagram(tmp_path):
    """Region posteriors pooled over shards are drawn as bench embodied draws one run's (OUT's .reliability.png)."""
    from pathlib import Path

    from eos_pomdp.cli.main import main

    committed = Path(__file__).parents[2] / "docs" / "results" / "embodied_40_fit1400000_calibration.jsonl"
    lines = committed.read_text().splitlines()
    (tmp_path / "a.jsonl").write_text("\n".join(lines[:4]) + "\n")  # the run line and three scenes
    assert main(["bench", "merge", str(tmp_path / "a.jsonl"), "--json", str(tmp_path / "m.json")]) == 0
    png = tmp_path / "m.reliability.png"
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
