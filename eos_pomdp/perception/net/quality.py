"""A cluster's quality: how likely the network's cluster is one whole object, predicted from the cluster alone.

SAM scores each mask by a predicted IoU; the centre votes' clusters get a score of that kind from a logistic model over
features the network's outputs give every cluster (no ground truth): its bandwidth and persistence, its foreground
probability, its size, how tight its votes gather, how much of its outline cuts through a continuous foreground
surface (a fragment of an object) rather than stepping down to what lies behind it (an object's edge), and how
many finer clusters it unites (a merge of neighbours). ``fit_mask_quality`` fits it by the cross-entropy against
whether each cluster of a labelled set reaches IoU :data:`QUALITY_IOU` with its best-matching object (``eos-pomdp
fit mask-quality``, on fitting seeds); the package's ``weights/mask_quality.json`` is that fit for the shipped
weights.
"""

from __future__ import annotations

import dataclasses
import json
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import scipy.optimize
import scipy.special

from eos_pomdp.errors import CheckpointError, ConfigError
from eos_pomdp.perception.masks import areas, intersections, label_image, pixel_pairs

FEATURES = ("level", "persistence", "fg_mean", "fg_low", "log_area", "vote_spread", "extent", "cut", "edge",
            "unites", "solidity", "seam_continuous", "seam_step")
"""Per cluster: its bandwidth's index over the coarsest's (0 fine … 1 coarse); the share of bandwidths that find
it; the mean and 10th percentile of its foreground probability; log10 of its area as a fraction of the image; the
RMS distance of its votes from their mean over its bandwidth; the largest spread of its points (m, 2·RMS along
the principal axis); of the pixel pairs across its outline, the share whose outer pixel is voting foreground
within ``CONTINUOUS_DEPTH`` of the inner one (a cut through a surface) and the share whose outer pixel lies more
than ``EDGE_DEPTH`` behind (an occluding edge); the number of finest clusters with more than half their area in
it, minus one; its area over its convex hull's; and, of the pixel pairs across the seams between the finest
clusters it unites, the share whose votes lie within ``SEAM_JUMP`` of each other (one object's vote field running
on across a seam where its votes fell short) and the share whose depths differ by more than ``CONTINUOUS_DEPTH``
(two surfaces: two objects side by side or one on another); 1 and 0 where it unites none."""

QUALITY_IOU = 0.7
"""A cluster counts as an object when its IoU with its best-matching object reaches this: a merge of two objects
of equal size reaches 0.5, a half of one 0.5. The model predicts the probability of that, not the IoU itself: fitted
to the IoU, UncOS's scored weighting picked merges and lost 8.4 and 5.3 points on the development sets."""

CONTINUOUS_DEPTH = 0.006  # m: neighbours this close in depth lie on one surface (sensor noise is ~2 mm at 0.7 m)
EDGE_DEPTH = 0.015  # m: an outer neighbour this far behind is what the object occludes
SEAM_JUMP = 0.005  # m: neighbours' votes this close run on across a seam (the network segmenter's join_distance)


