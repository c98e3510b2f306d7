"""Dense optical flow between two RGB frames (OpenCV DIS) and the 3-D correspondences it gives with depth.

Pixel coordinates follow OpenCV (``camera.py``): pixel (u, v) has its centre at integer (u, v); a flow vector
(du, dv) at pixel (u, v) of the previous frame says that its surface point appears at (u + du, v + dv) in the next.
"""

from __future__ import annotations

import cv2
import numpy as np

from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError, InputError

DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


def compute_flow(prev_rgb: np.ndarray, next_rgb: np.ndarray, *, width: int = 320, preset: str = "medium") -> np.ndarray:
    """Flow (H×W×2 float32, pixels at full resolution) from ``prev_rgb`` to ``next_rgb`` (H×W×3 uint8).

    DIS optical flow runs on the grey images resampled to ``width`` pixels wide (aspect kept; 0 or >= W means full
    resolution), which costs ~1/4 of the time at half resolution and smooths sensor noise; the flow is resampled
    back and rescaled to full-resolution pixels.
    """
    if prev_rgb.shape != next_rgb.shape or prev_rgb.ndim != 3:
        raise InputError(f"flow needs two H×W×3 images of one size, got {prev_rgb.shape} and {next_rgb.shape}")
    if preset not in DIS_PRESETS:
        raise ConfigError(f"unknown DIS preset {preset!r}; expected one of {sorted(DIS_PRESETS)}")
    h, w = prev_rgb.shape[:2]
    grey = [cv2.cvtColor(np.ascontiguousarray(im), cv2.COLOR_RGB2GRAY) for im in (prev_rgb, next_rgb)]
    scale = 1.0 if width <= 0 or width >= w else width / w
    if scale < 1.0:
        size = (int(round(w * scale)), int(round(h * scale)))
        grey = [cv2.resize(g, size, interpolation=cv2.INTER_AREA) for g in grey]
    dis = cv2.DISOpticalFlow_create(DIS_PRESETS[preset])
    flow = dis.calc(grey[0], grey[1], None)
    if scale < 1.0:
        flow = cv2.resize(flow, (w, h), interpolation=cv2.INTER_LINEAR)
        flow[..., 0] *= w / grey[0].shape[1]
        flow[..., 1] *= h / grey[0].shape[0]
    return flow.astype(np.float32)


def flow_correspondences(
    mask: np.ndarray, prev_depth: np.ndarray, next_depth: np.ndarray, K: Intrinsics, flow: np.ndarray,
    *, max_points: int | None = None, seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """3-D correspondences of the pixels of ``mask`` (H×W bool) between two depth frames, through ``flow``.

    Returns ``pixels`` (M×2 int, rows (v, u) in the previous frame), ``src`` (M×3) and ``dst`` (M×3) camera-frame
    metres: the previous point and the next frame's point where the flow lands (its depth read at the nearest pixel).
    Pixels without depth on either side, or whose flow leaves the image, give none. With ``max_points`` the pixels
    are subsampled (seeded) first.
    """
    v, u = np.nonzero(mask & (prev_depth > 0))
    if max_points is not None and len(v) > max_points:
        keep = np.sort(np.random.default_rng(seed).choice(len(v), max_points, replace=False))
        v, u = v[keep], u[keep]
    h, w = prev_depth.shape
    un = u + flow[v, u, 0].astype(np.float64)
    vn = v + flow[v, u, 1].astype(np.float64)
    ui, vi = np.rint(un).astype(np.int64), np.rint(vn).astype(np.int64)
    inside = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    zn = np.zeros(len(v))
    zn[inside] = next_depth[vi[inside], ui[inside]]
    ok = zn > 0
    v, u, un, vn, zn = v[ok], u[ok], un[ok], vn[ok], zn[ok]
    z = prev_depth[v, u].astype(np.float64)
    src = np.stack([(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z], axis=1)
    dst = np.stack([(un - K.cx) * zn / K.fx, (vn - K.cy) * zn / K.fy, zn], axis=1)
    return np.stack([v, u], axis=1), src, dst


def nearest_pixels(points: np.ndarray, K: Intrinsics, shape: tuple[int, int]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest pixel (v, u) of each camera-frame point (P×3) in an image of ``shape`` and whether it lies inside
    (in front of the camera and within the image); outside points get (0, 0)."""
    h, w = shape
    z = np.maximum(points[:, 2], 1e-6)
    u = np.rint(K.fx * points[:, 0] / z + K.cx).astype(np.int64)
    v = np.rint(K.fy * points[:, 1] / z + K.cy).astype(np.int64)
    inside = (points[:, 2] > 1e-6) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    return np.where(inside, v, 0), np.where(inside, u, 0), inside


def projective_residual(points: np.ndarray, transform: np.ndarray, depth: np.ndarray, K: Intrinsics) -> np.ndarray:
    """|observed − predicted| depth (P,, metres) of ``points`` (P×3, camera frame) moved by ``transform`` (4×4)
    and projected into ``depth`` (H×W, nearest pixel); inf where they leave the image or meet missing depth."""
    q = points @ transform[:3, :3].T + transform[:3, 3]
    v, u, inside = nearest_pixels(q, K, depth.shape)
    obs = np.where(inside, depth[v, u], 0.0)
    return np.where(obs > 0, np.abs(obs - q[:, 2]), np.inf)


def seen_agreement(points: np.ndarray, transform: np.ndarray, depth: np.ndarray, K: Intrinsics,
                   tolerance: float) -> float:
    """How well the next depth image confirms ``points`` (P×3, camera frame at t−1) moved by ``transform``: of the
    points it could have seen, the fraction it sees where they should be (0 when it could see none).

    At each point's nearest pixel the 3×3 neighbourhood gives the nearest and farthest observed depth. A point
    more than ``tolerance`` (m) in front of the nearest lies in seen free space (the camera looks through where
    it should be: evidence against the motion); one more than ``tolerance`` behind the farthest is hidden (no
    evidence, which is why a rigid object that turns a face away loses nothing); the rest are confirmed. Points
    that leave the image or meet missing depth count as neither."""
    q = points @ transform[:3, :3].T + transform[:3, 3]
    v, u, inside = nearest_pixels(q, K, depth.shape)
    d = np.asarray(depth, np.float32)
    kernel = np.ones((3, 3), np.uint8)
    near = cv2.erode(np.where(d > 0, d, np.inf).astype(np.float32), kernel)[v, u]
    far = cv2.dilate(np.where(d > 0, d, 0.0).astype(np.float32), kernel)[v, u]
    seen = inside & (far > 0)
    free = seen & (q[:, 2] < near - tolerance)
    confirmed = seen & ~free & (q[:, 2] <= far + tolerance)
    n = int(free.sum() + confirmed.sum())
    return float(confirmed.sum() / n) if n else 0.0
