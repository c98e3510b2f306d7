"""The supporting table plane (RANSAC, Open3D), the table frame, and the foreground above the table.

The table frame has z up (towards the camera's side of the plane), its origin where the camera's optical axis meets
the plane (or the inliers' centroid when the axis misses it), and x along the camera's x axis projected on the plane.
"""

from __future__ import annotations

import dataclasses
import logging

import cv2
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from eos_pomdp.camera import Intrinsics, backproject, pixel_grid_points
from eos_pomdp.errors import ConfigError, NoTablePlaneError
from eos_pomdp.validate import table_distance

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class TableConfig:
    """Thresholds of the plane fit (metres unless said).

    ``distance_threshold``: RANSAC inlier distance. ``voxel_size``: downsampling before RANSAC.
    ``ransac_iterations`` / ``seed``: planes tried per extraction and the seed of their generator (the fit is the
    same for a seed whatever else the machine runs). ``min_inlier_fraction``: a plane must hold this fraction of
    the valid points.
    ``max_planes``: planes extracted in turn (table, floor, wall...). ``parallel_deg``: planes within this angle are
    parallel; of parallel candidates the one nearest the camera holding at least ``nearer_fraction`` of the
    largest plane's inliers and lying at least ``min_table_rise`` above it is the table (a table in front of a
    floor; a large box's top lies lower above its table: the tallest objects the simulator draws stand 30 cm, and a
    table stands 40 cm or more above a floor). A parallel plane below the one so chosen, by less than
    ``min_table_rise``, and seen through it (most of its points within the chosen plane's footprint, which a table
    would hide) is what it stands on: the tops of many objects of one height can hold more points than the table
    seen between them.
    ``hull_margin``: foreground points may lie this far outside the table's convex hull; with ``near_side``, the
    hull widened to the camera's foot on the plane (an object at the image's near border hides the table it stands
    on). ``min_height``/``max_height``: foreground height band above the plane.
    ``connected_gap``: the table is the largest part of the plane's inliers whose pieces lie within this gap of each
    other (a chair seat or a shelf at the table's height beyond it is not the table); 0 keeps every inlier.
    """

    distance_threshold: float = 0.008
    voxel_size: float = 0.005
    min_inlier_fraction: float = 0.08
    max_planes: int = 3
    parallel_deg: float = 12.0
    nearer_fraction: float = 0.3
    min_table_rise: float = 0.3
    hull_margin: float = 0.03
    near_side: bool = True
    connected_gap: float = 0.1
    min_height: float = 0.004
    max_height: float = 0.5
    ransac_iterations: int = 500
    seed: int = 0
    refit: bool = True
    fill_px: int = 2

    def __post_init__(self):
        for name in ("distance_threshold", "voxel_size", "min_inlier_fraction", "hull_margin", "max_height",
                     "min_table_rise"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"TableConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.connected_gap >= 0:
            raise ConfigError(f"TableConfig.connected_gap must be >= 0, got {self.connected_gap}")
        if self.fill_px < 0:
            raise ConfigError(f"TableConfig.fill_px must be >= 0, got {self.fill_px}")
        if self.max_planes < 1 or self.ransac_iterations < 1:
            raise ConfigError("TableConfig.max_planes and ransac_iterations must be >= 1")


@dataclasses.dataclass(frozen=True)
class TablePlane:
    """``normal`` (3,) unit, camera frame, pointing to the camera's side; plane: normal·p + ``offset`` = 0.
    ``table_from_camera`` (4×4) maps camera-frame points to the table frame; ``hull`` (M×2) is the convex hull of
    the inliers in table-frame xy."""

    normal: np.ndarray
    offset: float
    table_from_camera: np.ndarray
    hull: np.ndarray

    @property
    def camera_from_table(self) -> np.ndarray:
        return np.linalg.inv(self.table_from_camera)

    def height(self, points_cam: np.ndarray) -> np.ndarray:
        """Signed height (metres) above the plane of camera-frame points (…×3)."""
        return points_cam @ self.normal + self.offset

    def to_table(self, points_cam: np.ndarray) -> np.ndarray:
        T = self.table_from_camera
        return points_cam @ T[:3, :3].T + T[:3, 3]

    def to_camera(self, points_table: np.ndarray) -> np.ndarray:
        T = self.camera_from_table
        return points_table @ T[:3, :3].T + T[:3, 3]

    def inside_hull(self, xy: np.ndarray, margin: float, *, near_side: bool = False) -> np.ndarray:
        """Whether table-frame xy points (N×2) lie within ``margin`` of the table's convex hull; with ``near_side``,
        of the hull together with the camera's foot on the plane (the table's part between the camera and what it
        sees of the table, hidden under the objects that stand there)."""
        corners = self.hull if not near_side else np.vstack([self.hull, self.to_table(np.zeros((1, 3)))[:, :2]])
        hull = ConvexHull(corners)
        return (xy @ hull.equations[:, :2].T + hull.equations[:, 2] <= margin).all(axis=1)


def _table_frame(normal: np.ndarray, offset: float, inliers: np.ndarray) -> np.ndarray:
    z = normal
    x = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - normal[1] * normal
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    # Origin: optical axis ∩ plane, t·(n·ẑ) + offset = 0, if in front of the camera and near the inliers.
    denom = normal[2]
    origin = inliers.mean(axis=0)
    if abs(denom) > 1e-6:
        t = -offset / denom
        if t > 0 and np.linalg.norm(np.array([0, 0, t]) - origin) < 2.0:
            origin = np.array([0.0, 0.0, t])
    R = np.stack([x, y, z])  # rows: table axes in camera frame
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ origin
    return T


def _seen_through(upper: tuple, lower: tuple) -> float:
    """The share of the ``lower`` plane's inlier points that lie within the ``upper`` one's footprint (the convex
    hull of its inliers, both projected on it): a table hides what is under it, the gaps between objects' tops do
    not. ``upper``/``lower``: (normal, offset, inlier points) candidates."""
    from scipy.spatial import Delaunay

    T = _table_frame(*upper)
    xy_upper, xy_lower = ((points @ T[:3, :3].T + T[:3, 3])[:, :2] for points in (upper[2], lower[2]))
    try:
        return float(np.mean(Delaunay(xy_upper).find_simplex(xy_lower) >= 0))
    except QhullError:
        return 0.0


def _least_squares_plane(points: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, float]:
    """Total-least-squares plane through ``points`` (N×3), its normal on the side of ``normal``, facing the camera."""
    centre = points.mean(axis=0)
    n = np.linalg.svd(points - centre, full_matrices=False)[2][-1]
    n = n if n @ normal > 0 else -n
    return n, float(-n @ centre)


def _largest_connected(xy: np.ndarray, gap: float) -> np.ndarray:
    """The points of ``xy`` (N×2, metres) in the largest group whose members lie within ``gap`` of one another
    (chained): points rasterised at a quarter of the gap, cells grown by half the gap, 8-connected parts."""
    from scipy import ndimage

    cell = gap / 4.0
    ij = np.floor((xy - xy.min(axis=0)) / cell).astype(int)
    grid = np.zeros(ij.max(axis=0) + 1, bool)
    grid[ij[:, 0], ij[:, 1]] = True
    grown = ndimage.binary_dilation(grid, iterations=2)
    parts, _ = ndimage.label(grown, structure=np.ones((3, 3), bool))
    of_point = parts[ij[:, 0], ij[:, 1]]
    return xy[of_point == np.bincount(of_point).argmax()]


def _ransac_plane(points: np.ndarray, threshold: float, iterations: int, rng: np.random.Generator,
                  chunk: int = 64) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC of a plane through ``points`` (N×3): ``iterations`` planes through 3 points drawn by ``rng``, the
    first with the most points within ``threshold``. Returns (unit normal, offset, inlier indices). Open3D's
    ``segment_plane`` samples on several threads, and which plane it returns then depends on the machine's load;
    this one depends only on the generator."""
    idx = rng.integers(0, len(points), size=(iterations, 3))
    p0, p1, p2 = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    normals = np.cross(p1 - p0, p2 - p0)
    length = np.linalg.norm(normals, axis=1)
    ok = length > 1e-12
    normals = np.where(ok[:, None], normals / np.maximum(length, 1e-12)[:, None], 0.0)
    offsets = -np.einsum("ij,ij->i", normals, p0)
    counts = np.concatenate([_within(points @ normals[i:i + chunk].T, offsets[i:i + chunk], threshold)
                             for i in range(0, iterations, chunk)])
    counts[~ok] = -1
    best = int(np.argmax(counts))
    n, d = normals[best], float(offsets[best])
    return n, d, np.flatnonzero(np.abs(points @ n + d) < threshold)


def _within(distances: np.ndarray, offsets: np.ndarray, threshold: float) -> np.ndarray:
    """Per column of ``distances`` (N×P, the points' ``n·p`` for P planes; overwritten), the number of points
    within ``threshold`` of its plane once ``offsets`` (P,) are added: in place, one N×P array in all."""
    distances += offsets
    np.abs(distances, out=distances)
    return np.count_nonzero(distances < threshold, axis=0)


def fit_table(depth: np.ndarray, K: Intrinsics, config: TableConfig = TableConfig()) -> TablePlane:
    """Fit the table plane to a (validated) depth image. Raises :class:`NoTablePlaneError`, and
    :class:`DepthUnitsError` when the plane lies too far for depth in metres
    (:func:`eos_pomdp.validate.table_distance`)."""
    import open3d as o3d  # here, so that importing perception does not need Open3D (GPU hosts run the planner)

    pts = backproject(depth, K)
    if len(pts) < 100:
        raise NoTablePlaneError(f"only {len(pts)} valid depth pixels: too few to fit a table plane")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(config.voxel_size)
    rng = np.random.default_rng(config.seed)
    total = len(cloud.points)
    candidates = []  # (normal, offset, inlier points)
    rest = np.asarray(cloud.points)
    for _ in range(config.max_planes):
        if len(rest) < max(30, config.min_inlier_fraction * total):
            break
        n, d, idx = _ransac_plane(rest, config.distance_threshold, config.ransac_iterations, rng)
        if len(idx) < config.min_inlier_fraction * total:
            break
        if d < 0:  # orient the normal towards the camera (origin): n·0 + d > 0
            n, d = -n, -d
        candidates.append((n, d, rest[idx]))
        rest = np.delete(rest, idx, axis=0)
    if not candidates:
        raise NoTablePlaneError(
            f"no plane holds {config.min_inlier_fraction:.0%} of the {total} depth points "
            "(is the table in view and the depth in metres?)"
        )
    best = max(candidates, key=lambda c: len(c[2]))
    cos_par = np.cos(np.deg2rad(config.parallel_deg))
    nearer = [c for c in candidates if abs(c[0] @ best[0]) > cos_par and c[1] <= best[1] - config.min_table_rise
              and len(c[2]) >= config.nearer_fraction * len(best[2])]
    if nearer:
        log.info("a nearer parallel plane was taken as the table (the larger one is likely the floor)")
        best = min(nearer, key=lambda c: c[1])
    under = [c for c in candidates if abs(c[0] @ best[0]) > cos_par and best[1] < c[1] < best[1] + config.min_table_rise
             and _seen_through(best, c) > 0.5]
    if under:
        log.info("a parallel plane seen through the chosen one, less than a table's height below it, was taken as "
                 "the table (the tops of objects of one height cover most of it)")
        best = max(under, key=lambda c: c[1])
    n, d, inl = best
    if config.refit:
        # Least squares on the inliers, re-selected from the whole cloud until the set is stable.
        pts_all = np.asarray(cloud.points)
        sel = np.abs(pts_all @ n + d) < config.distance_threshold
        for _ in range(5):
            n, d, inl = *_least_squares_plane(pts_all[sel], n), pts_all[sel]
            moved = np.abs(pts_all @ n + d) < config.distance_threshold
            if np.array_equal(sel, moved):
                break
            sel = moved
    table_distance(d)
    T = _table_frame(n, d, inl)
    xy = (inl @ T[:3, :3].T + T[:3, 3])[:, :2]
    if config.connected_gap > 0:
        xy = _largest_connected(xy, config.connected_gap)
    try:
        hull = xy[ConvexHull(xy).vertices]
    except QhullError:
        raise NoTablePlaneError("the table inliers are degenerate (collinear)") from None
    return TablePlane(n, float(d), T, hull)


def over_table_mask(depth: np.ndarray, K: Intrinsics, table: TablePlane, config: TableConfig = TableConfig(),
                    min_height: float = -np.inf, points: np.ndarray | None = None) -> np.ndarray:
    """H×W bool: valid pixels over the table's hull (within ``hull_margin``), between ``min_height`` and
    ``max_height`` above its plane: the table and what stands on it, without the floor or furniture beyond.
    ``points``: the H×W×3 :func:`~eos_pomdp.camera.pixel_grid_points` of ``depth`` when the caller has them."""
    pts = pixel_grid_points(depth, K) if points is None else points
    h = table.height(pts)
    mask = (depth > 0) & (h > min_height) & (h < config.max_height)
    if mask.any():
        xy = table.to_table(pts[mask])[:, :2]
        mask[mask] = table.inside_hull(xy, config.hull_margin, near_side=config.near_side)
    return mask


def foreground_mask(depth: np.ndarray, K: Intrinsics, table: TablePlane,
                    config: TableConfig = TableConfig()) -> np.ndarray:
    """H×W bool: valid pixels between ``min_height`` and ``max_height`` above the table, over the table's hull."""
    return over_table_mask(depth, K, table, config, config.min_height)


def object_mask(depth: np.ndarray, K: Intrinsics, table: TablePlane, config: TableConfig = TableConfig(),
                min_px: int = 1) -> np.ndarray:
    """H×W bool: :func:`foreground_mask`, plus missing-depth pixels closed in by it (within ``fill_px``), minus
    connected pieces (8-connected) smaller than ``min_px`` pixels (speckle of depth noise above the plane)."""
    fg = foreground_mask(depth, K, table, config)
    if config.fill_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * config.fill_px + 1,) * 2)
        closed = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_CLOSE, k) > 0
        fg |= closed & (depth <= 0)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
    return keep[lab]


__all__ = ["TableConfig", "TablePlane", "fit_table", "over_table_mask", "foreground_mask", "object_mask"]
