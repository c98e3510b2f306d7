"""The learned segmentation network behind the perception interfaces: ``SEGMENTERS["net"]`` and ``DETECTORS["net"]``.

``set_image`` runs the network once (the analogue of SAM's image embedding) and clusters the centre votes of the
pixels that the network calls foreground and that lie over the fitted table's hull (not the floor or furniture
beyond) at each of ``bandwidths`` (fine to coarse, metres). A point prompt returns the clusters that
contain it, one per bandwidth, smallest first, de-duplicated: where two objects' votes lie close (a flush pair, a
stack) the fine answer holds the objects and the coarse one their union, so UncOS sees the doubt. ``generate``
returns every distinct cluster. A cluster's score is the probability that it is one whole object, predicted from its
features by the fitted :class:`~eos_pomdp.perception.net.quality.MaskQuality` (``quality``); without one, its
persistence, the share of the bandwidths that find it (a cluster every bandwidth agrees on is one object at every
granularity), times its mean foreground probability. With the fitted model, clusters it scores below
``min_quality`` are not offered: fragments of objects and patches of table are then left out of every reading.

The top-down detector keeps only the clusters that every bandwidth agrees on (one object at every granularity) and
whose pixels the network is sure are foreground.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from eos_pomdp.camera import pixel_grid_points, validate_rgbd
from eos_pomdp.errors import ConfigError
from eos_pomdp.perception.base import DETECTORS, SEGMENTERS, image_key
from eos_pomdp.perception.masks import iou_from_intersections, label_intersections, working_frame
from eos_pomdp.perception.net.cluster import cluster_labels, join_continuous
from eos_pomdp.perception.net.quality import MaskQuality, cluster_features, default_quality_path
from eos_pomdp.perception.net.weights import weights_checksum
from eos_pomdp.perception.table import TableConfig, TablePlane, over_table_mask
from eos_pomdp.validate import is_real


@dataclasses.dataclass(frozen=True)
class NetSegmenterConfig:
    """``weights``: a safetensors file (``None``: the weights shipped in the package). ``max_side``: the network runs
    at this longer side (its training resolution): a larger frame is brought down to it, a smaller one up.
    ``bandwidths`` (m): mean-shift bandwidths, fine to coarse. ``fg_threshold``: foreground probability above which
    a pixel votes. ``min_area``: smallest cluster, as a fraction of the image. ``duplicate_iou``: clusters of two
    bandwidths this alike are one answer. ``topdown_fg``: the top-down detector's least mean foreground probability.
    ``quality``: how a cluster is scored: ``"shipped"`` (default) by the package's :class:`~.quality.MaskQuality`
    fit when the weights are the shipped ones, else as with ``None``; ``None`` by persistence × mean foreground
    probability; a path, by the mask-quality file there (``eos-pomdp fit mask-quality``), which must have been
    fitted for these weights. ``min_quality``: with a mask-quality model, clusters it scores below this are not
    offered to prompts or ``generate`` (a cluster the model gives less than a one-in-ten chance of being one whole
    object is a fragment or a patch of table; 0.1 chosen on the development sets, ``docs/segmenter.md``); ``None``:
    every cluster. ``join_distance`` / ``join_fine`` (m) and ``join_share``: at each bandwidth, two clusters are
    joined where at least ``join_share`` of the neighbouring pixel pairs along their border have votes closer than
    ``join_distance`` (``join_fine`` at the finest bandwidth; :func:`~.cluster.join_continuous`: a vote field that
    runs on across a border is one object's, whose offsets fell short of its centre); the finest bandwidth's
    distance lies below the vote jump at a flush pair's hair-line seam (3–5 mm), so that its clusters keep the
    pair apart; ``join_distance`` ``None``: mean shift's clusters as they are (chosen on development sets with and
    without short votes, ``docs/segmenter.md``). ``short_votes`` ``(gain, cap)``: a
    stress test, not a setting: the predicted offsets are scaled by ``gain`` and their length capped at ``cap`` (m),
    the failure measured on real images, whose votes fall short of large objects' centres (``docs/segmenter.md``)."""

    weights: str | None = None
    max_side: int = 320
    bandwidths: tuple[float, ...] = (0.01, 0.02, 0.04)
    fg_threshold: float = 0.5
    min_area: float = 0.0008
    duplicate_iou: float = 0.9
    topdown_fg: float = 0.85
    quality: str | None = "shipped"
    min_quality: float | None = 0.1
    join_distance: float | None = 0.005
    join_share: float = 0.5
    join_fine: float = 0.0025
    short_votes: tuple[float, float] | None = None
    table: TableConfig = TableConfig()

    @property
    def join_distances(self) -> tuple[float, ...]:
        """The joining distance at each bandwidth: ``join_fine`` at the finest, ``join_distance`` at the others."""
        return (self.join_fine,) + (self.join_distance,) * (len(self.bandwidths) - 1)

    def __post_init__(self):
        object.__setattr__(self, "bandwidths", tuple(float(b) for b in self.bandwidths))
        if not self.bandwidths or any(b <= 0 for b in self.bandwidths) or list(self.bandwidths) != sorted(
                self.bandwidths):
            raise ConfigError(f"bandwidths must be positive and increasing, got {self.bandwidths}")
        for name in ("fg_threshold", "duplicate_iou", "topdown_fg"):
            if not 0 < getattr(self, name) < 1 + 1e-9:
                raise ConfigError(f"NetSegmenterConfig.{name} must lie in (0, 1], got {getattr(self, name)}")
        if self.min_quality is not None and not 0 <= self.min_quality < 1:
            raise ConfigError(f"NetSegmenterConfig.min_quality must lie in [0, 1) or be None, got {self.min_quality}")
        joins = self.join_distance is None or 0 < self.join_fine <= self.join_distance and 0 < self.join_share <= 1
        if not joins:
            raise ConfigError("NetSegmenterConfig needs 0 < join_fine <= join_distance (or join_distance None) and "
                              f"join_share in (0, 1], got {self.join_fine}, {self.join_distance} and {self.join_share}")
        if self.short_votes is not None:
            stress = tuple(self.short_votes) if isinstance(self.short_votes, (tuple, list)) else ()
            if not (len(stress) == 2 and all(is_real(v) for v in stress) and 0 < stress[0] <= 1 and stress[1] > 0):
                raise ConfigError("NetSegmenterConfig.short_votes is (gain in (0, 1], cap > 0 m), "
                                  f"got {self.short_votes!r}")
            object.__setattr__(self, "short_votes", tuple(float(v) for v in stress))
        if self.max_side < 32 or not 0 <= self.min_area < 0.5:
            raise ConfigError("NetSegmenterConfig.max_side must be >= 32 and min_area in [0, 0.5)")


