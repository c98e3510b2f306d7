"""Building a :class:`FactoredBelief`: lift masks to table-frame point clouds, de-duplicate objects, pad to the
capacity buckets the scene needs.

Host-side (numpy, Open3D); the result is a pytree of ``jax.Array`` ready for the compiled operations.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief.config import BeliefConfig, Capacity
from eos_pomdp.belief.state import FactoredBelief
from eos_pomdp.camera import Intrinsics, as_intrinsics, backproject, validate_rgbd
from eos_pomdp.errors import InputError
from eos_pomdp.perception.hypotheses import SegmentationHypotheses
from eos_pomdp.perception.table import TablePlane, fit_table


def subsample_points(points: np.ndarray, capacity: int) -> tuple[np.ndarray, np.ndarray]:
    """Pad or subsample N×3 points to ``capacity``: farthest-point sampling (Open3D, deterministic: it starts
    from the first point), which keeps the object's extent. Returns ([capacity,3] float32, [capacity] bool)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((capacity, 3), np.float32)
    valid = np.zeros(capacity, bool)
    if len(points) > capacity:
        import open3d as o3d  # here, so that the belief and the planner import where Open3D is absent (GPU hosts)

        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        points = np.asarray(cloud.farthest_point_down_sample(capacity).points)
    out[: len(points)] = points
    valid[: len(points)] = True
    return out, valid


def lift_object(depth: np.ndarray, K: Intrinsics, mask: np.ndarray, table_from_camera: np.ndarray,
                capacity: int) -> tuple[np.ndarray, np.ndarray]:
    """Table-frame points of the valid depth pixels under ``mask`` (H×W bool), subsampled to ``capacity``.
    ``depth``: H×W float32 metres; returns ([capacity,3] float32 metres, [capacity] bool). The embodied loop
    calls this on a tracked mask to refresh an object (then :func:`~eos_pomdp.belief.ops.replace_object`)."""
    return subsample_points(_table_points(depth, K, mask, table_from_camera), capacity)


def _table_points(depth: np.ndarray, K: Intrinsics, mask: np.ndarray, table_from_camera: np.ndarray) -> np.ndarray:
    pts = backproject(depth, K, np.asarray(mask, bool))
    T = np.asarray(table_from_camera, np.float64)
    return pts @ T[:3, :3].T + T[:3, 3]


def check_capacity(config: BeliefConfig, num_objects: int, hypotheses: Sequence[Sequence[Sequence[int]]],
                   image_shape: tuple[int, int] = (480, 640)) -> Capacity:
    """The capacity (buckets) a scene of ``num_objects`` objects and these ``hypotheses`` (per region, per
    hypothesis, object indices) needs; raises :class:`CapacityError` naming the :class:`BeliefConfig` limit to
    raise, the value needed and its cost, if the scene does not fit."""
    return config.capacity(num_objects, len(hypotheses), max((len(o) for h in hypotheses for o in h), default=1),
                           max((len(h) for h in hypotheses), default=1), image_shape)


def make_belief(config: BeliefConfig, *, points: Sequence[np.ndarray], masks: np.ndarray, confident: Sequence[bool],
                hypotheses: Sequence[Sequence[Sequence[int]]], weights: Sequence[Sequence[float]],
                intrinsics: Intrinsics, table_from_camera: np.ndarray | None = None,
                region_area: Sequence[np.ndarray] | None = None) -> FactoredBelief:
    """Pad a scene given object by object into a :class:`FactoredBelief` with wholeness p0 and empty history.

    ``points``: n arrays of table-frame points (N_i×3, metres; subsampled to P); ``masks``: n×H×W bool;
    ``confident``: n bools; ``hypotheses[r][j]``: object indices (into the n objects) of hypothesis j of region r;
    ``weights[r][j]``: its bootstrap weight (> 0 in total per region; normalised here);
    ``region_area[r]``: H×W bool (default: the union of its hypotheses' masks);
    ``table_from_camera``: 4×4 (default identity). The arrays are padded to the scene's capacity buckets
    (:meth:`BeliefConfig.capacity`). Raises :class:`CapacityError` / :class:`InputError`.
    """
    c = config
    masks = np.asarray(masks, bool)
    n = len(points)
    if masks.ndim != 3 or len(masks) != n or len(confident) != n:
        raise InputError(f"need one mask (n×H×W) and one confident flag per object; got {n} point sets, "
                         f"masks {masks.shape}, {len(confident)} flags")
    cap = check_capacity(c, n, hypotheses, masks.shape[1:])
    if len(weights) != len(hypotheses) or any(len(w) != len(h) for w, h in zip(weights, hypotheses)):
        raise InputError("weights must give one weight per hypothesis of every region")
    K = as_intrinsics(intrinsics)
    H, W = masks.shape[1:]
    if (K.height, K.width) != (H, W):
        raise InputError(f"intrinsics are for {K.width}x{K.height} but the masks are {W}x{H}")
    (O, R, Hm, Kp), P, T = cap, c.points_per_object, c.history

    pts = np.zeros((O, P, 3), np.float32)
    pvalid = np.zeros((O, P), bool)
    for i, p in enumerate(points):
        pts[i], pvalid[i] = subsample_points(p, P)
    obj_masks = np.zeros((O, H, W), bool)
    obj_masks[:n] = masks
    object_valid = np.arange(O) < n
    conf = np.zeros(O, bool)
    conf[:n] = np.asarray(confident, bool)

    members = np.full((R, Hm, Kp), -1, np.int32)
    hyp_valid = np.zeros((R, Hm), bool)
    log_weight = np.full((R, Hm), -np.inf, np.float32)
    area = np.zeros((R, H, W), bool)
    for r, (hyps, w) in enumerate(zip(hypotheses, weights)):
        w = np.asarray(w, np.float64)
        if not (np.all(w >= 0) and w.sum() > 0):
            raise InputError(f"region {r}: hypothesis weights must be >= 0 with a positive sum, got {w.tolist()}")
        with np.errstate(divide="ignore"):
            log_weight[r, : len(w)] = np.log(w / w.sum())
        for j, objs in enumerate(hyps):
            if not len(objs):
                raise InputError(f"region {r} hypothesis {j} has no object")
            if min(objs) < 0 or max(objs) >= n:
                raise InputError(f"region {r} hypothesis {j} names objects {list(objs)} outside 0..{n - 1}")
            members[r, j, : len(objs)] = objs
            hyp_valid[r, j] = True
            area[r] |= masks[list(objs)].any(axis=0)
        if region_area is not None:
            area[r] = np.asarray(region_area[r], bool)
    region_valid = np.arange(R) < len(hypotheses)
    # UncOS's marginal of each object: 1 for a confident one, else the summed weight of the readings holding it
    perceived = np.where(conf, 1.0, np.nan)
    held = np.zeros(O)
    for r in range(len(hypotheses)):
        for j in np.flatnonzero(hyp_valid[r]):
            held[members[r, j][members[r, j] >= 0]] += np.exp(log_weight[r, j])
    perceived = np.where(object_valid & ~conf, held, perceived)

    T4 = np.eye(4) if table_from_camera is None else np.asarray(table_from_camera, np.float64)
    if T4.shape != (4, 4):
        raise InputError(f"table_from_camera must be 4×4, got {T4.shape}")
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return FactoredBelief(
        points=f32(pts), point_valid=jnp.asarray(pvalid), masks=jnp.asarray(obj_masks),
        object_valid=jnp.asarray(object_valid), confident=jnp.asarray(conf),
        wholeness=f32(np.where(object_valid, c.p0, 0.0)), score_sum=f32(np.zeros(O)), weight_sum=f32(np.zeros(O)),
        score_history=f32(np.zeros((O, T))), weight_history=f32(np.zeros((O, T))), step=jnp.asarray(0, jnp.int32),
        perceived=f32(perceived),
        region_valid=jnp.asarray(region_valid), region_area=jnp.asarray(area), members=jnp.asarray(members),
        hyp_valid=jnp.asarray(hyp_valid), log_weight=f32(log_weight), table_from_camera=f32(T4),
        intrinsics=f32([K.fx, K.fy, K.cx, K.cy]), config=c,
    )


