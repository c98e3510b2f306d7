"""Building beliefs from a segmentation of a synthetic RGB-D scene, capacities, persistence and the update hooks."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from belief_helpers import SMALL, box, random_belief

import eos_pomdp.belief as B
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import CapacityError, InputError
from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses
from eos_pomdp.perception.table import fit_table

SHAPE = (120, 160)
TABLE_DEPTH = 0.8
HEIGHT = 0.04


@pytest.fixture(scope="module")
def scene():
    """A camera looking straight at a table 0.8 m away, with 4 cm tall boxes; and a segmentation with one
    confident box (A), a region over two flush boxes (B|C as one object or two) and a region whose two hypotheses
    share one object (D) and differ in the other (E vs E2)."""
    K = Intrinsics(140.0, 140.0, 79.5, 59.5, SHAPE[1], SHAPE[0])
    A, BC, Bm, Cm = box(SHAPE, 10, 30, 10, 40), box(SHAPE, 50, 80, 20, 80), box(SHAPE, 50, 80, 20, 50), box(SHAPE, 50, 80, 50, 80)
    D, E, E2 = box(SHAPE, 20, 40, 100, 120), box(SHAPE, 20, 40, 120, 140), box(SHAPE, 20, 45, 120, 145)
    depth = np.full(SHAPE, TABLE_DEPTH, np.float32)
    depth[A | BC | D | E2] = TABLE_DEPTH - HEIGHT
    depth[95:100, 0:5] = 0.0  # a few missing pixels
    rgb = np.full((*SHAPE, 3), 128, np.uint8)
    result = SegmentationHypotheses(
        confident=A[None],
        regions=(Region(BC | Bm | Cm, (Hypothesis(BC[None], 0.7), Hypothesis(np.stack([Bm, Cm]), 0.3))),
                 Region(D | E2, (Hypothesis(np.stack([D, E]), 0.5), Hypothesis(np.stack([D, E2]), 0.5)))),
        shape=SHAPE,
    )
    return result, rgb, depth, K


def test_from_segmentation_lifts_deduplicated_objects_to_the_table_frame(scene):
    result, rgb, depth, K = scene
    b = B.from_segmentation(result, rgb, depth, K, SMALL)
    assert b.num_objects == 7 and b.num_regions == 2  # A, BC, B, C, D, E, E2: D is shared
    assert np.asarray(b.confident).tolist()[:7] == [True] + [False] * 6
    assert b.region_hypotheses(0) == [[1], [2, 3]]
    assert b.region_hypotheses(1) == [[4, 5], [4, 6]]
    np.testing.assert_allclose(np.exp(np.asarray(b.log_weight[:2, :2])), [[0.7, 0.3], [0.5, 0.5]], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(b.masks[4]), result.regions[1].hypotheses[0].masks[0])
    np.testing.assert_array_equal(np.asarray(b.region_area[0]), result.regions[0].area)
    # Points: P per object, top faces 4 cm above the table (z up); the flat-camera table frame keeps x along u.
    assert np.asarray(b.point_valid[:7]).all() and not np.asarray(b.point_valid[7:]).any()
    pts = np.asarray(b.points)
    np.testing.assert_allclose(pts[:7, :, 2], HEIGHT, atol=2e-3)
    assert pts[2, :, 0].max() < pts[3, :, 0].min()  # B lies left of C
    np.testing.assert_allclose(np.asarray(b.wholeness[:7]), SMALL.p0)
    assert b.camera() == K
    T = b.camera_from_table
    cam = pts[0] @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(cam[:, 2], TABLE_DEPTH - HEIGHT, atol=2e-3)  # back in the camera frame
    # The same result with a given table, and deterministic subsampling.
    again = B.from_segmentation(result, rgb, depth, K, SMALL, table=fit_table(depth, K))
    np.testing.assert_array_equal(np.asarray(again.points), pts)
    # The belief is ready for the compiled operations.
    assert B.region_uncertainty(b).tolist()[:2] == [2, 2]
    assert B.most_likely_world(b).choice.tolist()[:2] == [0, 0]


def test_from_segmentation_uses_the_results_table(scene):
    result, rgb, depth, K = scene
    table = fit_table(depth, K)
    up = np.eye(4)
    up[2, 3] = 1.0  # a table frame 1 m lower: the lifted points must follow the result's table
    shifted = dataclasses.replace(table, table_from_camera=up @ table.table_from_camera)
    with_table = dataclasses.replace(result, table=shifted)
    b = B.from_segmentation(with_table, rgb, depth, K, SMALL)
    np.testing.assert_allclose(np.asarray(b.points[0, :, 2]), HEIGHT + 1.0, atol=2e-3)


def test_capacity_errors_name_the_capacity(scene):
    result, rgb, depth, K = scene
    cases = {"max_objects": 6, "max_regions": 1, "max_hypotheses": 1, "max_parts": 1}
    for field, value in cases.items():
        with pytest.raises(CapacityError, match=f"BeliefConfig.{field}={value}; raise {field}"):
            B.from_segmentation(result, rgb, depth, K, dataclasses.replace(SMALL, **{field: value}))


def test_bad_inputs_raise(scene, two_boxes):
    result, rgb, depth, K = scene
    with pytest.raises(InputError):
        B.from_segmentation(result, rgb[:60], depth[:60], K.scaled(160, 60), SMALL)
    with pytest.raises(InputError, match="weights"):
        B.make_belief(SMALL, points=[np.zeros((3, 3))], masks=np.zeros((1, 4, 4), bool), confident=[False],
                      hypotheses=[[[0]]], weights=[[0.0]], intrinsics=Intrinsics(4, 4, 2, 2, 4, 4))
    with pytest.raises(InputError):
        B.replace_object(two_boxes, 7, mask=np.zeros((24, 32), bool))  # not a valid object


def test_save_load_round_trip(tmp_path, two_boxes):
    b, _ = B.update_wholeness(two_boxes, jnp.linspace(0, 1, 12), jnp.full(12, 0.02))
    b, _ = B.reweight(b, jnp.ones((4, 4)).at[0, 0].set(-1.0))
    b.save(tmp_path / "belief.npz")
    loaded = B.FactoredBelief.load(tmp_path / "belief.npz")
    assert loaded.config == b.config
    for name in (f.name for f in dataclasses.fields(b) if f.name != "config"):
        got, want = np.asarray(getattr(loaded, name)), np.asarray(getattr(b, name))
        assert got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert loaded.summary() == b.summary()
    size = B.most_likely_world.compiled._cache_size()
    B.most_likely_world(b), B.most_likely_world(loaded)
    assert B.most_likely_world.compiled._cache_size() <= size + 1  # a loaded belief shares the compilation
    with np.load(tmp_path / "belief.npz") as z:  # a belief saved before ``perceived`` existed
        np.savez(tmp_path / "older.npz", **{k: z[k] for k in z.files if k != "perceived"})
    older = B.FactoredBelief.load(tmp_path / "older.npz")
    assert np.isnan(np.asarray(older.perceived)).all() and older.summary() == b.summary()


def test_summary_reads(two_boxes):
    text = two_boxes.summary()
    assert "4/12 objects (1 confident), 1/4 regions" in text
    one_more = 0.5 - two_boxes.config.lam  # S = mean wholeness − λ per object beyond the coarsest reading
    assert "h0: S=+0.500 w=0.400 |h|=1" in text and f"h1: S={one_more:+.3f} w=0.600 |h|=2" in text


def test_split_by_motion_hooks(two_boxes):
    """The embodied loop's hooks: refresh a tracked object, add the parts of a split, add the hypothesis."""
    moved = np.roll(np.asarray(two_boxes.masks[1]), 3, axis=1)
    b = B.replace_object(two_boxes, 1, mask=moved, points=np.ones((16, 3), np.float32))
    np.testing.assert_array_equal(np.asarray(b.masks[1]), moved)
    assert np.asarray(b.points[1]).tolist() == [[1.0] * 3] * 16 and np.asarray(b.masks[0]).any()
    top, bottom = box((24, 32), 10, 15, 3, 13), box((24, 32), 15, 20, 3, 13)
    b, idx = B.add_objects(b, [np.zeros((40, 3)), np.ones((5, 3))], np.stack([top, bottom]))
    assert idx.tolist() == [4, 5]
    assert np.asarray(b.point_valid[5]).sum() == 5 and float(b.wholeness[5]) == SMALL.p0
    b = B.add_hypothesis(b, 0, idx, weight=0.2)
    assert b.region_hypotheses(0) == [[1], [2, 3], [4, 5]]
    np.testing.assert_allclose(np.exp(np.asarray(b.log_weight[0, :3])), [0.32, 0.48, 0.2], rtol=1e-5)
    size = B.hypothesis_scores.compiled._cache_size()
    assert np.isfinite(np.asarray(B.hypothesis_scores(b))[0, 2])
    assert B.hypothesis_scores.compiled._cache_size() <= size + 1
    # A confident object that splits opens a new region and stops being confident.
    b, halves = B.add_objects(b, [np.zeros((4, 3))] * 2, np.stack([box((24, 32), 0, 5, 0, 2), box((24, 32), 0, 5, 2, 5)]))
    b, r = B.add_region(b, [[0], halves.tolist()], [0.5, 0.5])
    assert r == 1 and not bool(b.confident[0]) and b.region_hypotheses(1) == [[0], [6, 7]]
    np.testing.assert_array_equal(np.asarray(b.region_area[1]), np.asarray(b.masks[0]))
    # Capacities hold.
    full = b
    for _ in range(SMALL.max_hypotheses - 3):
        full = B.add_hypothesis(full, 0, [2], 0.1)
    with pytest.raises(CapacityError, match="region 0 holds 4 hypotheses, all the slots of its bucket"):
        B.add_hypothesis(full, 0, [2], 0.1)
    with pytest.raises(CapacityError, match="max_objects"):
        B.add_objects(b, [np.zeros((2, 3))] * 5, np.zeros((5, 24, 32), bool))
    with pytest.raises(CapacityError, match="max_parts"):
        B.add_hypothesis(b, 0, [1, 2, 3, 4], 0.1)


