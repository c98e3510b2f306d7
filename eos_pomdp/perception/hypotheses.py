"""The result of UncOS: a factored distribution over segmentations of one image.

Confident masks are objects that every query agreed on. Each uncertain region carries a few alternative
partitions (hypotheses) of its area into objects, with bootstrap weights that sum to one per region.
Regions are independent, so a whole-image segmentation is the confident masks plus one hypothesis per region,
with probability the product of the chosen weights.
"""

from __future__ import annotations

import dataclasses
import heapq
import json
import zipfile
from pathlib import Path

import numpy as np

from eos_pomdp.errors import InputError
from eos_pomdp.eval.matching import matched_overlap, region_objects
from eos_pomdp.perception.table import TablePlane
from eos_pomdp.validate import input_file


@dataclasses.dataclass(frozen=True)
class Hypothesis:
    """One reading of a region. ``masks``: k×H×W bool, pairwise disjoint, one object each.
    ``weight``: its probability: the share of the region's samples in this equivalence class, each sample counted as
    :class:`~eos_pomdp.perception.uncos.UncOSConfig`'s ``weighting`` says (by default, by its mean segmenter score).
    ``score``: mean segmenter score of its masks (used by the no-bootstrap ablation).
    ``share``: the paper's bootstrap weight, the plain fraction of samples in the class (``None``: ``weight``)."""

    masks: np.ndarray
    weight: float
    score: float = 0.0
    share: float | None = None

    def __post_init__(self):
        if self.share is None:
            object.__setattr__(self, "share", self.weight)

    @property
    def num_objects(self) -> int:
        return int(self.masks.shape[0])


@dataclasses.dataclass(frozen=True)
class Region:
    """An uncertain region: ``area`` (H×W bool) and its ``hypotheses``, sorted by weight, highest first."""

    area: np.ndarray
    hypotheses: tuple[Hypothesis, ...]

    def __post_init__(self):
        if not self.hypotheses:
            raise InputError("a region needs at least one hypothesis")
        ordered = tuple(sorted(self.hypotheses, key=lambda h: -h.weight))
        object.__setattr__(self, "hypotheses", ordered)

    @property
    def weights(self) -> np.ndarray:
        return np.array([h.weight for h in self.hypotheses])