def _deduplicate(masks: list[np.ndarray], iou: float) -> tuple[list[np.ndarray], list[int]]:
    """Unique masks and, for every input mask, the index of its unique mask (first occurrence wins)."""
    unique, index, by_bytes = [], [], {}
    for m in masks:
        key = np.packbits(m).tobytes()
        if key in by_bytes:
            index.append(by_bytes[key])
            continue
        match = -1
        if iou < 1.0:
            for u, um in enumerate(unique):
                inter = np.logical_and(m, um).sum()
                if inter and inter / np.logical_or(m, um).sum() >= iou:
                    match = u
                    break
        if match < 0:
            match = len(unique)
            unique.append(m)
            by_bytes[key] = match
        index.append(match)
    return unique, index


def from_segmentation(result: SegmentationHypotheses, rgb: np.ndarray, depth: np.ndarray, K,
                      config: BeliefConfig = BeliefConfig(), table: TablePlane | None = None) -> FactoredBelief:
    """The initial belief from UncOS's result: every distinct mask becomes one object (confident masks first,
    then the regions' masks in order), lifted to table-frame points; wholeness starts at p0; hypothesis weights
    are the bootstrap weights. ``rgb``/``depth``/``K`` follow the conventions (validated); the belief keeps the
    frame (``belief.rgb``, ``belief.depth``) for the next update to track from.
    ``table``: the fitted plane; default ``result.table`` if the result carries one, else :func:`fit_table`.
    Raises :class:`CapacityError` (naming the capacity to raise) before any lifting work."""
    if not isinstance(result, SegmentationHypotheses):
        raise InputError(f"belief_from takes UncOS's result (eos.UncOS()(rgb, depth, K)), got {type(result).__name__}")
    rgb, depth, K = validate_rgbd(rgb, depth, K)
    if tuple(result.shape) != depth.shape:
        raise InputError(f"segmentation is {result.shape} but depth is {depth.shape}")
    masks = list(result.confident)
    hyp_slices = []  # per region, per hypothesis: positions in `masks`
    for region in result.regions:
        rows = []
        for h in region.hypotheses:
            rows.append(list(range(len(masks), len(masks) + h.num_objects)))
            masks.extend(np.asarray(h.masks, bool))
        hyp_slices.append(rows)
    unique, index = _deduplicate(masks, config.dedup_iou)
    hypotheses = [[[index[p] for p in row] for row in rows] for rows in hyp_slices]
    check_capacity(config, len(unique), hypotheses, depth.shape)

    table = table or getattr(result, "table", None) or fit_table(depth, K)
    T = table.table_from_camera
    n_conf = len(result.confident)
    confident = [False] * len(unique)
    for p in range(n_conf):
        confident[index[p]] = True
    points = [_table_points(depth, K, m, T) for m in unique]
    belief = make_belief(
        config, points=points, masks=np.stack(unique) if unique else np.zeros((0, *depth.shape), bool),
        confident=confident, hypotheses=hypotheses, weights=[list(r.weights) for r in result.regions],
        intrinsics=K, table_from_camera=T, region_area=[r.area for r in result.regions],
    )
    return belief.replace(rgb=jnp.asarray(rgb), depth=jnp.asarray(depth))


__all__ = ["from_segmentation", "make_belief", "lift_object", "subsample_points", "check_capacity"]
