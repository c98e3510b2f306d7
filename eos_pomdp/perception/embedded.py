"""The embedded, weight-free promptable segmenter and top-down detector (colour + depth + intrinsics only).

``set_image`` fits the table (or reuses a given plane), keeps the foreground above it, and builds the merge tree of
RGB-D superpixels (:mod:`eos_pomdp.perception.hierarchy`) at a reduced working resolution — the analogue of SAM's
image embedding. A point prompt walks from its superpixel to the root of its tree and returns three nested regions of
that path, smallest first: the root (group), the most stable node clearly smaller than it (object), and the most
stable node clearly smaller than that (part), each scored by its lifetime (the range of merge thresholds over which
it exists, a fraction of the [0, 1] range of boundary strengths). Where the evidence is ambiguous (a faint seam
between flush boxes, two colours on one rigid body) both the parts and their union live long, so both come back
and UncOS sees the doubt.

The top-down detector keeps only trees that are isolated in 3-D (nothing merges with them below ``max_merge``) and
whole across the hierarchy (no internal boundary stronger than ``topdown_max_height``, no solid part of it that
lived long on its own), and are not flat.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eos_pomdp.camera import validate_rgbd
from eos_pomdp.errors import ConfigError
from eos_pomdp.perception.base import DETECTORS, SEGMENTERS, image_key
from eos_pomdp.perception.hierarchy import HierarchyConfig, RegionHierarchy, build_hierarchy
from eos_pomdp.perception.masks import nms, smallest_extent, working_frame
from eos_pomdp.perception.table import TableConfig, TablePlane, object_mask


@dataclasses.dataclass(frozen=True)
class EmbeddedConfig:
    """Options of the embedded backend.

    ``max_side``: the working resolution's longer side in pixels (larger images are downsampled for the tree;
    masks come back at full resolution). ``min_area``: smallest mask, as a fraction of the working image's pixels.
    ``points_per_side``: the prompt grid of :meth:`EmbeddedSegmenter.generate`; ``min_score``: masks scored below
    this are dropped there; ``nms_iou``: its non-maximum suppression threshold.
    ``level_shrink``: each finer granularity of a point prompt covers at most this fraction of the coarser one.
    ``topdown_max_height``: a top-down mask's strongest internal boundary; ``topdown_min_thickness``: metres;
    a tree is no top-down mask when a part of it covering between ``topdown_part_area`` and
    ``1 - topdown_part_area`` of it, not flat, lived at least ``topdown_part_life``.
    """

    hierarchy: HierarchyConfig = HierarchyConfig()
    table: TableConfig = TableConfig()
    max_side: int = 320
    min_area: float = 0.0008
    points_per_side: int = 24
    min_score: float = 0.08
    nms_iou: float = 0.85
    level_shrink: float = 0.85
    topdown_max_height: float = 0.6
    topdown_min_thickness: float = 0.01
    topdown_part_area: float = 0.15
    topdown_part_life: float = 0.1

    def __post_init__(self):
        if self.max_side < 32:
            raise ConfigError(f"EmbeddedConfig.max_side must be >= 32, got {self.max_side}")
        if not 0 <= self.min_area < 0.5:
            raise ConfigError(f"EmbeddedConfig.min_area must lie in [0, 0.5), got {self.min_area}")
        if self.points_per_side < 1:
            raise ConfigError(f"EmbeddedConfig.points_per_side must be >= 1, got {self.points_per_side}")
        for name in ("min_score", "nms_iou", "level_shrink", "topdown_max_height"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"EmbeddedConfig.{name} must lie in [0, 1], got {getattr(self, name)}")


class EmbeddedSegmenter:
    """The weight-free promptable segmenter (see the module docstring). Not thread-safe: one image at a time."""

    name = "embedded"

    def __init__(self, config: EmbeddedConfig = EmbeddedConfig()):
        if not isinstance(config, EmbeddedConfig):
            raise ConfigError(f"config must be an EmbeddedConfig, got {type(config).__name__}")
        self.config = config
        self._image = None  # set by set_image: a dict of the working-resolution state

    # -- embedding ---------------------------------------------------------------------------------------------
    def set_image(self, rgb, depth, K, *, table: TablePlane | None = None) -> None:
        rgb, depth, K = validate_rgbd(rgb, depth, K)
        key = image_key(rgb, depth, K, table)
        if self._image is not None and self._image["key"] == key:
            return
        cfg = self.config
        rgb_w, depth_w, K_w, table = working_frame(rgb, depth, K, cfg.max_side, table, cfg.table)
        min_px = max(1, int(cfg.min_area * depth_w.size))
        fg_w = object_mask(depth_w, K_w, table, cfg.table, min_px)
        tree = build_hierarchy(rgb_w, depth_w, K_w, fg_w, cfg.hierarchy)
        # Full-resolution superpixel labels: nearest upsampling, trimmed to the full-resolution foreground.
        H, W = depth.shape
        h, w = depth_w.shape
        rows = np.minimum((np.arange(H) + 0.5) * h / H, h - 1).astype(int)
        cols = np.minimum((np.arange(W) + 0.5) * w / W, w - 1).astype(int)
        sp_full = tree.superpixels[rows[:, None], cols[None, :]]
        if (h, w) != (H, W):
            fg_full = object_mask(depth, K, table, cfg.table) & (sp_full > 0)
            sp_full = np.where(fg_full, sp_full, 0)
        self._image = dict(key=key, depth=depth, K=K, depth_w=depth_w, K_w=K_w, table=table, tree=tree,
                           foreground=fg_w, sp_full=sp_full, min_px=min_px, masks={})

    @property
    def table(self) -> TablePlane:
        return self._state["table"]

    @property
    def tree(self) -> RegionHierarchy:
        """The merge tree of the current image (working resolution)."""
        return self._state["tree"]

    @property
    def _state(self) -> dict:
        if self._image is None:
            raise ConfigError("call set_image before prompting the segmenter")
        return self._image

    def node_mask(self, node: int) -> np.ndarray:
        """H×W bool (full resolution) mask of a tree node, cached per image."""
        st = self._state
        if node not in st["masks"]:
            st["masks"][node] = st["tree"].mask(node, st["sp_full"])
        return st["masks"][node]

    # -- prompting ---------------------------------------------------------------------------------------------
    def _leaf_at(self, xy) -> int:
        st = self._state
        sp = st["tree"].superpixels
        h, w = sp.shape
        H, W = st["depth"].shape
        u = int(np.clip(np.floor((float(xy[0]) + 0.5) * w / W), 0, w - 1))
        v = int(np.clip(np.floor((float(xy[1]) + 0.5) * h / H), 0, h - 1))
        if sp[v, u] > 0:
            return int(sp[v, u]) - 1
        win = sp[max(0, v - 2):v + 3, max(0, u - 2):u + 3]  # a prompt a pixel off an object's edge still counts
        return int(win.max()) - 1

    def predict_nodes(self, xy) -> tuple[list[int], np.ndarray]:
        """Tree nodes answering the prompt ``xy`` (smallest first, at most three) and their scores."""
        leaf = self._leaf_at(xy)
        if leaf < 0:
            return [], np.zeros(0)
        tree = self._state["tree"]
        min_px = self._state["min_px"]
        path = [n for n in tree.path(leaf) if tree.area[n] >= min_px]
        if not path:
            return [], np.zeros(0)
        chosen = [path[-1]]  # group: the whole tree
        for _ in range(2):  # object, then part: the most stable node clearly smaller than the last one chosen
            cap = self.config.level_shrink * tree.area[chosen[-1]]
            smaller = [n for n in path if tree.area[n] <= cap]
            if not smaller:
                break
            chosen.append(max(smaller, key=lambda n: tree.lifetime[n]))
        chosen.reverse()
        scores = np.clip(tree.lifetime[chosen], 0, 1)
        return chosen, scores

    def predict_point(self, xy) -> tuple[np.ndarray, np.ndarray]:
        nodes, scores = self.predict_nodes(xy)
        H, W = self._state["depth"].shape
        if not nodes:
            return np.zeros((0, H, W), bool), np.zeros(0)
        return np.stack([self.node_mask(n) for n in nodes]), scores

    def generate(self) -> tuple[np.ndarray, np.ndarray]:
        st = self._state
        fg = st["foreground"]
        h, w = fg.shape
        H, W = st["depth"].shape
        k = self.config.points_per_side
        us = ((np.arange(k) + 0.5) * w / k).astype(int)
        vs = ((np.arange(k) + 0.5) * h / k).astype(int)
        nodes: dict[int, float] = {}
        for v in vs:
            for u in us:
                if fg[v, u]:
                    for n, s in zip(*self.predict_nodes(((u + 0.5) * W / w - 0.5, (v + 0.5) * H / h - 0.5))):
                        nodes[n] = s
        ids = [n for n, s in nodes.items() if s >= self.config.min_score]
        if not ids:
            return np.zeros((0, H, W), bool), np.zeros(0)
        masks = np.stack([self.node_mask(n) for n in ids])
        scores = np.array([nodes[n] for n in ids])
        keep = nms(masks, scores, self.config.nms_iou)
        return masks[keep], scores[keep]

    def paired_detector(self) -> "EmbeddedTopDown":
        """The top-down detector that reads this segmenter's merge tree (one tree per image)."""
        return EmbeddedTopDown(self.config, segmenter=self)