def cluster_features(masks: np.ndarray, level_of: np.ndarray, persistence: np.ndarray, fg: np.ndarray,
                     depth: np.ndarray, votes: np.ndarray, points: np.ndarray, voting: np.ndarray,
                     bandwidths: tuple[float, ...], overlaps: np.ndarray | None = None) -> np.ndarray:
    """M×len(FEATURES) float64 features of the clusters ``masks`` (M×H×W bool; ``level_of`` (M,) bandwidth index,
    ``persistence`` (M,) count of bandwidths) given the foreground probability ``fg`` (H×W), ``depth`` (H×W m),
    each pixel's vote ``votes`` and point ``points`` (H×W×3, camera frame, m) and the voting pixels ``voting``
    (H×W bool). ``overlaps``: the masks' M×M pixel overlaps where the caller has them (the segmenter counts them
    from its label images, :func:`~eos_pomdp.perception.masks.label_intersections`)."""
    M = len(masks)
    out = np.zeros((M, len(FEATURES)))
    if M == 0:
        return out
    H, W = depth.shape
    n_levels = len(bandwidths)
    # pixel pairs across every outline, counted for all masks at once: right and down neighbours, both directions
    cut = np.zeros(M, int)
    edge = np.zeros(M, int)
    total = np.zeros(M, int)
    for a, b in [(np.s_[:, :-1], np.s_[:, 1:]), (np.s_[:-1, :], np.s_[1:, :])]:
        for inner, outer in ((a, b), (b, a)):
            across = (masks[(slice(None), *inner)] & ~masks[(slice(None), *outer)]).reshape(M, -1)
            d_in, d_out = depth[inner].ravel(), depth[outer].ravel()
            continuous = (d_in > 0) & (d_out > 0) & voting[outer].ravel() & (np.abs(d_out - d_in) < CONTINUOUS_DEPTH)
            behind = ~(d_out > 0) | (d_out - d_in > EDGE_DEPTH)
            total += across.sum(1)
            cut += (across & continuous).sum(1)
            edge += (across & behind).sum(1)
    finest = level_of == 0
    if overlaps is None:
        area, in_finest = areas(masks), intersections(masks, masks[finest])
    else:
        area, in_finest = np.diag(overlaps), overlaps[:, finest]
    unites = np.maximum((in_finest > 0.5 * area[finest][None, :]).sum(1) - 1, 0)
    seam_continuous, seam_step = _seams(masks, masks[finest], votes, depth)
    for i, m in enumerate(masks):
        f = fg[m]
        v = votes[m]
        centred = points[m] - points[m].mean(0)
        spread = np.sqrt(np.linalg.eigvalsh(centred.T @ centred / max(len(centred), 1))[-1]) * 2.0
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        hull = cv2.contourArea(cv2.convexHull(np.concatenate(contours))) if contours else 0.0
        out[i] = (level_of[i] / max(n_levels - 1, 1), persistence[i] / n_levels, f.mean(), np.percentile(f, 10),
                  np.log10(area[i] / (H * W)), np.sqrt(((v - v.mean(0)) ** 2).sum(1).mean()) / bandwidths[level_of[i]],
                  spread, cut[i] / max(total[i], 1), edge[i] / max(total[i], 1), unites[i],
                  min(area[i] / max(hull, 1.0), 1.0), seam_continuous[i], seam_step[i])
    return out


