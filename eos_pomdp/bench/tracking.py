"""Tracker benchmark on simulated pushes: time per frame pair and accuracy against the simulator's ground truth.

Ground truth (poses, labels) is read here for scoring only; the tracker sees RGB-D, K and the masks at t−1.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from eos_pomdp.camera import backproject
from eos_pomdp.errors import InputError
from eos_pomdp.push import Push
from eos_pomdp.tracking.tracker import make_tracker


def _score(result, masks, before, after, poses_before, poses_after, ids, moved_min: float) -> list[dict]:
    cam, world = np.linalg.inv(before.camera_pose), before.camera_pose
    rows = []
    for k, i in enumerate(ids):
        true = cam @ poses_after[i] @ np.linalg.inv(poses_before[i]) @ world
        points = backproject(before.depth, before.K, masks[k])
        if len(points) == 0:
            continue
        T = result.transforms[k]
        gt_shift = float(np.linalg.norm(points @ true[:3, :3].T + true[:3, 3] - points, axis=1).mean())
        truth = points @ true[:3, :3].T + true[:3, 3]
        err = float(np.linalg.norm(points @ T[:3, :3].T + T[:3, 3] - truth, axis=1).mean())
        rot = float(np.degrees(Rotation.from_matrix((T @ np.linalg.inv(true))[:3, :3]).magnitude()))
        gt_next = after.label == i
        union = (result.masks_next[k] | gt_next).sum()
        rows.append(dict(moved=gt_shift >= moved_min, error_m=err, error_deg=rot,
                         iou=float((result.masks_next[k] & gt_next).sum() / union) if union else 1.0))
    return rows


def run_tracking_bench(scenes: int = 10, seed: int = 0, width: int = 640, height: int = 480, min_objects: int = 4,
                       max_objects: int = 6, tracker: str = "flow", push_range: tuple[float, float] = (0.02, 0.05),
                       clearance: float = 0.02) -> dict:
    """Track ``scenes`` simulated pushes (each scene from ``generate_scene(seed + j)`` with ``min_objects`` to
    ``max_objects`` visible objects; one push at a random object from a random side, starting ``clearance`` m
    before its visible footprint and travelling ``push_range`` m past it, like the planner's candidates).

    Returns ``{"pairs", "image", "objects_per_pair", "seconds_per_pair": {"mean", "median", "max"} (wall clock),
    "cpu_seconds_per_pair" (process CPU time, all threads; steadier on a shared machine), "moved": {"count",
    "error_mm_median", "error_deg_median", "within_5mm", "within_5mm_5deg", "iou_mean"}, "static": {"count",
    "iou_mean", "kept_identity"}}``. The error of a tracked transform is the mean distance between the object's
    visible points moved by it and by the true motion (mm), and the rotation between the two (degrees; not
    observable for a plain cylinder turning about its axis, hence also ``within_5mm`` alone).
    """
    from eos_pomdp.sim import CameraConfig, TabletopSim, generate_scene  # the simulator is only the benchmark's

    if scenes < 1 or min_objects < 1 or max_objects < min_objects:
        raise InputError("need scenes >= 1 and 1 <= min_objects <= max_objects")
    rng = np.random.default_rng(seed)
    trk = make_tracker(tracker)
    times, cpu, rows, counts, j = [], [], [], [], 0
    while len(times) < scenes and j < 50 * scenes:
        spec = generate_scene(seed=seed + j)
        j += 1
        with TabletopSim(spec, camera=CameraConfig(width, height), seed=seed + j) as sim:
            before, poses_before = sim.observe(), sim.object_poses()
            ids = [i for i in sorted(poses_before) if (before.label == i).sum() >= 50][:max_objects]
            if len(ids) < min_objects:
                continue
            pick = ids[int(rng.integers(len(ids)))]
            angle = rng.uniform(0, 2 * np.pi)
            d = np.array([np.cos(angle), np.sin(angle), 0.0])
            world = backproject(before.depth, before.K, before.label == pick) @ before.camera_pose[:3, :3].T
            world += before.camera_pose[:3, 3]
            centre = world.mean(axis=0)
            contact = float(((world - centre) @ d).min())  # the footprint's near side along d
            start = centre + (contact - clearance) * d
            travel = clearance + rng.uniform(*push_range)
            after = sim.push(Push((start[0], start[1], 0.0), tuple(d), travel, 0.015, frame="world"))
            poses_after = sim.object_poses()
        masks = np.stack([before.label == i for i in ids])
        t0, c0 = time.perf_counter(), time.process_time()
        result = trk.track(before.rgb, before.depth, after.rgb, after.depth, before.K, masks)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        counts.append(len(ids))
        scored = _score(result, masks, before, after, poses_before, poses_after, ids, moved_min=0.003)
        for row, k in zip(scored, range(len(ids))):
            row["kept_identity"] = bool(not result.moved[k])
        rows += scored
    moved = [r for r in rows if r["moved"]]
    static = [r for r in rows if not r["moved"]]
    return {
        "pairs": len(times), "image": f"{width}x{height}",
        "objects_per_pair": float(np.mean(counts)) if counts else 0.0,
        "seconds_per_pair": {"mean": float(np.mean(times)), "median": float(np.median(times)),
                             "max": float(np.max(times))} if times else {},
        "cpu_seconds_per_pair": float(np.mean(cpu)) if cpu else 0.0,
        "moved": {
            "count": len(moved),
            "error_mm_median": float(np.median([r["error_m"] for r in moved]) * 1000) if moved else None,
            "error_deg_median": float(np.median([r["error_deg"] for r in moved])) if moved else None,
            "within_5mm": float(np.mean([r["error_m"] < 0.005 for r in moved])) if moved else None,
            "within_5mm_5deg": float(np.mean([r["error_m"] < 0.005 and r["error_deg"] < 5 for r in moved]))
            if moved else None,
            "iou_mean": float(np.mean([r["iou"] for r in moved])) if moved else None,
        },
        "static": {
            "count": len(static),
            "iou_mean": float(np.mean([r["iou"] for r in static])) if static else None,
            "kept_identity": float(np.mean([r["kept_identity"] for r in static])) if static else None,
        },
    }
