"""SAM 2's video predictor behind the mask-tracker interface (:class:`eos_pomdp.tracking.tracker.MaskTracker`).

Two frames make a two-frame video: the previous masks are added on frame 0 (``add_new_mask``, one object id per
mask) and propagated to frame 1. Each pixel goes to the object with the largest positive logit, so the next masks
are disjoint. SAM 2 gives masks, not motions: each object's camera-frame rigid motion is then fitted from its points
under the two masks with :func:`eos_pomdp.tracking.registration.register` (centroid-shift and FPFH guesses, ICP),
which fills the :class:`~eos_pomdp.tracking.tracker.TrackResult` like the flow tracker does (``flow`` is None).

The predictor reads a video as a folder of JPEG frames, so the two frames are written to a temporary folder at
``jpeg_quality`` (its only input format).
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from eos_pomdp.camera import backproject, validate_rgbd
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.perception.learned.common import require
from eos_pomdp.perception.learned.sam2 import build_sam2_model
from eos_pomdp.tracking.registration import RegistrationConfig, mean_displacement, register
from eos_pomdp.tracking.tracker import TrackResult


@dataclasses.dataclass(frozen=True)
class Sam2TrackerConfig:
    """Options of :class:`Sam2Tracker`. ``device``: "auto" (CUDA when present) or a torch device.
    ``jpeg_quality``: of the two frames handed to the predictor (1–100). ``min_points``: an object needs this many
    valid depth pixels under both masks for a motion fit (else it is untracked, identity motion).
    ``moved_distance`` (metres): mean point displacement from which an object moved. ``registration``: the fit."""

    device: str = "auto"
    jpeg_quality: int = 95
    min_points: int = 30
    moved_distance: float = 0.003
    registration: RegistrationConfig = RegistrationConfig(voxel_size=0.003, max_points=2000, icp_distance=0.008)

    def __post_init__(self):
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"Sam2TrackerConfig.jpeg_quality must lie in [1, 100], got {self.jpeg_quality}")
        if self.min_points < 3 or not self.moved_distance > 0:
            raise ConfigError("Sam2TrackerConfig needs min_points >= 3 and moved_distance > 0")


class Sam2Tracker:
    """``Sam2Tracker(checkpoint, model_config=None, config)``: a SAM 2 / 2.1 checkpoint and its model config as for
    :class:`~eos_pomdp.perception.learned.sam2.Sam2Segmenter`; raises the same errors."""

    name = "sam2"

    def __init__(self, checkpoint, model_config=None, config: Sam2TrackerConfig = Sam2TrackerConfig()):
        if not isinstance(config, Sam2TrackerConfig):
            raise ConfigError(f"config must be a Sam2TrackerConfig, got {type(config).__name__}")
        self.config = config
        self._predictor, self.device = build_sam2_model(checkpoint, model_config, config.device, video=True)

    def _propagate(self, prev_rgb, next_rgb, masks_prev: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Logits (len(ids)×H×W float32) of the objects ``ids`` on the next frame."""
        torch = require("torch", "sam2")
        H, W = masks_prev.shape[1:]
        logits = np.full((len(ids), H, W), -np.inf, np.float32)
        with tempfile.TemporaryDirectory(prefix="eos_sam2_") as folder, torch.inference_mode():
            for t, rgb in enumerate((prev_rgb, next_rgb)):
                Image.fromarray(rgb).save(Path(folder) / f"{t:05d}.jpg", quality=self.config.jpeg_quality)
            state = self._predictor.init_state(video_path=folder)
            for i in ids:
                self._predictor.add_new_mask(state, frame_idx=0, obj_id=int(i), mask=masks_prev[i])
            for frame, obj_ids, video_logits in self._predictor.propagate_in_video(state):
                if frame == 1:
                    row = {int(o): k for k, o in enumerate(obj_ids)}
                    out = video_logits[:, 0].float().cpu().numpy()
                    logits = np.stack([out[row[int(i)]] for i in ids])
        return logits

    def track(
        self, prev_rgb: np.ndarray, prev_depth: np.ndarray, next_rgb: np.ndarray, next_depth: np.ndarray,
        K, masks_prev: np.ndarray,
    ) -> TrackResult:
        """Move ``masks_prev`` (N×H×W bool, frame t−1) to frame t (images as in DESIGN.md; ``K`` intrinsics).
        Raises :class:`InputError` for malformed input."""
        c = self.config
        prev_rgb, prev_depth, K = validate_rgbd(prev_rgb, prev_depth, K)
        next_rgb, next_depth, _ = validate_rgbd(next_rgb, next_depth, K)
        masks_prev = np.asarray(masks_prev)
        if masks_prev.ndim != 3 or masks_prev.shape[1:] != prev_depth.shape or masks_prev.dtype != bool:
            raise InputError(f"masks_prev must be N×H×W bool with H×W = {prev_depth.shape}, "
                             f"got {masks_prev.dtype} {masks_prev.shape}")
        n = len(masks_prev)
        ids = np.flatnonzero(masks_prev.reshape(n, -1).any(1))
        masks_next = np.zeros_like(masks_prev)
        if len(ids):
            logits = self._propagate(prev_rgb, next_rgb, masks_prev, ids)
            best = np.argmax(logits, axis=0)
            positive = logits.max(axis=0) > 0
            for k, i in enumerate(ids):
                masks_next[i] = positive & (best == k)
        transforms = np.tile(np.eye(4), (n, 1, 1))
        moved, tracked = np.zeros(n, bool), np.zeros(n, bool)
        inliers, counts = np.zeros(n), np.zeros(n, np.int64)
        for i in range(n):
            src = backproject(prev_depth, K, masks_prev[i])
            dst = backproject(next_depth, K, masks_next[i])
            counts[i] = min(len(src), len(dst))
            if counts[i] < c.min_points:
                continue
            fit = register(src, dst, config=c.registration)
            tracked[i], inliers[i] = True, fit.inlier_fraction
            moved[i] = mean_displacement(src, fit.transform) >= c.moved_distance
            if moved[i]:
                transforms[i] = fit.transform
        return TrackResult(masks_next, transforms, moved, tracked, inliers, counts, None)


def make_sam2_tracker(checkpoint=None, model_config=None, config: Sam2TrackerConfig | None = None,
                      **options) -> Sam2Tracker:
    """Factory of ``TRACKERS["sam2"]``: ``options`` are :class:`Sam2TrackerConfig` fields (``device``, ...)."""
    config = Sam2TrackerConfig() if config is None else config
    names = {f.name for f in dataclasses.fields(config)}
    if set(options) - names:
        raise ConfigError(f"unknown option(s) {sorted(set(options) - names)} for Sam2TrackerConfig")
    return Sam2Tracker(checkpoint, model_config, dataclasses.replace(config, **options))


__all__ = ["Sam2Tracker", "Sam2TrackerConfig", "make_sam2_tracker"]
