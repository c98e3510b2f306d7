"""The segmentation network: training data, a tiny CPU training run with resume, the weight file's checks, mean
shift, and the backend's interface."""

import dataclasses

import equinox as eqx
import jax
import numpy as np
import pytest

from eos_pomdp.bench.sim_dataset import write_training_data
from eos_pomdp.errors import CheckpointError, ConfigError, InputError
from eos_pomdp.perception.net.cluster import cluster_labels, join_continuous, mean_shift
from eos_pomdp.perception.net.model import NetConfig, SegNet
from eos_pomdp.perception.net.train import TrainConfig, ShardPool, centre_targets, loss_fn, seam_pixels, train
from eos_pomdp.perception.net.weights import default_weights_path, load_weights, save_weights
from eos_pomdp.sim.randomize import TrainingDataConfig, training_views

TINY = NetConfig(widths=(8, 16), groups=4)
SMALL_VIEWS = TrainingDataConfig(views=2, width=96, height=72)


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    out = tmp_path_factory.mktemp("shards")
    summary = write_training_data(out, 2, 1_000_000, scenes_per_shard=1, config=SMALL_VIEWS, progress=False)
    assert summary["images_written"] == 4
    return out


def test_training_views_are_seeded_and_labelled():
    a, b = training_views(1_000_007, SMALL_VIEWS), training_views(1_000_007, SMALL_VIEWS)
    assert len(a) == 2
    for va, vb in zip(a, b):
        assert np.array_equal(va.rgb, vb.rgb) and np.array_equal(va.depth, vb.depth)
        assert va.rgb.shape == (72, 96, 3) and va.label.dtype == np.uint8 and va.label.max() >= 1
        # the plane is the table: background pixels with depth lie near it, object pixels above it
        v, u = np.mgrid[0:72, 0:96]
        K = va.K
        p = np.stack([(u - K.cx) / K.fx * va.depth, (v - K.cy) / K.fy * va.depth, va.depth], -1)
        h = p @ va.plane[:3] + va.plane[3]
        assert np.median(h[(va.label > 0) & (va.depth > 0)]) > 0.005


def test_training_views_draw_correlated_depth_noise_apart_from_the_rest():
    """The correlated share of the depth noise is drawn per view from a generator of its own: the colour and the
    labels are the same whatever its range, the depth is not."""
    white = dataclasses.replace(SMALL_VIEWS, correlated_fraction=(0.0, 0.0))
    for a, b in zip(training_views(1_000_007, SMALL_VIEWS), training_views(1_000_007, white)):
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.label, b.label)
        assert not np.array_equal(a.depth, b.depth)
    with pytest.raises(ConfigError, match="correlated_fraction"):
        TrainingDataConfig(correlated_fraction=(0.5, 0.2))


def test_training_views_have_surroundings_that_are_background():
    """The training scenes' tables vary in size and shape, and furniture stands beyond them: rendered (depth
    readings off the table) but never labelled as an object."""
    from eos_pomdp.sim.generate import generate_scene
    from eos_pomdp.sim.model import SceneModel
    from eos_pomdp.sim.randomize import TRAINING_SCENES, _surroundings

    config = dataclasses.replace(SMALL_VIEWS, backdrop=(3, 3), p_wall=1.0, p_round=1.0)
    spec = generate_scene(1_000_011, TRAINING_SCENES)
    table, backdrop = _surroundings(np.random.default_rng(0), spec.table, config)
    assert table.round and table.half_size[0] == table.half_size[1] and len(backdrop) == 4
    for box in backdrop[:3]:  # clear of the table's footprint
        assert np.hypot(*box.pos[:2]) > table.half_size[0] + np.hypot(*box.half_size[:2])
    sm = SceneModel(dataclasses.replace(spec, table=table, backdrop=backdrop))
    names = [sm.model.geom(i).name for i in range(sm.model.ngeom)]
    assert [n for n in names if n.startswith("backdrop")] == [f"backdrop{i}" for i in range(4)]
    assert all(sm.geom_label[i] == 0 for i, n in enumerate(names) if n.startswith("backdrop"))
    views = training_views(1_000_011, config)
    assert all(v.label.max() >= 1 for v in views)
    with pytest.raises(ConfigError, match="table_half"):
        TrainingDataConfig(table_half=((0.1, 0.3), (0.3, 0.4)))