def _seams(masks: np.ndarray, finest: np.ndarray, votes: np.ndarray, depth: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """Per mask, over the pixel pairs inside it one or two pixels apart along a row or a column that lie in two
    different ``finest`` clusters (its inner seams; two pixels apart bridge a hair-line seam whose pixels neither
    cluster took): the share whose ``votes`` lie within :data:`SEAM_JUMP` and the share whose ``depth`` differs by
    more than :data:`CONTINUOUS_DEPTH`; 1 and 0 for a mask without inner seams."""
    M, H, W = masks.shape
    label = label_image(finest, (H, W)).reshape(-1)
    flat, field, z = masks.reshape(M, -1), votes.reshape(-1, 3), depth.reshape(-1)
    inner, close, step = [], [], []
    for p, q in pixel_pairs((H, W), gaps=(1, 2)):
        seam = (label[p] > 0) & (label[q] > 0) & (label[p] != label[q])
        p, q = p[seam], q[seam]
        inner.append(flat[:, p] & flat[:, q])
        close.append(np.linalg.norm(field[p] - field[q], axis=1) < SEAM_JUMP)
        step.append(np.abs(z[p] - z[q]) > CONTINUOUS_DEPTH)
    inner, close, step = np.concatenate(inner, 1), np.concatenate(close), np.concatenate(step)
    n = inner.sum(1)
    return (np.where(n > 0, (inner & close).sum(1) / np.maximum(n, 1), 1.0),
            np.where(n > 0, (inner & step).sum(1) / np.maximum(n, 1), 0.0))


def default_quality_path() -> Path:
    """The fit shipped with the package, for the shipped weights."""
    return Path(str(resources.files("eos_pomdp.perception.net") / "weights" / "mask_quality.json"))


def quality_samples(segmenter, frames, work_max_side: int, table_config) -> tuple[np.ndarray, np.ndarray]:
    """``(features, iou)`` of every cluster ``segmenter`` (a :class:`~.backend.NetSegmenter`) finds on ``frames``
    (objects with ``rgb``, ``depth``, ``K`` and a ``label``), each image taken at UncOS's working resolution
    ``work_max_side`` with the table fitted by ``table_config``: the features and the IoU of each cluster with the
    label's object it overlaps best."""
    from eos_pomdp.camera import validate_rgbd
    from eos_pomdp.perception.masks import iou_matrix, working_frame

    X, Y = [], []
    for frame in frames:
        rgb, depth, K = validate_rgbd(frame.rgb, frame.depth, frame.K)
        rgb_w, depth_w, K_w, table = working_frame(rgb, depth, K, work_max_side, config=table_config)
        segmenter.set_image(rgb_w, depth_w, K_w, table=table)
        masks = segmenter.cluster_masks
        label = cv2.resize(np.asarray(frame.label, np.int32), depth_w.shape[::-1], interpolation=cv2.INTER_NEAREST)
        objects = np.array([label == k for k in np.unique(label) if k > 0], bool).reshape(-1, *label.shape)
        X.append(segmenter.cluster_features())
        Y.append(iou_matrix(masks, objects).max(1) if len(objects) and len(masks) else np.zeros(len(masks)))
    return np.concatenate(X) if X else np.zeros((0, len(FEATURES))), np.concatenate(Y) if Y else np.zeros(0)


@dataclasses.dataclass(frozen=True)
class MaskQuality:
    """A logistic model of the probability that a cluster is an object (IoU >= ``fit["iou"]`` with its best-matching
    one): ``sigmoid(((x - mean) / scale) · coef + bias)`` over the features :data:`FEATURES`. ``fit`` records what it
    was fitted on: the data, the threshold and ``weights_sha256``, the checksum of the network's weights whose
    clusters it scores."""

    mean: tuple[float, ...]
    scale: tuple[float, ...]
    coef: tuple[float, ...]
    bias: float
    fit: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        n = len(FEATURES)
        if not (len(self.mean) == len(self.scale) == len(self.coef) == n):
            raise ConfigError(f"MaskQuality needs {n} means, scales and coefficients (one per feature)")
        if not all(np.isfinite([*self.mean, *self.scale, *self.coef, self.bias])) or min(self.scale) <= 0:
            raise ConfigError("MaskQuality's numbers must be finite and its scales positive")

    def __call__(self, features: np.ndarray) -> np.ndarray:
        z = (np.asarray(features, float) - np.asarray(self.mean)) / np.asarray(self.scale)
        return scipy.special.expit(z @ np.asarray(self.coef) + self.bias)

    def scores(self, features: np.ndarray, iou: np.ndarray) -> dict:
        """How well the model predicts whether clusters reach the threshold: mean log score (nats), Brier score,
        and the rank correlation of its prediction with the IoU, beside that of persistence × mean foreground."""
        from scipy.stats import spearmanr

        y = np.asarray(iou, float) >= self.fit.get("iou", QUALITY_IOU)
        p = np.clip(self(features), 1e-6, 1 - 1e-6)
        base = features[:, FEATURES.index("persistence")] * features[:, FEATURES.index("fg_mean")]
        return {"clusters": int(len(y)), "log_score": float(-np.mean(np.where(y, np.log(p), np.log(1 - p)))),
                "brier": float(np.mean((p - y) ** 2)), "spearman": float(spearmanr(p, iou)[0]),
                "spearman_unfitted": float(spearmanr(base, iou)[0])}

    @classmethod
    def load(cls, path: str | Path, weights_sha256: str | None = None) -> "MaskQuality":
        """The model in ``path``; with ``weights_sha256``, one fitted for those weights (else
        :class:`CheckpointError`)."""
        try:
            d = json.loads(Path(path).read_text())
        except (OSError, ValueError) as e:
            raise CheckpointError(f"cannot read the mask-quality file {path}: {e}") from e
        if d.get("features") != list(FEATURES):
            raise CheckpointError(f"the mask-quality file {path} is for the features {d.get('features')}, "
                                  f"not {list(FEATURES)}")
        try:
            model = cls(tuple(d["mean"]), tuple(d["scale"]), tuple(d["coef"]), float(d["bias"]), d.get("fit", {}))
        except (KeyError, TypeError, ValueError, ConfigError) as e:
            raise CheckpointError(f"the mask-quality file {path} is malformed: {e}") from e
        fitted_for = model.fit.get("weights_sha256")
        if weights_sha256 is not None and fitted_for != weights_sha256:
            raise CheckpointError(f"the mask-quality file {path} was fitted for the weights {fitted_for!r}, not "
                                  f"the network's {weights_sha256!r}: fit one for these weights "
                                  f"(eos-pomdp fit mask-quality) or score clusters without one (quality=None)")
        return model


def fit_mask_quality(features: np.ndarray, iou: np.ndarray, *, threshold: float = QUALITY_IOU, l2: float = 1e-3,
                     fit: dict | None = None) -> MaskQuality:
    """The logistic model with the least mean cross-entropy against whether ``iou`` (N,) reaches ``threshold``, on
    ``features`` (N×len(FEATURES)), with an L2 penalty ``l2`` on the standardised coefficients (L-BFGS)."""
    x = np.asarray(features, float)
    y = (np.asarray(iou, float) >= threshold).astype(float)
    if x.ndim != 2 or x.shape[1] != len(FEATURES) or len(x) != len(y) or len(x) < 2 * len(FEATURES):
        raise ConfigError(f"fit_mask_quality needs N×{len(FEATURES)} features and N IoUs, N >= {2 * len(FEATURES)}")
    mean, scale = x.mean(0), np.maximum(x.std(0), 1e-6)
    z = (x - mean) / scale

    def loss(theta):
        logit = z @ theta[:-1] + theta[-1]
        p = scipy.special.expit(logit)
        value = np.mean(np.logaddexp(0, logit) - y * logit) + l2 * theta[:-1] @ theta[:-1]
        grad = np.append(z.T @ (p - y) / len(y) + 2 * l2 * theta[:-1], np.mean(p - y))
        return value, grad

    theta = scipy.optimize.minimize(loss, np.zeros(z.shape[1] + 1), jac=True, method="L-BFGS-B").x
    return MaskQuality(tuple(mean.tolist()), tuple(scale.tolist()), tuple(theta[:-1].tolist()), float(theta[-1]),
                       {"iou": threshold, "clusters": len(y), "objects": int(y.sum())} | dict(fit or {}))


def fit_mask_quality_on(data: list[str], *, weights: str | None = None, threshold: float | None = None,
                        check: list[str] | None = None, short_votes: tuple[float, float] | None = None,
                        progress: bool = True) -> dict:
    """Fit :class:`MaskQuality` on the clusters the network with ``weights`` (default: the shipped ones) finds on
    the labelled datasets ``data`` (UncOS's working resolution and table fit); ``check``: datasets scored with the
    fit too (``held_out``). ``short_votes`` ``(gain, cap)``: every image is read twice, as it is and with the
    network's offsets shortened so (``NetSegmenterConfig.short_votes``), so that the model learns what the slices
    of an object whose votes fell short look like. Returns the file's content, which :meth:`MaskQuality.load`
    reads."""
    from tqdm import tqdm

    from eos_pomdp.errors import InputError
    from eos_pomdp.eval.datasets import open_dataset
    from eos_pomdp.perception.net.backend import NetSegmenter, NetSegmenterConfig
    from eos_pomdp.perception.net.weights import weights_checksum
    from eos_pomdp.perception.uncos import UncOSConfig

    uncos = UncOSConfig()
    config = NetSegmenterConfig(weights=weights, quality=None)
    readings = [config] + ([] if short_votes is None else [dataclasses.replace(config, short_votes=short_votes)])

    def samples(dirs: list[str], segmenter: NetSegmenter) -> tuple[np.ndarray, np.ndarray, list[dict]]:
        """The clusters' features and IoUs over the datasets ``dirs``, read one frame at a time, and each dataset's
        folder name with the range of its scene seeds (the seed protocol's sets)."""
        datasets = [open_dataset(d) for d in dirs]
        seeds: list[list[int]] = [[] for _ in dirs]

        def frames():
            for k, ds in enumerate(datasets):
                for frame in ds:
                    if frame.label is None:
                        raise InputError(f"fitting the mask quality needs labelled images; frame {frame.name} of "
                                         f"{dirs[k]} has no label")
                    if frame.spec and "seed" in frame.spec:
                        seeds[k].append(int(frame.spec["seed"]))
                    yield frame

        if not sum(map(len, datasets)):
            raise InputError(f"fitting the mask quality needs labelled images; {', '.join(map(str, dirs))} holds none")
        x, iou = quality_samples(segmenter, tqdm(frames(), total=sum(map(len, datasets)), desc="mask quality",
                                                 disable=not progress), uncos.work_max_side, uncos.table)
        described = [{"name": Path(d).name} | ({"seeds": [min(s), max(s)]} if s else {}) for d, s in zip(dirs, seeds)]
        return x, iou, described

    read = [samples(data, NetSegmenter(c)) for c in readings]
    x, iou, described = np.concatenate([r[0] for r in read]), np.concatenate([r[1] for r in read]), read[0][2]
    stress = {} if short_votes is None else {"short_votes": list(readings[1].short_votes)}
    model = fit_mask_quality(x, iou, threshold=QUALITY_IOU if threshold is None else threshold,
                             fit={"data": described, "weights_sha256": weights_checksum(weights)} | stress)
    content = {"features": list(FEATURES)} | dataclasses.asdict(model) | {"fitted": model.scores(x, iou)}
    if check:
        x_check, iou_check, described_check = samples(check, NetSegmenter(config))
        content["held_out"] = {"data": described_check} | model.scores(x_check, iou_check)
    return content


__all__ = ["FEATURES", "QUALITY_IOU", "MaskQuality", "cluster_features", "default_quality_path", "fit_mask_quality",
           "fit_mask_quality_on", "quality_samples"]