def _label_image(masks: list[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    label = np.zeros(shape, dtype=np.int32)
    for i, m in enumerate(masks, start=1):
        label[m & (label == 0)] = i
    return label


@dataclasses.dataclass(frozen=True)
class SegmentationHypotheses:
    """``confident``: C×H×W bool masks; ``regions``: the uncertain regions; ``shape``: (H, W);
    ``table``: the table plane fitted to the image (camera frame), when known, for reuse downstream."""

    confident: np.ndarray
    regions: tuple[Region, ...]
    shape: tuple[int, int]
    table: TablePlane | None = None

    def __post_init__(self):
        conf = np.asarray(self.confident, dtype=bool).reshape(-1, *self.shape)
        object.__setattr__(self, "confident", conf)
        object.__setattr__(self, "regions", tuple(self.regions))
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))

    @property
    def num_regions(self) -> int:
        return len(self.regions)

    def masks_for(self, choice: tuple[int, ...]) -> list[np.ndarray]:
        """Object masks of the whole-image segmentation that picks hypothesis ``choice[r]`` in region r."""
        if len(choice) != len(self.regions):
            raise InputError(f"choice needs one index per region ({len(self.regions)}), got {len(choice)}")
        masks = list(self.confident)
        for region, j in zip(self.regions, choice):
            masks.extend(region.hypotheses[j].masks)
        return masks

    def label_image(self, choice: tuple[int, ...]) -> np.ndarray:
        """H×W int32 labels (0 = background) for a choice of one hypothesis per region."""
        return _label_image(self.masks_for(choice), self.shape)

    def most_likely(self) -> np.ndarray:
        """Labels of the most probable segmentation: the highest-weight hypothesis in every region."""
        return self.label_image((0,) * len(self.regions))

    def enumerate(self, top_k: int) -> list[tuple[tuple[int, ...], float]]:
        """The ``top_k`` most probable whole-image choices with their probabilities (product of weights),
        best first, found lazily over the product of regions."""
        if not self.regions:
            return [((), 1.0)]
        w = [r.weights for r in self.regions]
        start = (0,) * len(w)
        prob = lambda c: float(np.prod([w[r][j] for r, j in enumerate(c)]))  # noqa: E731
        heap, seen, out = [(-prob(start), start)], {start}, []
        while heap and len(out) < top_k:
            neg_p, c = heapq.heappop(heap)
            out.append((c, -neg_p))
            for r in range(len(c)):
                if c[r] + 1 < len(w[r]):
                    n = c[:r] + (c[r] + 1,) + c[r + 1:]
                    if n not in seen:
                        seen.add(n)
                        heapq.heappush(heap, (-prob(n), n))
        return out

    def oracle(self, gt_label: np.ndarray) -> tuple[int, ...]:
        """For evaluation only: the choice of the best hypothesis per region against a ground-truth label image
        (H×W int, 0 = background). Within each region's area, a hypothesis scores the sum of the pixel F-measures
        of its Hungarian-matched (mask, object) pairs over max(#masks, #objects), counting the objects with at least
        half of their pixels in the area; ties keep the heavier one."""
        gt = np.asarray(gt_label)
        if gt.shape != self.shape:
            raise InputError(f"gt_label shape {gt.shape} differs from the segmentation's {self.shape}")
        choice = []
        for region in self.regions:
            gt_masks = region_objects(gt, region.area)
            scores = [matched_overlap(h.masks, gt_masks, "f") for h in region.hypotheses]
            choice.append(int(np.argmax(scores)))
        return tuple(choice)

    def num_segmentations(self) -> int:
        return int(np.prod([len(r.hypotheses) for r in self.regions])) if self.regions else 1

    # -- persistence ---------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Save as a compressed ``.npz`` (masks) with a JSON header (weights, scores)."""
        arrays = {"confident": self.confident}
        meta = {"shape": list(self.shape), "regions": []}
        for r, region in enumerate(self.regions):
            arrays[f"r{r}_area"] = region.area
            hyps = []
            for j, h in enumerate(region.hypotheses):
                arrays[f"r{r}_h{j}"] = h.masks
                hyps.append({"weight": h.weight, "score": h.score, "share": h.share})
            meta["regions"].append(hyps)
        if self.table is not None:
            t = self.table
            arrays.update(table_normal=t.normal, table_offset=np.array(t.offset), table_T=t.table_from_camera,
                          table_hull=t.hull)
        np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "SegmentationHypotheses":
        """The result :meth:`save` wrote to ``path``. Raises :class:`InputError` for a missing file, or one that is
        not such a result, or whose masks do not have the size its header names."""
        path = input_file(path, "segmentation file")
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                shape = tuple(int(s) for s in meta["shape"])
                regions = tuple(
                    Region(z[f"r{r}_area"], tuple(Hypothesis(z[f"r{r}_h{j}"], h["weight"], h["score"], h.get("share"))
                                                  for j, h in enumerate(hyps)))
                    for r, hyps in enumerate(meta["regions"]))
                masks = [z["confident"], *(r.area for r in regions), *(h.masks for r in regions for h in r.hypotheses)]
                if any(m.shape[-2:] != shape for m in masks if m.size):
                    raise ValueError(f"masks of another size than the header's {shape}")
                table = None
                if "table_normal" in z:
                    table = TablePlane(z["table_normal"], float(z["table_offset"]), z["table_T"], z["table_hull"])
                return cls(z["confident"], regions, shape, table=table)
        except (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as err:
            raise InputError(f"{path} is not a segmentation saved by SegmentationHypotheses.save "
                             f"({type(err).__name__}: {err})") from None


__all__ = ["Hypothesis", "Region", "SegmentationHypotheses"]
