"""UncOS: a factored distribution over segmentations from many queries of a promptable segmenter.

After the paper's Algorithms 1–3 (Fang, Kaelbling, Lozano-Pérez, IROS 2024), as short stages:

1. **dense masks** — the segmenter's automatic masks, restricted to the foreground above the fitted table;
   flat masks (thinner than ``min_thickness`` along their least principal 3-D axis, or with fewer than
   ``min_points`` depth points) are dropped as not objects (a label, one face of a box) — unless a thin mask
   stands clear of everything around it: then it is the top of an object whose sides the camera does not see;
2. **partition** (Alg. 1) — masks are nodes of a graph with an edge where their intersection over the smaller
   (IoM) exceeds ``iom_threshold``; a component of several masks is an *uncertain region* (their union). A lone mask
   is *verified* by re-prompting at ``verify_points`` random pixels inside it: if an answer's IoU with the mask
   falls below ``verify_iou`` the mask is uncertain too, else it is *confident*;
3. **hypotheses** (Alg. 2) — per region, ``num_samples`` partitions are sampled: each starts from the top-down
   masks lying in the region (seeds), then prompts random pixels of the still unexplained area (once it is nearly
   all explained, the innermost pixel of each piece left that could be an object of its own), accepting a
   returned mask (one granularity, drawn in proportion to its score) when at least ``min_new_fraction`` of it is
   unexplained and its new part is not flat; flat or tiny leftovers (a label, a face) then join the nearest part;
4. **equivalence classes** (Alg. 3) — two samples are the same hypothesis when they have as many parts and the
   mean IoU of their Hungarian-matched parts exceeds ``duplicate_iou``; a class's bootstrap weight is its share of
   the samples, each sample counted by the mean segmenter score of its parts (``weighting="scored"``; by their
   product, ``"product"``; the paper counts each sample once, ``"counted"``). A region whose samples all agree
   becomes confident.

Everything runs at a working resolution (longer side ``work_max_side``); the result is upsampled to the input's
resolution and trimmed to the full-resolution foreground. Randomness comes from one ``numpy`` Generator seeded by
the call's ``seed``: the same seed gives the same result.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import connected_components

from eos_pomdp.camera import Intrinsics, validate_rgbd
from eos_pomdp.errors import ConfigError, EmptySceneError
from eos_pomdp.perception.base import DEFAULT_SEGMENTER, make_detector, make_segmenter
import eos_pomdp.perception.embedded  # noqa: F401  (registers the "embedded" segmenter and detector)
from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses
from eos_pomdp.perception.masks import (areas, innermost_pixel, iom_matrix, iou_matrix, is_flat, resize_masks,
                                        working_frame)
from eos_pomdp.perception.table import TableConfig, TablePlane, object_mask
from eos_pomdp.validate import seed as check_seed

log = logging.getLogger(__name__)

#: How a sample counts towards its equivalence class's weight (``UncOSConfig.weighting``), from its parts' scores:
#: their mean, their product (either 0 for a sample of no parts) or once.
SAMPLE_COUNT = {"scored": lambda scores: float(np.mean(scores)) if scores else 0.0,
                "product": lambda scores: float(np.prod(scores)) if scores else 0.0,
                "counted": lambda scores: 1.0}
WEIGHTINGS = tuple(SAMPLE_COUNT)


@dataclasses.dataclass(frozen=True)
class UncOSConfig:
    """Every threshold of UncOS, with the paper's defaults where it gives them.

    ``work_max_side``: working resolution (pixels, longer side). ``min_area``: smallest mask as a fraction of the
    working image. ``iom_threshold``: IoM above which two dense masks are linked (0.7).
    ``verify_points`` / ``verify_iou``: re-prompts per lone mask and the IoU below which it is uncertain (5, 0.7).
    ``num_samples``: sampled partitions per uncertain region; ``max_prompts``: point prompts per sample;
    ``min_new_fraction``: share of an accepted mask that must be unexplained; ``explained_fraction``: a sample stops
    prompting at random once this share of its region is explained; each unexplained piece that could still be an
    object of its own is then prompted once, at its innermost pixel, and an answer there needs a score of at least
    ``leftover_score`` (0.5: the segmenter rates it an object more likely than not). ``seed_iom``: a top-down mask
    seeds a region when this share of it lies inside. ``min_thickness`` (m, 0.01) / ``min_points`` (30) /
    ``clear_drop`` (m): the flat-mask test; a thin mask whose surroundings lie ``clear_drop`` lower than its lowest
    points is the top of an object (4 mm, chosen on development seeds: small objects whose visible points lie near
    one plane, 0.7–1 cm above the table, were lost at 1 cm), over at least ``clear_share`` of the ring (0.5, chosen
    on development seeds: the ring around a box's top takes in a band of its sides, and at 0.6 the tops of boxes on
    the randomised views were lost).
    ``duplicate_iou``: the equivalence test (0.8). ``weighting``: how a sample counts towards its class's weight:
    ``"scored"``, by the mean segmenter score of its parts, ``"product"``, by their product (the probability that
    every part is one whole object, were the scores such probabilities), or ``"counted"``, once (the paper). One
    prompt's coarse answer explains a region that its fine answers explain only over several prompts, so counted
    samples favour merged readings; scoring them was chosen on development seeds (``docs/segmenter.md``). The
    product favours fewer pieces: it reads the real images better and two of three development sets worse
    (``docs/segmenter.md#how-a-regions-readings-are-weighted``), so it is a choice, not the default.
    ``sample_granularity``: draw a prompt's answer in proportion to its score raised to ``granularity_power``
    (True) or take the best (False). ``raise_on_empty``: raise :class:`EmptySceneError`
    when nothing stands on the table, instead of returning an empty result (logged).
    ``flat_filter``: apply the flat-mask test (on, as in the paper; off, a network's masks keep thin objects
    that touch others, but its fragments of large textured objects on real images stay too).
    ``part_doubt`` (beyond the paper; ``None`` = off): a confident mask whose finer answer at its innermost pixel
    cuts it into two solid pieces (each at least ``part_min_share`` of it, neither flat) becomes a region with
    both readings, the split weighted ``part_doubt`` — the doubt a seam leaves that the prompts never voiced, for
    the embodied loop to test with a push; the most likely reading stays the whole (``part_doubt`` < 0.5).
    """

    work_max_side: int = 320
    min_area: float = 0.0008
    iom_threshold: float = 0.7
    verify_points: int = 5
    verify_iou: float = 0.7
    num_samples: int = 12
    max_prompts: int = 16
    min_new_fraction: float = 0.7
    explained_fraction: float = 0.95
    leftover_score: float = 0.5
    seed_iom: float = 0.8
    min_thickness: float = 0.01
    min_points: int = 30
    clear_drop: float = 0.004
    clear_share: float = 0.5
    duplicate_iou: float = 0.8
    weighting: str = "scored"
    sample_granularity: bool = True
    granularity_power: float = 2.0
    raise_on_empty: bool = False
    flat_filter: bool = True
    part_doubt: float | None = None
    part_min_share: float = 0.15
    table: TableConfig = TableConfig()

    def __post_init__(self):
        if self.work_max_side < 32:
            raise ConfigError(f"UncOSConfig.work_max_side must be >= 32, got {self.work_max_side}")
        for name in ("iom_threshold", "verify_iou", "min_new_fraction", "explained_fraction", "leftover_score",
                     "seed_iom", "duplicate_iou"):
            if not 0 < getattr(self, name) <= 1:
                raise ConfigError(f"UncOSConfig.{name} must lie in (0, 1], got {getattr(self, name)}")
        if not 0 <= self.min_area < 0.5:
            raise ConfigError(f"UncOSConfig.min_area must lie in [0, 0.5), got {self.min_area}")
        for name in ("verify_points", "num_samples", "max_prompts"):
            if getattr(self, name) < 1:
                raise ConfigError(f"UncOSConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.granularity_power < 0:
            raise ConfigError(f"UncOSConfig.granularity_power must be >= 0, got {self.granularity_power}")
        if self.part_doubt is not None and not 0 < self.part_doubt < 0.5:
            raise ConfigError(f"UncOSConfig.part_doubt must lie in (0, 0.5) or be None, got {self.part_doubt}")
        if not 0 < self.part_min_share < 0.5:
            raise ConfigError(f"UncOSConfig.part_min_share must lie in (0, 0.5), got {self.part_min_share}")
        if self.weighting not in WEIGHTINGS:
            raise ConfigError(f"UncOSConfig.weighting must be one of {WEIGHTINGS}, got {self.weighting!r}")
        if not 0 < self.clear_share < 1:
            raise ConfigError(f"UncOSConfig.clear_share must lie in (0, 1), got {self.clear_share}")
        if self.min_thickness < 0 or self.min_points < 0 or self.clear_drop < 0:
            raise ConfigError("UncOSConfig.min_thickness, min_points and clear_drop must be >= 0")


@dataclasses.dataclass(frozen=True)
class UncOSTrace:
    """Intermediate results of one image, shared by UncOS, its ablations and the baselines (working resolution
    h×w unless said). ``dense`` M×h×w bool and ``dense_scores`` (M,): segmenter masks in the foreground;
    ``dense_flat`` (M,) bool: the flat-mask test; ``topdown`` D×h×w bool; ``foreground`` h×w bool and
    ``foreground_full`` H×W bool; ``depth``/``K``: the working depth and intrinsics."""

    table: TablePlane
    depth: np.ndarray
    K: Intrinsics
    foreground: np.ndarray
    foreground_full: np.ndarray
    dense: np.ndarray
    dense_scores: np.ndarray
    dense_flat: np.ndarray
    topdown: np.ndarray
    topdown_scores: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.foreground.shape

    @property
    def full_shape(self) -> tuple[int, int]:
        return self.foreground_full.shape

    def upsample(self, masks: np.ndarray) -> np.ndarray:
        """k×h×w masks to k×H×W, trimmed to the full-resolution foreground."""
        return resize_masks(masks, self.full_shape) & self.foreground_full[None]


class UncOS:
    """``UncOS(config, segmenter=DEFAULT_SEGMENTER, topdown=DEFAULT_SEGMENTER)(rgb, depth, K, seed=0)`` ->
    :class:`SegmentationHypotheses`. ``segmenter`` / ``topdown``: a registered name or an instance of
    :class:`~eos_pomdp.perception.base.PromptableSegmenter` / :class:`~eos_pomdp.perception.base.TopDownDetector`;
    ``topdown=None`` runs without seeds."""

    def __init__(self, config: UncOSConfig = UncOSConfig(), segmenter=DEFAULT_SEGMENTER, topdown=DEFAULT_SEGMENTER):
        if not isinstance(config, UncOSConfig):
            raise ConfigError(f"config must be an UncOSConfig, got {type(config).__name__}")
        self.config = config
        self._flat_memo: dict = {}
        self.segmenter = make_segmenter(segmenter)
        if isinstance(topdown, str) and topdown == getattr(self.segmenter, "name", None):
            self.topdown = self.segmenter.paired_detector()  # one embedding per image for both
        else:
            self.topdown = None if topdown is None else make_detector(topdown)

    def __call__(self, rgb, depth, K, seed: int = 0) -> SegmentationHypotheses:
        seed = check_seed(seed)  # before the look's seconds of work
        trace = self.observe(rgb, depth, K)
        return self.hypotheses(trace, seed=seed)

    # -- stage 1: dense masks, top-down masks ------------------------------------------------------------------
    def observe(self, rgb, depth, K) -> UncOSTrace:
        """Fit the table, embed the image, collect dense and top-down masks. Raises :class:`NoTablePlaneError`
        (no plane), :class:`EmptySceneError` (nothing on the table, with ``raise_on_empty``), input errors."""
        cfg = self.config
        rgb_w, depth_w, K_w, table, fg, fg_full = self.frame(rgb, depth, K)
        min_px = self._min_px(depth_w.shape)
        h, w = depth_w.shape
        empty = np.zeros((0, h, w), bool)
        if fg.sum() < min_px:
            if cfg.raise_on_empty:
                raise EmptySceneError("no object stands on the table (no foreground above the fitted plane)")
            log.info("no foreground above the table: returning an empty segmentation")
            return UncOSTrace(table, depth_w, K_w, fg, fg_full, empty, np.zeros(0), np.zeros(0, bool), empty,
                              np.zeros(0))
        self.segmenter.set_image(rgb_w, depth_w, K_w, table=table)
        dense, scores = self.segmenter.generate()
        dense = dense & fg[None]
        keep = areas(dense) >= min_px
        dense, scores = dense[keep], np.asarray(scores)[keep]
        flat = np.array([self._flat(m, depth_w, K_w, table) for m in dense], bool)
        if self.topdown is not None:
            td, td_scores = self.topdown.detect(rgb_w, depth_w, K_w, table=table)
            td = td & fg[None]
            ok = np.array([m.sum() >= min_px and not (cfg.flat_filter and self._flat(m, depth_w, K_w, table))
                           for m in td], bool)
            td, td_scores = td[ok] if len(td) else empty, np.asarray(td_scores)[ok] if len(td) else np.zeros(0)
        else:
            td, td_scores = empty, np.zeros(0)
        return UncOSTrace(table, depth_w, K_w, fg, fg_full, dense, scores, flat, td, td_scores)

    def frame(self, rgb, depth, K):
        """The frame at the working resolution, its table and what stands on it: ``(rgb_w, depth_w, K_w, table,
        foreground h×w, foreground_full H×W)``. Raises :class:`NoTablePlaneError` (no plane), input errors."""
        cfg = self.config
        rgb, depth, K = validate_rgbd(rgb, depth, K)
        rgb_w, depth_w, K_w, table = working_frame(rgb, depth, K, cfg.work_max_side, config=cfg.table)
        fg = object_mask(depth_w, K_w, table, cfg.table, self._min_px(depth_w.shape))
        fg_full = object_mask(depth, K, table, cfg.table) if depth.shape != depth_w.shape else fg.copy()
        fg_full &= resize_masks(fg[None], depth.shape)[0]
        return rgb_w, depth_w, K_w, table, fg, fg_full

    def _min_px(self, shape) -> int:
        return max(1, int(self.config.min_area * shape[0] * shape[1]))

    def _flat(self, mask: np.ndarray, depth: np.ndarray, K: Intrinsics, table: TablePlane) -> bool:
        """The flat-mask test (:func:`~eos_pomdp.perception.masks.is_flat`), memoised per image (prompts return the
        same masks again and again)."""
        key = hashlib.blake2b(np.packbits(mask).tobytes(), digest_size=16).digest()
        if self._flat_memo.get("depth") is not depth:
            self._flat_memo = {"depth": depth}
        if key not in self._flat_memo:
            self._flat_memo[key] = is_flat(mask, depth, K, table, self.config.min_thickness, self.config.min_points,
                                             self.config.clear_drop, self.config.clear_share)
        return self._flat_memo[key]

    # -- stages 2-4 ----------------------------------------------------------------------------------------------
    def hypotheses(self, trace: UncOSTrace, *, seed: int = 0, use_topdown: bool = True,
                   flat_filter: bool | None = None) -> SegmentationHypotheses:
        """Partition, sample hypotheses and weigh them (the segmenter must still hold ``trace``'s image).
        ``use_topdown=False`` / ``flat_filter=False`` are the paper's ablations (``flat_filter=None``: the
        configuration's choice)."""
        rng = np.random.default_rng(check_seed(seed))
        if flat_filter is None:
            flat_filter = self.config.flat_filter
        dense = trace.dense[~trace.dense_flat] if flat_filter else trace.dense
        scores = trace.dense_scores[~trace.dense_flat] if flat_filter else trace.dense_scores
        seeds = trace.topdown if use_topdown else trace.topdown[:0]
        confident, areas = self.partition(trace, dense, scores, rng, flat_filter)
        regions = []
        for area in areas:
            samples = [self._sample(trace, area, seeds, rng, flat_filter) for _ in range(self.config.num_samples)]
            classes = self._classes(samples)
            if len(classes) == 1:  # every sample agrees: the region is certain after all
                confident.extend(classes[0][0][0])
                continue
            hyps = []
            for members, weight in zip(classes, self._class_weights(classes)):
                masks = np.stack(members[0][0]) if members[0][0] else np.zeros((0, *trace.shape), bool)
                score = float(np.mean([SAMPLE_COUNT["scored"](part_scores) for _, part_scores in members]))
                hyps.append(Hypothesis(trace.upsample(masks), weight, score, len(members) / len(samples)))
            regions.append(Region(trace.upsample(area[None])[0], tuple(hyps)))
        if self.config.part_doubt is not None:
            confident, doubted = self._doubt_parts(trace, confident, flat_filter)
            regions.extend(doubted)
        conf = np.stack(confident) if confident else np.zeros((0, *trace.shape), bool)
        return SegmentationHypotheses(trace.upsample(conf), tuple(regions), trace.full_shape, table=trace.table)

    def _doubt_parts(self, trace, confident, flat_filter) -> tuple[list[np.ndarray], list[Region]]:
        """Confident masks that stay confident, and regions [[whole], [part, rest]] for those a finer answer cuts
        in two (see ``UncOSConfig.part_doubt``)."""
        cfg = self.config
        kept, regions = [], []
        for mask in confident:
            answers, _ = self.segmenter.predict_point(innermost_pixel(mask))
            split = None
            n = mask.sum()
            for a in answers & trace.foreground[None]:
                part = a & mask
                rest = mask & ~part
                if (a.sum() - part.sum() > 0.1 * a.sum() or min(part.sum(), rest.sum()) < cfg.part_min_share * n
                        or (flat_filter and (self._flat(part, trace.depth, trace.K, trace.table)
                                             or self._flat(rest, trace.depth, trace.K, trace.table)))):
                    continue
                split = np.stack([part, rest])
                break
            if split is None:
                kept.append(mask)
                continue
            w = cfg.part_doubt
            regions.append(Region(trace.upsample(mask[None])[0], (
                Hypothesis(trace.upsample(mask[None]), 1 - w, 1.0), Hypothesis(trace.upsample(split), w, 1.0))))
        return kept, regions

    def partition(self, trace: UncOSTrace, dense: np.ndarray, scores: np.ndarray, rng: np.random.Generator,
                  flat_filter: bool = True) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Alg. 1: confident masks (pairwise disjoint) and uncertain region areas (pairwise disjoint), h×w bool."""
        cfg = self.config
        if len(dense) == 0:
            return [], []
        linked = iom_matrix(dense, dense) > cfg.iom_threshold
        n_comp, comp = connected_components(linked, directed=False)
        confident, areas = [], []
        for c in range(n_comp):
            idx = np.flatnonzero(comp == c)
            if len(idx) > 1:
                areas.append(dense[idx].any(0))
                continue
            mask = dense[idx[0]]
            answers = self._verify(trace, mask, rng, flat_filter)
            if any(iou < cfg.verify_iou for iou, _ in answers):
                area = mask.copy()
                for _, a in answers:
                    if iom_matrix(a[None], mask[None])[0, 0] > cfg.iom_threshold:
                        area |= a
                areas.append(area)
            else:
                confident.append((scores[idx[0]], mask))
        areas = _merge_overlapping(areas)
        taken = np.any(areas, axis=0) if areas else np.zeros(trace.shape, bool)
        out = []
        for _, mask in sorted(confident, key=lambda t: -t[0]):
            rest = mask & ~taken
            if rest.sum() < 0.5 * mask.sum():  # mostly inside a region: it is one of that region's readings
                continue
            if rest.sum() >= self._min_px(trace.shape):
                out.append(rest)
                taken |= rest
        return out, areas

    def _verify(self, trace, mask, rng, flat_filter) -> list[tuple[float, np.ndarray]]:
        """(IoU with ``mask``, answer) of the best-scored answer at ``verify_points`` random pixels of the mask."""
        v, u = np.nonzero(mask)
        out = []
        for k in rng.choice(len(v), size=min(self.config.verify_points, len(v)), replace=False):
            masks, scores = self.segmenter.predict_point((u[k], v[k]))
            masks = masks & trace.foreground[None]
            ok = [i for i in np.argsort(-scores) if masks[i].sum() >= self._min_px(trace.shape)
                  and not (flat_filter and self._flat(masks[i], trace.depth, trace.K, trace.table))]
            if ok:
                a = masks[ok[0]]
                out.append((float(iou_matrix(a[None], mask[None])[0, 0]), a))
        return out

    def _sample(self, trace, area, seeds, rng, flat_filter) -> tuple[list[np.ndarray], tuple[float, ...]]:
        """Alg. 2: one partition of ``area`` (list of disjoint masks) and the segmenter scores of its parts."""
        cfg = self.config
        min_px = self._min_px(trace.shape)
        parts, part_scores = [], []
        explained = np.zeros(trace.shape, bool)
        if len(seeds):
            inside = iom_matrix(seeds, area[None])[:, 0] >= cfg.seed_iom
            for s in seeds[inside]:
                new = s & area & ~explained
                if new.sum() >= min_px:
                    parts.append(new)
                    part_scores.append(1.0)
                    explained |= new
        total = area.sum()
        tried = np.zeros(trace.shape, bool)
        for _ in range(cfg.max_prompts):
            unexplained = area & ~explained
            left = unexplained.sum()
            if left < min_px:
                break
            leftover = left < (1 - cfg.explained_fraction) * total
            if leftover:
                piece = self._leftover_piece(trace, unexplained & ~tried, flat_filter)
                if piece is None:
                    break
                tried |= piece
                xy = innermost_pixel(piece)
            else:
                v, u = np.nonzero(unexplained)
                k = rng.integers(len(v))
                xy = (u[k], v[k])
            masks, scores = self.segmenter.predict_point(xy)
            cands = []
            for m, s in zip(masks, scores):
                m = m & area
                new = m & unexplained
                n_new = new.sum()
                if n_new < min_px or n_new < cfg.min_new_fraction * m.sum() or leftover and s < cfg.leftover_score:
                    continue
                if flat_filter and self._flat(new, trace.depth, trace.K, trace.table):
                    continue
                cands.append((new, float(s)))
            if not cands:
                continue
            w = np.array([s for _, s in cands]) ** cfg.granularity_power + 1e-9
            pick = rng.choice(len(cands), p=w / w.sum()) if cfg.sample_granularity else int(np.argmax(w))
            new, s = cands[pick]
            parts.append(new)
            part_scores.append(s)
            explained |= new
        if parts and flat_filter:
            parts = self._absorb_flat_leftovers(trace, area, parts)
        return parts, tuple(part_scores)

    def _leftover_piece(self, trace, untried, flat_filter) -> np.ndarray | None:
        """What an explained region leaves to ask about: the largest piece of ``untried`` (its unexplained pixels
        not prompted yet) that could be an object of its own (at least ``min_area``, not flat), else ``None``. A
        small object beside a large one is less than ``1 - explained_fraction`` of their region, and is lost
        unless it is asked about."""
        _, comp, stats, _ = cv2.connectedComponentsWithStats(untried.astype(np.uint8), connectivity=8)
        for c in 1 + np.argsort(-stats[1:, cv2.CC_STAT_AREA], kind="stable"):
            piece = comp == c
            if stats[c, cv2.CC_STAT_AREA] < self._min_px(trace.shape):
                break
            if flat_filter and self._flat(piece, trace.depth, trace.K, trace.table):
                continue
            return piece
        return None

    def _absorb_flat_leftovers(self, trace, area, parts) -> list[np.ndarray]:
        """Unexplained pieces of the region that cannot be objects (flat or tiny: a label, a face) join the part
        nearest to them, so that "box" and "box minus its label" are one reading."""
        left = area & ~np.any(parts, axis=0)
        if not left.any():
            return parts
        n, comp = cv2.connectedComponents(left.astype(np.uint8), connectivity=8)
        owner = np.zeros(trace.shape, np.int32)
        for i, p in enumerate(parts, start=1):
            owner[p] = i
        _, (iy, ix) = distance_transform_edt(owner == 0, return_indices=True)
        nearest = owner[iy, ix]
        parts = [p.copy() for p in parts]
        for c in range(1, n):
            piece = comp == c
            if piece.sum() < self._min_px(trace.shape) or self._flat(piece, trace.depth, trace.K, trace.table):
                for i in np.unique(nearest[piece]):
                    parts[i - 1] |= piece & (nearest == i)
        return parts

    def _class_weights(self, classes) -> np.ndarray:
        """Each class's weight: its samples' share, a sample counted by the mean of its parts' scores
        (``"scored"``), by their product (``"product"``; either counted once where every sample's is 0) or once
        (``"counted"``)."""
        count = SAMPLE_COUNT[self.config.weighting]
        w = np.array([sum(count(s) for _, s in c) for c in classes], float)
        w = w if w.sum() > 0 else np.array([len(c) for c in classes], float)
        return w / w.sum()

    def _classes(self, samples) -> list[list[tuple[list[np.ndarray], tuple[float, ...]]]]:
        """Alg. 3: group samples into equivalence classes, largest first (ties: first seen)."""
        classes: list[list] = []
        for smp in samples:
            for cls in classes:
                if _same(cls[0][0], smp[0], self.config.duplicate_iou):
                    cls.append(smp)
                    break
            else:
                classes.append([smp])
        return sorted(classes, key=lambda c: -len(c))


def _same(a: list[np.ndarray], b: list[np.ndarray], threshold: float) -> bool:
    """Same number of parts and mean Hungarian-matched IoU above ``threshold``."""
    if len(a) != len(b):
        return False
    if not a:
        return True
    iou = iou_matrix(np.stack(a), np.stack(b))
    r, c = linear_sum_assignment(iou, maximize=True)
    return float(iou[r, c].mean()) > threshold


def _merge_overlapping(areas: list[np.ndarray]) -> list[np.ndarray]:
    """Union the region areas that overlap, until all are disjoint."""
    if len(areas) < 2:
        return areas
    inter = iom_matrix(np.stack(areas), np.stack(areas)) > 0
    n, comp = connected_components(inter, directed=False)
    return [np.any([areas[i] for i in np.flatnonzero(comp == c)], axis=0) for c in range(n)]


__all__ = ["UncOS", "UncOSConfig", "UncOSTrace", "WEIGHTINGS"]
