"""Calibration of the belief's region posteriors against the ground truth (evaluation only).

For every uncertain region of a belief (a valid region with at least two valid hypotheses; one with a single
hypothesis is trivially "right"), the pair (p, hit): p is the normalised weight of its most likely hypothesis
(highest ``log_weight``), hit whether that hypothesis is the closest to the ground truth — the highest mean
Hungarian-matched IoU of its objects' masks with the ground-truth objects of the region
(:func:`~eos_pomdp.eval.matching.region_objects`, :func:`~eos_pomdp.eval.matching.matched_overlap`); a
hypothesis tied with the closest counts as closest. Pooled pairs give the reliability diagram (equal-width bins of
p: the mean p against the fraction of hits), the expected calibration error ECE = Σ_b (n_b / N)·|hits_b − p_b| and
the Brier score mean (p − hit)².
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eos_pomdp.errors import InputError
from eos_pomdp.eval.matching import matched_overlap, region_objects

#: Bins of the reliability diagram and of the ECE (equal width on [0, 1]).
DEFAULT_BINS = 10


@dataclasses.dataclass(frozen=True)
class Reliability:
    """The reliability diagram of N (p, hit) pairs in B equal-width bins of p. ``edges`` [B+1]; ``count`` [B] int,
    pairs per bin; ``confidence`` [B] their mean p; ``accuracy`` [B] their fraction of hits (NaN for empty bins)."""

    edges: np.ndarray
    count: np.ndarray
    confidence: np.ndarray
    accuracy: np.ndarray

    @property
    def ece(self) -> float:
        """Expected calibration error: Σ_b (n_b / N)·|accuracy_b − confidence_b|."""
        full = self.count > 0
        gap = np.abs(self.accuracy[full] - self.confidence[full])
        return float((self.count[full] * gap).sum() / self.count.sum())

    def to_dict(self) -> dict:
        """JSON-able: lists, NaN (empty bin) as None."""
        plain = lambda x: [None if np.isnan(v) else float(v) for v in x]  # noqa: E731
        return {"edges": self.edges.tolist(), "count": self.count.tolist(),
                "confidence": plain(self.confidence), "accuracy": plain(self.accuracy)}

    @classmethod
    def from_dict(cls, d: dict) -> "Reliability":
        nan = lambda x: np.array([np.nan if v is None else v for v in x], float)  # noqa: E731
        return cls(np.array(d["edges"], float), np.array(d["count"], int), nan(d["confidence"]), nan(d["accuracy"]))


def check_pairs(p, hit) -> tuple[np.ndarray, np.ndarray]:
    """(p, hit) as float arrays [N]; raises :class:`InputError` unless they are N >= 1 probabilities in [0, 1]
    and N outcomes 0/1."""
    p, hit = np.asarray(p, float).ravel(), np.asarray(hit, float).ravel()
    if p.shape != hit.shape:
        raise InputError(f"{p.size} probabilities but {hit.size} outcomes")
    if not p.size:
        raise InputError("calibration needs at least one (probability, outcome) pair")
    if np.any(~np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        raise InputError("probabilities must lie in [0, 1]")
    if np.any((hit != 0) & (hit != 1)):
        raise InputError("outcomes must be 0 or 1")
    return p, hit


def reliability(p, hit, bins: int = DEFAULT_BINS) -> Reliability:
    """The reliability diagram of probabilities ``p`` [N] in [0, 1] and outcomes ``hit`` [N] (bool or 0/1) in
    ``bins`` equal-width bins; bin b holds b/B ≤ p < (b+1)/B, the last one p = 1 too."""
    if bins < 1:
        raise InputError(f"calibration needs bins >= 1, got {bins}")
    p, hit = check_pairs(p, hit)
    which = np.minimum((p * bins).astype(int), bins - 1)
    count = np.bincount(which, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        confidence = np.bincount(which, p, minlength=bins) / count
        accuracy = np.bincount(which, hit, minlength=bins) / count
    return Reliability(np.linspace(0.0, 1.0, bins + 1), count, confidence, accuracy)


def expected_calibration_error(p, hit, bins: int = DEFAULT_BINS) -> float:
    """ECE of ``p`` against ``hit`` over ``bins`` equal-width bins (see :class:`Reliability`)."""
    return reliability(p, hit, bins).ece


def brier_score(p, hit) -> float:
    """Mean squared difference between the probabilities ``p`` and the outcomes ``hit`` (0/1)."""
    p, hit = check_pairs(p, hit)
    return float(np.mean((p - hit) ** 2))


#: The keys of :func:`calibration_figures`.
FIGURES = ("ece", "brier", "reliability")


def calibration_figures(p, hit, bins: int = DEFAULT_BINS) -> dict:
    """``{"ece", "brier", "reliability"}`` of ``p`` against ``hit`` (the diagram as :meth:`Reliability.to_dict`)."""
    rel = reliability(p, hit, bins)
    return {"ece": rel.ece, "brier": brier_score(p, hit), "reliability": rel.to_dict()}


def calibrated_figures(p, hit, calibration, bins: int = DEFAULT_BINS) -> dict:
    """``calibration_pairs`` and :func:`calibration_figures` of the (p, hit) pairs, of the weights and
    (``*_calibrated``) of the weights through ``calibration`` (a callable on an array of weights), what the belief
    reports; the ``*_calibrated`` figures are None where ``calibration`` is None (no map for these weights)."""
    if calibration is None:
        calibrated = dict.fromkeys(FIGURES)
    else:
        calibrated = calibration_figures(np.asarray(calibration(np.asarray(p)), np.float64), hit, bins)
    return {"calibration_pairs": len(p), **calibration_figures(p, hit, bins),
            **{f"{k}_calibrated": v for k, v in calibrated.items()}}


def closest_hypothesis(hypotheses, gt_label: np.ndarray, area: np.ndarray) -> tuple[int, np.ndarray]:
    """(index of the closest, [H] scores) of ``hypotheses`` (a sequence of [k,H,W] bool mask stacks, one per
    hypothesis of a region) against the ground-truth objects of ``area`` in ``gt_label``: the mean
    Hungarian-matched IoU of each; ties go to the first."""
    gt_masks = region_objects(gt_label, area)
    scores = np.array([matched_overlap(masks, gt_masks, "iou") for masks in hypotheses])
    return int(np.argmax(scores)), scores


def region_posterior_pairs(belief, gt_label: np.ndarray) -> list[tuple[float, bool]]:
    """(p, hit) of every uncertain region of ``belief`` (a full :class:`~eos_pomdp.belief.FactoredBelief`, with its
    masks and region areas) against the ground-truth labels ``gt_label`` (H×W) of the same frame."""
    masks, areas = np.asarray(belief.masks), np.asarray(belief.region_area)
    log_weight = np.asarray(belief.log_weight, np.float64)
    out = []
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        slots = belief.hypothesis_slots(int(r))
        if len(slots) < 2:
            continue
        lw = log_weight[r, [j for j, _ in slots]]
        w = np.exp(lw - lw.max())
        w /= w.sum()
        top = int(np.argmax(w))
        _, scores = closest_hypothesis([masks[objs] for _, objs in slots], gt_label, areas[r])
        out.append((float(w[top]), bool(scores[top] >= scores.max() - 1e-9)))
    return out


__all__ = ["DEFAULT_BINS", "FIGURES", "Reliability", "brier_score", "calibrated_figures", "calibration_figures",
           "check_pairs", "closest_hypothesis", "expected_calibration_error", "region_posterior_pairs", "reliability"]
