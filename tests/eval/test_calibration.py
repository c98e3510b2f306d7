"""Calibration of the region posteriors: ECE and Brier against hand-computed values, the hypothesis closest to the
ground truth on hand-built masks and beliefs, the reliability diagram, and the figures of a tiny bench embodied."""

import json

import numpy as np
import pytest

from eos_pomdp import belief as B
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import InputError
from eos_pomdp.eval.calibration import (Reliability, brier_score, closest_hypothesis, expected_calibration_error,
                                        region_posterior_pairs, reliability)
from eos_pomdp.eval.matching import matched_overlap, region_objects


def test_a_calibrated_set_has_zero_ece_and_its_brier_score_by_hand():
    p = [0.75] * 4 + [0.25] * 4
    hit = [1, 1, 1, 0] + [1, 0, 0, 0]  # 3/4 right at 0.75, 1/4 at 0.25
    assert expected_calibration_error(p, hit) == pytest.approx(0.0)
    # (3·0.25² + 0.75²) + (0.75² + 3·0.25²) over 8
    assert brier_score(p, hit) == pytest.approx(1.5 / 8)


def test_a_miscalibrated_set_has_its_ece_and_brier_by_hand():
    p, hit = [0.9, 0.9, 0.6, 0.6], [True, False, True, True]
    # bin 9: confidence 0.9, accuracy 0.5; bin 6: 0.6 and 1.0; each holds half the pairs
    assert expected_calibration_error(p, hit) == pytest.approx(0.5 * 0.4 + 0.5 * 0.4)
    assert brier_score(p, hit) == pytest.approx((0.01 + 0.81 + 0.16 + 0.16) / 4)
    assert expected_calibration_error([1.0, 1.0], [1, 1]) == 0.0 and brier_score([1.0, 0.0], [0, 0]) == 0.5


def test_reliability_bins_are_equal_width_with_one_in_the_last():
    rel = reliability([0.0, 0.05, 0.1, 0.55, 0.999, 1.0], [0, 0, 1, 1, 1, 0])
    assert rel.count.tolist() == [2, 1, 0, 0, 0, 1, 0, 0, 0, 2]
    assert rel.confidence[9] == pytest.approx(0.9995) and rel.accuracy[9] == 0.5 and np.isnan(rel.accuracy[2])
    back = Reliability.from_dict(json.loads(json.dumps(rel.to_dict())))
    np.testing.assert_array_equal(back.count, rel.count)
    np.testing.assert_allclose(back.accuracy, rel.accuracy, equal_nan=True)
    assert back.ece == pytest.approx(rel.ece)
    assert reliability([0.3, 0.7], [1, 0], bins=2).count.tolist() == [1, 1]


@pytest.mark.parametrize("p, hit", [([0.5], [1, 0]), ([1.2], [1]), ([0.5], [2]), ([], [])])
def test_bad_pairs_raise(p, hit):
    with pytest.raises(InputError):
        expected_calibration_error(p, hit)


def _gt():
    """8×12 labels: objects 1 and 2 side by side in the region (columns 0..7), object 3 mostly outside it."""
    gt = np.zeros((8, 12), np.int32)
    gt[2:6, 0:4], gt[2:6, 4:8], gt[6:8, 6:12] = 1, 2, 3
    area = np.zeros((8, 12), bool)
    area[:, :8] = True
    return gt, area


def test_the_closest_hypothesis_is_the_best_mean_matched_iou():
    gt, area = _gt()
    objects = region_objects(gt, area)
    assert len(objects) == 2  # object 3 has 4 of its 12 pixels in the area: not the region's
    whole = (gt == 1) | (gt == 2)
    parts = np.stack([gt == 1, (gt == 2) & area])
    half = np.stack([gt == 1])
    # whole: IoU 0.5 with one object, the other unmatched → 0.25; half: 1 over 2 objects → 0.5; parts: 1
    assert matched_overlap(whole[None], objects, "iou") == pytest.approx(0.25)
    best, scores = closest_hypothesis([whole[None], parts, half], gt, area)
    assert best == 1 and scores == pytest.approx([0.25, 1.0, 0.5])


def _belief(weights):
    """Region 0: [[0], [1, 2]] (object 0 the union of the parts 1 and 2); region 1: one hypothesis [[3]]."""
    gt, _ = _gt()
    masks = np.zeros((4, 8, 12), bool)
    masks[0], masks[1], masks[2], masks[3] = (gt == 1) | (gt == 2), gt == 1, gt == 2, gt == 3
    rng = np.random.default_rng(0)
    config = B.BeliefConfig(max_objects=8, max_regions=2, max_hypotheses=4, max_parts=4, points_per_object=16)
    return B.make_belief(config, points=[rng.normal(size=(20, 3)) * 0.01 for _ in range(4)], masks=masks,
                         confident=[False] * 4, hypotheses=[[[0], [1, 2]], [[3]]], weights=[weights, [1.0]],
                         intrinsics=Intrinsics(20, 20, 6, 4, 12, 8)), gt


