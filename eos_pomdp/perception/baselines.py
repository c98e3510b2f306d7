"""The baselines and ablations of the paper's Table I, each a map from one image to a label image.

They share one :class:`~eos_pomdp.perception.uncos.UncOSTrace` (table, embedding, dense and top-down masks), so the
segmenter's hierarchy is built once per image:

- ``dense``: the segmenter's dense masks as they come (the "SAM" row), larger masks painted first so that smaller
  ones stay visible on top, as SAM's automatic masks are usually shown;
- ``cluster``: connected components of the IoM graph over the dense masks, each union one object;
- ``per_pixel_ml``: every pixel takes the highest-scoring dense mask covering it;
- ``topdown``: the top-down detector's masks only;
- ``net``: the segmentation network alone, single shot (the "UCN" row): its vote clusters at the middle
  bandwidth (:meth:`~eos_pomdp.perception.net.NetSegmenter.single_shot`), whatever UncOS's segmenter is, run and
  timed on its own from the frame (table, foreground, network, one bandwidth), as a single-shot network runs;
- ``uncos_no_bootstrap``: UncOS choosing in each region the hypothesis of highest mean segmenter score;
- ``uncos_no_topdown``: UncOS without top-down seeds;
- ``uncos_no_topdown_no_depth``: UncOS without top-down seeds and without the flat-mask filter;
- ``uncos_counted``: UncOS choosing in each region the hypothesis of the largest plain share of samples (the paper's
  bootstrap weight, ``UncOSConfig(weighting="counted")``);
- ``uncos``: the most likely segmentation of UncOS;
- ``oracle_uncos``: the best hypothesis of every UncOS region against the ground truth (evaluation only).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.sparse.csgraph import connected_components

from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.perception.masks import areas, iom_matrix, label_image
from eos_pomdp.perception.uncos import UncOS, UncOSTrace

METHODS = ("dense", "cluster", "per_pixel_ml", "topdown", "net", "uncos_no_bootstrap", "uncos_no_topdown",
           "uncos_no_topdown_no_depth", "uncos_counted", "uncos", "oracle_uncos")
"""Method names, in the order of the paper's Table I."""


def _full_label(foreground_full: np.ndarray, label_work: np.ndarray) -> np.ndarray:
    """A working-resolution label image at full resolution (nearest), trimmed to the full-resolution foreground
    (H×W bool)."""
    H, W = foreground_full.shape
    h, w = label_work.shape
    rows = np.minimum((np.arange(H) + 0.5) * h / H, h - 1).astype(int)
    cols = np.minimum((np.arange(W) + 0.5) * w / W, w - 1).astype(int)
    return np.where(foreground_full, label_work[rows[:, None], cols[None, :]], 0).astype(np.int32)


def dense_label(trace: UncOSTrace) -> np.ndarray:
    masks = trace.dense
    if len(masks) == 0:
        return _full_label(trace.foreground_full, np.zeros(trace.shape, np.int32))
    label = np.zeros(trace.shape, np.int32)
    for k, i in enumerate(np.argsort(-areas(masks), kind="stable"), start=1):
        label[masks[i]] = k  # later (smaller) masks overwrite
    return _full_label(trace.foreground_full, label)


def cluster_label(trace: UncOSTrace, iom_threshold: float) -> np.ndarray:
    masks = trace.dense
    if len(masks) == 0:
        return _full_label(trace.foreground_full, np.zeros(trace.shape, np.int32))
    n, comp = connected_components(iom_matrix(masks, masks) > iom_threshold, directed=False)
    unions = np.stack([masks[comp == c].any(0) for c in range(n)])
    best = np.array([trace.dense_scores[comp == c].max() for c in range(n)])
    return _full_label(trace.foreground_full, label_image(unions, trace.shape, np.argsort(-best, kind="stable")))


def per_pixel_label(trace: UncOSTrace) -> np.ndarray:
    masks = trace.dense
    if len(masks) == 0:
        return _full_label(trace.foreground_full, np.zeros(trace.shape, np.int32))
    score = np.where(masks, trace.dense_scores[:, None, None] + 1e-6, 0.0)
    best = score.argmax(0)
    label = np.where(score.max(0) > 0, best + 1, 0).astype(np.int32)
    return _full_label(trace.foreground_full, label)


