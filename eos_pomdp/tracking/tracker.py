"""Mask trackers between two RGB-D frames: the interface, a registry by name, and the weight-free default.

The default :class:`FlowTracker` (the paper used XMem; a SAM2 video-predictor adapter may register beside it):

1. dense optical flow between the two grey images (OpenCV DIS, at reduced resolution);
2. per mask, the flow and both depth images give 3-D correspondences; a seeded RANSAC + Kabsch fit gives the
   object's rigid motion, refined by point-to-plane ICP (Open3D) against the next frame's points near where the
   fit puts the object; a fit that puts too few of the object's points on surfaces seen at their depth and in
   their colour (flow fails on large motions of plain objects and confuses look-alike neighbours; depth alone
   cannot tell a box from its neighbour of the same height) competes with the identity and with a search: ICP
   from the object shifted onto each region where the depth came nearer;
3. the mask moves by projecting its transformed points into the next image, closed by morphology (OpenCV);
4. overlaps are resolved by depth: a pixel whose observed depth disagrees with an object's predicted depth is
   dropped from it (it is occluded, or the object is not there), and of the objects that agree the nearer wins;
5. surfaces the motion revealed (newly nearer pixels next to a moved mask and close to its points) join it.

An object whose fitted motion is below ``moved_distance`` keeps its mask (less what something now hides).
All transforms are camera-frame rigid motions prev → next (``p_next = R p_prev + t``, metres).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Protocol

import cv2
import numpy as np
from scipy.spatial import cKDTree

from eos_pomdp.camera import Intrinsics, backproject, validate_rgbd
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.tracking.flow import (DIS_PRESETS, compute_flow, flow_correspondences, nearest_pixels,
                                     projective_residual)
from eos_pomdp.tracking.registration import (
    RegistrationConfig, apply_transform, mean_displacement, ransac_rigid, register,
)


@dataclasses.dataclass(frozen=True)
class TrackResult:
    """Masks at t from masks at t−1, for N objects in an H×W image.

    ``masks_next`` (N×H×W bool). ``transforms`` (N×4×4): camera-frame rigid motion prev → next (identity for an
    object that did not move or could not be fitted). ``moved`` (N,) bool: the motion exceeds the tracker's
    threshold. ``tracked`` (N,) bool: enough correspondences for a fit. ``inlier_fraction`` (N,): the fraction of
    the object's flow correspondences that the transform explains (low when its parts moved differently); NaN
    when the flow could not explain the motion and the tracker's search found it (the flow's rigidity is unknown).
    ``num_correspondences`` (N,) int. ``flow`` (H×W×2 float32 pixels, prev → next) when the tracker computes one,
    for :func:`~eos_pomdp.tracking.motion.split_mask_by_motion`; None otherwise. ``agreement`` (N,), where the
    tracker measures it: the fraction of the object's points at t−1 that the transform puts where the next depth
    sees a surface at their depth (low: hidden, or lost).
    """

    masks_next: np.ndarray
    transforms: np.ndarray
    moved: np.ndarray
    tracked: np.ndarray
    inlier_fraction: np.ndarray
    num_correspondences: np.ndarray
    flow: np.ndarray | None = None
    agreement: np.ndarray | None = None


class MaskTracker(Protocol):
    """Anything that moves N masks from one RGB-D frame to the next (see :class:`TrackResult`)."""

    def track(
        self, prev_rgb: np.ndarray, prev_depth: np.ndarray, next_rgb: np.ndarray, next_depth: np.ndarray,
        K, masks_prev: np.ndarray,
    ) -> TrackResult: ...


@dataclasses.dataclass(frozen=True)
class FlowTrackerConfig:
    """Settings of :class:`FlowTracker` (metres, and pixels of the input image, unless said).

    Flow: ``flow_width`` (flow computed at this image width; 0 = full), ``flow_preset`` (DIS preset).
    Fit: masks are eroded by ``erode_px`` before sampling (flow is unreliable at boundaries) and at most
    ``max_correspondences`` are used; fewer than ``min_correspondences`` leaves the object untracked.
    ``ransac_distance`` / ``ransac_iterations``: RANSAC inlier distance and hypotheses.
    ``icp``: refine with ICP (``registration``: its settings) against the next-frame points where the object may
    be: within ``search_radius`` of its mask, on pixels that came nearer by ``depth_tolerance``, that the mask
    covered, or that lie near where the flow fit puts it (both within ``icp_margin_px``).
    Agreement: the fraction of the object's points that a transform puts where the next depth sees a surface
    within ``depth_tolerance`` and the next image sees their colour within ``colour_tolerance`` (CIELAB distance
    with lightness halved, since shading changes as a face turns; None: depth alone). Around 25 simulated pushes
    (320×240, true motions), 99% of an object's visible points changed chroma by less than 11 and lightness by less
    than 12, while the median chromas of two different objects lay more than 11 apart in nine pairs of ten.
    A flow fit below ``accept_agreement`` competes with the identity and with a search (the object shifted onto
    each of the ``search_candidates`` largest regions that came nearer, ICP at ``search_icp_distance`` then fine),
    which must beat both by ``search_margin``.
    ``moved_distance``: mean point displacement below which the object did not move.
    Masks: ``depth_tolerance`` (observed vs predicted depth), ``close_px`` (closing of the projected mask),
    ``open_px`` (opening of a moved mask), ``min_area_fraction`` (connected parts smaller than this fraction of
    the image are dropped from a moved mask), ``grow_distance`` (revealed surfaces within this of a moved object's
    points join its mask, see :meth:`FlowTracker._grow`; 0 = off); pixel sizes are kernel radii. ``seed``: subsampling and RANSAC.
    """

    flow_width: int = 640
    flow_preset: str = "medium"
    erode_px: int = 2
    max_correspondences: int = 500
    min_correspondences: int = 30
    ransac_distance: float = 0.006
    ransac_iterations: int = 128
    icp: bool = True
    icp_margin_px: int = 6
    accept_agreement: float = 0.9
    search_radius: float = 0.15
    search_candidates: int = 4
    search_icp_distance: float = 0.03
    search_margin: float = 0.05
    registration: RegistrationConfig = RegistrationConfig(voxel_size=0.003, max_points=2000, icp_distance=0.008)
    moved_distance: float = 0.003
    depth_tolerance: float = 0.015
    colour_tolerance: float | None = 10.0
    close_px: int = 2
    open_px: int = 1
    min_area_fraction: float = 1e-4
    grow_distance: float = 0.02
    seed: int = 0

    def __post_init__(self):
        if self.flow_preset not in DIS_PRESETS:
            raise ConfigError(
                f"FlowTrackerConfig.flow_preset must be one of {sorted(DIS_PRESETS)}, got {self.flow_preset!r}")
        for name in ("ransac_distance", "search_radius", "search_icp_distance", "moved_distance", "depth_tolerance"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"FlowTrackerConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("erode_px", "icp_margin_px", "close_px", "open_px", "flow_width"):
            if getattr(self, name) < 0:
                raise ConfigError(f"FlowTrackerConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.colour_tolerance is not None and not self.colour_tolerance > 0:
            raise ConfigError(f"FlowTrackerConfig.colour_tolerance must be > 0 or None, got {self.colour_tolerance}")
        if not 0 <= self.accept_agreement <= 1 or self.search_candidates < 0:
            raise ConfigError("FlowTrackerConfig needs 0 <= accept_agreement <= 1 and search_candidates >= 0")
        if self.min_correspondences < 3 or self.max_correspondences < self.min_correspondences:
            raise ConfigError("FlowTrackerConfig needs 3 <= min_correspondences <= max_correspondences")


def _kernel(px: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))


def _check_masks(masks, shape) -> np.ndarray:
    m = np.asarray(masks)
    if m.ndim != 3 or m.shape[1:] != shape:
        raise InputError(f"masks_prev must be N×H×W with H×W = {shape}, got shape {m.shape}")
    if m.dtype != bool:
        raise InputError(f"masks_prev must be bool, got dtype {m.dtype}")
    return m


def _project(points: np.ndarray, K: Intrinsics, shape, close_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Splat camera-frame ``points`` into an H×W z-buffer and close its holes: (mask, depth with inf outside)."""
    h, w = shape
    zbuf = np.full(shape, np.inf, np.float32)
    z = points[:, 2]
    front = z > 1e-6
    u = np.rint(K.fx * points[front, 0] / z[front] + K.cx).astype(np.int64)
    v = np.rint(K.fy * points[front, 1] / z[front] + K.cy).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    np.minimum.at(zbuf, (v[inside], u[inside]), z[front][inside].astype(np.float32))
    splat = np.isfinite(zbuf)
    if close_px == 0:
        return splat, zbuf
    kernel = _kernel(close_px)
    closed = cv2.morphologyEx(splat.astype(np.uint8), cv2.MORPH_CLOSE, kernel).astype(bool)
    filled = cv2.erode(zbuf, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)  # nearest surface nearby
    depth = np.where(splat, zbuf, np.where(closed, filled, np.inf))
    return closed & np.isfinite(depth), depth


