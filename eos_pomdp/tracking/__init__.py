"""eos_pomdp.tracking — building blocks of the belief update after a push: track → register → score → reweight.

- :mod:`~eos_pomdp.tracking.tracker`: the mask-tracker interface, its registry, and the weight-free flow tracker;
  :mod:`~eos_pomdp.tracking.sam2`: SAM 2's video predictor as a tracker (``TRACKERS["sam2"]``, a local checkpoint).
- :mod:`~eos_pomdp.tracking.registration`: rigid registration (the rigidity score s^t) and point fusion.
- :mod:`~eos_pomdp.tracking.motion`: splitting an object whose parts moved differently.
- :mod:`~eos_pomdp.tracking.likelihood`: the robust depth likelihood of each world's predicted outcome.

One step of the chain, for N objects (masks at t−1) and their point clouds η^{t−1} (camera frame at t−1)::

    result = make_tracker("flow").track(rgb0, depth0, rgb1, depth1, K, masks)          # masks at t, T_i
    reg = register(eta[i], backproject(depth1, K, result.masks_next[i]), init=result.transforms[i])
    s_t, weight = reg.inlier_fraction, reg.displacement                                 # step score s^t
    eta_t = fuse_points(apply_transform(reg.transform, eta[i]), new_points, capacity, seed)
    split = split_mask_by_motion(masks[i], depth0, depth1, K, result.flow, reg.transform)  # None: rigid
    obs, K_small = downsample_depth(depth1, K, (60, 80))
    log_lik = world_log_likelihoods(obs, rendered_worlds_depth)                        # (W,), for reweighting
"""

from eos_pomdp.tracking.flow import (compute_flow, flow_correspondences, nearest_pixels, projective_residual,
                                    seen_agreement)
from eos_pomdp.tracking.likelihood import (
    LikelihoodConfig, depth_log_likelihood, downsample_depth, world_log_likelihoods,
)
from eos_pomdp.tracking.motion import MotionSplit, MotionSplitConfig, split_by_motion, split_mask_by_motion
from eos_pomdp.tracking.registration import (
    Registration, RegistrationConfig, apply_transform, fuse_points, inlier_fraction, kabsch, mean_displacement,
    ransac_rigid, register,
)
from eos_pomdp.tracking.tracker import TRACKERS, FlowTracker, FlowTrackerConfig, MaskTracker, TrackResult, make_tracker

__all__ = [
    "FlowTracker", "FlowTrackerConfig", "LikelihoodConfig", "MaskTracker", "MotionSplit", "MotionSplitConfig",
    "Registration", "RegistrationConfig", "TRACKERS", "TrackResult", "apply_transform", "compute_flow",
    "depth_log_likelihood", "downsample_depth", "flow_correspondences", "fuse_points", "inlier_fraction", "kabsch",
    "make_tracker", "mean_displacement", "nearest_pixels", "projective_residual", "ransac_rigid", "register",
    "seen_agreement", "split_by_motion", "split_mask_by_motion",
    "world_log_likelihoods",
]
