"""GroundedSAM adapter: a tiny GroundingDINO (transformers) saved with save_pretrained, prompting a tiny SAM."""

import json

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")
pytest.importorskip("segment_anything")

from tiny_models import FAST, H, W, scene  # noqa: E402

from eos_pomdp.errors import CheckpointError, ConfigError  # noqa: E402
from eos_pomdp.perception import (DETECTORS, TopDownDetector, UncOS, UncOSConfig, fit_table,  # noqa: E402
                                  foreground_mask, make_detector, make_segmenter)
from eos_pomdp.perception.base import DEFAULT_SEGMENTER  # noqa: E402
from eos_pomdp.perception.learned import make_perception  # noqa: E402
from eos_pomdp.perception.learned.grounded import GroundedSAM  # noqa: E402

KEEP_ALL = dict(box_threshold=0.0, text_threshold=0.0, max_box_fraction=1.0, max_background_fraction=1.0)
"""Thresholds that keep an untrained detector's boxes and masks (its scores are arbitrary)."""


@pytest.fixture(scope="module")
def sam(sam_ckpt):
    return make_segmenter("sam", checkpoint=sam_ckpt[0], model_config=sam_ckpt[1], max_background_fraction=1.0,
                          **FAST)


def test_detect_disjoint_foreground_masks(gdino_dir, sam):
    det = make_detector("grounded", detector=gdino_dir, segmenter=sam, device="cpu", **KEEP_ALL)
    assert "grounded" in DETECTORS and isinstance(det, GroundedSAM) and isinstance(det, TopDownDetector)
    rgb, depth, K = scene()
    boxes, box_scores = det.detect_boxes(rgb)
    assert boxes.shape == (20, 4) and np.all(boxes[:, 2] >= boxes[:, 0]) and np.all(boxes[:, 3] >= boxes[:, 1])
    assert np.all((box_scores >= 0) & (box_scores <= 1)) and np.all(np.diff(box_scores) <= 0)
    masks, scores = det.detect(rgb, depth, K)
    assert masks.dtype == bool and masks.shape[1:] == (H, W) and len(masks) >= 1
    assert (masks.sum(0) <= 1).all()  # pairwise disjoint
    fg = foreground_mask(depth, K, fit_table(depth, K))
    assert not (masks & ~fg[None]).any()
    assert np.all((scores >= 0) & (scores <= 1)) and np.all(np.diff(scores) <= 0)
    m2, s2 = det.detect(rgb, depth, K, table=fit_table(depth, K))
    np.testing.assert_array_equal(masks, m2)
    np.testing.assert_allclose(scores, s2)


def test_background_masks_dropped(gdino_dir, sam):
    strict = make_detector("grounded", detector=gdino_dir, segmenter=sam, device="cpu",
                           **{**KEEP_ALL, "max_background_fraction": 0.05})
    rgb, depth, K = scene()
    fg = foreground_mask(depth, K, fit_table(depth, K))
    sam.set_image(rgb, depth, K)  # this test's own image: the module's segmenter may not have seen one yet
    kept = 0
    for box in strict.detect_boxes(rgb)[0]:
        mask, _ = sam.predict_box(box)
        kept += (mask & ~fg).sum() <= 0.05 * mask.sum() and (mask & fg).sum() >= 0.0008 * H * W
    assert len(strict.detect(rgb, depth, K)[0]) <= kept


def test_uncos_with_grounded_seeds(gdino_dir, sam_ckpt):
    seg, det = make_perception("sam", "grounded", checkpoint=sam_ckpt[0], model_config=sam_ckpt[1],
                               detector=gdino_dir, device="cpu", max_background_fraction=1.0,
                               points_per_side=4, pred_iou_thresh=0.0, stability_score_thresh=0.0)
    assert det.segmenter is seg  # one embedding per image
    det = GroundedSAM(gdino_dir, seg, det.config.__class__(**KEEP_ALL, device="cpu"))
    uncos = UncOS(UncOSConfig(num_samples=3, max_prompts=4, verify_points=2), segmenter=seg, topdown=det)
    rgb, depth, K = scene()
    trace = uncos.observe(rgb, depth, K)
    assert trace.topdown.shape[1:] == (H, W) and len(trace.topdown) == len(trace.topdown_scores)
    a, b = uncos.hypotheses(trace, seed=0), uncos(rgb, depth, K, seed=0)
    np.testing.assert_array_equal(a.confident, b.confident)
    assert a.confident.shape[1:] == (H, W)


def test_error_paths(gdino_dir, sam, tmp_path):
    with pytest.raises(CheckpointError, match="--detector"):
        make_detector("grounded", segmenter=sam, device="cpu")
    with pytest.raises(CheckpointError, match="no config.json"):
        make_detector("grounded", detector=tmp_path, segmenter=sam, device="cpu")
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "bert"}))
    with pytest.raises(CheckpointError, match="not GroundingDINO"):
        make_detector("grounded", detector=tmp_path, segmenter=sam, device="cpu")
    with pytest.raises(ConfigError, match="--segmenter sam"):
        make_detector("grounded", detector=gdino_dir, segmenter=make_segmenter("embedded"), device="cpu")
    with pytest.raises(ConfigError, match="--segmenter sam"):
        make_perception("embedded", "grounded", detector=gdino_dir)
    with pytest.raises(ConfigError, match="prompt"):
        make_detector("grounded", detector=gdino_dir, segmenter=sam, prompt=" ")
    assert make_perception() == (DEFAULT_SEGMENTER, DEFAULT_SEGMENTER)
