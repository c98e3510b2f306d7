"""The network's cluster quality: its features, the fit, the file's checks, and the segmenter's use of it."""

import json

import jax
import numpy as np
import pytest

from eos_pomdp.cli.main import main
from eos_pomdp.errors import CheckpointError, ConfigError
from eos_pomdp.perception.net import NetSegmenter, NetSegmenterConfig
from eos_pomdp.perception.net.model import NetConfig, SegNet
from eos_pomdp.perception.net.quality import (FEATURES, MaskQuality, cluster_features, default_quality_path,
                                              fit_mask_quality)
from eos_pomdp.perception.net.weights import save_weights, weights_checksum


def _box_scene():
    """A 60×80 view of a table 0.8 m away with a 20×24 px box 4 cm proud of it; every box pixel votes for the box's
    centre. Clusters: the whole box (fine), its left half (fine) and the box with a strip of table (coarse)."""
    H, W = 60, 80
    depth = np.full((H, W), 0.8)
    box = np.zeros((H, W), bool)
    box[20:40, 28:52] = True
    depth[box] = 0.76
    points = np.dstack([np.tile(np.arange(W) / 500.0, (H, 1)), np.tile(np.arange(H)[:, None] / 500.0, (1, W)),
                        depth])
    votes = points.copy()
    votes[box] = points[box].mean(0)
    fg = np.where(box, 0.98, 0.02)
    half = box.copy()
    half[:, 40:] = False
    wide = box.copy()
    wide[20:40, 52:56] = True
    masks = np.stack([box, half, wide])
    return masks, np.array([0, 0, 1]), np.array([2, 1, 1]), fg, depth, votes, points, box


def test_features_tell_an_object_from_its_half_and_from_a_merge():
    masks, level_of, persistence, fg, depth, votes, points, voting = _box_scene()
    x = cluster_features(masks, level_of, persistence, fg, depth, votes, points, voting, (0.01, 0.02))
    f = {name: x[:, i] for i, name in enumerate(FEATURES)}
    assert x.shape == (3, len(FEATURES)) and np.isfinite(x).all()
    # the whole box steps down to the table all round; its half cuts through the box's top along one side
    assert f["edge"][0] > 0.99 and f["cut"][0] == 0
    assert 0.2 < f["cut"][1] < 0.35 and f["edge"][1] < 0.8
    # the box with a strip of table: its votes spread, its foreground is low at the 10th percentile
    assert f["vote_spread"][2] > f["vote_spread"][0] and f["fg_low"][2] < 0.5 < f["fg_low"][0]
    assert f["unites"].tolist() == [1, 0, 1]  # the box and its half lie in the box and in the wide mask
    assert np.allclose(f["solidity"], 1.0) and f["level"].tolist() == [0, 0, 1]
    assert cluster_features(masks[:0], level_of[:0], persistence[:0], fg, depth, votes, points, voting,
                            (0.01, 0.02)).shape == (0, len(FEATURES))


def test_seam_features_tell_two_touching_objects_from_one_whose_votes_run_on():
    """Two boxes with a one-pixel hair-line between them, each voting for its own centre, and one box whose votes
    fall short (each pixel votes 1 mm from itself, so the field runs on across the middle), each cut in two fine
    clusters and united by a coarse one."""
    H, W = 60, 80
    depth = np.full((H, W), 0.8)
    points = np.dstack([np.tile(np.arange(W) / 500.0, (H, 1)), np.tile(np.arange(H)[:, None] / 500.0, (1, W)),
                        depth])
    left, right = np.zeros((H, W), bool), np.zeros((H, W), bool)
    left[20:40, 20:39] = True
    right[20:40, 40:60] = True
    union = left | right
    union[20:40, 39] = True
    depth[union] = 0.76
    points[..., 2] = depth
    touching = points.copy()
    touching[left], touching[right] = points[left].mean(0), points[right].mean(0)
    running_on = points + 0.001
    masks, level_of, persistence = np.stack([left, right, union]), np.array([0, 0, 1]), np.array([1, 1, 1])
    seam = [FEATURES.index("seam_continuous"), FEATURES.index("seam_step")]
    for votes, continuous in ((touching, 0.0), (running_on, 1.0)):
        x = cluster_features(masks, level_of, persistence, np.where(union, 0.98, 0.02), depth, votes, points,
                             union, (0.01, 0.02))
        assert x[2, seam].tolist() == [continuous, 0.0]  # one surface: no depth step across the seam
        assert x[:2, seam].tolist() == [[1.0, 0.0], [1.0, 0.0]]  # a fine cluster holds no seam
    depth[right] = 0.75  # the right box 1 cm nearer: two surfaces
    x = cluster_features(masks, level_of, persistence, np.where(union, 0.98, 0.02), depth, touching, points, union,
                         (0.01, 0.02))
    assert x[2, seam].tolist() == [0.0, 1.0]