def test_a_plain_share_of_training_scenes_is_the_benchmarks_tabletop():
    """With ``p_plain``, a share of the scenes is drawn at the benchmark's sizes on its table with nothing beyond;
    the choice has a generator of its own, so every other scene is the one drawn without it."""
    from eos_pomdp.sim.randomize import training_scene
    from eos_pomdp.sim.spec import TableSpec

    mixed = dataclasses.replace(SMALL_VIEWS, p_plain=0.5, backdrop=(2, 2))
    varied = dataclasses.replace(SMALL_VIEWS, backdrop=(2, 2))
    plain = 0
    for seed in range(1_000_100, 1_000_140):
        a, b = training_scene(seed, mixed), training_scene(seed, varied)
        if a.backdrop:
            assert a == b
        else:
            plain += 1
            assert a.table.half_size == TableSpec().half_size and not a.table.round and a != b
    assert 10 <= plain <= 30
    assert not training_scene(1_000_100, dataclasses.replace(SMALL_VIEWS, p_plain=1.0)).backdrop
    with pytest.raises(ConfigError, match="p_plain"):
        TrainingDataConfig(p_plain=1.5)


def test_a_benchmark_share_of_training_scenes_is_seen_as_the_benchmark_sees_it_and_pushed():
    """With ``p_benchmark``, a share of the scenes is the benchmark's scene of that seed, observed as ``bench
    embodied`` observes it (the same first frame) and then after each random push, with objects that move and keep
    their labels; the choice has a generator of its own, so every other scene is the one drawn without it."""
    from eos_pomdp.sim.config import CameraConfig
    from eos_pomdp.sim.pushed import pushed_views

    config = dataclasses.replace(SMALL_VIEWS, p_benchmark=0.5, benchmark_pushes=2)
    drawn = {seed: training_views(seed, config) for seed in range(1_000_200, 1_000_212)}
    benchmark = [s for s, v in drawn.items() if len(v) == 3]
    assert 2 <= len(benchmark) <= 10 and all(len(v) in (1, 2, 3) for v in drawn.values())
    for seed, views in drawn.items():
        if seed not in benchmark:
            assert all(np.array_equal(a.rgb, b.rgb) for a, b in zip(views, training_views(seed, SMALL_VIEWS)))
    seed = benchmark[0]
    first = pushed_views(seed, 0, CameraConfig(width=96, height=72))[0]
    views = drawn[seed]
    assert np.array_equal(views[0].rgb, first.rgb) and np.array_equal(views[0].label, first.label)
    assert set(np.unique(views[-1].label)) <= set(np.unique(views[0].label))
    moved = [np.mean(v.label != views[0].label) for v in views[1:]]
    assert max(moved) > 0  # a push moved something
    with pytest.raises(ConfigError, match="p_benchmark"):
        TrainingDataConfig(p_benchmark=-0.1)


def test_contact_shadows_darken_only_the_seams_of_touching_objects():
    """Two boxes flush (same depth across their seam) and a third seen in front of the table far behind it: only the
    pixels at the flush seam darken; the occlusion edge and the rest keep their colour; p = 0 changes nothing."""
    from eos_pomdp.sim.randomize import _contact_shadows

    label = np.zeros((40, 60), np.uint8)
    label[10:30, 10:30], label[10:30, 30:50] = 1, 2
    label[32:38, 10:20] = 3
    depth = np.full(label.shape, 0.9, np.float32)
    depth[label > 0] = 0.6
    depth[label == 3] = 0.5  # in front of box 1's side: 10 cm apart, not touching
    depth[30:32, 10:20] = 0.5
    label[30:32, 10:20] = 3
    rgb = np.full((*label.shape, 3), 200, np.uint8)
    rng = np.random.default_rng(0)
    out = _contact_shadows(rgb, depth, label, rng, p=1.0)
    dark = out[..., 0] < 200
    assert dark[10:30, 28:32].any() and dark[10:30, 29:31].all()  # the seam, both sides
    assert not dark[:, :27].any() and not dark[:, 33:].any()  # nothing else, the occlusion edge included
    assert np.array_equal(_contact_shadows(rgb, depth, label, rng, p=0.0), rgb)
    with pytest.raises(ConfigError, match="p_contact_shadow"):
        TrainingDataConfig(p_contact_shadow=2.0)


