"""Pinhole camera intrinsics, RGB-D input validation and back-projection.

Conventions (see DESIGN.md): ``rgb`` is H×W×3 uint8; ``depth`` is H×W float32 in metres with 0 = missing;
the camera frame has x right, y down, z forward.
Pixel coordinates follow OpenCV: pixel (u, v) has its centre at integer (u, v), so a point projects to
``u = fx·x/z + cx``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from eos_pomdp.errors import InputError
from eos_pomdp.io import atomic_write_json
from eos_pomdp.validate import depth_image, integer, number, read_json, rgb_image

FIELDS = ("fx", "fy", "cx", "cy", "width", "height")
#: The field of view (degrees, along either image axis) a camera of the intrinsics may have: a telephoto lens gives a
#: few degrees, a fisheye close to 180; outside this range the focal length is not in pixels (or not this image's).
FIELD_OF_VIEW_DEG = (1.0, 170.0)


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; ``width``×``height`` is the image size. Validates itself: finite positive focal
    lengths, a principal point inside the image (``-0.5 <= cx <= width - 0.5``, the image's extent in pixel-centre
    coordinates), a whole positive size, and a field of view within :data:`FIELD_OF_VIEW_DEG` along both axes;
    numbers are stored as float (and int for the size)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self):
        values = {"fx": number(self.fx, "fx", positive=True), "fy": number(self.fy, "fy", positive=True),
                  "cx": number(self.cx, "cx"), "cy": number(self.cy, "cy"),
                  "width": integer(self.width, "width"), "height": integer(self.height, "height")}
        for name, value in values.items():
            object.__setattr__(self, name, value)
        for c, size in (("cx", "width"), ("cy", "height")):
            if not -0.5 <= values[c] <= values[size] - 0.5:
                raise InputError(f"{c} = {values[c]} lies outside the {values['width']}x{values['height']} image "
                                 f"(expected -0.5 <= {c} <= {size} - 0.5 = {values[size] - 0.5})")
        low, high = FIELD_OF_VIEW_DEG
        for f, size in (("fx", "width"), ("fy", "height")):
            view = math.degrees(2 * math.atan(values[size] / (2 * values[f])))
            if not low <= view <= high:
                raise InputError(f"{f} = {values[f]:.4g} pixels gives a {size} of {values[size]} pixels a field of "
                                 f"view of {view:.3g} degrees (expected {low:g}-{high:g}): is the focal length in "
                                 "pixels, and for this image size?")

    @property
    def matrix(self) -> np.ndarray:
        """The 3×3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, width: int, height: int) -> "Intrinsics":
        """The same camera resampled to ``width``×``height`` pixels. Pixel centres sit at integers, so a pixel's
        edge is at −0.5 and the principal point maps as ``(c + 0.5)·s − 0.5``."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5,
                          int(width), int(height))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Intrinsics":
        """From a dict with the keys fx, fy, cx, cy, width, height (others ignored)."""
        if not isinstance(d, dict):
            raise InputError(f"camera intrinsics must be a JSON object / dict with keys {', '.join(FIELDS)}, "
                             f"got {type(d).__name__}")
        if missing := [k for k in FIELDS if k not in d]:
            raise InputError(f"camera intrinsics need {', '.join(FIELDS)}; missing {', '.join(missing)}")
        return cls(*(d[k] for k in FIELDS))

    @classmethod
    def load(cls, path: str | Path) -> tuple["Intrinsics", float]:
        """Read a camera JSON: returns the intrinsics and ``depth_scale`` (metres per depth unit, default 0.001).
        Raises :class:`InputError` for a missing file, malformed JSON and missing or bad values."""
        d = read_json(path, "camera JSON")
        try:
            K = cls.from_dict(d)
            scale = number(d.get("depth_scale", 0.001), "depth_scale", positive=True)
        except InputError as e:
            raise InputError(f"camera JSON {path}: {e}") from None
        return K, scale

    def save(self, path: str | Path, depth_scale: float = 0.001) -> None:
        atomic_write_json(path, {**self.to_dict(), "depth_scale": depth_scale})


def as_intrinsics(K) -> Intrinsics:
    """Accept an :class:`Intrinsics`, a dict, or a (fx, fy, cx, cy, width, height) sequence."""
    if isinstance(K, Intrinsics):
        return K
    if isinstance(K, dict):
        return Intrinsics.from_dict(K)
    try:
        fx, fy, cx, cy, w, h = K
    except (TypeError, ValueError):
        raise InputError(
            "K must be Intrinsics, a dict, or (fx, fy, cx, cy, width, height); a 3x3 matrix lacks the image size; "
            f"got {type(K).__name__}"
        ) from None
    return Intrinsics(fx, fy, cx, cy, w, h)


def validate_rgbd(rgb: np.ndarray, depth: np.ndarray, K) -> tuple[np.ndarray, np.ndarray, Intrinsics]:
    """Check an RGB-D frame against the conventions and return ``(rgb, depth, K)`` (:mod:`eos_pomdp.validate`).

    Raises :class:`InputError` (wrong shape/dtype/size, bad intrinsics), :class:`DepthUnitsError` (integer or
    millimetre depth), :class:`EmptyDepthError` (no valid pixel). NaN and inf depth are read as missing (0): sensors
    and simulators both emit them for no return, and this is the documented convention, not a silent fix.
    """
    K = as_intrinsics(K)
    rgb = rgb_image(rgb)
    depth = depth_image(depth, rgb.shape[:2])
    if (K.height, K.width) != depth.shape:
        raise InputError(f"intrinsics are for {K.width}x{K.height} but the image is {depth.shape[1]}x{depth.shape[0]}")
    return rgb, depth, K


def backproject(depth: np.ndarray, K: Intrinsics, mask: np.ndarray | None = None) -> np.ndarray:
    """Camera-frame points (N×3, metres) of the valid depth pixels, optionally restricted to ``mask``."""
    v, u = np.nonzero((depth > 0) if mask is None else (mask & (depth > 0)))
    z = depth[v, u].astype(np.float64)
    return np.stack([(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z], axis=1)


def pixel_grid_points(depth: np.ndarray, K: Intrinsics) -> np.ndarray:
    """H×W×3 camera-frame points for every pixel (zeros where depth is missing)."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    z = depth.astype(np.float64)
    return np.stack([(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z], axis=-1)


def project(points_cam: np.ndarray, K: Intrinsics) -> np.ndarray:
    """Pixel coordinates (N×2, u right, v down) of camera-frame points."""
    p = np.asarray(points_cam, dtype=np.float64)
    return np.stack([K.fx * p[:, 0] / p[:, 2] + K.cx, K.fy * p[:, 1] / p[:, 2] + K.cy], axis=1)