def topdown_label(trace: UncOSTrace) -> np.ndarray:
    order = np.argsort(-trace.topdown_scores, kind="stable")
    return _full_label(trace.foreground_full, label_image(trace.topdown, trace.shape, order))


def net_label(uncos: UncOS, rgb, depth, K) -> np.ndarray:
    """The network's single-shot segmentation of the frame, at full resolution, computed alone as a single-shot
    network runs: UncOS's working frame, table and foreground, then the network's clusters at the middle bandwidth
    (:meth:`~eos_pomdp.perception.net.NetSegmenter.single_shot`), none of UncOS's other work."""
    from eos_pomdp.perception.net import NetSegmenter

    seg = uncos.segmenter if isinstance(uncos.segmenter, NetSegmenter) else NetSegmenter()  # the network loads once
    rgb_w, depth_w, K_w, table, fg, fg_full = uncos.frame(rgb, depth, K)
    return _full_label(fg_full, np.where(fg, seg.single_shot(rgb_w, depth_w, K_w, table=table), 0))


def run_methods(uncos: UncOS, rgb, depth, K, *, methods=METHODS, seed: int = 0,
                gt_label: np.ndarray | None = None) -> dict[str, tuple[np.ndarray, float]]:
    """Run the named methods on one image. Returns ``{name: (label H×W int32, seconds)}``; the seconds of each
    method include the shared stage it needs (table, embedding, dense and top-down masks) plus its own; ``net``'s
    are its own run from the frame (table, foreground, network, one bandwidth).
    ``gt_label`` (H×W) is needed by ``oracle_uncos`` only."""
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ConfigError(f"unknown methods {unknown}; known: {', '.join(METHODS)}")
    if "oracle_uncos" in methods and gt_label is None:
        raise InputError("oracle_uncos needs the ground-truth label image (gt_label)")
    out: dict[str, tuple[np.ndarray, float]] = {}
    if "net" in methods:  # alone, from the frame: a single-shot network shares none of UncOS's stage
        t = time.perf_counter()
        out["net"] = (net_label(uncos, rgb, depth, K), time.perf_counter() - t)
    if not set(methods) - {"net"}:
        return out
    t0 = time.perf_counter()
    trace = uncos.observe(rgb, depth, K)
    shared = time.perf_counter() - t0

    def timed(name, fn):
        t = time.perf_counter()
        value = fn()
        return value, shared + time.perf_counter() - t

    simple = {"dense": lambda: dense_label(trace),
              "cluster": lambda: cluster_label(trace, uncos.config.iom_threshold),
              "per_pixel_ml": lambda: per_pixel_label(trace),
              "topdown": lambda: topdown_label(trace)}
    for name in methods:
        if name in simple:
            out[name] = timed(name, simple[name])
    if {"uncos", "uncos_no_bootstrap", "uncos_counted", "oracle_uncos"} & set(methods):
        result, secs = timed("uncos", lambda: uncos.hypotheses(trace, seed=seed))
        if "uncos" in methods:
            out["uncos"] = (result.most_likely(), secs)
        for name, key in (("uncos_no_bootstrap", "score"), ("uncos_counted", "share")):
            if name in methods:  # each region's hypothesis of the highest score, or of the largest plain share
                choice = tuple(int(np.argmax([getattr(h, key) for h in r.hypotheses])) for r in result.regions)
                out[name] = (result.label_image(choice), secs)
        if "oracle_uncos" in methods:
            out["oracle_uncos"] = (result.label_image(result.oracle(gt_label)), secs)
    for name, kw in (("uncos_no_topdown", dict(use_topdown=False)),
                     ("uncos_no_topdown_no_depth", dict(use_topdown=False, flat_filter=False))):
        if name in methods:
            result, secs = timed(name, lambda: uncos.hypotheses(trace, seed=seed, **kw))
            out[name] = (result.most_likely(), secs)
    return {name: out[name] for name in methods}


__all__ = ["METHODS", "run_methods", "dense_label", "cluster_label", "per_pixel_label", "topdown_label", "net_label"]