def test_the_fit_ranks_by_what_predicts_a_whole_object_and_is_deterministic():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, len(FEATURES)))
    iou = 1 / (1 + np.exp(-3 * x[:, FEATURES.index("fg_low")] + 2 * x[:, FEATURES.index("cut")]))
    model = fit_mask_quality(x, iou, threshold=0.5)
    assert model.coef[FEATURES.index("fg_low")] > 1 and model.coef[FEATURES.index("cut")] < -0.5
    p = model(x)
    y = iou >= 0.5
    assert p[y].mean() > 0.7 > 0.3 > p[~y].mean()
    scores = model.scores(x, iou)
    assert scores["log_score"] < np.log(2) and scores["spearman"] > 0.8
    assert fit_mask_quality(x, iou, threshold=0.5) == model
    with pytest.raises(ConfigError):
        fit_mask_quality(x[:5], iou[:5])


def _tiny_weights(tmp_path):
    return save_weights(tmp_path / "tiny.safetensors", SegNet(NetConfig(widths=(8, 16), groups=4),
                                                               jax.random.key(0)),
                        NetConfig(widths=(8, 16), groups=4), dtype=np.float32)


def test_quality_file_checks(tmp_path):
    shipped = MaskQuality.load(default_quality_path(), weights_checksum())
    assert shipped.fit["weights_sha256"] == weights_checksum() and shipped.fit["iou"] == 0.7
    with pytest.raises(CheckpointError, match="missing.json"):
        MaskQuality.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="bad.json"):
        MaskQuality.load(tmp_path / "bad.json")
    content = json.loads(default_quality_path().read_text())
    (tmp_path / "short.json").write_text(json.dumps(content | {"features": ["level"]}))
    with pytest.raises(CheckpointError, match="features"):
        MaskQuality.load(tmp_path / "short.json")
    (tmp_path / "nan.json").write_text(json.dumps(content | {"scale": [0.0] * len(FEATURES)}))
    with pytest.raises(CheckpointError, match="malformed"):
        MaskQuality.load(tmp_path / "nan.json")
    tiny = _tiny_weights(tmp_path)
    with pytest.raises(CheckpointError, match="fitted for the weights"):
        NetSegmenter(NetSegmenterConfig(weights=str(tiny), quality=str(default_quality_path())))
    # other weights with the default: the fit is for the shipped weights, so clusters are scored without one
    assert NetSegmenter(NetSegmenterConfig(weights=str(tiny))).quality is None
    assert NetSegmenter().quality == shipped


def test_mask_quality_flag_scores_a_checkpoint_by_its_own_fit(tmp_path):
    from eos_pomdp.perception.learned import make_perception

    tiny = _tiny_weights(tmp_path)
    seg, topdown = make_perception("net", "net", checkpoint=str(tiny))
    assert seg.quality is None and topdown.segmenter is seg  # other weights: no fit unless one is named
    seg, _ = make_perception("net", "net", mask_quality=str(default_quality_path()))
    assert seg.quality == MaskQuality.load(default_quality_path(), weights_checksum())
    with pytest.raises(CheckpointError, match="fitted for the weights"):  # the shipped fit is not tiny's
        make_perception("net", "net", checkpoint=str(tiny), mask_quality=str(default_quality_path()))
    with pytest.raises(ConfigError, match="--mask-quality"):
        make_perception("embedded", "embedded", mask_quality=str(default_quality_path()))


