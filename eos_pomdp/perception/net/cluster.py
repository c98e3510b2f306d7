"""Objects from centre votes: Gaussian mean shift in metres (camera frame).

Each foreground pixel with depth votes for its object's centre (its point plus the predicted offset). Votes of one
object gather at one point, so the modes of the votes' density are the objects. The bandwidth is a length: two
objects whose centres lie closer than about twice the bandwidth come out as one. Run at several bandwidths, the
answers nest (fine to coarse), which is the granularity a promptable segmenter offers.

Where the network's offsets fall short of an object's centre (a large object seen by a real sensor), its votes do
not gather: they drift with the pixel across the object, and mean shift cuts the drift into pieces. The drift is
smooth, while the votes of two objects that touch jump at their common border by about the distance between their
centres. :func:`join_continuous` therefore joins two clusters whose common border the vote field crosses without a
jump.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from eos_pomdp.perception.masks import pixel_pairs


def mean_shift(votes: np.ndarray, bandwidth: float, *, max_points: int = 2500, max_seeds: int = 300,
               iterations: int = 12, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Modes of the Gaussian kernel density of ``votes`` (N×3 metres) and each vote's mode.

    The density is estimated on at most ``max_points`` votes and climbed from one vote per occupied grid cell of
    the bandwidth's size, at most ``max_seeds`` (drawn with a generator seeded by ``seed``: deterministic); modes
    closer than ``bandwidth`` merge, the denser
    one kept. Returns ``modes`` M×3 (densest first) and ``assign`` (N,) int, the nearest mode of every vote."""
    n = len(votes)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0, int)
    rng = np.random.default_rng(seed)
    pts = (votes[rng.choice(n, max_points, replace=False)] if n > max_points else votes).astype(np.float32)
    # one seed per occupied cell of a grid of the bandwidth's size, so that a small object gets a seed too
    _, first = np.unique(np.floor(pts / bandwidth).astype(np.int64), axis=0, return_index=True)
    seeds = pts[np.sort(first)]
    if len(seeds) > max_seeds:
        seeds = seeds[rng.choice(len(seeds), max_seeds, replace=False)]
    inv = -0.5 / bandwidth ** 2
    p2 = (pts ** 2).sum(1)

    def kernel(s):  # seeds × points Gaussian weights, squared distances by one matrix product
        return np.exp(inv * np.maximum((s ** 2).sum(1)[:, None] + p2[None, :] - 2.0 * s @ pts.T, 0.0))

    for _ in range(iterations):
        w = kernel(seeds)
        seeds = (w @ pts) / np.maximum(w.sum(1, keepdims=True), 1e-300)
    density = kernel(seeds).sum(1)
    ranked = seeds[np.argsort(-density, kind="stable")]
    near = np.linalg.norm(ranked[:, None] - ranked[None], axis=2) < bandwidth
    taken = np.zeros(len(ranked), bool)  # within a bandwidth of a denser mode kept
    keep = []
    for i in range(len(ranked)):
        if not taken[i]:
            keep.append(i)
            taken |= near[i]
    modes_arr = ranked[keep]
    d2 = np.full(n, np.inf)
    assign = np.zeros(n, int)
    for k, m in enumerate(modes_arr):  # chunked nearest mode: M passes over N votes, no N×M matrix
        dk = ((votes - m) ** 2).sum(1)
        closer = dk < d2
        d2[closer], assign[closer] = dk[closer], k
    return modes_arr, assign


def cluster_labels(votes: np.ndarray, pixels: np.ndarray, shape: tuple[int, int], bandwidth: float,
                   min_px: int, seed: int = 0) -> np.ndarray:
    """H×W int32 instance labels (0 = none) from the votes (N×3) of the pixels ``pixels`` (N flat indices):
    one label per mode, clusters under ``min_px`` pixels dropped, labels 1.. in order of decreasing size."""
    labels = np.zeros(shape[0] * shape[1], np.int32)
    if len(votes) == 0:
        return labels.reshape(shape)
    _, assign = mean_shift(votes, bandwidth, seed=seed)
    labels[pixels] = _by_size(assign, min_px, background=None)
    return labels.reshape(shape)


def _by_size(assign: np.ndarray, min_size: int = 1, background: int | None = 0) -> np.ndarray:
    """``assign`` (ints) relabelled 1.. in order of decreasing count (stable), groups under ``min_size`` and the
    ``background`` value (if any) to 0."""
    counts = np.bincount(assign)
    order = [k for k in np.argsort(-counts, kind="stable") if counts[k] >= max(min_size, 1) and k != background]
    relabel = np.zeros(len(counts), np.int32)
    relabel[order] = np.arange(1, len(order) + 1)
    return relabel[assign]


def join_continuous(labels: np.ndarray, votes: np.ndarray, distance: float, share: float,
                    min_border: int = 5) -> np.ndarray:
    """``labels`` (H×W int, 0 = none) with every two clusters joined whose border is continuous: of the pairs of
    4-neighbouring pixels, one in each, at least ``min_border``, and at least ``share`` of them with votes
    (``votes``, H×W×3 m) closer than ``distance``. Joins chain (a joined with b, b with c: one cluster). Labels
    1.. in order of decreasing size."""
    H, W = labels.shape
    flat, field = labels.reshape(-1), votes.reshape(-1, 3)
    pairs = []
    for p, q in pixel_pairs((H, W)):  # right and down neighbours
        a, b = flat[p], flat[q]
        border = (a > 0) & (b > 0) & (a != b)
        close = np.linalg.norm(field[p[border]] - field[q[border]], axis=1) < distance
        pairs.append((np.minimum(a, b)[border], np.maximum(a, b)[border], close))
    lo, hi, close = (np.concatenate(x) for x in zip(*pairs))
    n = int(flat.max()) + 1
    key = lo.astype(np.int64) * n + hi
    border_keys, inverse = np.unique(key, return_inverse=True)
    length, continuous = np.bincount(inverse), np.bincount(inverse, weights=close.astype(float))
    joined = border_keys[(length >= min_border) & (continuous >= share * length)]
    graph = coo_matrix((np.ones(len(joined)), (joined // n, joined % n)), shape=(n, n))
    _, root = connected_components(graph, directed=False)
    root = np.where(np.arange(n) > 0, root + 1, 0)[flat]  # background stays 0
    return _by_size(root).reshape(H, W)


__all__ = ["mean_shift", "cluster_labels", "join_continuous"]
