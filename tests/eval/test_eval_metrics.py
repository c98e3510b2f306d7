"""Segmentation metrics: hand-computed cases, properties, empty conventions, input errors."""

import numpy as np
import pytest

from eos_pomdp.errors import InputError
from eos_pomdp.eval import SCORE_FIELDS, SegmentationMetrics, mean_metrics, segmentation_metrics

H, W = 120, 160


def two_boxes() -> np.ndarray:
    """GT: object 1 is a 40×40 box (1600 px), object 2 a 40×60 box (2400 px), apart on background."""
    gt = np.zeros((H, W), np.int32)
    gt[10:50, 10:50] = 1
    gt[60:100, 80:140] = 2
    return gt


def random_scene(rng, n_objects: int, shape=(H, W)) -> np.ndarray:
    """Non-overlapping rectangles on a grid of cells, ids 1..n."""
    h, w = shape
    label = np.zeros(shape, np.int32)
    cells = rng.permutation(16)[:n_objects]
    ch, cw = h // 4, w // 4
    for k, c in enumerate(cells, start=1):
        r, q = divmod(int(c), 4)
        y0, x0 = r * ch + rng.integers(1, ch // 4), q * cw + rng.integers(1, cw // 4)
        y1, x1 = (r + 1) * ch - rng.integers(1, ch // 4), (q + 1) * cw - rng.integers(1, cw // 4)
        label[y0:y1, x0:x1] = k
    return label


def scores(m: SegmentationMetrics) -> np.ndarray:
    return np.array([getattr(m, f) for f in SCORE_FIELDS])


def test_perfect_prediction_scores_one_with_any_ids():
    gt = two_boxes()
    pred = np.where(gt == 1, 7, np.where(gt == 2, 3, 0))  # same segments, other ids
    m = segmentation_metrics(pred, gt)
    np.testing.assert_allclose(scores(m), 1.0)
    assert (m.num_pred, m.num_gt, m.num_F75) == (2, 2, 2)


def test_split_object_hand_computed():
    gt = two_boxes()
    pred = gt.copy()
    pred[10:50, 30:50] = 3  # object 1 split into two 800-px halves: segments 1 (left) and 3 (right)
    m = segmentation_metrics(pred, gt)
    # Pairs: (1, g1) P=1, R=800/1600=0.5, F=2/3; (2, g2) P=R=F=1; (3, g1) P=1, R=0.5, F=2/3, but g1 is taken.
    # Assignment {1->g1, 2->g2} (or {3->g1, 2->g2}: same sums), segment 3 unmatched.
    # P_n = (1 + 1) / N_s=3 = 2/3: each half is pure, yet the unmatched half adds to N_s with no credit.
    # R_n = (0.5 + 1) / N_g=2 = 0.75: the matched half covers only half of its object.
    # F_n = (2/3 + 1) / max(3, 2) = 5/9.
    assert m.P_n == pytest.approx(2 / 3)
    assert m.R_n == pytest.approx(0.75)
    assert m.F_n == pytest.approx(5 / 9)
    # Overlap pools pixels: P = (800 + 2400) / 4000 (all predicted px) = 0.8; R = 3200 / 4000 (all GT px) = 0.8.
    assert (m.P, m.R, m.F) == pytest.approx((0.8, 0.8, 0.8))
    assert m.frac_F75 == pytest.approx(0.5) and m.num_F75 == 1  # only object 2 is matched with F > 0.75
    assert (m.num_pred, m.num_gt) == (3, 2)
    # The seam inside object 1 is a predicted boundary with no GT boundary nearby: boundary precision drops.
    assert m.boundary_P < 1.0 and m.boundary_R < 1.0


def test_partial_overlap_hand_computed():
    gt = np.zeros((H, W), np.int32)
    gt[0:10, 0:10] = 1  # 100 px
    pred = np.zeros_like(gt)
    pred[0:10, 5:15] = 4  # 100 px, 50 of them on the object
    m = segmentation_metrics(pred, gt)
    # P = R = 50/100 = 0.5, F = 0.5; one object, one segment, so normalised equals pooled.
    assert (m.P_n, m.R_n, m.F_n, m.P, m.R, m.F) == pytest.approx((0.5,) * 6)
    assert m.frac_F75 == 0.0


def test_boundary_tolerance_hand_computed():
    gt = np.zeros((H, W), np.int32)
    gt[20:40, 20:40] = 1  # 20×20 box: inner boundary of 4·20 − 4 = 76 px
    pred = np.zeros_like(gt)
    pred[20:40, 22:42] = 1  # the same box shifted 2 px right
    exact = segmentation_metrics(pred, gt, boundary_tolerance=0)
    loose = segmentation_metrics(pred, gt, boundary_tolerance=2)
    # Exact: the shared boundary pixels are the top and bottom rows over columns 22..39 (18 each) = 36 of 76.
    assert exact.boundary_P == pytest.approx(36 / 76)
    assert exact.boundary_R == pytest.approx(36 / 76)
    # Within 2 px every boundary pixel of one box is near the other's.
    assert loose.boundary_P == pytest.approx(1.0) and loose.boundary_R == pytest.approx(1.0)
    # The default is 0.3 % of the diagonal rounded up: ceil(0.003 · 200) = 1 px at 160×120 (3 px at 640×480).
    default = segmentation_metrics(pred, gt)
    assert exact.boundary_F < default.boundary_F < loose.boundary_F


def test_permutation_invariance_of_ids():
    rng = np.random.default_rng(3)
    gt = random_scene(rng, 8)
    pred = np.roll(random_scene(np.random.default_rng(4), 9), 5, axis=1)
    base = segmentation_metrics(pred, gt)
    for seed in range(3):
        r = np.random.default_rng(seed)
        perm_p = np.concatenate([[0], r.permutation(np.arange(1, pred.max() + 1)) * 1000 + 5])  # big, sparse ids
        perm_g = np.concatenate([[0], r.permutation(np.arange(1, gt.max() + 1))])
        m = segmentation_metrics(perm_p[pred], perm_g[gt])
        np.testing.assert_allclose(scores(m), scores(base), rtol=0, atol=1e-12)
        assert (m.num_pred, m.num_gt) == (base.num_pred, base.num_gt)


def test_swapping_roles_swaps_precision_and_recall():
    gt = two_boxes()
    pred = gt.copy()
    pred[10:50, 30:50] = 3
    a, b = segmentation_metrics(pred, gt), segmentation_metrics(gt, pred)
    assert (a.P_n, a.R_n, a.F_n) == pytest.approx((b.R_n, b.P_n, b.F_n))
    assert (a.boundary_P, a.boundary_R) == pytest.approx((b.boundary_R, b.boundary_P))


@pytest.mark.parametrize("seed", range(4))
def test_splitting_any_object_lowers_all_normalised_scores(seed):
    rng = np.random.default_rng(seed)
    gt = random_scene(rng, 6)
    target = int(rng.integers(1, 7))
    ys, xs = np.nonzero(gt == target)
    pred = gt.copy()
    pred[(gt == target) & (np.arange(W)[None, :] > np.median(xs))] = 99  # cut the object in two
    base, split = segmentation_metrics(gt, gt), segmentation_metrics(pred, gt)
    # Each part is pure (pixel precision 1), but the unmatched part adds to N_s with no credit, so P_n falls; the
    # matched part covers only part of its object, so R_n falls too; F_n falls from both and from max(N_s, N_g).
    assert split.P_n < base.P_n and split.R_n < base.R_n and split.F_n < base.F_n
    assert split.P_n == pytest.approx(6 / 7)  # 6 pure matched segments over N_s = 7
    assert split.num_pred == 7


def test_merging_two_objects_lowers_recall():
    gt = np.zeros((H, W), np.int32)
    gt[20:60, 20:60] = 1
    gt[20:60, 60:100] = 2  # flush neighbour, 1600 px each
    merged = (gt > 0).astype(np.int32)
    m = segmentation_metrics(merged, gt)
    # One segment of 3200 px matched to one object: P = 0.5, R = 1, F = 2/3.
    # R_n = 1 / N_g=2 = 0.5 (the other object is missed); P_n = 0.5 / N_s=1; F_n = (2/3) / 2 = 1/3.
    assert m.R_n == pytest.approx(0.5)
    assert m.P_n == pytest.approx(0.5)
    assert m.F_n == pytest.approx(1 / 3)
    assert m.R == pytest.approx(0.5) and m.P == pytest.approx(0.5)
    assert m.frac_F75 == 0.0


def test_unmatched_false_positive_lowers_normalised_precision_only():
    gt = two_boxes()
    pred = gt.copy()
    pred[105:115, 5:15] = 9  # a spurious 100-px segment on the background
    m = segmentation_metrics(pred, gt)
    assert m.P_n == pytest.approx(2 / 3) and m.R_n == pytest.approx(1.0) and m.F_n == pytest.approx(2 / 3)
    assert m.P == pytest.approx(4000 / 4100) and m.R == pytest.approx(1.0)


@pytest.mark.parametrize(
    "n_pred, n_gt, expected_p, expected_r, expected_f",
    [(0, 0, 1.0, 1.0, 1.0), (0, 2, 1.0, 0.0, 0.0), (2, 0, 0.0, 1.0, 0.0)],
)
def test_empty_conventions(n_pred, n_gt, expected_p, expected_r, expected_f):
    empty = np.zeros((H, W), np.int32)
    pred = two_boxes() if n_pred else empty
    gt = two_boxes() if n_gt else empty
    m = segmentation_metrics(pred, gt)
    assert (m.P_n, m.P, m.boundary_P) == (expected_p,) * 3
    assert (m.R_n, m.R, m.boundary_R) == (expected_r,) * 3
    assert (m.F_n, m.F, m.boundary_F, m.frac_F75) == (expected_f,) * 4
    assert (m.num_pred, m.num_gt, m.num_F75) == (n_pred, n_gt, 0)


def test_label_without_background_pixels():
    gt = np.ones((H, W), np.int32)  # one object filling the image: it has no boundary pixel
    m = segmentation_metrics(gt.copy(), gt)
    np.testing.assert_allclose(scores(m), 1.0)
    half = gt.copy()
    half[:, W // 2 :] = 2
    m = segmentation_metrics(half, gt)
    assert m.R_n == pytest.approx(0.5) and m.P_n == pytest.approx(0.5)


def test_bool_labels_are_single_objects():
    gt = two_boxes() > 0
    m = segmentation_metrics(gt, gt)
    assert m.num_gt == 1 and m.F_n == 1.0


@pytest.mark.parametrize(
    "pred, gt, match",
    [
        (np.zeros((4, 5), np.int32), np.zeros((5, 4), np.int32), "shape"),
        (np.zeros((4, 4), np.float32), np.zeros((4, 4), np.int32), "integer"),
        (np.full((4, 4), -1), np.zeros((4, 4), np.int32), "negative"),
        (np.zeros((4, 4, 1), np.int32), np.zeros((4, 4, 1), np.int32), "H×W"),
    ],
)
def test_bad_inputs_raise_typed_errors(pred, gt, match):
    with pytest.raises(InputError, match=match):
        segmentation_metrics(pred, gt)


def test_bad_options_raise():
    gt = two_boxes()
    with pytest.raises(InputError, match="boundary_tolerance"):
        segmentation_metrics(gt, gt, boundary_tolerance=-1)
    with pytest.raises(InputError, match="f_threshold"):
        segmentation_metrics(gt, gt, f_threshold=1.5)


def test_mean_metrics():
    gt = two_boxes()
    split = gt.copy()
    split[10:50, 30:50] = 3
    a, b = segmentation_metrics(gt, gt), segmentation_metrics(split, gt)
    mean = mean_metrics([a, b])
    assert mean["num_frames"] == 2
    assert mean["P_n"] == pytest.approx((1 + 2 / 3) / 2)
    assert mean["num_pred"] == pytest.approx(2.5)
    assert set(SCORE_FIELDS) <= set(mean)
    with pytest.raises(InputError):
        mean_metrics([])
    with pytest.raises(InputError):
        mean_metrics([a.to_dict()])


def test_twenty_objects_vga_match_a_direct_computation():
    rng = np.random.default_rng(0)
    gt = random_scene(rng, 16, shape=(480, 640))
    gt[gt == 16] = 0
    for k in range(16, 21):  # four more small objects inside cells, 20 in all
        y, x = 5 + 120 * (k - 16) // 2, 5
        gt[y : y + 8, x : x + 8] = k
    pred = np.roll(gt, (2, -3), axis=(0, 1))
    pred[pred == 5] = 0
    pred[100:140, 300:360] = 30  # and a spurious segment
    m = segmentation_metrics(pred, gt)
    assert m.num_gt == 20
    # Cross-check the normalised scores against a brute-force mask-by-mask computation.
    from scipy.optimize import linear_sum_assignment

    pid, gid = [i for i in np.unique(pred) if i], [j for j in np.unique(gt) if j]
    inter = np.array([[np.sum((pred == i) & (gt == j)) for j in gid] for i in pid], float)
    ps, gs = np.array([np.sum(pred == i) for i in pid]), np.array([np.sum(gt == j) for j in gid])
    f = 2 * inter / (ps[:, None] + gs[None, :])
    r, c = linear_sum_assignment(f, maximize=True)
    assert m.F_n == pytest.approx(f[r, c].sum() / max(len(pid), len(gid)))
    assert m.P_n == pytest.approx((inter[r, c] / ps[r]).sum() / len(pid))
    assert m.R_n == pytest.approx((inter[r, c] / gs[c]).sum() / len(gid))
    assert m.P == pytest.approx(inter[r, c].sum() / ps.sum())
