"""Mask overlaps: the joint histogram of label images counts what the product of mask stacks counts."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from eos_pomdp.perception.masks import intersections, iou_from_intersections, iou_matrix, label_intersections


@settings(max_examples=25, deadline=None, database=None)
@given(st.lists(st.integers(0, 6), min_size=1, max_size=4), st.integers(0, 2**31 - 1))
def test_label_images_overlap_as_their_masks_do(labels_per_image, seed):
    rng = np.random.default_rng(seed)
    labels = [rng.integers(0, n + 1, (12, 17)) for n in labels_per_image]
    masks = np.array([lab == k for lab in labels for k in range(1, lab.max() + 1)], bool).reshape(-1, 12, 17)
    inter = label_intersections(labels)
    np.testing.assert_array_equal(inter, intersections(masks, masks))
    np.testing.assert_array_equal(iou_from_intersections(inter, np.diag(inter), np.diag(inter)),
                                  iou_matrix(masks, masks))
