"""bench headroom: the ceiling of the scenes read whole, and how far the others lie below it."""

import pytest

from eos_pomdp.bench.headroom import format_headroom, headroom_result, run_bench_headroom
from eos_pomdp.errors import ConfigError, EmptySceneError

RUN = {"benchmark": "headroom", "scenes": 5, "seed": 0, "image": "320x240"}


def _row(scene, F_n, outcomes, F_n_oracle=None, outcomes_oracle=None, target_F=None, target_whole=False):
    return {"scene": scene, "regions": 1, "F_n": F_n, "outcomes": outcomes,
            "F_n_oracle": F_n if F_n_oracle is None else F_n_oracle,
            "outcomes_oracle": outcomes if outcomes_oracle is None else outcomes_oracle,
            "target_F": target_F, "target_whole": target_whole}


def test_headroom_counts_only_scenes_read_wrong_below_the_ceiling_of_those_read_whole():
    rows = [_row(0, 0.95, {"whole": 4}, target_F=0.96, target_whole=True), _row(1, 0.97, {"whole": 2}),
            # a merge no reading holds: the oracle is no better
            _row(2, 0.80, {"whole": 1, "merged": 2}, 0.90, {"whole": 1, "merged": 2}),
            # a split one of the region's readings fixes
            _row(3, 0.70, {"whole": 2, "split": 1}, 0.96, {"whole": 3}, target_F=0.5),
            {"scene": 4, "error": "EmptySceneError: nothing"}]
    r = headroom_result(RUN, rows)
    assert r["scenes"] == 4 and r["failed"] == [{"scene": 4, "error": "EmptySceneError: nothing"}]
    assert r["scenes_read_whole"] == 2 and r["ceiling"] == pytest.approx(96.0)
    # a whole scene below the ceiling (95) has nothing a push could fix
    assert r["headroom"] == pytest.approx((16 + 26) / 4)
    assert r["headroom_in_regions"] == pytest.approx((16 + 26) / 4 - 6 / 4)
    assert r["outcomes"] == {"whole": 9, "merged": 2, "split": 1, "missed": 0, "partial": 0}
    assert r["outcomes_oracle"]["whole"] == 10
    # targets: scene 0 read whole (96), scene 3 read wrong (50); scenes 1 and 2 have none
    assert r["target_scenes"] == 2 and r["target_F"] == pytest.approx(73.0)
    assert r["target_ceiling"] == pytest.approx(96.0) and r["target_headroom"] == pytest.approx(46 / 2)
    text = format_headroom(r)
    assert "at most +10.50" in text and "headroom +23.00" in text


def test_headroom_needs_a_scene_read_whole_and_a_scene_count():
    with pytest.raises(EmptySceneError, match="ceiling"):
        headroom_result(RUN, [_row(0, 0.5, {"whole": 1, "merged": 2})])
    with pytest.raises(EmptySceneError, match="every scene failed"):
        headroom_result(RUN, [{"scene": 0, "error": "InputError: x"}])
    with pytest.raises(ConfigError):
        run_bench_headroom(scenes=0)


@pytest.mark.slow
def test_bench_headroom_reads_the_first_look_of_the_embodied_scenes(tmp_path):
    out = tmp_path / "headroom.json"
    r = run_bench_headroom(scenes=1, seed=110000, json_out=out, progress=False)
    assert r["scenes"] == 1 and out.exists() and out.with_suffix(".jsonl").exists()
    assert 0 < r["F_n"] <= r["F_n_oracle"] <= 100
    assert sum(r["outcomes"].values()) == sum(r["outcomes_oracle"].values()) > 0
    assert r["target_scenes"] in (0, 1)