def test_a_one_colour_flush_pair_looks_alike_in_every_training_view():
    """With ``flush_same_look`` (the training scenes) the two boxes of a one-colour flush pair keep one look through
    the colour jitter and the texture draws: their median colours lie close (what differs is light and the faces
    each shows); without it they lie far apart."""
    from eos_pomdp.sim.randomize import TRAINING_SCENES

    pairs = dataclasses.replace(TRAINING_SCENES, p_clutter=0.0, sparse_groups=(1, 1), group_weights=(0, 1, 0, 0),
                                p_flush_same_colour=1.0)
    gap = {}
    for same in (True, False):
        config = dataclasses.replace(SMALL_VIEWS, views=4, width=192, height=144, p_contact_shadow=0.0,
                                     scene=dataclasses.replace(pairs, flush_same_look=same))
        diffs = []
        for view in training_views(1_000_021, config):
            a, b = (np.median(view.rgb[view.label == k].astype(float), axis=0) for k in (1, 2))
            diffs.append(np.abs(a - b).max())
        gap[same] = np.mean(diffs)
    assert gap[True] < 0.3 * gap[False], gap


def test_interrupted_shard_writing_continues(shards, tmp_path):
    again = write_training_data(shards, 2, 1_000_000, scenes_per_shard=1, config=SMALL_VIEWS, progress=False)
    assert again["shards_written"] == 0  # every shard is there already
    assert len(ShardPool(shards)) == 4


def test_centre_targets_point_at_the_centroid():
    depth = np.full((4, 6), 1.0, np.float32)
    label = np.zeros((4, 6), np.uint8)
    label[1:3, 1:3] = 1
    K = np.array([10.0, 10.0, 2.5, 1.5], np.float32)
    offset, weight = centre_targets(depth, label, K)
    offset, weight = np.asarray(offset), np.asarray(weight)
    v, u = np.mgrid[0:4, 0:6]
    xyz = np.stack([(u - 2.5) / 10, (v - 1.5) / 10, np.ones((4, 6))], -1)
    target = xyz[1:3, 1:3].reshape(-1, 3).mean(0)
    assert np.allclose((xyz + offset)[label == 1], target, atol=1e-6)
    assert np.allclose(weight[label == 1], 0.25) and np.all(weight[label == 0] == 0)


def test_seam_weight_raises_only_the_pixels_beside_another_object():
    depth = np.full((6, 8), 1.0, np.float32)
    label = np.zeros((6, 8), np.uint8)
    label[1:5, 0:4], label[1:5, 4:8] = 1, 2  # two touching objects, their seam between columns 3 and 4
    K = np.array([10.0, 10.0, 3.5, 2.5], np.float32)
    seam = np.asarray(seam_pixels(label, 1))
    assert seam[1:5, 3:5].all() and not seam[1:5, [1, 2, 5, 6]].any()
    assert not seam[label == 0].any()  # rows 1 and 4 border the background, which is no seam
    _, plain = centre_targets(depth, label, K)
    _, weighted = centre_targets(depth, label, K, seam_weight=3.0, seam_px=1)
    plain, weighted = np.asarray(plain), np.asarray(weighted)
    assert np.allclose(weighted[seam], 4.0 * plain[seam]) and np.allclose(weighted[~seam], plain[~seam])


def test_tiny_training_run_learns_and_resumes_exactly(shards, tmp_path):
    config = TrainConfig(steps=12, batch=2, lr=5e-3, warmup=2, log_every=4, checkpoint_every=4, seed=3)
    pool = ShardPool(shards)
    batch = {k: jax.numpy.asarray(v) for k, v in pool.sample(np.random.default_rng(0), 4).items()}
    loss = eqx.filter_jit(lambda m: loss_fn(m, batch, jax.random.key(9), config, TINY)[0])
    before = float(loss(SegNet(TINY, jax.random.key(3))))

    straight = train(shards, tmp_path / "a", config, TINY, progress=False)
    model, _, record = load_weights(tmp_path / "a" / "segnet.safetensors")
    after = float(loss(model))
    assert straight["steps"] == 12 and record["steps"] == 12 and after < before

    snapshots = dataclasses.replace(config, snapshot_every=4)
    interrupted = train(shards, tmp_path / "b", snapshots, TINY, stop_after=5, progress=False)
    assert interrupted["steps"] == 5
    resumed = train(shards, tmp_path / "b", snapshots, TINY, progress=False)
    assert resumed["resumed_from"] == 5 and resumed["steps"] == 12
    assert resumed["loss"] == pytest.approx(straight["loss"], rel=1e-5)
    # snapshots at steps 4, 8 and 12 across the resume; the last one is the final weights
    assert sorted(p.name for p in (tmp_path / "b").glob("segnet_step*")) == [
        f"segnet_step{n:06d}.safetensors" for n in (4, 8, 12)]
    last, _, record = load_weights(tmp_path / "b" / "segnet_step000012.safetensors")
    assert record["steps"] == 12 and float(loss(last)) == pytest.approx(after, rel=1e-5)
    with pytest.raises(ConfigError, match="snapshot_every"):
        TrainConfig(snapshot_every=-1)


