"""Object reconstruction from a partial point cloud: completion towards the table, convex parts, mass.

A camera sees the front and the top of an object; its back and bottom are hidden. The completion drops every
observed point vertically onto the table (z = 0 of the table frame), which fills the hidden volume under what was
seen. Completed points that the camera would have seen, had they existed (they lie in front of the observed depth
along their pixel's ray), are free space and are removed. The convex hull of what remains is then checked the same
way, as a whole: if it occludes observed points behind it by more than a margin (a hull that bridges a visible gap
between two parts of one hypothesised object), the points are split in two (k-means) and each half is hulled again,
so that one rigid object becomes a few convex parts. Each part keeps at most ``max_vertices`` vertices, as
the physics engines want (MJX: small convex meshes).

Frames: table frame (z up, table plane z = 0). The object's body frame is the table frame translated to the centroid
of its completed points; part vertices and face planes are given in that body frame.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.spatial import ConvexHull, QhullError

from eos_pomdp.belief.config import bucket
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.models.render import PartGeometry, camera_arrays, render_depth


@dataclasses.dataclass(frozen=True)
class ReconstructionConfig:
    """Thresholds of the reconstruction (metres, kilograms).

    ``max_vertices``: vertices per convex part (MJX wants small convex meshes; 64 at most).
    ``density``: nominal density (kg/m³) giving mass = volume × density. ``free_space_margin``: a point or hull
    surface closer to the camera than the observed depth by more than this is in seen free space.
    ``max_violation_fraction``: a hull may occlude observed points behind it at this fraction of its pixels (noise).
    ``max_parts``: at most this many convex parts per object. ``check_width``: the free-space check renders the
    hull at this image width (the observed depth is subsampled to it). ``min_thickness``: flat objects are
    thickened to this height so that the hull has a volume. ``seed``: k-means seed (the split is deterministic).
    """

    max_vertices: int = 16
    density: float = 400.0
    free_space_margin: float = 0.01
    max_violation_fraction: float = 0.03
    max_parts: int = 4
    check_width: int = 160
    min_thickness: float = 0.004
    seed: int = 0

    def __post_init__(self):
        if not 4 <= self.max_vertices <= 64:
            raise ConfigError(f"ReconstructionConfig.max_vertices must be in [4, 64], got {self.max_vertices}")
        for name in ("density", "free_space_margin", "check_width", "min_thickness"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"ReconstructionConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.max_parts < 1:
            raise ConfigError(f"ReconstructionConfig.max_parts must be >= 1, got {self.max_parts}")


class DepthView(NamedTuple):
    """The depth the camera saw, whose free space a reconstruction must not fill: ``depth`` (H×W float32 metres,
    0 = missing), its intrinsics ``K``, and ``camera_from_table`` (4×4) mapping table-frame points to the camera
    frame. (The simulator's full frame is :class:`eos_pomdp.sim.Observation`.)"""

    depth: np.ndarray
    K: Intrinsics
    camera_from_table: np.ndarray


@dataclasses.dataclass(frozen=True)
class ObjectModel:
    """A reconstructed rigid object.

    ``position``: (3,) table-frame origin of the body frame (centroid of the completed points), metres.
    ``parts``: convex parts, each a (V_i, 3) array of hull vertices in the body frame, V_i <= max_vertices.
    ``planes``: per part, (F_i, 4) face planes ``n·x + b <= 0`` (unit outward ``n``) in the body frame.
    ``volume`` (m³) and ``mass`` (kg) sum over the parts.
    """

    position: np.ndarray
    parts: tuple[np.ndarray, ...]
    planes: tuple[np.ndarray, ...]
    volume: float
    mass: float

    @property
    def height(self) -> float:
        """Top of the object above the table (metres)."""
        return float(self.position[2] + max(p[:, 2].max() for p in self.parts))

    @property
    def vertices_table(self) -> np.ndarray:
        """(ΣV_i, 3) all part vertices in the table frame."""
        return np.concatenate(self.parts) + self.position


MIN_HULL_THICKNESS = 1e-4
"""m: a convex part thinner than this along its thinnest axis is a plane, not a solid (:func:`hull_vertices`)."""


def hull_vertices(points: np.ndarray, max_vertices: int) -> np.ndarray:
    """Vertices (V, 3) of the convex hull of ``points`` (N×3), at most ``max_vertices`` of them.

    Larger hulls keep a farthest-point subset of their vertices (starting from the one farthest from the centroid),
    which keeps the extreme corners and so loses the least volume; when those corners lie in one plane (a thin
    object seen mostly from its base), the last gives way to the vertex farthest from that plane. Raises
    :class:`InputError` when degenerate: fewer than four points, or a hull thinner than :data:`MIN_HULL_THICKNESS`.
    """
    try:
        hull = ConvexHull(points)
    except QhullError:
        raise InputError("points are degenerate (coplanar or too few) and have no convex hull") from None
    v = points[hull.vertices]
    if len(v) <= max_vertices:
        return _solid(v)
    chosen = [int(np.argmax(np.linalg.norm(v - v.mean(0), axis=1)))]
    dist = np.linalg.norm(v - v[chosen[0]], axis=1)
    for _ in range(max_vertices - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(v - v[chosen[-1]], axis=1))
    v = v[chosen]
    try:
        return _solid(v[ConvexHull(v).vertices])
    except (QhullError, InputError):  # the extreme corners lie in one plane: trade the last for the vertex
        # farthest from it
        normal = _least_axes(v)[1][-1]
        all_v = points[hull.vertices]
        v = np.vstack([v[:-1], all_v[np.argmax(np.abs((all_v - v.mean(0)) @ normal))]])
    try:
        return _solid(v[ConvexHull(v).vertices])
    except QhullError:
        raise InputError("points are nearly coplanar: no hull of at most max_vertices vertices") from None


def _least_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(singular values (3,), principal axes 3×3)`` of the centred points, the thinnest axis last."""
    _, s, axes = np.linalg.svd(points - points.mean(0), full_matrices=False)
    return s, axes


def _thickness(points: np.ndarray) -> float:
    """The extent (m) of ``points`` along their thinnest principal axis."""
    proj = points @ _least_axes(points)[1][-1]
    return float(proj.max() - proj.min())


def _solid(vertices: np.ndarray) -> np.ndarray:
    """``vertices`` if their hull has a thickness of at least :data:`MIN_HULL_THICKNESS` along its thinnest axis,
    else :class:`InputError`: qhull in double precision accepts points that lie in one plane but for rounding,
    and MuJoCo's compiler then rejects the mesh as coplanar."""
    thickness = _thickness(vertices)
    if thickness < MIN_HULL_THICKNESS:
        raise InputError(f"points lie in one plane (a hull {thickness:.1e} m thick)")
    return vertices


def hull_planes(vertices: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """(F, 4) distinct face planes ``(n, b)``, ``n·x + b <= 0`` inside, of the hull of ``vertices``."""
    eq = ConvexHull(vertices).equations
    keep = []
    for e in eq:  # qhull splits a flat face into triangles: keep one plane per face
        if not any(np.abs(e - k).max() < tol for k in keep):
            keep.append(e)
    return np.array(keep)


def support_floor(points: np.ndarray, supports: tuple[ObjectModel, ...] | list[ObjectModel],
                  tolerance: float = 0.01) -> np.ndarray:
    """(N,) the height (table frame, m) each point drops to: the top of the highest support part under it that
    it lies on (the point is above that top, or less than ``tolerance`` below it, noise), else the table (0).

    A support part is under a point when the vertical line through the point crosses the part (its vertical
    faces hold the point's x, y); the part's top there is the lowest of its upward faces."""
    floor = np.zeros(len(points))
    for model in supports:
        for planes in model.planes:
            xy, n = points[:, :2] - model.position[:2], planes[:, :3]
            up, down, side = n[:, 2] > 1e-6, n[:, 2] < -1e-6, np.abs(n[:, 2]) <= 1e-6
            lin = -(xy @ n[:, :2].T + planes[:, 3])  # inside the part: n_z·z <= lin (z in the body frame)
            top = np.min(np.where(up, lin / np.where(up, n[:, 2], 1.0), np.inf), axis=1) + model.position[2]
            bottom = np.max(np.where(down, lin / np.where(down, n[:, 2], 1.0), -np.inf), axis=1) + model.position[2]
            inside = (np.where(side, -lin, -np.inf).max(axis=1) <= 0) & (top >= bottom) & np.isfinite(top)
            on = inside & (points[:, 2] > top - tolerance)
            floor = np.where(on, np.maximum(floor, np.minimum(top, points[:, 2])), floor)
    return floor


def _complete(points: np.ndarray, min_thickness: float, floor: np.ndarray | None = None) -> np.ndarray:
    dropped = points.copy()
    dropped[:, 2] = 0.0 if floor is None else floor
    top = points.copy()
    top[:, 2] = np.maximum(top[:, 2], dropped[:, 2] + min_thickness)
    return np.concatenate([top, dropped])


def _in_free_space(points: np.ndarray, obs: DepthView, margin: float) -> np.ndarray:
    """(N,) bool: the camera saw past these table-frame points (their pixel's depth is farther by > margin)."""
    T = np.asarray(obs.camera_from_table)
    pc = points @ T[:3, :3].T + T[:3, 3]
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(obs.K.fx * pc[:, 0] / z + obs.K.cx).astype(np.int64)
        v = np.round(obs.K.fy * pc[:, 1] / z + obs.K.cy).astype(np.int64)
    inside = (z > 0) & (u >= 0) & (u < obs.K.width) & (v >= 0) & (v < obs.K.height)
    seen = np.zeros(len(points))
    seen[inside] = obs.depth[v[inside], u[inside]]
    return inside & (seen > 0) & (z < seen - margin)


_render_one = jax.jit(render_depth, static_argnames=("width", "height", "tile"))


def _violation_fraction(vertices: np.ndarray, obs: DepthView, config: ReconstructionConfig) -> float:
    """Fraction of the hull's pixels where it would hide an observed point behind it."""
    stride = max(1, int(round(obs.K.width / config.check_width)))
    depth = np.asarray(obs.depth)[::stride, ::stride]
    K = obs.K.scaled(depth.shape[1], depth.shape[0])
    geom = PartGeometry.from_parts([hull_planes(vertices)], [vertices], [0], max_planes=_plane_capacity(config),
                                   max_vertices=config.max_vertices)
    # one tile covering the whole check image: one compilation per check size, whatever the object (one hull: cheap)
    tile = bucket(max(K.width, K.height))
    hull_depth = np.asarray(_render_one(
        jnp.array([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]]), jnp.array([0]), geom,
        jnp.asarray(obs.camera_from_table, jnp.float32), jnp.asarray(camera_arrays(K)),
        jnp.zeros(K.width * K.height), width=K.width, height=K.height, tile=tile)).reshape(depth.shape)
    covered = hull_depth > 0
    if not covered.any():
        return 0.0
    hides = covered & (depth > 0) & (hull_depth < depth - config.free_space_margin)
    return float(hides.sum() / covered.sum())


def _plane_capacity(config: ReconstructionConfig) -> int:
    # A convex polytope with V vertices has at most 2V − 4 faces.
    return 2 * config.max_vertices - 4


def _parts(points: np.ndarray, obs: DepthView | None, config: ReconstructionConfig, budget: int,
           rng: np.random.Generator) -> list[np.ndarray]:
    verts = hull_vertices(points, config.max_vertices)
    if obs is None or budget <= 1 or len(points) < 16:
        return [verts]
    if _violation_fraction(verts, obs, config) <= config.max_violation_fraction:
        return [verts]
    _, label = kmeans2(points, 2, minit="++", seed=rng)
    halves = [points[label == k] for k in (0, 1)]
    if min(len(h) for h in halves) < 8:
        return [verts]
    out = []
    for i, h in enumerate(halves):
        try:
            out += _parts(h, obs, config, budget // 2 if i == 0 else budget - budget // 2, rng)
        except InputError:  # a degenerate half (a line of points) contributes nothing
            continue
    return out or [verts]


def reconstruct_object(points_table: np.ndarray, observation: DepthView | None = None,
                       config: ReconstructionConfig = ReconstructionConfig(), *,
                       supports: tuple[ObjectModel, ...] | list[ObjectModel] = ()) -> ObjectModel:
    """Reconstruct one object from its observed points (N×3, table frame, metres).

    ``observation`` (optional) is the full depth image the points came from; with it, completions in seen free
    space are removed and hulls that hide observed points are split into convex parts. ``supports``: objects
    it may rest on (e.g. the lower box of a stack); its points drop onto them (:func:`support_floor`) rather
    than through them to the table.
    Points that lie in one plane (a vertical face, whose completion down to the table lies in that plane) become a plate
    ``min_thickness`` thick. Raises :class:`InputError` for fewer than 4 points or points on one line.
    """
    pts = np.asarray(points_table, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4 or not np.isfinite(pts).all():
        raise InputError(f"object points must be a finite N×3 array with N >= 4, got shape {pts.shape}")
    completed = _complete(pts, config.min_thickness, support_floor(pts, supports) if len(supports) else None)
    if observation is not None:
        n = len(pts)
        free = _in_free_space(completed[n:], observation, config.free_space_margin)
        completed = np.concatenate([completed[:n], completed[n:][~free]])
    rng = np.random.default_rng(config.seed)
    return object_from_parts(_parts(_plate_if_flat(completed, config.min_thickness), observation, config,
                                    config.max_parts, rng), config.density)


def _plate_if_flat(points: np.ndarray, thickness: float) -> np.ndarray:
    """``points`` as they are if they span a solid; if they lie in one plane (a vertical face: its completion down
    to the table lies in it), with their copies moved by ``thickness`` along that plane's normal: a plate.
    Raises :class:`InputError` for points on one line (no plane to thicken)."""
    if _thickness(points) >= MIN_HULL_THICKNESS:
        return points
    s, axes = _least_axes(points)
    if s[1] < MIN_HULL_THICKNESS * np.sqrt(len(points)):
        raise InputError("object points lie on one line: no solid can be built from them")
    normal = axes[-1] * (1.0 if axes[-1][2] <= 0 else -1.0)  # downward where the plane is not vertical
    return np.concatenate([points, points + thickness * normal])


def object_from_parts(parts_table: list[np.ndarray], density: float) -> ObjectModel:
    """An :class:`ObjectModel` from convex parts given as (V_i, 3) table-frame vertex arrays."""
    origin = np.concatenate(parts_table).mean(axis=0)
    parts = tuple(np.asarray(p, np.float64) - origin for p in parts_table)
    planes = tuple(hull_planes(p) for p in parts)
    volume = float(sum(ConvexHull(p).volume for p in parts))
    return ObjectModel(origin, parts, planes, volume, volume * density)


def box_object(centre, half_size, density: float = ReconstructionConfig.density) -> ObjectModel:
    """An axis-aligned box (table frame, metres) as an :class:`ObjectModel` (scenes with known answers)."""
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64)
    return object_from_parts([np.asarray(centre, np.float64) + corners * np.asarray(half_size, np.float64)], density)


__all__ = ["ObjectModel", "DepthView", "ReconstructionConfig", "box_object", "hull_planes", "hull_vertices",
           "object_from_parts", "reconstruct_object", "support_floor"]