def _lab(rgb: np.ndarray) -> np.ndarray:
    """H×W×3 float32 CIELAB of an RGB uint8 image, lightness halved (see ``FlowTrackerConfig.colour_tolerance``)."""
    lab = cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)
    lab[..., 0] *= 0.5
    return lab


@dataclasses.dataclass(frozen=True)
class _Frames:
    """What every object's fit shares: both depth images, K, the flow, where the scene came nearer, and both
    images in CIELAB (lightness halved; None when colour is not used)."""

    prev_depth: np.ndarray
    next_depth: np.ndarray
    K: Intrinsics
    flow: np.ndarray
    nearer: np.ndarray  # H×W bool: at t something stands in front of what was there at t−1 (or depth appeared)
    prev_lab: np.ndarray | None = None
    next_lab: np.ndarray | None = None


class FlowTracker:
    """The weight-free tracker (optical flow + depth + RANSAC/ICP); see the module docstring."""

    name = "flow"

    def __init__(self, config: FlowTrackerConfig = FlowTrackerConfig()):
        self.config = config

    def _agreement(self, points: np.ndarray, T: np.ndarray, f: _Frames) -> float:
        """The fraction of ``points`` (camera frame at t−1) that ``T`` puts where the next frame sees a surface at
        their depth and, when colour is used, in their colour."""
        agree = projective_residual(points, T, f.next_depth, f.K) < self.config.depth_tolerance
        if f.prev_lab is not None:
            v0, u0, _ = nearest_pixels(points, f.K, f.prev_depth.shape)
            v1, u1, _ = nearest_pixels(apply_transform(T, points), f.K, f.next_depth.shape)
            change = np.linalg.norm(f.next_lab[v1, u1] - f.prev_lab[v0, u0], axis=1)
            agree &= change < self.config.colour_tolerance
        return float(np.mean(agree))

    def _target(self, mask: np.ndarray, f: _Frames, points: np.ndarray | None = None,
                T: np.ndarray | None = None) -> np.ndarray:
        """Next-frame points (Q×3) where the object may be at t: within ``search_radius`` of its mask, on pixels
        that came nearer or that it covered before (the static table and neighbours are left out), and, given a
        guess ``T`` of its previous ``points``, all pixels within ``icp_margin_px`` of where ``T`` puts them."""
        margin = _kernel(self.config.icp_margin_px)
        own = cv2.dilate(mask.astype(np.uint8), margin).astype(bool)
        pixels = self._window(mask, f) & (f.nearer | own)
        if T is not None:
            guess, _ = _project(apply_transform(T, points), f.K, mask.shape, self.config.close_px)
            pixels |= cv2.dilate(guess.astype(np.uint8), margin).astype(bool)
        return backproject(f.next_depth, f.K, pixels)

    def _window(self, mask: np.ndarray, f: _Frames) -> np.ndarray:
        """The mask's bounding box grown by ``search_radius`` (metres, at the object's median depth)."""
        v, u = np.nonzero(mask)
        z = np.median(f.prev_depth[mask & (f.prev_depth > 0)])
        r = int(np.ceil(self.config.search_radius * f.K.fx / z))
        window = np.zeros(mask.shape, bool)
        window[max(v.min() - r, 0):v.max() + r + 1, max(u.min() - r, 0):u.max() + r + 1] = True
        return window

    def _search(self, src, target, mask, f: _Frames) -> np.ndarray | None:
        """A transform where the flow failed: the object shifted onto each large region that came nearer around
        it, ICP coarse (``search_icp_distance``) to fine from each, the best registration (None: no region)."""
        c = self.config
        window = self._window(mask, f)
        _, labels, stats, _ = cv2.connectedComponentsWithStats((window & f.nearer).astype(np.uint8), connectivity=8)
        areas = stats[1:, cv2.CC_STAT_AREA]
        order = 1 + np.argsort(-areas, kind="stable")[: c.search_candidates]
        guesses = []
        for lab in order:
            if stats[lab, cv2.CC_STAT_AREA] < max(c.min_area_fraction * mask.size, 0.1 * mask.sum()):
                continue
            region = backproject(f.next_depth, f.K, labels == lab)
            if len(region) < 3:
                continue
            T = np.eye(4)
            T[:3, 3] = region.mean(axis=0) - src.mean(axis=0)
            guesses.append(T)
        if not guesses:
            return None
        coarse = dataclasses.replace(c.registration, coarse_icp_distance=c.search_icp_distance)
        return register(src, target, init=np.stack(guesses), config=coarse).transform

    def _fit(self, mask: np.ndarray, f: _Frames):
        """(transform, tracked, inlier fraction, correspondences, agreement) of one object.

        The flow fit (RANSAC over flow correspondences, ICP-refined) and the identity compete on depth agreement
        (the share of the object's points put on surfaces seen at their depth) plus the share of the flow
        correspondences each explains. When the winner's agreement is below ``accept_agreement``, the search
        competes too (on depth agreement; it must win by ``search_margin``)."""
        c = self.config
        eroded = cv2.erode(mask.astype(np.uint8), _kernel(c.erode_px)).astype(bool) if c.erode_px else mask
        if (eroded & (f.prev_depth > 0)).sum() < c.min_correspondences:
            eroded = mask
        _, src, dst = flow_correspondences(
            eroded, f.prev_depth, f.next_depth, f.K, f.flow, max_points=c.max_correspondences, seed=c.seed
        )
        tracked = len(src) >= c.min_correspondences
        points = backproject(f.prev_depth, f.K, mask)
        if len(points) < 3:
            return np.eye(4), False, 0.0, len(src), 0.0
        rng = np.random.default_rng(c.seed)
        probe = points if len(points) <= c.max_correspondences else points[
            np.sort(rng.choice(len(points), c.max_correspondences, replace=False))]
        candidates = [np.eye(4)]
        if tracked:
            T, _ = ransac_rigid(src, dst, threshold=c.ransac_distance, iterations=c.ransac_iterations, seed=c.seed)
            if c.icp and mean_displacement(src, T) >= c.moved_distance:
                target = self._target(mask, f, points, T)
                if len(target) >= 3:
                    T = register(points, target, init=T, config=c.registration).transform
            candidates.insert(0, T)
        # Depth agreement cannot see a box slide over its own top face; the flow can: both vote.
        agreements = [self._agreement(probe, T, f) for T in candidates]
        flow_votes = [self._flow_inliers(T, src, dst) if tracked else 0.0 for T in candidates]
        k = int(np.argmax(np.add(agreements, flow_votes)))  # the first of equal scores: the flow fit, then identity
        best, agreement = candidates[k], agreements[k]
        if agreement < c.accept_agreement and c.search_candidates > 0:
            target = self._target(mask, f)  # without the guess's surroundings: coarse ICP would grab the table
            found = self._search(points, target, mask, f) if len(target) >= 3 else None
            if found is not None and (a := self._agreement(probe, found, f)) > agreement + c.search_margin:
                # The flow failed (a long push): its correspondences say nothing of the object's rigidity.
                return found, tracked, float("nan"), len(src), a
        if not tracked:
            return best, False, 0.0, len(src), agreement
        return best, True, flow_votes[k], len(src), agreement

    def _flow_inliers(self, T: np.ndarray, src: np.ndarray, dst: np.ndarray) -> float:
        """The fraction of flow correspondences ``src`` → ``dst`` that ``T`` explains (within ``ransac_distance``)."""
        return float(np.mean(np.linalg.norm(apply_transform(T, src) - dst, axis=1) < self.config.ransac_distance))

    def track(
        self, prev_rgb: np.ndarray, prev_depth: np.ndarray, next_rgb: np.ndarray, next_depth: np.ndarray,
        K, masks_prev: np.ndarray,
    ) -> TrackResult:
        """Move ``masks_prev`` (N×H×W bool, frame t−1) to frame t. Images as in DESIGN.md (rgb H×W×3 uint8, depth
        H×W float32 metres, 0 = missing; ``K`` intrinsics). Raises :class:`InputError` for malformed input."""
        c = self.config
        prev_rgb, prev_depth, K = validate_rgbd(prev_rgb, prev_depth, K)
        next_rgb, next_depth, _ = validate_rgbd(next_rgb, next_depth, K)
        masks_prev = _check_masks(masks_prev, prev_depth.shape)
        n, shape = len(masks_prev), prev_depth.shape
        flow = compute_flow(prev_rgb, next_rgb, width=c.flow_width, preset=c.flow_preset)
        nearer = (next_depth > 0) & ((prev_depth == 0) | (next_depth < prev_depth - c.depth_tolerance))
        colour = c.colour_tolerance is not None
        frames = _Frames(prev_depth, next_depth, K, flow, nearer, _lab(prev_rgb) if colour else None,
                         _lab(next_rgb) if colour else None)
        transforms = np.tile(np.eye(4), (n, 1, 1))
        moved, tracked = np.zeros(n, bool), np.zeros(n, bool)
        inlier_fraction, counts, agreement = np.zeros(n), np.zeros(n, np.int64), np.zeros(n)
        in_mask = np.zeros((n,) + shape, bool)
        predicted = np.full((n,) + shape, np.nan, np.float32)  # NaN: in the mask, depth unknown
        moved_points = {}
        for i, mask in enumerate(masks_prev):
            T, tracked[i], inlier_fraction[i], counts[i], agreement[i] = self._fit(mask, frames)
            points = backproject(prev_depth, K, mask)
            moved[i] = mean_displacement(points, T) >= c.moved_distance
            if moved[i]:
                transforms[i] = T
                moved_points[i] = apply_transform(T, points)
                in_mask[i], depth = _project(moved_points[i], K, shape, c.close_px)
                predicted[i] = np.where(in_mask[i], depth, np.nan)
            else:
                in_mask[i] = mask
                predicted[i] = np.where(mask & (prev_depth > 0), prev_depth, np.nan)
        masks_next = self._grow(self._resolve(in_mask, predicted, next_depth, moved), moved_points, frames)
        return TrackResult(masks_next, transforms, moved, tracked, inlier_fraction, counts, flow=flow,
                           agreement=agreement)

    def _resolve(self, in_mask, predicted, observed, moved) -> np.ndarray:
        """Drop pixels whose observed depth disagrees with the prediction, give each pixel to the nearest
        agreeing object, and clean the moved masks (opening, small parts)."""
        c = self.config
        agree = in_mask & ((observed == 0) | np.isnan(predicted) | (np.abs(observed - predicted) < c.depth_tolerance))
        key = np.where(agree, np.where(np.isnan(predicted), np.float32(1e6), predicted), np.inf)
        winner = np.argmin(key, axis=0) if len(key) else np.zeros(observed.shape, np.int64)
        out = agree & (np.arange(len(key))[:, None, None] == winner[None])
        min_area = c.min_area_fraction * observed.size
        for i in np.nonzero(moved)[0]:
            m = out[i].astype(np.uint8)
            if c.open_px:
                m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _kernel(c.open_px))
            k, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
            big = np.nonzero(stats[:, cv2.CC_STAT_AREA] >= min_area)[0]
            out[i] = np.isin(labels, big[big > 0])
        return out

    def _grow(self, masks: np.ndarray, moved_points: dict[int, np.ndarray], f: _Frames) -> np.ndarray:
        """Add the surfaces a motion revealed (a box turned shows a new side): unclaimed pixels that came nearer,
        in a connected region touching a moved mask, whose points lie within ``grow_distance`` of that object's
        moved points (the nearest moved object takes a pixel)."""
        c = self.config
        free = f.nearer & ~masks.any(axis=0)
        if c.grow_distance <= 0 or not moved_points or not free.any():
            return masks
        _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
        v, u = np.nonzero(free)
        z = f.next_depth[v, u].astype(np.float64)
        pts = np.stack([(u - f.K.cx) * z / f.K.fx, (v - f.K.cy) * z / f.K.fy, z], axis=1)
        nearest, owner = np.full(len(pts), np.inf), np.full(len(pts), -1)
        for i, q in moved_points.items():
            touching = np.unique(labels[cv2.dilate(masks[i].astype(np.uint8), _kernel(1)).astype(bool) & free])
            d, _ = cKDTree(q).query(pts, distance_upper_bound=c.grow_distance)
            take = np.isin(labels[v, u], touching) & (d < nearest)
            nearest[take], owner[take] = d[take], i
        out = masks.copy()
        for i in moved_points:
            out[i, v[owner == i], u[owner == i]] = True
        return out


def _sam2_tracker(**options) -> MaskTracker:
    """SAM 2's video predictor (:mod:`eos_pomdp.tracking.sam2`), imported when built: torch only then."""
    from eos_pomdp.tracking.sam2 import make_sam2_tracker

    return make_sam2_tracker(**options)


TRACKERS: dict[str, Callable[..., MaskTracker]] = {"flow": FlowTracker, "sam2": _sam2_tracker}


def make_tracker(name: str = "flow", **kwargs) -> MaskTracker:
    """The tracker registered as ``name`` (``TRACKERS``), built with ``kwargs`` (e.g. ``config=...``)."""
    if name not in TRACKERS:
        raise ConfigError(f"unknown mask tracker {name!r}; registered: {sorted(TRACKERS)}")
    return TRACKERS[name](**kwargs)
