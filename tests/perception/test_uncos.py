"""UncOS on scenes whose answer is known, its determinism, its configuration and its handling of bad input."""

import cv2
import numpy as np
import pytest
import synth
from perception_helpers import best_iou, observe

from eos_pomdp import sim
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import (ConfigError, DepthUnitsError, EmptyDepthError, EmptySceneError, InputError,
                              NoTablePlaneError)
from eos_pomdp.perception import SegmentationHypotheses, UncOS, UncOSConfig
from eos_pomdp.perception.masks import is_flat, smallest_extent
from eos_pomdp.perception.table import TablePlane
from eos_pomdp.perception.uncos import UncOSTrace


def test_two_separate_boxes_are_two_confident_objects(uncos, separate_boxes):
    obs = separate_boxes
    res = uncos(obs.rgb, obs.depth, obs.K, seed=0)
    assert res.num_regions == 0
    assert len(res.confident) == 2
    matched = sorted(best_iou(m, obs.label) for m in res.confident)
    assert [i for i, _ in matched] == [1, 2]
    assert all(iou > 0.8 for _, iou in matched)


def _unfitted_uncos(config=UncOSConfig()):
    """UncOS over the network with its clusters scored by persistence × foreground (no fitted quality)."""
    from eos_pomdp.perception.net import NetSegmenter, NetSegmenterConfig

    seg = NetSegmenter(NetSegmenterConfig(quality=None))
    return UncOS(config, segmenter=seg, topdown=seg.paired_detector())


def test_flush_boxes_of_one_colour_are_uncertain_with_both_readings(flush_boxes):
    obs = flush_boxes
    res = _unfitted_uncos()(obs.rgb, obs.depth, obs.K, seed=0)
    assert len(res.confident) == 0 and res.num_regions == 1
    region = res.regions[0]
    assert np.isclose(region.weights.sum(), 1.0)
    both = (obs.label > 0)
    one = [h for h in region.hypotheses if h.num_objects == 1]
    two = [h for h in region.hypotheses if h.num_objects == 2]
    assert one and two, [h.num_objects for h in region.hypotheses]
    assert (one[0].masks[0] & both).sum() / (one[0].masks[0] | both).sum() > 0.85
    assert sorted(best_iou(m, obs.label)[0] for m in two[0].masks) == [1, 2]
    assert all(best_iou(m, obs.label)[1] > 0.8 for m in two[0].masks)
    # the oracle picks the two-object reading, which is the truth
    assert res.regions[0].hypotheses[res.oracle(obs.label.astype(int))[0]].num_objects == 2


def test_with_fitted_cluster_scores_flush_boxes_are_most_likely_two_objects(uncos, flush_boxes):
    # the fitted quality rates each box far above their union (persistence × foreground: 0.67 and 0.33), so the
    # 2 mm seam reads as two objects, the union at most a small doubt: the two-object reading holds 0.8 or more
    obs = flush_boxes
    res = uncos(obs.rgb, obs.depth, obs.K, seed=0)
    two = [float(w) for r in res.regions for h, w in zip(r.hypotheses, r.weights) if h.num_objects == 2]
    assert res.num_regions == len(two) <= 1 and all(w >= 0.8 for w in two)
    label = res.most_likely()
    objects = [label == k for k in np.unique(label) if k > 0]
    assert sorted(best_iou(m, obs.label)[0] for m in objects) == [1, 2]
    assert all(best_iou(m, obs.label)[1] > 0.8 for m in objects)


def test_a_class_weighs_its_samples_by_their_scores_and_keeps_the_plain_share(flush_boxes):
    obs = flush_boxes
    cfg = UncOSConfig(num_samples=8)
    scored = _unfitted_uncos(cfg)(obs.rgb, obs.depth, obs.K, seed=0).regions[0].hypotheses
    counted = _unfitted_uncos(UncOSConfig(num_samples=8, weighting="counted"))(obs.rgb, obs.depth, obs.K, seed=0)
    counted = counted.regions[0].hypotheses
    shares = np.array([h.share for h in scored])
    assert np.isclose(shares.sum(), 1.0) and np.allclose(shares * 8, np.round(shares * 8))  # whole samples
    # each class's samples counted by their scores, with the same samples as the counted run
    assert sorted(h.share for h in counted) == sorted(shares.tolist())
    assert all(np.isclose(h.weight, h.share) for h in counted)
    by_score = np.array([h.share * h.score for h in scored])
    assert np.allclose([h.weight for h in scored], by_score / by_score.sum())


