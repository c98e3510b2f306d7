"""The PNG rendering of a belief, and the embodied step panel."""

import numpy as np
from PIL import Image
from toy_beliefs import toy_belief

from eos_pomdp import belief as B
from eos_pomdp.viz.belief import render_belief


def test_render_belief_writes_a_png_with_one_row_per_region(tmp_path, two_boxes):
    rgb = np.zeros((24, 32, 3), np.uint8)
    image = render_belief(two_boxes, rgb, tmp_path / "belief.png")
    saved = np.asarray(Image.open(tmp_path / "belief.png"))
    assert saved.shape[:2] == image.shape[:2] and image.dtype == np.uint8
    assert image.std() > 10  # something was drawn
    # A belief without regions renders one row: the image is shorter.
    no_regions = two_boxes.replace(region_valid=two_boxes.region_valid & False)
    assert render_belief(no_regions, rgb).shape[0] < image.shape[0]


def test_step_panel_draws_the_most_likely_reading_of_a_region_whose_first_slot_was_freed(monkeypatch):
    """Region 0 of the toy belief reads [[0], [1, 2]]; adding [1] (weight 0.6) in slot 2 and merging slot 0 into
    slot 1 leaves valid slots 1 and 2. The panel must draw slot 2's reading, found by slot index, not by position
    in the list of valid readings."""
    import eos_pomdp.viz.embodied as V

    b = B.add_hypothesis(toy_belief(), 0, [1], 0.6)
    b = B.merge_hypotheses(b, 0, keep=1, drop=0)
    assert [j for j, _ in b.hypothesis_slots(0)] == [1, 2]
    drawn = []
    real = V.overlay_masks
    monkeypatch.setattr(V, "overlay_masks", lambda rgb, masks, **kw: drawn.append(masks) or real(rgb, masks, **kw))
    label = np.zeros((12, 16), np.int32)
    panel = V.step_panel(np.zeros((12, 16, 3), np.uint8), b, label, label)
    assert panel.dtype == np.uint8
    np.testing.assert_array_equal(np.stack(drawn[0]), np.asarray(b.masks)[[1]])
