"""World-model fidelity: a simulated push outcome against the observed one, and whether a ranking of hypothesis worlds
puts the right one first (evaluation only: the ground truth that says which is right never reaches the method).

- Depth: per world, the absolute difference between its rendered depth and the observed depth over a set of pixels
  (both valid, > 0): median, mean and the share within a tolerance (1 cm).
- Motion: a predicted and an observed rigid motion of one object compared where they move the same point (its
  centroid): the distance between the two images of the point and the angle of the relative rotation.
- Identification: given each hypothesis' closeness to the ground truth and a ranking score, the credit of the
  ranking's first place — the share of the hypotheses tied for first that are tied for closest (1 or 0 without
  ties; a ranking that cannot tell them apart earns what a uniform draw among its tied first places would).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eos_pomdp.errors import InputError

#: Depth error (m) under which a pixel counts as predicted right.
WITHIN_M = 0.01
#: Scores closer than this count as tied.
TIE = 1e-9


@dataclasses.dataclass(frozen=True)
class DepthErrors:
    """Per world of W: ``pixels`` (W,) int, the pixels compared; ``median`` and ``mean`` (W,) absolute depth error
    (m; NaN where no pixel was compared); ``within`` (W,) the share of pixels within the tolerance (NaN likewise)."""

    pixels: np.ndarray
    median: np.ndarray
    mean: np.ndarray
    within: np.ndarray


def depth_errors(predicted: np.ndarray, observed: np.ndarray, pixels: np.ndarray, *,
                 tolerance: float = WITHIN_M) -> DepthErrors:
    """|predicted − observed| of W worlds' depth ``predicted`` (W, h, w) against ``observed`` (h, w) (metres, 0 =
    missing) over the h×w bool ``pixels``, where both are valid."""
    predicted, observed = np.asarray(predicted, np.float64), np.asarray(observed, np.float64)
    pixels = np.asarray(pixels, bool)
    if predicted.ndim != 3 or predicted.shape[1:] != observed.shape or pixels.shape != observed.shape:
        raise InputError(f"depth_errors wants predicted (W, h, w), observed and pixels (h, w); got "
                         f"{predicted.shape}, {observed.shape}, {pixels.shape}")
    n, med, mean, within = [], [], [], []
    for d in predicted:
        err = np.abs(d - observed)[pixels & (d > 0) & (observed > 0)]
        n.append(err.size)
        med.append(np.median(err) if err.size else np.nan)
        mean.append(err.mean() if err.size else np.nan)
        within.append((err <= tolerance).mean() if err.size else np.nan)
    return DepthErrors(np.array(n, np.int64), np.array(med), np.array(mean), np.array(within))


def pooled_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """An H×W bool ``mask`` pooled to ``shape`` = (h, w) by whole blocks: a pixel is in where at least half of its
    block is (as :func:`~eos_pomdp.tracking.downsample_depth` pools depth)."""
    mask = np.asarray(mask, bool)
    (H, W), (h, w) = mask.shape, shape
    if h < 1 or w < 1 or H % h or W % w:
        raise InputError(f"mask {W}x{H} does not pool to {w}x{h} by whole factors")
    return mask.reshape(h, H // h, w, W // w).mean(axis=(1, 3)) >= 0.5


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """(…) radians in [0, π]: the angle of rotation matrices (…, 3, 3), from atan2 (accurate near 0 and π)."""
    R = np.asarray(R, np.float64)
    axis = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    return np.arctan2(0.5 * np.linalg.norm(axis, axis=-1), 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0))


def motion_errors(predicted: np.ndarray, observed: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(translation (N,) in the units of ``points``, rotation (N,) radians): N predicted and observed rigid motions
    (N, 4, 4), one frame) compared at ``points`` (N, 3) of that frame: |T_pred·p − T_obs·p| and the angle of
    R_predᵀ·R_obs."""
    predicted, observed = np.asarray(predicted, np.float64), np.asarray(observed, np.float64)
    points = np.asarray(points, np.float64)
    if predicted.shape != observed.shape or predicted.shape[1:] != (4, 4) or points.shape != (len(predicted), 3):
        raise InputError(f"motion_errors wants two (N, 4, 4) stacks and (N, 3) points; got {predicted.shape}, "
                         f"{observed.shape}, {points.shape}")
    moved = lambda T: np.einsum("nij,nj->ni", T[:, :3, :3], points) + T[:, :3, 3]  # noqa: E731
    translation = np.linalg.norm(moved(predicted) - moved(observed), axis=-1)
    rotation = rotation_angle(np.swapaxes(predicted[:, :3, :3], -1, -2) @ observed[:, :3, :3])
    return translation, rotation


def first_place_credit(closeness: np.ndarray, ranking: np.ndarray) -> float:
    """In [0, 1]: of the hypotheses that ``ranking`` (H,) puts first (ties within :data:`TIE`; NaN ranks last),
    the share that ``closeness`` (H,) puts first too (its ties alike)."""
    closeness, ranking = np.asarray(closeness, np.float64), np.asarray(ranking, np.float64)
    if closeness.ndim != 1 or closeness.shape != ranking.shape or not len(closeness):
        raise InputError(f"first_place_credit wants two non-empty (H,) arrays; got {closeness.shape}, "
                         f"{ranking.shape}")
    ranking = np.where(np.isnan(ranking), -np.inf, ranking)
    top = ranking == ranking.max()
    if np.isfinite(ranking.max()):
        top = ranking >= ranking.max() - TIE
    closest = closeness >= closeness.max() - TIE
    return float((top & closest).sum() / top.sum())


__all__ = ["TIE", "WITHIN_M", "DepthErrors", "depth_errors", "first_place_credit", "motion_errors", "pooled_mask",
           "rotation_angle"]