def test_the_product_of_part_scores_weighs_a_reading_of_fewer_pieces_up(flush_boxes):
    obs = flush_boxes
    scored = _unfitted_uncos(UncOSConfig(num_samples=8))(obs.rgb, obs.depth, obs.K, seed=0).regions[0]
    product = _unfitted_uncos(UncOSConfig(num_samples=8, weighting="product"))(obs.rgb, obs.depth, obs.K, seed=0)
    product = product.regions[0]
    parts = lambda region: {h.num_objects: h for h in region.hypotheses}  # noqa: E731
    assert sorted(parts(scored)) == sorted(parts(product)) and min(parts(scored)) == 1  # the same readings
    assert np.isclose(product.weights.sum(), 1.0)
    one, many = parts(scored)[1], parts(scored)[max(parts(scored))]
    assert parts(product)[1].share == one.share  # the same samples
    # a part's score is at most 1, so a product is at most the mean: the one-piece reading gains
    assert parts(product)[1].weight > one.weight and parts(product)[max(parts(scored))].weight < many.weight
    # a reading's score stays the mean of its samples' mean scores, whatever weighs it
    assert all(np.isclose(parts(product)[k].score, parts(scored)[k].score) for k in parts(scored))


@pytest.mark.parametrize("weighting, expected", [
    ("scored", [0.9 + 0.6, 0.65]),  # means: 0.9 and 0.6 for the first class's samples, (0.8 + 0.5) / 2
    ("product", [0.9 + 0.6, 0.4]),  # products: 0.8 × 0.5
    ("counted", [2, 1]),
])
def test_a_class_weight_sums_its_samples_counts(weighting, expected):
    m = np.zeros((4, 4), bool)
    classes = [[([m], (0.9,)), ([m], (0.6,))], [([m, m], (0.8, 0.5))]]
    w = UncOS(UncOSConfig(weighting=weighting))._class_weights(classes)
    assert np.allclose(w, np.array(expected) / sum(expected))
    nothing = [[([m], (0.0,))], [([m], (0.0,)), ([m], (0.0,))]]  # every sample counts 0: each counts once
    assert np.allclose(UncOS(UncOSConfig(weighting=weighting))._class_weights(nothing), [1 / 3, 2 / 3])


def test_flat_label_on_a_box_is_not_an_object(uncos, labelled_box):
    obs = labelled_box
    res = uncos(obs.rgb, obs.depth, obs.K, seed=0)
    label = res.most_likely()
    assert label.max() == 1
    _, iou = best_iou(label == 1, obs.label)
    assert iou > 0.8
    for region in res.regions:  # no alternative either holds the sticker alone
        for h in region.hypotheses:
            assert h.num_objects == 1


def test_box_seen_from_above_is_an_object_not_a_flat_label():
    # From straight above a box shows its top only: a thin mask, but one that stands clear of the table around it.
    obs = observe(sim.single_box(half=(0.05, 0.04, 0.03), camera=sim.CameraPose(elevation_deg=89.0)))
    assert smallest_extent(obs.label == 1, obs.depth, obs.K)[0] < UncOSConfig().min_thickness
    label = UncOS()(obs.rgb, obs.depth, obs.K, seed=0).most_likely()
    assert label.max() == 1 and best_iou(label == 1, obs.label)[1] > 0.9


def test_low_box_seen_from_above_stands_clear_by_the_configured_drop():
    # A 7 mm box from straight above: its top lies 7 mm above the table around it. It is an object where the
    # surroundings need drop only 4 mm (the default), and a flat patch where they must drop a whole centimetre.
    obs = observe(sim.single_box(half=(0.05, 0.04, 0.0035), camera=sim.CameraPose(elevation_deg=89.0)))
    found = {}
    for drop in (UncOSConfig().clear_drop, 0.01):
        label = UncOS(UncOSConfig(clear_drop=drop))(obs.rgb, obs.depth, obs.K, seed=0).most_likely()
        found[drop] = label.max() == 1 and best_iou(label == 1, obs.label)[1] > 0.8
    assert found == {UncOSConfig().clear_drop: True, 0.01: False}