class EmbeddedTopDown:
    """High-precision detector on the embedded merge tree. Given ``segmenter`` (an :class:`EmbeddedSegmenter`),
    it reuses that segmenter's tree when it already holds the same image."""

    def __init__(self, config: EmbeddedConfig = EmbeddedConfig(), segmenter: EmbeddedSegmenter | None = None):
        self.config = config
        self.segmenter = segmenter if segmenter is not None else EmbeddedSegmenter(config)

    def detect(self, rgb, depth, K, *, table: TablePlane | None = None) -> tuple[np.ndarray, np.ndarray]:
        seg = self.segmenter
        seg.set_image(rgb, depth, K, table=table)
        st = seg._state
        tree: RegionHierarchy = st["tree"]
        cfg = self.config
        H, W = st["depth"].shape
        out, scores = [], []
        flat = lambda m: smallest_extent(m, st["depth_w"], st["K_w"])[0] < cfg.topdown_min_thickness  # noqa: E731
        for r in tree.roots:
            if tree.area[r] < st["min_px"] or tree.height[r] > cfg.topdown_max_height or flat(tree.mask(r)):
                continue
            if any(not flat(tree.mask(n)) for n in self._lasting_parts(tree, int(r))):
                continue  # a solid part of it stood apart over a range of thresholds: maybe two objects
            out.append(seg.node_mask(int(r)))
            scores.append(1.0 - tree.height[r] / max(cfg.topdown_max_height, 1e-9))
        if not out:
            return np.zeros((0, H, W), bool), np.zeros(0)
        return np.stack(out), np.array(scores)


    def _lasting_parts(self, tree: RegionHierarchy, root: int) -> list[int]:
        """Nodes under ``root`` that cover a sizeable share of it and lived at least ``topdown_part_life``."""
        cfg = self.config
        lo, hi = cfg.topdown_part_area * tree.area[root], (1 - cfg.topdown_part_area) * tree.area[root]
        out, stack = [], list(tree.children[root][tree.children[root] >= 0])
        while stack:
            n = int(stack.pop())
            if tree.area[n] < lo:
                continue
            if tree.area[n] <= hi and tree.lifetime[n] >= cfg.topdown_part_life:
                out.append(n)
            stack.extend(c for c in tree.children[n] if c >= 0)
        return out


SEGMENTERS["embedded"] = EmbeddedSegmenter
DETECTORS["embedded"] = EmbeddedTopDown

__all__ = ["EmbeddedConfig", "EmbeddedSegmenter", "EmbeddedTopDown"]
