"""Rigid registration of object point clouds: the wholeness (rigidity) score of the paper's belief update.

All points are camera-frame metres (x right, y down, z forward); a transform is a 4×4 matrix that maps
``points_prev`` onto ``points_next`` (``p_next = R p_prev + t``).

RANSAC is written here (vectorised Kabsch over numpy's seeded generator) rather than taken from Open3D, whose
multi-threaded RANSAC does not reproduce its results even with ``o3d.utility.random.seed`` (Open3D issue #7475);
Open3D supplies the FPFH features, normals, voxel grids and ICP. ICP runs on one Open3D thread: its
multi-threaded reductions sum in a varying order and differ in the last bits from run to run.
"""

from __future__ import annotations

import contextlib
import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from eos_pomdp.errors import ConfigError, InputError


def _open3d():
    """Open3D, imported on first use: hosts that only plan (a GPU machine running MJX) need not install it."""
    import open3d

    return open3d


@dataclasses.dataclass(frozen=True)
class RegistrationConfig:
    """Thresholds of :func:`register` (metres unless said).

    ``inlier_distance``: a point of η^{t−1} is an inlier under T when a point at t lies this close (the step score).
    ``voxel_size``: both clouds are voxel-downsampled to this before features and ICP.
    ``max_points``: then randomly subsampled (seeded) to at most this many points, for a bounded cost.
    ``normal_radius`` / ``fpfh_radius``: neighbourhoods of the normals and FPFH features.
    ``ransac_distance`` / ``ransac_iterations``: the global guess from FPFH matches (only where no ``init``).
    ``icp_distance`` / ``icp_iterations``: point-to-plane ICP's correspondence distance and iteration cap.
    ``coarse_icp_distance``: when > 0, a first ICP pass at this wider distance (for guesses centimetres off).
    ``seed``: the RANSAC and subsampling seed.
    """

    inlier_distance: float = 0.006
    voxel_size: float = 0.004
    max_points: int = 3000
    normal_radius: float = 0.012
    fpfh_radius: float = 0.025
    ransac_distance: float = 0.008
    ransac_iterations: int = 1000
    icp_distance: float = 0.01
    icp_iterations: int = 30
    coarse_icp_distance: float = 0.0
    seed: int = 0

    def __post_init__(self):
        for name in ("inlier_distance", "voxel_size", "normal_radius", "fpfh_radius", "ransac_distance",
                     "icp_distance"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"RegistrationConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("max_points", "ransac_iterations", "icp_iterations"):
            if getattr(self, name) < 1:
                raise ConfigError(f"RegistrationConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.coarse_icp_distance < 0:
            raise ConfigError(f"RegistrationConfig.coarse_icp_distance must be >= 0, got {self.coarse_icp_distance}")


@dataclasses.dataclass(frozen=True)
class Registration:
    """The result of :func:`register`.

    ``transform`` (4×4): camera-frame motion prev → next. ``inlier_fraction``: the step score s^t, the fraction of
    the previous points that land within ``inlier_distance`` of a next point under ``transform`` (both clouds
    voxel-downsampled as configured).
    ``displacement``: mean distance (m) the previous points travel under ``transform`` (weights a step's score: a
    push that did not move the object tells nothing). ``fitness`` / ``rmse``: as Open3D defines them, the fraction
    of previous points with a next point within ``icp_distance``, and the RMSE (m) of those distances.
    """

    transform: np.ndarray
    inlier_fraction: float
    displacement: float
    fitness: float
    rmse: float


def _check_points(points, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name} must be N×3 camera-frame points in metres, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise InputError(f"{name} has non-finite coordinates")
    return p


def apply_transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points`` (N×3) moved by the 4×4 rigid transform ``T``."""
    return points @ T[:3, :3].T + T[:3, 3]


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares rigid transforms (…×4×4) taking ``src`` (…×M×3) onto ``dst`` (…×M×3), batched over the
    leading axes."""
    cs, cd = src.mean(axis=-2, keepdims=True), dst.mean(axis=-2, keepdims=True)
    H = np.swapaxes(src - cs, -1, -2) @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    D = np.broadcast_to(np.eye(3), H.shape).copy()
    D[..., 2, 2] = np.where(d == 0, 1.0, d)
    R = np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)
    T = np.broadcast_to(np.eye(4), H.shape[:-2] + (4, 4)).copy()
    T[..., :3, :3] = R
    T[..., :3, 3] = cd[..., 0, :] - (R @ cs[..., 0, :, None])[..., 0]
    return T


def ransac_rigid(
    src: np.ndarray, dst: np.ndarray, *, threshold: float, iterations: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Robust rigid fit to putative correspondences ``src[i] ↔ dst[i]`` (M×3 each).

    Samples ``iterations`` minimal sets of 3 with ``np.random.default_rng(seed)``, keeps the hypothesis with most
    correspondences within ``threshold`` (m), then refits on its inliers twice. Returns the 4×4 transform and the
    inlier mask (M,). Fewer than 3 correspondences give the identity and no inlier.
    """
    m = len(src)
    if m < 3:
        return np.eye(4), np.zeros(m, bool)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, m, (iterations, 3))  # a repeated index makes a degenerate sample that wins nothing
    hyp = kabsch(src[idx], dst[idx])
    moved = src[None] @ np.swapaxes(hyp[:, :3, :3], 1, 2) + hyp[:, None, :3, 3]  # batched BLAS, not einsum
    counts = (np.square(moved - dst).sum(axis=-1) < threshold**2).sum(axis=1)
    T = hyp[int(np.argmax(counts))]
    inliers = np.linalg.norm(apply_transform(T, src) - dst, axis=1) < threshold
    for _ in range(2):
        if inliers.sum() < 3:
            break
        T = kabsch(src[inliers], dst[inliers])
        inliers = np.linalg.norm(apply_transform(T, src) - dst, axis=1) < threshold
    return T, inliers


def to_cloud(points: np.ndarray, normal_radius: float | None = None) -> "open3d.geometry.PointCloud":
    """An Open3D cloud of ``points`` (N×3), with normals estimated within ``normal_radius`` (m) when given."""
    o3d = _open3d()
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    if normal_radius is not None:
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius, max_nn=30))
    return cloud


@contextlib.contextmanager
def _one_open3d_thread():
    """Limit Open3D to one thread (reproducible sums) and restore the previous limit afterwards. Open3D before 0.20
    has no thread setting: there ``OMP_NUM_THREADS`` alone limits it."""
    o3d = _open3d()
    if not hasattr(o3d.utility, "set_max_threads"):
        yield
        return
    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(before)


def _icp(source: "open3d.geometry.PointCloud", target: "open3d.geometry.PointCloud", init: np.ndarray,
         distance: float, iterations: int) -> np.ndarray:
    """Point-to-plane ICP (Open3D) of ``source`` onto ``target`` (with normals) from ``init``: the 4×4 result."""
    _reg = _open3d().pipelines.registration
    with _one_open3d_thread():
        result = _reg.registration_icp(
            source, target, distance, init,
            _reg.TransformationEstimationPointToPlane(), _reg.ICPConvergenceCriteria(max_iteration=iterations),
        )
    return np.asarray(result.transformation)


def inlier_fraction(points_prev: np.ndarray, points_next: np.ndarray, transform: np.ndarray, distance: float) -> float:
    """The step score s^t: the fraction of ``points_prev`` (P×3) that ``transform`` brings within ``distance`` (m)
    of some point of ``points_next`` (Q×3); 0 when either set is empty."""
    if len(points_prev) == 0 or len(points_next) == 0:
        return 0.0
    d, _ = cKDTree(points_next).query(apply_transform(transform, points_prev), distance_upper_bound=distance)
    return float(np.mean(d < distance))


def mean_displacement(points: np.ndarray, transform: np.ndarray) -> float:
    """Mean distance (m) that ``transform`` moves ``points`` (N×3); 0 for no point."""
    return float(np.linalg.norm(apply_transform(transform, points) - points, axis=1).mean()) if len(points) else 0.0


def _downsample(points: np.ndarray, voxel: float, max_points: int, seed: int) -> np.ndarray:
    p = np.asarray(to_cloud(points).voxel_down_sample(voxel).points)
    if len(p) > max_points:
        p = p[np.sort(np.random.default_rng(seed).choice(len(p), max_points, replace=False))]
    return p


def _feature_guess(src: np.ndarray, dst: np.ndarray, config: RegistrationConfig) -> np.ndarray | None:
    """A global initial guess: RANSAC over mutual nearest FPFH matches (None when too few matches)."""
    o3d = _open3d()
    _reg = o3d.pipelines.registration
    feats = []
    for p in (src, dst):
        cloud = to_cloud(p, config.normal_radius)
        search = o3d.geometry.KDTreeSearchParamHybrid(radius=config.fpfh_radius, max_nn=100)
        fpfh = _reg.compute_fpfh_feature(cloud, search)
        feats.append(np.asarray(fpfh.data).T)
    _, fwd = cKDTree(feats[1]).query(feats[0])
    _, bwd = cKDTree(feats[0]).query(feats[1])
    mutual = np.nonzero(bwd[fwd] == np.arange(len(src)))[0]
    if len(mutual) < 3:
        return None
    T, _ = ransac_rigid(
        src[mutual], dst[fwd[mutual]], threshold=config.ransac_distance,
        iterations=config.ransac_iterations, seed=config.seed,
    )
    return T


def register(
    points_prev: np.ndarray, points_next: np.ndarray, init: np.ndarray | None = None, *,
    config: RegistrationConfig = RegistrationConfig(),
) -> Registration:
    """Register an object's previous points η^{t−1} (P×3) to the points under its tracked mask at t (Q×3).

    ``init``: a 4×4 guess (e.g. the tracker's transform) or a G×4×4 stack of guesses. ICP starts from each (after
    a coarse pass when ``config.coarse_icp_distance`` is set), and each guess itself competes with its ICP result,
    so a diverging ICP never makes the answer worse. Without ``init`` the guesses are the centroid shift and a
    global FPFH + RANSAC match. The candidate with the highest inlier fraction wins (the first of equals).
    Raises :class:`InputError` for malformed points, transforms, or fewer than 3 points on a side.
    """
    prev, nxt = _check_points(points_prev, "points_prev"), _check_points(points_next, "points_next")
    if len(prev) < 3 or len(nxt) < 3:
        raise InputError(f"registration needs >= 3 points on each side, got {len(prev)} and {len(nxt)}")
    src = _downsample(prev, config.voxel_size, config.max_points, config.seed)
    dst = _downsample(nxt, config.voxel_size, config.max_points, config.seed + 1)
    if init is not None:
        guesses = np.asarray(init, dtype=np.float64)
        if guesses.shape[-2:] != (4, 4) or guesses.ndim not in (2, 3):
            raise InputError(f"init must be 4×4 or G×4×4, got shape {guesses.shape}")
        guesses = list(guesses.reshape(-1, 4, 4))
    else:
        shift = np.eye(4)
        shift[:3, 3] = dst.mean(axis=0) - src.mean(axis=0)
        guesses = [shift] + ([g] if (g := _feature_guess(src, dst, config)) is not None else [])
    source, target = to_cloud(src), to_cloud(dst, config.normal_radius)
    tree = cKDTree(dst)
    bound = max(config.inlier_distance, config.icp_distance)

    def evaluate(T):  # (inlier fraction, fitness, rmse)
        d, _ = tree.query(apply_transform(T, src), distance_upper_bound=bound)
        close = d < config.icp_distance
        return (float(np.mean(d < config.inlier_distance)), float(close.mean()),
                float(np.sqrt(np.mean(d[close] ** 2))) if close.any() else 0.0)

    candidates = []
    for guess in guesses:
        start = guess
        if config.coarse_icp_distance > 0:
            start = _icp(source, target, guess, config.coarse_icp_distance, config.icp_iterations)
        candidates.append(_icp(source, target, start, config.icp_distance, config.icp_iterations))
        if init is not None:
            candidates.append(guess)
    scored = [(evaluate(T), T) for T in candidates]
    (score, fitness, rmse), T = max(scored, key=lambda c: c[0][0])  # max() keeps the first of equal scores
    return Registration(transform=T, inlier_fraction=score, displacement=mean_displacement(prev, T),
                        fitness=fitness, rmse=rmse)


def fuse_points(
    points_prev_transformed: np.ndarray, points_new: np.ndarray, capacity: int, seed: int, *, voxel_size: float = 0.004
) -> np.ndarray:
    """η^t = T·η^{t−1} ∪ new points: the union (P×3 and Q×3, camera frame at t), voxel-downsampled (Open3D, one
    point per ``voxel_size`` cell) and, if still above ``capacity``, subsampled with ``seed``. Returns M×3 with
    M <= capacity (the caller pads to the belief's fixed capacity)."""
    if capacity < 1:
        raise InputError(f"capacity must be >= 1, got {capacity}")
    if not voxel_size > 0:
        raise InputError(f"voxel_size must be > 0, got {voxel_size}")
    a, b = _check_points(points_prev_transformed, "points_prev_transformed"), _check_points(points_new, "points_new")
    union = np.concatenate([a, b])
    if len(union) == 0:
        return union
    return _downsample(union, voxel_size, capacity, seed)
