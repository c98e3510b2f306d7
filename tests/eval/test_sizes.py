"""Objects read whole by size: lengths of known bars, best IoUs by hand, the bins, and each object's outcome."""

import numpy as np
import pytest

from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import InputError
from eos_pomdp.eval.metrics import best_iou
from eos_pomdp.eval.sizes import (OUTCOMES, SEGMENT_OUTCOMES, SIZE_BINS, object_lengths, object_outcomes,
                                  outcome_counts, segment_outcomes, size_bin_names, whole_by_size)

K = Intrinsics(500.0, 500.0, 99.5, 49.5, 200, 100)


def test_a_bar_facing_the_camera_is_as_long_as_it_is():
    depth = np.full((100, 200), 0.5)
    label = np.zeros((100, 200), int)
    label[40:60, 20:120] = 1  # 100 px at 0.5 m and f = 500: 10 cm long, 2 cm high
    label[40:45, 150:190] = 2  # 4 cm by 1 cm
    label[0, 0:5] = 3  # 5 pixels: too few to measure
    depth[45:60, 150:190] = 0.0  # (outside object 2)
    lengths = object_lengths(label, depth, K)
    assert lengths[1] == pytest.approx(0.10, rel=0.02) and lengths[2] == pytest.approx(0.04, rel=0.05)
    assert np.isnan(lengths[3])
    depth[40:60, 20:120] = 0.0  # no depth on the bar: no length
    assert np.isnan(object_lengths(label, depth, K)[1])
    with pytest.raises(InputError):
        object_lengths(label[:50], depth, K)


def test_best_iou_is_the_best_segment_of_each_object_by_hand():
    label = np.zeros((4, 6), int)
    label[:, :3], label[:, 3:] = 7, 9  # two objects of 12 pixels
    pred = np.zeros((4, 6), int)
    pred[:2, :3], pred[2:, :3] = 1, 2  # object 7 cut in halves: IoU 6/12 each
    pred[:, 3:] = 5
    pred[0, 5] = 0  # object 9 covered but for one pixel: 11/12
    assert best_iou(pred, label) == pytest.approx({7: 0.5, 9: 11 / 12})
    assert best_iou(np.zeros_like(pred), label) == {7: 0.0, 9: 0.0}
    assert best_iou(pred, np.zeros_like(label)) == {}
    with pytest.raises(InputError):
        best_iou(pred[:, :5], label)


def test_objects_fall_into_bins_and_count_whole_at_the_threshold():
    assert size_bin_names() == ["<8", "8-12", "12-16", "16-22", ">=22"] and len(SIZE_BINS) == 4
    counts, share = whole_by_size([0.05, 0.10, 0.11, 0.30, float("nan")], [0.9, 0.75, 0.74, 0.2, 1.0])
    assert counts == [1, 2, 0, 0, 1]
    assert share[0] == 1.0 and share[1] == 0.5 and np.isnan(share[2]) and share[4] == 0.0


def test_each_object_outcome_by_hand():
    gt = np.zeros((10, 10), int)
    gt[:5, :5], gt[:5, 5:] = 1, 2  # two neighbours read as one segment
    gt[6:, :3] = 3  # read whole
    gt[6:, 4:8] = 4  # cut in two halves
    gt[8:, 9:] = 5  # not found
    gt[6:8, 9] = 6  # found, but its segment spills over the background
    pred = np.zeros_like(gt)
    pred[:5, :] = 1
    pred[6:, :3] = 2
    pred[6:8, 4:8], pred[8:, 4:8] = 3, 4
    pred[5:8, 8:] = 5
    out = object_outcomes(pred, gt)
    assert out == {1: "merged", 2: "merged", 3: "whole", 4: "split", 5: "missed", 6: "partial"}
    assert outcome_counts(list(out.values())) == {"whole": 1, "merged": 2, "split": 1, "missed": 1, "partial": 1}
    assert set(out.values()) == set(OUTCOMES)
    assert object_outcomes(np.zeros_like(gt), gt) == {k: "missed" for k in range(1, 7)}
    assert object_outcomes(gt, gt) == {k: "whole" for k in range(1, 7)}
    with pytest.raises(InputError):
        object_outcomes(pred[:5], gt)
    # segment 1 is object 1's (and 2's), 3 the first of object 4's equal halves and 4 the other half; 5 lies mostly
    # on the table
    assert segment_outcomes(pred, gt) == ["object", "object", "object", "fragment", "false"]
    assert outcome_counts(segment_outcomes(pred, gt), SEGMENT_OUTCOMES) == {"object": 3, "fragment": 1, "false": 1}
    assert segment_outcomes(pred, np.zeros_like(gt)) == ["false"] * 5
    assert segment_outcomes(np.zeros_like(gt), gt) == []