@pytest.mark.parametrize("weights, pair", [([0.7, 0.3], (0.7, False)), ([0.2, 0.8], (0.8, True))])
def test_region_pairs_of_a_hand_built_belief(weights, pair):
    belief, gt = _belief(weights)
    pairs = region_posterior_pairs(belief, gt)
    assert len(pairs) == 1  # the single-hypothesis region is not uncertain
    assert pairs[0][0] == pytest.approx(pair[0]) and pairs[0][1] == pair[1]


def test_the_reliability_diagram_is_a_png(tmp_path):
    from eos_pomdp.viz.calibration import reliability_diagram

    path = reliability_diagram(tmp_path / "d" / "rel.png", {"eos": reliability([0.9, 0.6, 0.6], [1, 0, 1])})
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(InputError):
        reliability_diagram(tmp_path / "none.png", {})


@pytest.mark.slow
def test_bench_embodied_reports_calibration_that_pools_over_its_scene_rows(tmp_path):
    from eos_pomdp.bench.embodied import _calibration_summary, run_bench_embodied
    from eos_pomdp.bench.results import read_rows

    out = tmp_path / "bench.json"
    r = run_bench_embodied(scenes=1, seed=0, steps=1, methods=("random", "final_frame"), json_out=out,
                           progress=False, width=160, height=120)
    m = r["methods"]["random"]
    assert {"ece", "brier", "calibration_pairs", "reliability"} <= set(m)
    assert r["methods"]["final_frame"]["ece"] is None  # it answers without the belief
    _, rows, _ = read_rows(tmp_path / "bench.jsonl")
    record = rows[0]["methods"]["random"]["calibration"]
    assert len(record["p"]) == len(record["hit"]) == len(record["step"]) == m["calibration_pairs"]
    assert set(record["step"]) <= {0, 1}
    assert m["calibration_pairs"] > 0  # this scene's belief has uncertain regions
    assert 0 <= m["ece"] <= 1 and 0 <= m["brier"] <= 1
    assert sum(m["reliability"]["count"]) == m["calibration_pairs"]
    # Two partial runs pool like one: the summary of the rows equals the pooled pairs' figures.
    twice = _calibration_summary([rows[0]["methods"]["random"]] * 2)
    assert twice["calibration_pairs"] == 2 * m["calibration_pairs"]
    assert twice["ece"] == pytest.approx(m["ece"], rel=1e-12) and twice["brier"] == pytest.approx(m["brier"], rel=1e-12)


def test_the_calibrated_figures_are_those_of_the_shipped_map():
    from eos_pomdp.belief.reading_confidence import shipped
    from eos_pomdp.bench.embodied import _calibration_summary

    p, hit = [0.95, 0.9, 0.6, 0.55, 0.99], [1, 0, 1, 0, 1]
    summary = _calibration_summary([{"calibration": {"step": [0] * 5, "p": p, "hit": hit}}])
    q = np.asarray(shipped()(np.asarray(p)), np.float64)
    assert summary["ece"] == pytest.approx(expected_calibration_error(p, hit))
    assert summary["ece_calibrated"] == pytest.approx(expected_calibration_error(q, hit))
    assert summary["brier_calibrated"] == pytest.approx(brier_score(q, hit))
    assert sum(summary["reliability_calibrated"]["count"]) == 5
    assert _calibration_summary([{"F_n": [1.0]}])["ece_calibrated"] is None


def test_a_run_is_calibrated_through_its_segmenters_map_and_through_none_without_one():
    from eos_pomdp.belief.reading_confidence import shipped
    from eos_pomdp.bench.embodied import _calibration_summary

    p, hit = [0.95, 0.9, 0.6, 0.55, 0.99], [1, 0, 1, 0, 1]
    rows = [{"calibration": {"step": [0] * 5, "p": p, "hit": hit}}]
    embedded = _calibration_summary(rows, "embedded")
    q = np.asarray(shipped("embedded")(np.asarray(p)), np.float64)
    assert embedded["brier_calibrated"] == pytest.approx(brier_score(q, hit))
    assert embedded["brier_calibrated"] != pytest.approx(_calibration_summary(rows, "net")["brier_calibrated"])
    other = _calibration_summary(rows, "SamSegmenter(weights=sam.pt)")  # no map is shipped for it
    assert other["ece"] == pytest.approx(expected_calibration_error(p, hit))
    assert other["ece_calibrated"] is None and other["brier_calibrated"] is None