def test_fit_mask_quality_writes_a_file_the_segmenter_reads(tmp_path, capsys):
    from eos_pomdp.bench.sim_dataset import write_sim_dataset

    data = tmp_path / "data"
    write_sim_dataset(data, 6, 1_600_000, width=160, height=120, progress=False)
    out = tmp_path / "q.json"
    assert main(["fit", "mask-quality", "--data", str(data), "--out", str(out), "--quiet"]) == 0
    content = json.loads(out.read_text())
    assert content["fit"]["data"] == [{"name": "data", "seeds": [1_600_000, 1_600_005]}]
    seg = NetSegmenter(NetSegmenterConfig(quality=str(out)))
    from eos_pomdp.eval.datasets import open_dataset
    from eos_pomdp.perception.table import fit_table

    frame = open_dataset(data)[0]
    seg.set_image(frame.rgb, frame.depth, frame.K, table=fit_table(frame.depth, frame.K))
    masks, scores = seg.generate()
    assert len(masks) and np.all((scores > 0) & (scores < 1)) and np.all(np.diff(scores) <= 0)
    assert set(np.round(scores, 9)) <= set(np.round(seg.quality(seg.cluster_features()), 9))
    assert main(["fit", "mask-quality", "--runs", str(out), "--out", str(tmp_path / "x.json")]) != 0
    assert not (tmp_path / "x.json").exists()
    # with short votes every image is read twice: more clusters, and the stress is recorded in the fit
    stressed = tmp_path / "q_short.json"
    assert main(["fit", "mask-quality", "--data", str(data), "--out", str(stressed), "--short-votes", "0.85", "0.05",
                 "--quiet"]) == 0
    twice = json.loads(stressed.read_text())
    assert twice["fit"]["short_votes"] == [0.85, 0.05] and "short_votes" not in content["fit"]
    assert twice["fit"]["clusters"] > content["fit"]["clusters"]
    assert main(["fit", "mask-quality", "--data", str(data), "--out", str(tmp_path / "y.json"), "--short-votes", "2",
                 "0.05", "--quiet"]) != 0
    assert not (tmp_path / "y.json").exists()


def test_clusters_scored_below_the_floor_are_not_offered(tmp_path):
    from eos_pomdp.bench.sim_dataset import write_sim_dataset
    from eos_pomdp.eval.datasets import open_dataset
    from eos_pomdp.perception.table import fit_table

    write_sim_dataset(tmp_path, 1, 1_600_001, width=160, height=120, progress=False)  # a scene of seven clusters
    frame = open_dataset(tmp_path)[0]
    table = fit_table(frame.depth, frame.K)

    def offered(**config):
        seg = NetSegmenter(NetSegmenterConfig(**config))
        seg.set_image(frame.rgb, frame.depth, frame.K, table=table)
        return seg, *seg.generate()

    seg, masks, scores = offered(min_quality=None)
    assert len(scores) >= 2 and scores.min() < scores.max()
    floor = float((scores.min() + scores.max()) / 2)
    seg_f, masks_f, scores_f = offered(min_quality=floor)
    assert np.array_equal(scores_f, scores[scores >= floor]) and np.array_equal(masks_f, masks[scores >= floor])
    dropped = masks[int(np.argmin(scores))]
    v, u = np.argwhere(dropped)[len(np.argwhere(dropped)) // 2]
    answers, answer_scores = seg_f.predict_point((u, v))
    assert np.all(answer_scores >= floor) and not any(np.array_equal(a, dropped) for a in answers)
    assert any(np.array_equal(a, dropped) for a in seg.predict_point((u, v))[0])
    # without a fitted model the scores are another scale, and the floor is not applied
    assert len(offered(quality=None, min_quality=0.99)[1]) == len(offered(quality=None, min_quality=None)[1])
    with pytest.raises(ConfigError):
        NetSegmenterConfig(min_quality=1.5)
