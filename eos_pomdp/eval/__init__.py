"""eos_pomdp.eval: segmentation metrics, objects read whole by size, calibration of the region posteriors, world-model
fidelity and RGB-D dataset readers/writers (benchmarks build on these)."""

from eos_pomdp.eval.calibration import (
    Reliability,
    brier_score,
    expected_calibration_error,
    region_posterior_pairs,
    reliability,
)

from eos_pomdp.eval.datasets import (
    LAYOUTS,
    OCID_DEFAULT_INTRINSICS,
    Dataset,
    DatasetError,
    DatasetWriter,
    Frame,
    fit_intrinsics_from_organized_cloud,
    open_dataset,
)
from eos_pomdp.eval.fidelity import (
    DepthErrors,
    depth_errors,
    first_place_credit,
    motion_errors,
    pooled_mask,
    rotation_angle,
)
from eos_pomdp.eval.metrics import (
    DEFAULT_BOUNDARY_TOLERANCE,
    DEFAULT_F_THRESHOLD,
    SCORE_FIELDS,
    SegmentationMetrics,
    best_iou,
    mean_metrics,
    segmentation_metrics,
)
from eos_pomdp.eval.sizes import (OUTCOMES, SEGMENT_OUTCOMES, SIZE_BINS, WHOLE_IOU, object_lengths, object_outcomes,
                                  segment_outcomes, whole_by_size)

__all__ = [
    "segmentation_metrics", "mean_metrics", "SegmentationMetrics", "SCORE_FIELDS",
    "DEFAULT_BOUNDARY_TOLERANCE", "DEFAULT_F_THRESHOLD",
    "open_dataset", "Dataset", "Frame", "DatasetWriter", "DatasetError", "LAYOUTS",
    "OCID_DEFAULT_INTRINSICS", "fit_intrinsics_from_organized_cloud",
    "Reliability", "reliability", "expected_calibration_error", "brier_score", "region_posterior_pairs",
    "DepthErrors", "depth_errors", "first_place_credit", "motion_errors", "pooled_mask", "rotation_angle",
    "SIZE_BINS", "WHOLE_IOU", "best_iou", "object_lengths", "whole_by_size", "OUTCOMES", "object_outcomes",
    "SEGMENT_OUTCOMES", "segment_outcomes",
]
