"""eos_pomdp.perception: everything that looks at pixels.

The table plane and foreground (:mod:`.table`), the promptable-segmenter and top-down-detector interfaces with
their registries (:mod:`.base`), the segmentation network trained in the simulator, the default backend
(:mod:`.net`), the embedded weight-free backend (:mod:`.hierarchy`, :mod:`.embedded`), UncOS
(:mod:`.uncos`) and its result type (:mod:`.hypotheses`), and the baselines of the paper's Table I
(:mod:`.baselines`).
"""

from eos_pomdp.perception.base import (DEFAULT_SEGMENTER, DETECTORS, SEGMENTERS, PromptableSegmenter, TopDownDetector,
                                       make_detector, make_segmenter)
from eos_pomdp.perception.embedded import EmbeddedConfig, EmbeddedSegmenter, EmbeddedTopDown
from eos_pomdp.perception.hierarchy import HierarchyConfig
from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses
from eos_pomdp.perception.table import TableConfig, TablePlane, fit_table, foreground_mask
from eos_pomdp.perception.uncos import UncOS, UncOSConfig, UncOSTrace

__all__ = [
    "DEFAULT_SEGMENTER", "DETECTORS", "SEGMENTERS", "PromptableSegmenter", "TopDownDetector", "make_detector", "make_segmenter",
    "EmbeddedConfig", "EmbeddedSegmenter", "EmbeddedTopDown", "HierarchyConfig",
    "Hypothesis", "Region", "SegmentationHypotheses", "TableConfig", "TablePlane", "fit_table", "foreground_mask",
    "UncOS", "UncOSConfig", "UncOSTrace",
]
import eos_pomdp.perception.learned  # noqa: F401,E402  (registers sam, sam2 and grounded; no torch import)
import eos_pomdp.perception.net  # noqa: F401,E402  (registers "net"; JAX and the weights load when one is built)
