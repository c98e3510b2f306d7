"""Operations on stacks of binary masks: overlaps, non-maximum suppression, the flat (degenerate) mask test,
label images, pixel pairs, a mask's innermost pixel and resizing. Masks are M×H×W bool arrays; overlaps are
computed as one matrix product."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt

from eos_pomdp.camera import Intrinsics, backproject
from eos_pomdp.perception.table import TableConfig, TablePlane, fit_table


def _flat(masks: np.ndarray) -> np.ndarray:
    m = np.asarray(masks, bool)
    return m.reshape(m.shape[0], int(np.prod(m.shape[1:]))).astype(np.float32)  # also for an empty stack


def areas(masks: np.ndarray) -> np.ndarray:
    """(M,) pixel counts of an M×H×W stack (M may be 0)."""
    return np.asarray(masks, bool).sum(axis=(1, 2))


def intersections(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(A, B) pixel counts of pairwise intersections of A×H×W and B×H×W masks."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if len(a) * len(b) <= 16:  # a few pairs: logical AND beats converting whole stacks to float
        return np.array([[np.count_nonzero(x & y) for y in b] for x in a], np.float64).reshape(len(a), len(b))
    return (_flat(a) @ _flat(b).T).astype(np.float64)


def label_intersections(labels) -> np.ndarray:
    """(M, M) pixel counts of pairwise intersections of the masks that the H×W int label images ``labels`` hold,
    in the order ``[lab == k for lab in labels for k in range(1, lab.max() + 1)]`` (0 is no mask; the masks of one
    image are disjoint): one joint histogram of each pair of images, instead of a product of M×H×W stacks."""
    flat = [np.asarray(lab).ravel().astype(np.int64) for lab in labels]
    counts = [int(lab.max(initial=0)) for lab in flat]
    start = np.cumsum([0, *counts])
    out = np.zeros((start[-1], start[-1]))
    for i, (a, na) in enumerate(zip(flat, counts)):
        for j in range(i, len(flat)):
            nb = counts[j]
            joint = np.bincount(a * (nb + 1) + flat[j], minlength=(na + 1) * (nb + 1)).reshape(na + 1, nb + 1)
            out[start[i]:start[i + 1], start[j]:start[j + 1]] = joint[1:, 1:]
            out[start[j]:start[j + 1], start[i]:start[i + 1]] = joint[1:, 1:].T
    return out


def iou_from_intersections(inter: np.ndarray, sa: np.ndarray, sb: np.ndarray) -> np.ndarray:
    """(A, B) intersection over union from the (A, B) intersections and the areas ``sa`` (A,) and ``sb`` (B,)."""
    return inter / np.maximum(sa[:, None] + sb[None, :] - inter, 1)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(A, B) intersection over union."""
    return iou_from_intersections(intersections(a, b), areas(a), areas(b))


def iom_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(A, B) intersection over the smaller of the two areas (IoM)."""
    inter = intersections(a, b)
    sa, sb = areas(a), areas(b)
    return inter / np.maximum(np.minimum(sa[:, None], sb[None, :]), 1)


def nms(masks: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Indices of the masks kept by greedy non-maximum suppression, best score first."""
    order = np.argsort(-np.asarray(scores), kind="stable")
    if len(order) == 0:
        return order
    iou = iou_matrix(masks[order], masks[order])
    keep: list[int] = []
    for i in range(len(order)):
        if all(iou[i, j] <= iou_threshold for j in keep):
            keep.append(i)
    return order[keep]