class _Network:
    """The loaded network and its jit-compiled forward pass: ``(rgb, depth, K4, plane4) -> (fg prob, offsets)``."""

    def __init__(self, weights: str | None):
        import jax

        from eos_pomdp.perception.net.model import input_features
        from eos_pomdp.perception.net.weights import load_weights

        self.model, self.config, self.record = load_weights(weights)
        scale = self.config.offset_scale

        def forward(model, rgb, depth, K, plane):
            out = model(input_features(rgb, depth, K, plane))
            return jax.nn.sigmoid(out[0]), jax.numpy.moveaxis(out[1:4], 0, -1) * scale

        self._forward = jax.jit(forward)

    def __call__(self, rgb, depth, K, table: TablePlane) -> tuple[np.ndarray, np.ndarray]:
        K4 = np.array([K.fx, K.fy, K.cx, K.cy], np.float32)
        plane = np.array([*table.normal, table.offset], np.float32)
        fg, offset = self._forward(self.model, rgb, depth.astype(np.float32), K4, plane)
        return np.asarray(fg), np.asarray(offset)


_NETWORKS: dict[str | None, _Network] = {}


def _network(weights: str | None) -> _Network:
    """One loaded network per weights file in a process (loading and compiling cost seconds)."""
    if weights not in _NETWORKS:
        _NETWORKS[weights] = _Network(weights)
    return _NETWORKS[weights]


def _quality(config: NetSegmenterConfig) -> MaskQuality | None:
    """The cluster-quality model that ``config.quality`` names (see :class:`NetSegmenterConfig`)."""
    if config.quality is None or (config.quality == "shipped" and config.weights is not None):
        return None
    path = default_quality_path() if config.quality == "shipped" else config.quality
    return MaskQuality.load(path, weights_checksum(config.weights))


