"""The embedded promptable segmenter and top-down detector, the backend registry and the merge tree."""

import cv2
import numpy as np
import pytest
import synth
from perception_helpers import best_iou

from eos_pomdp.errors import ConfigError
from eos_pomdp.perception import (SEGMENTERS, EmbeddedConfig, EmbeddedSegmenter, EmbeddedTopDown, HierarchyConfig,
                                  PromptableSegmenter, TopDownDetector, make_detector, make_segmenter)
from eos_pomdp.sim import CameraConfig, NoiseConfig, TabletopSim, generate_scene


@pytest.fixture(scope="module")
def scene():
    boxes = [synth.box(-0.12, 0.0, 0.08, 0.1, 0.1), synth.box(0.1, 0.05, 0.06, 0.06, 0.06, (200, 60, 40))]
    return synth.render(boxes, 320, 240, noise=0.001)


@pytest.fixture(scope="module")
def segmenter(scene):
    rgb, depth, _, K = scene
    seg = EmbeddedSegmenter()
    seg.set_image(rgb, depth, K)
    return seg


def test_registry_and_protocols():
    assert isinstance(make_segmenter("embedded"), PromptableSegmenter)
    assert isinstance(make_detector("embedded"), TopDownDetector)
    seg = EmbeddedSegmenter()
    assert make_segmenter(seg) is seg
    assert "embedded" in SEGMENTERS
    with pytest.raises(ConfigError):
        make_segmenter("sam-that-is-not-installed")
    with pytest.raises(ConfigError):
        make_detector(object())


def test_prompt_before_set_image_is_an_error():
    with pytest.raises(ConfigError):
        EmbeddedSegmenter().predict_point((3, 3))


def test_point_prompt_gives_nested_masks_with_scores(scene, segmenter):
    rgb, depth, label, K = scene
    v, u = np.nonzero(label == 1)
    masks, scores = segmenter.predict_point((u[len(u) // 2], v[len(v) // 2]))
    assert masks.shape[1:] == depth.shape and masks.dtype == bool and 1 <= len(masks) <= 3
    assert len(scores) == len(masks) and ((scores >= 0) & (scores <= 1)).all()
    areas = masks.reshape(len(masks), -1).sum(1)
    assert (np.diff(areas) > 0).all()
    for small, big in zip(masks[:-1], masks[1:]):
        assert not (small & ~big).any()  # nested
    assert best_iou(masks[-1], label) == (1, pytest.approx(best_iou(masks[-1], label)[1]))
    assert best_iou(masks[-1], label)[1] > 0.8
    assert scores[-1] == scores.max()  # an isolated box is most stable as a whole


def test_prompt_on_the_table_gives_nothing(scene, segmenter):
    masks, scores = segmenter.predict_point((2, 2))
    assert masks.shape == (0, *scene[1].shape) and scores.shape == (0,)


def test_generate_finds_each_box_and_is_sorted(scene, segmenter):
    label = scene[2]
    masks, scores = segmenter.generate()
    assert (np.diff(scores) <= 1e-12).all()
    found = {i for i, iou in (best_iou(m, label) for m in masks) if iou > 0.8}
    assert found == {1, 2}


def test_topdown_returns_isolated_whole_boxes(scene):
    rgb, depth, label, K = scene
    masks, scores = EmbeddedTopDown().detect(rgb, depth, K)
    assert len(masks) == 2 and len(scores) == 2
    assert not (masks[0] & masks[1]).any()
    assert sorted(best_iou(m, label)[0] for m in masks) == [1, 2]


def test_working_resolution_masks_come_back_at_full_size():
    rgb, depth, label, K = synth.render([synth.box(0, 0, 0.08, 0.08, 0.08)], 640, 480)
    seg = EmbeddedSegmenter(EmbeddedConfig(max_side=160))
    seg.set_image(rgb, depth, K)
    assert seg.tree.superpixels.shape == (120, 160)
    masks, _ = seg.generate()
    assert masks.shape[1:] == (480, 640)
    assert max(best_iou(m, label)[1] for m in masks) > 0.85


@pytest.mark.parametrize("make", [lambda: EmbeddedConfig(max_side=4), lambda: EmbeddedConfig(nms_iou=2.0),
                                  lambda: HierarchyConfig(w_step=1.5), lambda: HierarchyConfig(superpixel_px=0),
                                  lambda: HierarchyConfig(max_merge=0.0)])
def test_config_validation(make):
    with pytest.raises(ConfigError):
        make()


def test_a_tree_never_joins_objects_with_table_between_them():
    """A simulated scene (seed 2539, depth noise on) where SLIC, run under the foreground mask, left one superpixel
    in two pieces, a pixel on one box and the rest on a box 3 cm away: the two trees became one, and every group
    answer held both. Superpixels are 4-connected, so each tree stays on one piece of foreground."""
    camera = CameraConfig(320, 240)
    with TabletopSim(generate_scene(2539, camera=camera), camera=camera, noise=NoiseConfig(), seed=2539) as sim:
        frame = sim.observe()
    seg = EmbeddedSegmenter()
    seg.set_image(frame.rgb, frame.depth, frame.K)
    sp = seg.tree.superpixels
    pieces = [cv2.connectedComponents((sp == s).astype(np.uint8), connectivity=4)[0] - 1
              for s in range(1, sp.max() + 1)]
    assert pieces == [1] * int(sp.max())
    _, foreground = cv2.connectedComponents((sp > 0).astype(np.uint8), connectivity=8)  # pieces of foreground
    spans = [len(set(np.unique(foreground[seg.tree.mask(r)])) - {0}) for r in seg.tree.roots]
    assert len(spans) >= 2 and spans == [1] * len(spans)


def test_a_new_colour_image_or_intrinsics_with_the_same_depth_is_segmented_anew(scene):
    """The embedding is cached by everything that determines it: a second image that shares only the depth is
    answered as a fresh segmenter answers it, not with the first image's masks."""
    rgb, depth, _, K = scene
    painted = rgb.copy()
    painted[:, : rgb.shape[1] // 2] = (30, 200, 90)  # the left half of the image in one new colour
    import dataclasses
    other_K = dataclasses.replace(K, fx=K.fx * 1.3, fy=K.fy * 1.3)
    for new_rgb, new_K in ((painted, K), (rgb, other_K)):
        cached = EmbeddedSegmenter()
        cached.set_image(rgb, depth, K)
        cached.set_image(new_rgb, depth, new_K)
        fresh = EmbeddedSegmenter()
        fresh.set_image(new_rgb, depth, new_K)
        (a, sa), (b, sb) = cached.generate(), fresh.generate()
        assert a.shape == b.shape and np.array_equal(a, b) and np.allclose(sa, sb)
    first = EmbeddedSegmenter()
    first.set_image(rgb, depth, K)
    repainted = EmbeddedSegmenter()
    repainted.set_image(painted, depth, K)
    assert repainted.generate()[0].shape != first.generate()[0].shape or not np.array_equal(
        repainted.generate()[0], first.generate()[0])  # the colour matters, so the stale answer would be wrong