def test_merge_hypotheses_adds_the_weights_and_resolves_a_region_of_one_reading(two_boxes):
    """Merging the halves' reading into the whole's (as if the two had come to say the same) leaves one reading:
    the region resolves, the whole becomes confident, the halves are freed."""
    b = B.merge_hypotheses(two_boxes, 0, keep=0, drop=1)
    assert b.num_regions == 0 and np.asarray(b.confident)[:4].tolist() == [True, True, False, False]
    assert np.asarray(b.object_valid)[:4].tolist() == [True, True, False, False]
    assert not np.asarray(b.region_area[0]).any() and np.isneginf(np.asarray(b.log_weight[0])).all()
    for region, keep, drop in ((0, 0, 0), (0, 0, 3), (2, 0, 1)):
        with pytest.raises(InputError):
            B.merge_hypotheses(two_boxes, region, keep, drop)


def test_remove_frees_a_region_and_a_confident_object(two_boxes):
    """What tracking lost leaves the belief: a region with every object only it held, a confident object; the
    freed slots take new objects."""
    b = B.remove(two_boxes, regions=[0])
    assert b.num_regions == 0 and np.asarray(b.object_valid).sum() == 1 and bool(b.object_valid[0])
    assert not np.asarray(b.masks)[1:4].any() and not np.asarray(b.point_valid)[1:4].any()
    assert np.isneginf(np.asarray(b.log_weight[0])).all() and not np.asarray(b.region_area[0]).any()
    assert np.isneginf(np.asarray(B.hypothesis_scores(b))[0]).all()
    b2, idx = B.add_objects(b, [np.zeros((4, 3))], np.asarray(two_boxes.masks[1:2]))
    assert idx.tolist() == [1]
    empty = B.remove(b, objects=[0])
    assert empty.num_objects == 0 and not bool(empty.confident[0])
    with pytest.raises(InputError, match="still members"):
        B.remove(two_boxes, objects=[2])  # region 0 still holds it
    with pytest.raises(InputError):
        B.remove(two_boxes, regions=[3])  # not a valid region


def test_hypothesis_slots_pair_every_valid_slot_with_its_objects():
    b = random_belief(1)
    for r in np.flatnonzero(np.asarray(b.region_valid)):
        slots = b.hypothesis_slots(int(r))
        assert [j for j, _ in slots] == np.flatnonzero(np.asarray(b.hyp_valid[r])).tolist()
        assert [objs for _, objs in slots] == b.region_hypotheses(int(r))
        members = np.asarray(b.members[r])
        assert all(objs == [int(o) for o in members[j] if o >= 0] and np.isfinite(float(b.log_weight[r, j]))
                   for j, objs in slots)
