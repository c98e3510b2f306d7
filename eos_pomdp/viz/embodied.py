"""Per-step panels of an embodied episode: the image with the push as an arrow, the belief's hypotheses, the most
likely segmentation and the ground truth, side by side (H×(4W)×3 uint8, OpenCV drawing)."""

from __future__ import annotations

import cv2
import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.push import Push
from eos_pomdp.viz.segmentation import _caption, overlay_masks


def _label_masks(label: np.ndarray) -> list[np.ndarray]:
    return [label == i for i in np.unique(label) if i > 0]


def _arrow(img: np.ndarray, push: Push, K) -> np.ndarray:
    """Draw a camera-frame push from its start to its end (projected with intrinsics ``K``)."""
    out = img.copy()
    pts = []
    for p in (push.start, push.end):
        if p[2] <= 1e-6:
            return out
        pts.append((int(round(K.fx * p[0] / p[2] + K.cx)), int(round(K.fy * p[1] / p[2] + K.cy))))
    cv2.arrowedLine(out, pts[0], pts[1], (255, 255, 0), 2, cv2.LINE_AA, tipLength=0.25)
    cv2.circle(out, pts[0], 3, (255, 255, 0), -1)
    return out


def step_panel(rgb: np.ndarray, belief: B.FactoredBelief, pred_label: np.ndarray, gt_label: np.ndarray, *,
               push: Push | None = None, title: str = "") -> np.ndarray:
    """One step's panel. ``rgb`` H×W×3 uint8 (the frame of ``belief``); ``push``: the push executed next (camera
    frame), drawn on the image; ``pred_label``/``gt_label`` H×W int labels (0 = background)."""
    K = belief.camera()
    img = _arrow(rgb, push, K) if push is not None and push.frame == "camera" else rgb
    masks = np.asarray(belief.masks)
    hyps, text = [], []
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        lw = np.asarray(belief.log_weight[r])
        slots = belief.hypothesis_slots(int(r))
        text += [f"r{r}h{j}:{len(objs)}obj w{np.exp(lw[j]):.2f}" for j, objs in slots]
        _, best = max(slots, key=lambda slot: lw[slot[0]])  # slot indices, not list positions: slots can be freed
        hyps += [masks[o] for o in best]
    areas = [np.asarray(belief.region_area[r]) for r in np.flatnonzero(np.asarray(belief.region_valid))]
    tiles = [
        _caption(img, title or "image + push"),
        _caption(overlay_masks(rgb, hyps, outline=areas, dim=0.5), " ".join(text[:3]) or "no uncertain region"),
        _caption(overlay_masks(rgb, _label_masks(pred_label)), "most likely"),
        _caption(overlay_masks(rgb, _label_masks(gt_label)), "ground truth"),
    ]
    return np.concatenate(tiles, axis=1)


__all__ = ["step_panel"]
