"""The belief benchmark runs end to end on a small image and reports its figures, and so does its batched
throughput (``bench belief --batch``)."""

import dataclasses
import functools
import json

import pytest

from eos_pomdp.bench.belief import BENCH_CONFIG, run_bench_belief
from eos_pomdp.cli.main import main


SMALL = dataclasses.replace(BENCH_CONFIG, max_objects=16, max_regions=4, max_hypotheses=4, max_parts=4,
                            points_per_object=32)


@pytest.mark.slow  # ~15 s: the benchmark measures compile times with the persistent cache off
def test_bench_belief_writes_its_figures(tmp_path):
    out = tmp_path / "bench.json"
    result = run_bench_belief(out, repeats=3, image_shape=(48, 64), config=SMALL)
    saved = json.loads(out.read_text())
    assert saved["scene"]["regions"] == 4 and saved["scene"]["objects"] == 16
    for key in ("step_public", "step_fused_jit", "step_vmap8_fused", "top_k_worlds_k16"):
        assert 0 < saved[key]["median_ms"] < 1e4
    assert all(v > 0 for v in result["compile_s"].values())


def test_bench_belief_batch_reports_beliefs_per_second_per_batch_and_draws_them(tmp_path, capsys, monkeypatch):
    import eos_pomdp.bench.belief as bench

    monkeypatch.setattr(bench, "run_bench_belief_batch", functools.partial(bench.run_bench_belief_batch, config=SMALL))
    out, png = tmp_path / "batch.json", tmp_path / "batch.png"
    assert main(["bench", "belief", "--batch", "1", "2", "--repeats", "2", "--image", "64x48",
                 "--json", str(out), "--plot", str(png)]) == 0
    saved = json.loads(out.read_text())
    assert saved["benchmark"] == "belief_batch" and saved["scene"]["image"] == [48, 64]
    assert set(saved["batches"]) == {"1", "2"}
    for size, row in saved["batches"].items():
        assert row["seconds_per_batch"] > 0
        assert row["beliefs_per_second"] == pytest.approx(int(size) / row["seconds_per_batch"])
    speedup = saved["batches"]["2"]["beliefs_per_second"] / saved["batches"]["1"]["beliefs_per_second"]
    assert saved["speedup_largest_vs_smallest"] == pytest.approx(speedup)
    # the batch holds no image field: the objects' points (3 float32 and a flag each) are most of it
    points = SMALL.max_objects * SMALL.points_per_object * 13
    assert points < saved["bytes_per_belief"] < 2 * points
    assert saved["bytes_per_belief_with_images"] > saved["bytes_per_belief"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "B=   2" in capsys.readouterr().out


def test_bench_belief_plot_needs_batch(tmp_path, capsys):
    assert main(["bench", "belief", "--plot", str(tmp_path / "p.png")]) == 2
    assert "--plot draws the throughput against the batch size" in capsys.readouterr().err
    assert not (tmp_path / "p.png").exists()