def smallest_extent(mask: np.ndarray, depth: np.ndarray, K: Intrinsics, max_points: int = 3000,
                    quantile: float = 0.05) -> tuple[float, int]:
    """The mask's 3-D thickness (metres) along its least principal axis — the spread between the
    ``quantile`` and ``1 - quantile`` of the points' coordinates on that axis, robust to depth noise — and the
    number of valid depth points. At most ``max_points`` points (evenly strided) enter the PCA."""
    pts = backproject(depth, K, mask)
    n = len(pts)
    if n < 4:
        return 0.0, n
    if n > max_points:
        pts = pts[:: int(np.ceil(n / max_points))]
    centred = pts - pts.mean(0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    proj = centred @ vt[-1]
    lo, hi = np.quantile(proj, [quantile, 1 - quantile])
    return float(hi - lo), n


def stands_clear(mask: np.ndarray, depth: np.ndarray, K: Intrinsics, table: TablePlane, drop: float, *,
                 share: float, ring_px: int = 4) -> bool:
    """Whether ``mask`` is the top of something standing up, seen without its sides: at least ``share`` of the
    ring of ``ring_px`` pixels around it (with depth) lies more than ``drop`` metres lower above the ``table`` than
    the mask's lowest points (5% quantile). A label lies on a surface as high as itself and a box's face reaches down
    to the table; neither stands clear."""
    size = 2 * ring_px + 1
    ring = cv2.dilate(mask.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool) & ~mask & (depth > 0)
    inside = table.height(backproject(depth, K, mask))
    around = table.height(backproject(depth, K, ring))
    if len(inside) == 0 or len(around) == 0:
        return False
    return bool(np.mean(around < np.quantile(inside, 0.05) - drop) >= share)


def is_flat(mask: np.ndarray, depth: np.ndarray, K: Intrinsics, table: TablePlane, min_thickness: float,
            min_points: int, clear_drop: float, clear_share: float) -> bool:
    """The flat-mask test: fewer than ``min_points`` depth points, or thinner than ``min_thickness`` (metres,
    :func:`smallest_extent`) without standing clear of its surroundings by ``clear_drop`` metres over ``clear_share``
    of its ring (:func:`stands_clear`) — a label, one face of a box, not an object. A thin mask that stands clear is
    the top of an object whose sides are hidden."""
    thickness, n = smallest_extent(mask, depth, K)
    return n < min_points or (thickness < min_thickness
                              and not stands_clear(mask, depth, K, table, clear_drop, share=clear_share))


def label_image(masks, shape: tuple[int, int], order=None) -> np.ndarray:
    """H×W int32 labels 1..M of masks painted in ``order`` (default as given); a pixel keeps its first label."""
    label = np.zeros(shape, np.int32)
    idx = range(len(masks)) if order is None else order
    for k, i in enumerate(idx, start=1):
        label[masks[i] & (label == 0)] = k
    return label


def pixel_pairs(shape: tuple[int, int], gaps: tuple[int, ...] = (1,)) -> list[tuple[np.ndarray, np.ndarray]]:
    """Flat indices ``(p, q)`` of the pixel pairs of an H×W image ``gap`` pixels apart along a row (``q`` right of
    ``p``) and along a column (``q`` below ``p``), one pair of arrays per gap and direction, rows first."""
    H, W = shape
    out = []
    for gap in gaps:
        p = np.arange(H * W - gap)
        p = p[p % W < W - gap]
        out.append((p, p + gap))
    for gap in gaps:
        p = np.arange(H * W - gap * W)
        out.append((p, p + gap * W))
    return out


def innermost_pixel(mask: np.ndarray) -> tuple[int, int]:
    """``(u, v)``: the pixel of ``mask`` (H×W bool, not empty) farthest from its boundary (the first in row-major
    order among equals)."""
    v, u = np.unravel_index(int(np.argmax(distance_transform_edt(mask))), mask.shape)
    return int(u), int(v)


def resize_masks(masks: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of an M×h×w bool stack to M×H×W (``shape`` = (H, W))."""
    masks = np.asarray(masks, bool)
    if masks.shape[1:] == tuple(shape):
        return masks
    out = np.zeros((len(masks), *shape), bool)
    for i, m in enumerate(masks):
        out[i] = cv2.resize(m.astype(np.uint8), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST) > 0
    return out


def resize_rgbd(rgb: np.ndarray, depth: np.ndarray, K: Intrinsics, max_side: int, upsample: bool = False):
    """Downsample an RGB-D frame so that its longer side is at most ``max_side`` (area-averaged colour,
    nearest-neighbour depth so that no depth is invented across edges), and with ``upsample`` bring a smaller one up
    to it (linear colour, nearest depth); returns ``(rgb, depth, K)``."""
    h, w = depth.shape
    s = max_side / max(h, w)
    if s == 1 or (s > 1 and not upsample):
        return rgb, depth, K
    nw, nh = max(1, round(w * s)), max(1, round(h * s))
    rgb_s = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    depth_s = cv2.resize(depth, (nw, nh), interpolation=cv2.INTER_NEAREST)
    return rgb_s, depth_s, K.scaled(nw, nh)


def working_frame(rgb: np.ndarray, depth: np.ndarray, K: Intrinsics, max_side: int, table: TablePlane | None = None,
                  config: TableConfig = TableConfig(), upsample: bool = False):
    """The frame at the working resolution (:func:`resize_rgbd`) and its table plane: ``table`` when given, else
    the plane fitted to the working depth. Returns ``(rgb, depth, K, table)``."""
    rgb_w, depth_w, K_w = resize_rgbd(rgb, depth, K, max_side, upsample)
    return rgb_w, depth_w, K_w, table if table is not None else fit_table(depth_w, K_w, config)


__all__ = ["intersections", "label_intersections", "iou_from_intersections", "iou_matrix", "iom_matrix", "nms",
           "smallest_extent", "stands_clear", "is_flat", "label_image", "pixel_pairs", "innermost_pixel",
           "resize_masks", "resize_rgbd", "working_frame"]