def test_a_box_top_stands_clear_though_its_ring_takes_in_a_band_of_its_side():
    # Straight down onto a table 0.6 m away: a box's top 5 cm up, 40 px square. Its 4-px ring lies on the table but
    # for a band of the box's side along one and three quarter edges, as high as the top (44 % of the ring). More than
    # half the ring lies lower: it stands clear at the default share and not where 60 % must.
    K = Intrinsics(500.0, 500.0, 50.0, 50.0, 100, 100)
    table = TablePlane(np.array([0.0, 0.0, -1.0]), 0.6, np.eye(4), np.array([[-1, -1], [1, -1], [1, 1], [-1, 1.0]]))
    depth = np.full((100, 100), 0.6, np.float32)
    mask = np.zeros((100, 100), bool)
    mask[30:70, 30:70] = True
    depth[mask] = 0.55
    ring = cv2.dilate(mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & ~mask
    side = ring & ((np.arange(100)[None, :] >= 70) | (np.arange(100)[:, None] >= 70) & (np.arange(100)[None, :] >= 40))
    depth[side] = 0.55
    assert 0.4 < side.sum() / ring.sum() < 0.5
    assert is_flat(mask, depth, K, table, 0.01, 30, 0.004, UncOSConfig().clear_share) is False
    assert is_flat(mask, depth, K, table, 0.01, 30, 0.004, 0.6) is True


def test_flat_mask_test_can_be_switched_off(labelled_box):
    # The weight-free segmenter cuts by colour, so the sticker comes out as a mask of its own: the flat-mask test
    # is what keeps it from being an object.
    obs = labelled_box
    counts = {}
    for flat_filter in (True, False):
        u = UncOS(UncOSConfig(flat_filter=flat_filter), segmenter="embedded", topdown="embedded")
        res = u(obs.rgb, obs.depth, obs.K, seed=0)
        counts[flat_filter] = max([res.most_likely().max()] + [h.num_objects + len(res.confident)
                                                               for r in res.regions for h in r.hypotheses])
    assert counts[True] == 1 and counts[False] > 1


def test_synthetic_flush_boxes_with_seam_are_ambiguous_by_unfitted_scores_and_two_by_fitted_ones():
    # a 0.5 mm seam: the union's vote field jumps across it, which the fitted score reads as two objects
    boxes = [synth.box(-0.04, 0.0, 0.08, 0.1, 0.1), synth.box(0.0405, 0.0, 0.08, 0.1, 0.1)]
    rgb, depth, label, K = synth.render(boxes, 320, 240, noise=0.001)
    res = _unfitted_uncos()(rgb, depth, K, seed=0)
    assert res.num_regions == 1
    weight = {k: sum(h.weight for h in res.regions[0].hypotheses if h.num_objects == k) for k in (1, 2)}
    assert weight[1] > 0 and weight[2] > 0 and weight[1] + weight[2] > 0.9, res.regions[0].weights
    fitted = UncOS()(rgb, depth, K, seed=0).most_likely()
    assert sorted(best_iou(fitted == k, label)[0] for k in range(1, fitted.max() + 1)) == [1, 2]


def test_same_seed_same_result(uncos, flush_boxes):
    obs = flush_boxes
    a = uncos(obs.rgb, obs.depth, obs.K, seed=3)
    b = UncOS()(obs.rgb, obs.depth, obs.K, seed=3)
    assert np.array_equal(a.most_likely(), b.most_likely())
    assert [r.weights.tolist() for r in a.regions] == [r.weights.tolist() for r in b.regions]
    for ra, rb in zip(a.regions, b.regions):
        for ha, hb in zip(ra.hypotheses, rb.hypotheses):
            assert np.array_equal(ha.masks, hb.masks)


def test_result_round_trips_with_its_table(uncos, flush_boxes, tmp_path):
    obs = flush_boxes
    res = uncos(obs.rgb, obs.depth, obs.K, seed=0)
    assert res.table is not None
    res.save(tmp_path / "r.npz")
    back = SegmentationHypotheses.load(tmp_path / "r.npz")
    assert np.array_equal(back.most_likely(), res.most_likely())
    assert np.allclose(back.table.normal, res.table.normal) and np.isclose(back.table.offset, res.table.offset)
    assert [r.weights.tolist() for r in back.regions] == [r.weights.tolist() for r in res.regions]


@pytest.mark.parametrize("kwargs", [dict(iom_threshold=0.0), dict(verify_iou=1.5), dict(num_samples=0),
                                    dict(work_max_side=8), dict(min_thickness=-1.0), dict(clear_drop=-0.001),
                                    dict(granularity_power=-1), dict(weighting="votes"), dict(clear_share=1.0)])
def test_config_validation(kwargs):
    with pytest.raises(ConfigError):
        UncOSConfig(**kwargs)


def test_config_type_is_checked():
    with pytest.raises(ConfigError):
        UncOS(config={"iom_threshold": 0.7})
    with pytest.raises(ConfigError):
        UncOS(segmenter="no-such-backend")


def _plane_scene():
    return synth.render([], 160, 120)


def test_bad_inputs_raise_typed_errors(uncos):
    rgb, depth, _, K = synth.render([synth.box(0, 0, 0.08, 0.08, 0.08)], 160, 120)
    with pytest.raises(InputError):
        uncos(rgb[..., :2], depth, K)
    with pytest.raises(InputError):
        uncos(rgb.astype(np.float32), depth, K)
    with pytest.raises(InputError):
        uncos(rgb, depth[:-1], K)
    with pytest.raises(DepthUnitsError):
        uncos(rgb, (depth * 1000).astype(np.uint16), K)
    with pytest.raises(DepthUnitsError):
        uncos(rgb, depth * 1000, K)
    with pytest.raises(EmptyDepthError):
        uncos(rgb, np.zeros_like(depth), K)
    with pytest.raises(NoTablePlaneError):
        noise = np.random.default_rng(0).uniform(0.4, 3.0, depth.shape).astype(np.float32)
        uncos(rgb, noise, K)


def test_nan_depth_reads_as_missing(uncos):
    rgb, depth, label, K = synth.render([synth.box(0, 0, 0.08, 0.08, 0.08)], 160, 120)
    holes = depth.copy()
    holes[::7, ::5] = np.nan
    res = uncos(rgb, holes, K, seed=0)
    assert len(res.confident) + res.num_regions == 1
    assert best_iou(res.most_likely() == 1, label)[1] > 0.7


def test_empty_table_gives_empty_result_or_raises_when_asked(uncos):
    rgb, depth, _, K = _plane_scene()
    res = uncos(rgb, depth, K)
    assert len(res.confident) == 0 and res.num_regions == 0 and res.most_likely().max() == 0
    with pytest.raises(EmptySceneError):
        UncOS(UncOSConfig(raise_on_empty=True))(rgb, depth, K)


def test_part_doubt_voices_a_seam_without_changing_the_answer():
    """Scene 3 of the generator (a stack beside isolated objects): with ``part_doubt`` some confident masks that a
    finer answer cuts in two become regions [[whole], [part, rest]]; the most likely answer stays the same."""
    from eos_pomdp.eval.metrics import segmentation_metrics
    from eos_pomdp.sim import CameraConfig, NoiseConfig, TabletopSim, generate_scene

    camera = CameraConfig(320, 240)
    with TabletopSim(generate_scene(3, camera=camera), camera=camera, noise=NoiseConfig(), seed=3) as sim:
        obs = sim.observe()
    plain = UncOS(segmenter="embedded", topdown="embedded")(obs.rgb, obs.depth, obs.K, seed=3)
    doubt = UncOS(UncOSConfig(part_doubt=0.2), segmenter="embedded", topdown="embedded")(obs.rgb, obs.depth, obs.K,
                                                                                          seed=3)
    new = doubt.regions[plain.num_regions:]
    assert len(new) >= 1 and len(doubt.confident) == len(plain.confident) - len(new)
    for region in new:
        whole, split = region.hypotheses
        assert whole.num_objects == 1 and split.num_objects == 2
        np.testing.assert_allclose(region.weights, [0.8, 0.2])
        assert not (split.masks[0] & split.masks[1]).any()
        np.testing.assert_array_equal(split.masks.any(axis=0), whole.masks[0])
    np.testing.assert_array_equal(doubt.most_likely() > 0, plain.most_likely() > 0)
    assert segmentation_metrics(doubt.most_likely(), obs.label).F_n == pytest.approx(
        segmentation_metrics(plain.most_likely(), obs.label).F_n)
    with pytest.raises(ConfigError):
        UncOSConfig(part_doubt=0.6)


class _BigAndSmall:
    """A promptable segmenter over a large square and a small one beside it: a prompt on the small one answers it
    and, scored higher, their union; a prompt on the large one answers the large one."""

    def __init__(self, big, small):
        self.big, self.small = big, small

    def set_image(self, rgb, depth, K, *, table=None):
        pass

    def generate(self):
        return np.stack([self.big, self.big | self.small]), np.array([1.0, 0.95])

    def predict_point(self, xy):
        u, v = xy
        if self.small[v, u]:
            return np.stack([self.small, self.big | self.small]), np.array([0.9, 0.95])
        if self.big[v, u]:
            return self.big[None], np.array([1.0])
        return np.zeros((0, *self.big.shape), bool), np.zeros(0)


def test_a_small_object_beside_a_large_one_is_asked_about_once_the_region_is_nearly_explained():
    """The small square is 25 of the region's 1,625 pixels, under 1 - explained_fraction of it: a sample that stops
    prompting at random there must still ask about it, or every sample agrees on the large square alone and the
    small object is lost."""
    H, W = 120, 160
    big, small = np.zeros((H, W), bool), np.zeros((H, W), bool)
    big[40:80, 40:80] = True
    small[55:60, 80:85] = True
    seg = _BigAndSmall(big, small)
    table = TablePlane(np.array([0.0, 0.0, -1.0]), 1.0, np.eye(4), np.zeros((0, 2)))
    dense, scores = seg.generate()
    fg = big | small
    trace = UncOSTrace(table, np.ones((H, W), np.float32), Intrinsics(100.0, 100.0, W / 2, H / 2, W, H), fg, fg, dense,
                       scores, np.zeros(2, bool), big[None], np.ones(1))
    res = UncOS(UncOSConfig(flat_filter=False), segmenter=seg, topdown=None).hypotheses(trace, seed=0)
    assert res.num_regions == 0
    found = sorted(int(m.sum()) for m in res.confident)
    assert found == [25, 1600]
