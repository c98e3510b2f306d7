"""World-model fidelity metrics against hand-computed values: depth errors, pooled masks, rigid-motion errors, the
credit of a ranking's first place, and the ground-truth objects of a region."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eos_pomdp.errors import InputError
from eos_pomdp.eval.fidelity import depth_errors, first_place_credit, motion_errors, pooled_mask, rotation_angle
from eos_pomdp.eval.matching import region_object_ids


def test_depth_errors_over_the_pixels_where_both_depths_are_valid():
    observed = np.array([[1.0, 1.0, 1.0], [1.0, 0.0, 1.0]])  # one missing pixel
    predicted = np.stack([observed + np.array([[0.005, 0.02, 0.0], [0.03, 0.5, 0.0]]),
                          np.where(np.eye(2, 3, dtype=bool), 0.0, 1.0)])  # world 1: predicts nothing on the diagonal
    pixels = np.array([[True, True, True], [True, True, False]])  # (1, 2) left out
    e = depth_errors(predicted, observed, pixels)
    # world 0: errors 0.005, 0.02, 0, 0.03 (the missing observed pixel and the pixel outside do not count)
    assert e.pixels.tolist() == [4, 3]
    assert e.median[0] == pytest.approx(0.0125) and e.mean[0] == pytest.approx(0.055 / 4)
    assert e.within[0] == pytest.approx(0.5)
    assert e.median[1] == 0.0 and e.within[1] == 1.0  # (0, 1), (0, 2) and (1, 0), all right
    empty = depth_errors(predicted, observed, np.zeros_like(pixels))
    assert empty.pixels.tolist() == [0, 0] and np.isnan(empty.median).all() and np.isnan(empty.within).all()
    with pytest.raises(InputError):
        depth_errors(predicted[0], observed, pixels)


def test_a_mask_pools_by_the_majority_of_each_block():
    mask = np.zeros((4, 6), bool)
    mask[:2, :2] = True  # a whole block
    mask[2, 2:4] = True  # half a block
    mask[3, 4] = True  # a quarter
    assert pooled_mask(mask, (2, 3)).tolist() == [[True, False, False], [False, True, False]]
    with pytest.raises(InputError):
        pooled_mask(mask, (3, 3))


def test_rotation_angle_is_exact_near_zero_and_at_half_a_turn():
    angles = np.array([0.0, 1e-7, np.pi / 6, np.pi / 2, np.pi])
    R = Rotation.from_rotvec(np.outer(angles, [0.0, 0.6, 0.8])).as_matrix()
    np.testing.assert_allclose(rotation_angle(R), angles, atol=1e-12)


def test_motion_errors_compare_where_two_motions_take_a_point():
    shift = np.eye(4)
    shift[:3, 3] = [0.01, 0.0, 0.0]
    quarter = np.eye(4)
    quarter[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()  # about the origin
    still = np.eye(4)
    trans, rot = motion_errors(np.stack([shift, quarter, quarter]), np.stack([still, still, quarter]),
                               np.array([[0.3, 0.2, 0.1], [1.0, 0.0, 0.0], [5.0, 0.0, 0.0]]))
    np.testing.assert_allclose(trans, [0.01, np.sqrt(2.0), 0.0], atol=1e-12)
    np.testing.assert_allclose(np.degrees(rot), [0.0, 90.0, 0.0], atol=1e-9)
    with pytest.raises(InputError):
        motion_errors(np.stack([shift]), np.stack([still]), np.zeros((2, 3)))


def test_first_place_credit_shares_ties_and_ranks_nan_last():
    closeness = np.array([0.2, 0.9, 0.5])
    assert first_place_credit(closeness, np.array([1.0, 3.0, 2.0])) == 1.0
    assert first_place_credit(closeness, np.array([3.0, 1.0, 2.0])) == 0.0
    assert first_place_credit(closeness, np.array([3.0, 3.0, 2.0])) == 0.5  # a tie with a wrong one: half
    assert first_place_credit(closeness, np.array([np.nan, 1.0, np.nan])) == 1.0
    assert first_place_credit(closeness, np.full(3, -np.inf)) == pytest.approx(1 / 3)  # no ranking: chance
    assert first_place_credit(closeness, np.array([-np.inf, np.inf, 0.0])) == 1.0
    assert first_place_credit(np.array([0.9, 0.9, 0.1]), np.array([0.0, 1.0, 0.5])) == 1.0  # tied closest
    with pytest.raises(InputError):
        first_place_credit(closeness, np.ones(2))


def test_region_object_ids_are_the_objects_mostly_inside():
    gt = np.zeros((4, 4), np.int32)
    gt[:, :2], gt[:, 2], gt[0, 3] = 1, 2, 3
    area = np.zeros((4, 4), bool)
    area[:, 1:3] = True  # half of object 1, all of object 2, none of object 3
    assert region_object_ids(gt, area).tolist() == [1, 2]
    with pytest.raises(InputError):
        region_object_ids(gt, area[:2])