def test_fine_tuning_starts_from_the_given_weights(shards, tmp_path):
    config = TrainConfig(steps=1, batch=2, lr=1e-9, warmup=0, seed=4)
    base = train(shards, tmp_path / "base", TrainConfig(steps=6, batch=2, lr=5e-3, warmup=1, seed=3), TINY,
                 progress=False)
    tuned = train(shards, tmp_path / "tuned", config, TINY, init=tmp_path / "base" / "segnet.safetensors",
                  progress=False)
    fresh = train(shards, tmp_path / "fresh", config, TINY, progress=False)
    assert tuned["resumed_from"] == 0 and tuned["loss"] < fresh["loss"]
    assert tuned["loss"] == pytest.approx(base["loss"], rel=0.5)
    _, _, record = load_weights(tmp_path / "tuned" / "segnet.safetensors")
    assert record["init"] == "segnet.safetensors"
    with pytest.raises(ConfigError, match="architecture"):
        train(shards, tmp_path / "other", config, NetConfig(widths=(8, 8), groups=4),
              init=tmp_path / "base" / "segnet.safetensors", progress=False)


def test_weights_round_trip_and_typed_errors(tmp_path):
    model = SegNet(TINY, jax.random.key(0))
    path = save_weights(tmp_path / "w.safetensors", model, TINY, {"note": "test"}, dtype=np.float32)
    loaded, config, record = load_weights(path)
    x = jax.random.normal(jax.random.key(1), (8, 16, 16))
    assert config == TINY and record == {"note": "test"}
    assert np.allclose(model(x), loaded(x))

    with pytest.raises(CheckpointError, match="not found"):
        load_weights(tmp_path / "missing.safetensors")
    data = path.read_bytes()
    (tmp_path / "cut.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="cut.safetensors"):
        load_weights(tmp_path / "cut.safetensors")
    flipped = bytearray(data)
    flipped[-3] ^= 0xFF  # a byte of the last tensor
    (tmp_path / "flip.safetensors").write_bytes(bytes(flipped))
    with pytest.raises(CheckpointError, match="checksum"):
        load_weights(tmp_path / "flip.safetensors")
    other = save_weights(tmp_path / "o.safetensors", SegNet(NetConfig(widths=(8, 8), groups=4), jax.random.key(0)),
                         TINY)  # tensors of one architecture under the name of another
    with pytest.raises(CheckpointError, match="shape|architecture"):
        load_weights(other)


def test_blended_weights_lie_between_their_ends(tmp_path):
    from eos_pomdp.perception.net.weights import blend_weights, weights_checksum

    a = save_weights(tmp_path / "a.safetensors", SegNet(TINY, jax.random.key(0)), TINY, {"note": "a"})
    b = save_weights(tmp_path / "b.safetensors", SegNet(TINY, jax.random.key(1)), TINY, {"note": "b"})
    leaves = {}
    for alpha in (0.0, 0.5, 1.0):
        out = blend_weights(a, b, alpha, tmp_path / f"m{alpha}.safetensors")
        model, config, record = load_weights(out)
        leaves[alpha] = [np.asarray(x) for x in jax.tree_util.tree_leaves(eqx.filter(model, eqx.is_inexact_array))]
        assert config == TINY and record["blend"]["alpha"] == alpha
        assert record["blend"]["start"] == {"record": {"note": "a"}, "sha256": weights_checksum(a)}
    for x0, xm, x1 in zip(leaves[0.0], leaves[0.5], leaves[1.0]):
        assert np.allclose(xm, 0.5 * (x0 + x1), atol=2e-3)
    assert weights_checksum(tmp_path / "m1.0.safetensors") == weights_checksum(b)
    with pytest.raises(ConfigError, match="alpha"):
        blend_weights(a, b, 1.5, tmp_path / "bad.safetensors")
    other = save_weights(tmp_path / "o.safetensors", SegNet(NetConfig(widths=(8, 8), groups=4), jax.random.key(0)),
                         NetConfig(widths=(8, 8), groups=4))
    with pytest.raises(CheckpointError, match="architecture"):
        blend_weights(a, other, 0.5, tmp_path / "bad.safetensors")
    assert not (tmp_path / "bad.safetensors").exists()


def _trained_records(record: dict) -> list[dict]:
    """The training records at the leaves of a weights file's lineage (a blend's two ends, each maybe a blend)."""
    if "blend" not in record:
        return [record]
    return [r for end in ("start", "end") for r in _trained_records(record["blend"][end]["record"])]


def test_shipped_weights_load():
    model, config, record = load_weights(default_weights_path())
    trained = _trained_records(record)
    assert trained and all(r["steps"] > 0 and r["images"] >= 10_000 for r in trained)
    out = model(np.zeros((8, 48, 64), np.float32))
    assert out.shape == (4, 48, 64) and np.isfinite(np.asarray(out)).all()


def test_mean_shift_finds_separated_objects_deterministically():
    rng = np.random.default_rng(0)
    a = rng.normal([0, 0, 1.0], 0.003, (400, 3))
    b = rng.normal([0.06, 0, 1.0], 0.003, (300, 3))
    votes = np.concatenate([a, b])
    modes, assign = mean_shift(votes, 0.01)
    assert len(modes) == 2 and np.allclose(sorted(modes[:, 0]), [0, 0.06], atol=0.003)
    assert len(set(assign[:400])) == 1 and len(set(assign[400:])) == 1
    coarse, _ = mean_shift(votes, 0.08)
    assert len(coarse) == 1  # a bandwidth wider than the gap joins them
    again = cluster_labels(votes, np.arange(700), (10, 70), 0.01, min_px=10)
    assert np.array_equal(again, cluster_labels(votes, np.arange(700), (10, 70), 0.01, min_px=10))
    assert set(np.unique(again)) == {1, 2}


def test_join_continuous_joins_a_drifting_vote_field_and_keeps_a_jump():
    """Votes that drift smoothly across a border (an object whose offsets fell short, cut by mean shift) join; votes
    that jump at the border (two objects that touch) stay apart, and so does a border shorter than ``min_border``."""
    H, W = 20, 60
    x = np.arange(W) * 0.001  # 1 mm a pixel
    votes = np.zeros((H, W, 3))
    votes[..., 0] = x[None, :]
    labels = np.zeros((H, W), int)
    labels[:, :20], labels[:, 20:40], labels[:, 40:] = 1, 2, 3
    votes[:, 40:, 0] += 0.05  # the third cluster's votes jump 5 cm at its border
    joined = join_continuous(labels, votes, distance=0.005, share=0.5)
    assert len(np.unique(joined[:, :40])) == 1 and joined[0, 0] == 1  # the larger cluster first
    assert set(np.unique(joined[:, 40:])) == {2} and (joined > 0).all()
    short = labels.copy()
    short[:17, 18:22] = 0  # a border of 3 pixel pairs between clusters 1 and 2
    assert len(np.unique(join_continuous(short, votes, 0.005, 0.5, min_border=5)[short > 0])) == 3
    assert np.array_equal(join_continuous(np.zeros((H, W), int), votes, 0.005, 0.5), np.zeros((H, W), int))
    from eos_pomdp.perception.net import NetSegmenterConfig

    assert NetSegmenterConfig().join_distances == (0.0025, 0.005, 0.005)  # the finest keeps a flush pair's seam
    for bad in (dict(join_fine=0.01), dict(join_fine=0.0), dict(join_share=0.0)):
        with pytest.raises(ConfigError, match="join"):
            NetSegmenterConfig(**bad)
    assert NetSegmenterConfig(join_distance=None, join_fine=0.01).join_distance is None  # no joining at all


def test_the_network_sees_a_small_frame_at_its_training_side():
    """A frame smaller than ``max_side`` is brought up to it (the network was trained at that side; at half of it
    the tiny test set's 10 cm box came apart): linear colour, nearest depth (no depth invented), intrinsics scaled;
    UncOS's own working frame is never enlarged."""
    from eos_pomdp.perception.masks import resize_rgbd

    view = training_views(1_000_003, TrainingDataConfig(views=1, width=160, height=120))[0]
    rgb, depth, K = resize_rgbd(view.rgb, view.depth, view.K, 320, upsample=True)
    assert rgb.shape == (240, 320, 3) and depth.shape == (240, 320) and (K.width, K.height) == (320, 240)
    assert K.fx == pytest.approx(2 * view.K.fx, rel=0.01) and set(np.unique(depth)) <= set(np.unique(view.depth))
    same = resize_rgbd(view.rgb, view.depth, view.K, 320)
    assert same[0] is view.rgb and same[2] == view.K


def test_backend_interface(tmp_path):
    from eos_pomdp.perception.net import NetSegmenter, NetSegmenterConfig

    with pytest.raises(ConfigError):
        NetSegmenterConfig(bandwidths=(0.04, 0.01))
    view = training_views(1_000_003, TrainingDataConfig(views=1, width=160, height=120))[0]
    seg = NetSegmenter(NetSegmenterConfig(max_side=160))
    from eos_pomdp.perception.table import fit_table
    seg.set_image(view.rgb, view.depth, view.K, table=fit_table(view.depth, view.K))
    masks, scores = seg.generate()
    assert masks.shape[1:] == (120, 160) and len(masks) == len(scores) and np.all(np.diff(scores) <= 0)
    y, x = np.argwhere(masks[0])[0]
    nested, s = seg.predict_point((x, y))
    assert len(nested) >= 1 and all(m[y, x] for m in nested)
    assert np.all(np.diff(nested.reshape(len(nested), -1).sum(1)) >= 0)  # smallest first
    assert seg.label_image().shape == (120, 160)
    alone = seg.single_shot(view.rgb, view.depth, view.K, table=seg.table)  # the middle bandwidth, computed alone
    assert alone.max() >= 1 and np.array_equal(alone, seg.label_image())
    assert np.array_equal(seg.generate()[0], masks)  # the image that prompts answer on is kept
    detector = seg.paired_detector()
    td, td_scores = detector.detect(view.rgb, view.depth, view.K, table=seg.table)
    assert td.shape[1:] == (120, 160) and (td.sum(0) <= 1).all()  # disjoint


def test_short_votes_shorten_the_offsets_and_are_checked():
    """The stress test of ``short_votes`` scales the offsets and caps their length; its numbers are checked, and only
    the network takes it."""
    from eos_pomdp.perception.base import backend_label
    from eos_pomdp.perception.learned import make_perception
    from eos_pomdp.perception.net import NetSegmenter, NetSegmenterConfig
    from eos_pomdp.perception.table import fit_table

    for bad in ((0.0, 0.03), (0.7, -1.0), (0.7,), (1.5, 0.03), ("0.7", 0.03), 0.7, (float("nan"), 0.03)):
        with pytest.raises(ConfigError):
            NetSegmenterConfig(short_votes=bad)
    with pytest.raises(ConfigError, match="--short-votes"):
        make_perception("embedded", "embedded", short_votes=(0.7, 0.035))
    view = training_views(1_000_003, TrainingDataConfig(views=1, width=160, height=120))[0]
    table = fit_table(view.depth, view.K)
    plain = NetSegmenter(NetSegmenterConfig(max_side=160))
    plain.set_image(view.rgb, view.depth, view.K, table=table)
    seg, _ = make_perception("net", "net", short_votes=(0.5, 0.01))
    assert seg.config.short_votes == (0.5, 0.01) and "short_votes=0.5,0.01" in backend_label(seg)
    seg = NetSegmenter(dataclasses.replace(seg.config, max_side=160))
    seg.set_image(view.rgb, view.depth, view.K, table=table)
    full, short = (np.linalg.norm(s._state["offset"], axis=-1) for s in (plain, seg))
    assert short.max() <= 0.01 + 1e-6 and full.max() > 0.01
    small = full < 0.01
    assert np.allclose(short[small], np.minimum(0.5 * full[small], 0.01), atol=1e-6)


def test_weights_of_a_diverged_run_and_a_corrupt_shard_are_refused(tmp_path):
    model = SegNet(TINY, jax.random.key(0))
    diverged = jax.tree_util.tree_map(lambda x: x * np.nan if eqx.is_inexact_array(x) else x, model)
    path = save_weights(tmp_path / "nan.safetensors", diverged, TINY, dtype=np.float32)
    with pytest.raises(CheckpointError, match="NaN"):
        load_weights(path)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "shard_00000000.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="shard_00000000.npz"):
        ShardPool(tmp_path / "data")
