"""The belief benchmark runs end to end on a small image and reports its figures."""

import json

import dataclasses

import pytest

from eos_pomdp.bench.belief import BENCH_CONFIG, run_bench_belief


@pytest.mark.slow  # ~15 s: the benchmark measures compile times with the persistent cache off
def test_bench_belief_writes_its_figures(tmp_path):
    out = tmp_path / "bench.json"
    small = dataclasses.replace(BENCH_CONFIG, max_objects=16, max_regions=4, max_hypotheses=4, max_parts=4,
                                points_per_object=32)
    result = run_bench_belief(out, repeats=3, image_shape=(48, 64), config=small)
    saved = json.loads(out.read_text())
    assert saved["scene"]["regions"] == 4 and saved["scene"]["objects"] == 16
    for key in ("step_public", "step_fused_jit", "step_vmap8_fused", "top_k_worlds_k16"):
        assert 0 < saved[key]["median_ms"] < 1e4
    assert all(v > 0 for v in result["compile_s"].values())
