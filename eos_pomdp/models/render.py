"""Depth rendering of convex polytopes and the table plane by ray casting, in JAX.

Each convex part is the intersection of half-spaces ``n·x + b <= 0`` (its face planes, in its object's body frame).
A camera ray ``o + t·d`` enters a part at ``t_in = max`` over the planes facing the ray and leaves at
``t_out = min`` over the planes facing away (the slab test); it hits the part when ``t_in <= t_out`` and ``t_out > 0``.
Ray directions are camera-frame vectors with unit z, so ``t`` is the depth (camera z), as a depth camera reports.

Only the pixels a part can cover are cast: each part gets a ``tile``×``tile`` block of pixels at the corner of its
projected bounding box, and the tiles' depths are z-buffered (scatter-min) over the table's depth image. A world of
M parts thus costs M·tile²·F plane tests instead of H·W·M·F, which is what makes hundreds of renders per plan
affordable on a CPU. ``tile`` must cover the largest part's projection (:func:`tile_size` picks it).

Nothing here is jitted or vmapped: the callers do that once (see :mod:`eos_pomdp.models.simulate`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief.config import bucket
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import CapacityError, InputError

# A padded plane: 0·x − 1 <= 0 holds everywhere, so it never cuts a ray.
PAD_PLANE = np.array([0.0, 0.0, 0.0, -1.0])


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PartGeometry:
    """Convex parts of every object, padded to fixed capacities.

    ``planes``: (P, F, 4) float32 face planes ``(n, b)`` in the owning object's body frame, padded with
    :data:`PAD_PLANE`. ``vertices``: (P, V, 3) float32 vertices in the body frame, padded by repeating the first.
    ``part_object``: (P,) int32 index of the owning object (``-1`` for a padding part).
    """

    planes: jax.Array
    vertices: jax.Array
    part_object: jax.Array

    @staticmethod
    def from_parts(part_planes: list[np.ndarray], part_vertices: list[np.ndarray], part_object: list[int],
                   max_planes: int, max_vertices: int, max_parts: int | None = None) -> "PartGeometry":
        """Pad lists of (F_i, 4) planes and (V_i, 3) vertices to the capacities (raises :class:`CapacityError`)."""
        n = max(len(part_planes) if max_parts is None else max_parts, 1)
        if len(part_planes) > n:
            raise CapacityError(f"{len(part_planes)} convex parts exceed the capacity max_parts={n}")
        planes = np.tile(PAD_PLANE, (n, max_planes, 1))
        verts = np.zeros((n, max_vertices, 3))
        owner = np.full(n, -1, np.int32)
        for i, (p, v, o) in enumerate(zip(part_planes, part_vertices, part_object)):
            if len(p) > max_planes or len(v) > max_vertices:
                raise CapacityError(f"a convex part has {len(p)} planes and {len(v)} vertices, over the capacities "
                                    f"max_planes={max_planes}, max_vertices={max_vertices}")
            planes[i, : len(p)] = p
            verts[i] = v[np.minimum(np.arange(max_vertices), len(v) - 1)]
            owner[i] = o
        # device_put of float32 host arrays: jnp.asarray would compile a conversion for every new shape
        return PartGeometry(*jax.device_put((planes.astype(np.float32), verts.astype(np.float32), owner)))


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``camera_from_table`` (4×4) of a camera at ``eye`` looking at ``target`` (table frame, metres), image
    x to the right and y down, the table's ``up`` pointing up in the image."""
    eye, target, up = (np.asarray(a, np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise InputError("look_at: the view direction is parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z])  # rows: camera axes in the table frame
    T[:3, 3] = -T[:3, :3] @ eye
    return T


def quat_to_mat(q: jax.Array) -> jax.Array:
    """Rotation matrices (…, 3, 3) of unit quaternions (…, 4) in MuJoCo's (w, x, y, z) order."""
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def camera_arrays(K: Intrinsics) -> np.ndarray:
    """(4,) float32 ``(fx, fy, cx, cy)`` of ``K``, the traced form of the intrinsics (its size stays static)."""
    return np.array([K.fx, K.fy, K.cx, K.cy], np.float32)


def table_depth(camera_from_table: np.ndarray, K: Intrinsics) -> np.ndarray:
    """(H·W,) float32 depth of the table plane z = 0 at every pixel (row-major), 0 where the ray misses it."""
    T = np.linalg.inv(np.asarray(camera_from_table, np.float64))
    u, v = np.meshgrid(np.arange(K.width, dtype=np.float64), np.arange(K.height, dtype=np.float64))
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], axis=-1).reshape(-1, 3)
    dz = rays @ T[2, :3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -T[2, 3] / dz
    return np.where(np.isfinite(t) & (t > 0), t, 0.0).astype(np.float32)


def tile_size(vertices_table: list[np.ndarray], camera_from_table: np.ndarray, K: Intrinsics,
              margin: float = 1.3, smallest: int = 16) -> int:
    """Tile (pixels) covering every part's projection at rest, × ``margin`` for its motion, rounded up to a power
    of two of at least ``smallest`` (the tile is a static size: scenes then share a few compilations).
    ``vertices_table``: (V_i, 3) table-frame vertices."""
    T = np.asarray(camera_from_table, np.float64)
    extent = 1.0
    for v in vertices_table:
        c = v @ T[:3, :3].T + T[:3, 3]
        if (c[:, 2] <= 0).any():
            raise InputError("a part lies behind the camera")
        uv = np.stack([K.fx * c[:, 0] / c[:, 2], K.fy * c[:, 1] / c[:, 2]], axis=1)
        extent = max(extent, float((uv.max(0) - uv.min(0)).max()))
    return bucket(int(np.ceil(extent * margin)), smallest)


def render_depth(poses: jax.Array, parts: jax.Array, geometry: PartGeometry, camera_from_table: jax.Array,
                 intrinsics: jax.Array, background: jax.Array, *, width: int, height: int, tile: int) -> jax.Array:
    """Depth image (H·W,) float32 metres, row-major; ``background`` where no part is hit.

    ``poses``: (N, 7) object body poses in the table frame, ``(x, y, z, qw, qx, qy, qz)``.
    ``parts``: (M,) int indices into ``geometry`` of the parts present in this world, ``-1`` for none (padding).
    ``camera_from_table``: (4, 4). ``intrinsics``: (4,) ``(fx, fy, cx, cy)`` (:func:`camera_arrays`) of a
    ``width``×``height`` image. ``background``: (H·W,) depth behind every part (:func:`table_depth`; 0 = nothing).
    """
    fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
    table_from_camera = jnp.linalg.inv(camera_from_table)
    origin = table_from_camera[:3, 3]  # camera centre in the table frame
    safe = jnp.maximum(parts, 0)
    owner = geometry.part_object[safe]
    present = (parts >= 0) & (owner >= 0)
    owner = jnp.maximum(owner, 0)
    rot, pos = quat_to_mat(poses[owner, 3:]), poses[owner, :3]  # (M, 3, 3), (M, 3)
    # Tile corner: the first pixel centre inside the projected bounding box of each part.
    v_table = jnp.einsum("mij,mvj->mvi", rot, geometry.vertices[safe]) + pos[:, None]
    v_cam = v_table @ camera_from_table[:3, :3].T + camera_from_table[:3, 3]
    z = jnp.maximum(v_cam[..., 2], 1e-6)
    u0 = jnp.ceil(jnp.min(fx * v_cam[..., 0] / z + cx, axis=1))
    v0 = jnp.ceil(jnp.min(fy * v_cam[..., 1] / z + cy, axis=1))
    grid = jnp.arange(tile, dtype=jnp.float32)
    pu = jnp.broadcast_to(u0[:, None, None] + grid[None, None, :], (len(parts), tile, tile)).reshape(len(parts), -1)
    pv = jnp.broadcast_to(v0[:, None, None] + grid[None, :, None], (len(parts), tile, tile)).reshape(len(parts), -1)
    rays = jnp.stack([(pu - cx) / fx, (pv - cy) / fy, jnp.ones_like(pu)], axis=-1)  # (M, T², 3), camera frame
    dirs = rays @ table_from_camera[:3, :3].T  # table frame, still unit camera-z
    n = jnp.einsum("mij,mfj->mfi", rot, geometry.planes[safe, :, :3])  # (M, F, 3), table frame
    b = geometry.planes[safe, :, 3] - jnp.einsum("mfi,mi->mf", n, pos)
    num = -(n @ origin + b).T[:, :, None]  # (F, M, 1): −(n·o + b)
    # n·d written out over a leading plane axis (not a batched dot of inner size 3, which XLA's CPU backend runs
    # slowly): the reductions over F are then elementwise over the long ray axis, and fuse with it.
    n = jnp.transpose(n, (1, 0, 2))[:, :, None, :]  # (F, M, 1, 3)
    den = sum(n[..., k] * dirs[None, ..., k] for k in range(3))  # (F, M, T²)
    t = num / jnp.where(den == 0, 1.0, den)
    # One max-reduction gives both ends: t_in = max over entering planes, −t_out = max over leaving ones; a ray
    # parallel to a plane and outside it misses (t_in = +inf).
    enter = jnp.where(den < 0, t, jnp.where((den == 0) & (num < 0), jnp.inf, -jnp.inf))
    leave = jnp.where(den > 0, -t, -jnp.inf)
    ends = jnp.max(jnp.stack([enter, leave], axis=1), axis=0)  # (2, M, T²)
    t_in, t_out = ends[0], -ends[1]
    inside = (pu >= 0) & (pu < width) & (pv >= 0) & (pv < height)
    hit = present[:, None] & inside & (t_in <= t_out) & (t_out > 0)
    index = jnp.where(hit, pv * width + pu, width * height).astype(jnp.int32)
    behind = jnp.where(background > 0, background, jnp.inf)
    image = behind.at[index.reshape(-1)].min(jnp.maximum(t_in, 0.0).reshape(-1), mode="drop")
    return jnp.where(jnp.isfinite(image), image, 0.0).astype(jnp.float32)


__all__ = ["PAD_PLANE", "PartGeometry", "camera_arrays", "look_at", "quat_to_mat", "render_depth", "table_depth",
           "tile_size"]