class NetSegmenter:
    """The network as a promptable segmenter (see the module docstring). One image at a time."""

    name = "net"

    def __init__(self, config: NetSegmenterConfig = NetSegmenterConfig(), **options):
        if options:
            config = dataclasses.replace(config, **options)
        if not isinstance(config, NetSegmenterConfig):
            raise ConfigError(f"config must be a NetSegmenterConfig, got {type(config).__name__}")
        self.config = config
        self.network = _network(config.weights)
        self.quality = _quality(config)
        self._image: dict | None = None

    def set_image(self, rgb, depth, K, *, table: TablePlane | None = None) -> None:
        rgb, depth, K = validate_rgbd(rgb, depth, K)
        key = image_key(rgb, depth, K, table)
        if self._image is not None and self._image["key"] == key:
            return
        cfg = self.config
        read = self._votes(rgb, depth, K, table)
        table, fg, xyz, offset, voting_mask = (read[k] for k in ("table", "fg", "xyz", "offset", "voting"))
        H, W = depth.shape
        levels = [self._level(read, i) for i in range(len(cfg.bandwidths))]
        masks = np.array([lab == k for lab in levels for k in range(1, lab.max() + 1)], bool).reshape(-1, H, W)
        level_of = np.array([i for i, lab in enumerate(levels) for _ in range(lab.max())], int)
        inter = label_intersections(levels)
        # clusters that are one answer, computed once
        alike = iou_from_intersections(inter, np.diag(inter), np.diag(inter)) >= cfg.duplicate_iou
        persistence = self._persistence(alike, level_of)
        fg_mean = np.array([fg[m].mean() for m in masks]).reshape(-1)
        self._image = dict(key=key, table=table, levels=levels, fg=fg, shape=(H, W), masks=masks,
                           level_of=level_of, overlaps=inter, alike=alike, persistence=persistence,
                           fg_mean=fg_mean, depth=depth, xyz=xyz, offset=offset, voting=voting_mask)
        self._image["scores"] = (fg_mean * persistence / len(cfg.bandwidths) if self.quality is None
                                 else self.quality(self.cluster_features()))
        # the floor applies to the fitted probability only (the unfitted score is another scale)
        floor = None if self.quality is None else cfg.min_quality
        self._image["offered"] = np.ones(len(masks), bool) if floor is None else self._image["scores"] >= floor

    def single_shot(self, rgb, depth, K, *, table: TablePlane | None = None) -> np.ndarray:
        """H×W int32: the single-shot segmentation of one frame (the middle bandwidth's clusters), computed alone,
        as a single-shot network runs: the same label image as :meth:`set_image` then :meth:`label_image`, without
        the other bandwidths and the clusters' scores, and without changing the image that prompts answer on."""
        rgb, depth, K = validate_rgbd(rgb, depth, K)
        return self._level(self._votes(rgb, depth, K, table), len(self.config.bandwidths) // 2)

    def _votes(self, rgb, depth, K, table: TablePlane | None) -> dict:
        """The network's reading of a validated frame at the frame's resolution: ``fg`` H×W foreground
        probability, ``offset`` H×W×3 centre offsets (m), ``xyz`` the pixels' points, ``voting`` H×W bool (the
        pixels that vote: foreground over the table's hull), ``field`` every pixel's vote (H×W×3) and ``votes``
        the voting pixels' (N×3, at the flat ``indices``), with the ``table`` and ``depth`` they were read on."""
        cfg = self.config
        rgb_w, depth_w, K_w, table = working_frame(rgb, depth, K, cfg.max_side, table, cfg.table, upsample=True)
        fg_w, offset_w = self.network(rgb_w, depth_w, K_w, table)
        if cfg.short_votes is not None:
            gain, cap = cfg.short_votes
            length = np.linalg.norm(offset_w, axis=-1, keepdims=True)
            offset_w = offset_w * gain * np.minimum(1.0, cap / np.maximum(gain * length, 1e-9))
        H, W = depth.shape
        if fg_w.shape != (H, W):
            fg = cv2.resize(fg_w, (W, H), interpolation=cv2.INTER_LINEAR)
            offset = cv2.resize(offset_w, (W, H), interpolation=cv2.INTER_NEAREST)
        else:
            fg, offset = fg_w, offset_w
        xyz = pixel_grid_points(depth, K)
        on_table = over_table_mask(depth, K, table, cfg.table, points=xyz)
        voting_mask = (fg > cfg.fg_threshold) & on_table
        voting = np.flatnonzero(voting_mask)
        field = xyz + offset
        return dict(table=table, fg=fg, offset=offset, xyz=xyz, voting=voting_mask, field=field, depth=depth,
                    votes=field.reshape(-1, 3)[voting], indices=voting)

    def _level(self, read: dict, i: int) -> np.ndarray:
        """H×W int32: the clusters of ``read``'s votes (:meth:`_votes`) at bandwidth ``i``, joined where their vote
        field runs on across a border (``join_distance``)."""
        cfg = self.config
        H, W = read["depth"].shape
        label = cluster_labels(read["votes"], read["indices"], (H, W), cfg.bandwidths[i],
                               max(1, int(cfg.min_area * H * W)))
        if cfg.join_distance is None:
            return label
        return join_continuous(label, read["field"], cfg.join_distances[i], cfg.join_share)

    @property
    def cluster_masks(self) -> np.ndarray:
        """M×H×W bool: every cluster of the current image at every bandwidth, duplicates included (the rows of
        :meth:`cluster_features`)."""
        return self._state["masks"]

    def cluster_features(self) -> np.ndarray:
        """M×len(FEATURES) features of the current image's clusters (:func:`~.quality.cluster_features`)."""
        st = self._state
        return cluster_features(st["masks"], st["level_of"], st["persistence"], st["fg"], st["depth"],
                                st["xyz"] + st["offset"], st["xyz"], st["voting"], self.config.bandwidths,
                                st["overlaps"])

    def _persistence(self, alike: np.ndarray, level_of: np.ndarray) -> np.ndarray:
        """For each cluster, the number of bandwidths that find it (its own included): a cluster of that level with
        IoU >= ``duplicate_iou`` (``alike``, M×M). A cluster's score is its mean foreground probability times the
        share."""
        return sum(alike[:, level_of == j].any(1).astype(int) for j in range(len(self.config.bandwidths)))

    @property
    def _state(self) -> dict:
        if self._image is None:
            raise ConfigError("call set_image before prompting the segmenter")
        return self._image

    @property
    def table(self) -> TablePlane:
        return self._state["table"]

    def _distinct(self, idx: list[int]) -> list[int]:
        """``idx`` (mask indices) without near-duplicates (the first of a pair kept)."""
        alike, keep = self._state["alike"], []
        for i in idx:
            if not alike[i, keep].any():
                keep.append(i)
        return keep

    def predict_point(self, xy) -> tuple[np.ndarray, np.ndarray]:
        st = self._state
        H, W = st["shape"]
        x, y = int(round(float(xy[0]))), int(round(float(xy[1])))
        if not (0 <= x < W and 0 <= y < H):
            return np.zeros((0, H, W), bool), np.zeros(0)
        idx = [int(i) for i in np.flatnonzero(st["masks"][:, y, x])]
        idx = self._offered(self._distinct(sorted(idx, key=lambda i: st["level_of"][i])))
        idx.sort(key=lambda i: st["masks"][i].sum())
        return st["masks"][idx], st["scores"][idx]

    def generate(self) -> tuple[np.ndarray, np.ndarray]:
        st = self._state
        idx = self._offered(self._distinct([int(i) for i in np.argsort(-st["scores"], kind="stable")]))
        return st["masks"][idx], st["scores"][idx]

    def _offered(self, idx: list[int]) -> list[int]:
        """``idx`` without the clusters the mask-quality model scores below ``min_quality`` (``set_image``'s
        ``offered``)."""
        offered = self._state["offered"]
        return [i for i in idx if offered[i]]

    def label_image(self) -> np.ndarray:
        """H×W int32: the single-shot segmentation of the current image (the middle bandwidth's clusters)."""
        st = self._state
        return st["levels"][len(self.config.bandwidths) // 2].copy()

    def paired_detector(self) -> "NetTopDown":
        """The top-down detector that reads this segmenter's clusters (the network runs once per image)."""
        return NetTopDown(segmenter=self)


class NetTopDown:
    """High-precision detector on the network's clusters; given ``segmenter``, it shares that one's image."""

    def __init__(self, config: NetSegmenterConfig = NetSegmenterConfig(), segmenter: NetSegmenter | None = None,
                 **options):
        self.segmenter = segmenter if segmenter is not None else NetSegmenter(config, **options)

    def detect(self, rgb, depth, K, *, table: TablePlane | None = None) -> tuple[np.ndarray, np.ndarray]:
        seg = self.segmenter
        seg.set_image(rgb, depth, K, table=table)
        st, cfg = seg._state, seg.config
        H, W = st["shape"]
        mid = len(cfg.bandwidths) // 2
        keep = ((st["level_of"] == mid) & (st["persistence"] == len(cfg.bandwidths))
                & (st["fg_mean"] >= cfg.topdown_fg))
        if not keep.any():
            return np.zeros((0, H, W), bool), np.zeros(0)
        return st["masks"][keep], st["scores"][keep]


SEGMENTERS["net"] = NetSegmenter
DETECTORS["net"] = NetTopDown

__all__ = ["NetSegmenter", "NetTopDown", "NetSegmenterConfig"]
