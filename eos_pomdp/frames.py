"""The robot's base frame: camera-to-robot extrinsics, so that pushes come out where an arm controller wants them.

The library works in the camera frame (x right, y down, z forward) and the table frame (z up, origin on the fitted
plane, see :mod:`eos_pomdp.perception.table`). A robot moves in its base frame; the hand-eye calibration gives
``base_from_camera``, the rigid transform that maps camera-frame points to base-frame points. :class:`Extrinsics`
holds it, validated, and expresses pushes and points in the base frame::

    extrinsics = Extrinsics.load("base_from_camera.json")   # {"base_from_camera": [[...4 rows...]]}
    result = eos.plan(belief, key, extrinsics=extrinsics)   # result.push_base: start, direction in the base frame
    push_base = extrinsics.to_base(result.push_camera)      # the same, by hand

Units: metres. A push's ``height`` (the tip's height above the table plane) and ``distance`` do not change with
the frame.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from eos_pomdp.errors import InputError
from eos_pomdp.io import atomic_write_text
from eos_pomdp.push import Push
from eos_pomdp.validate import read_json

#: Tolerance of the orthonormality test of the rotation (|RᵀR − I| and |det R − 1|): a calibration stored with six
#: decimals passes, a scaled or sheared matrix does not.
ORTHONORMAL_TOLERANCE = 1e-4
#: The farthest a robot's base may be from its camera (m): a translation beyond this is in millimetres.
MAX_CAMERA_DISTANCE_M = 10.0


@dataclasses.dataclass(frozen=True, eq=False)
class Extrinsics:
    """``base_from_camera``: 4×4 float64 rigid transform, camera-frame points to the robot's base frame (metres).

    Validated on construction: numbers (not booleans), shape 4×4, finite, last row (0, 0, 0, 1), rotation
    orthonormal with determinant +1 (within :data:`ORTHONORMAL_TOLERANCE`), a translation within
    :data:`MAX_CAMERA_DISTANCE_M`; anything else raises :class:`~eos_pomdp.errors.InputError`."""

    base_from_camera: np.ndarray

    def __post_init__(self):
        try:
            given = np.asarray(self.base_from_camera)
            T = given.astype(np.float64)
        except (TypeError, ValueError):
            raise InputError(f"base_from_camera must be a 4×4 numeric matrix, got {self.base_from_camera!r}") from None
        if given.dtype == bool:
            raise InputError("base_from_camera must be a 4×4 numeric matrix, got booleans")
        if T.shape != (4, 4):
            raise InputError(f"base_from_camera must be 4×4, got shape {T.shape}")
        if not np.isfinite(T).all():
            raise InputError("base_from_camera must be finite (it holds NaN or inf)")
        if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=ORTHONORMAL_TOLERANCE):
            raise InputError(f"base_from_camera's last row must be (0, 0, 0, 1), got {T[3].tolist()}")
        R = T[:3, :3]
        error = np.abs(R.T @ R - np.eye(3)).max()
        if error > ORTHONORMAL_TOLERANCE or abs(np.linalg.det(R) - 1.0) > ORTHONORMAL_TOLERANCE:
            raise InputError(f"base_from_camera's rotation must be orthonormal with determinant +1 (|RᵀR − I| = "
                             f"{error:.2g}, det = {np.linalg.det(R):.4f}): a rigid transform in metres was expected")
        distance = float(np.linalg.norm(T[:3, 3]))
        if distance > MAX_CAMERA_DISTANCE_M:
            raise InputError(f"base_from_camera puts the camera {distance:.4g} m from the base, beyond "
                             f"{MAX_CAMERA_DISTANCE_M:g} m: the translation must be in metres (millimetres × 0.001)")
        T[3] = (0.0, 0.0, 0.0, 1.0)
        T.setflags(write=False)
        object.__setattr__(self, "base_from_camera", T)

    @classmethod
    def from_rotation_translation(cls, rotation, translation) -> "Extrinsics":
        """From a 3×3 rotation and a 3-vector translation (metres): p_base = R·p_camera + t."""
        R, t = np.asarray(rotation, np.float64), np.asarray(translation, np.float64).reshape(-1)
        if R.shape != (3, 3) or t.shape != (3,):
            raise InputError(f"need a 3×3 rotation and a 3-vector translation, got {R.shape} and {t.shape}")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        return cls(T)

    @classmethod
    def load(cls, path: str | Path) -> "Extrinsics":
        """Read ``{"base_from_camera": [[4 numbers] × 4]}`` from a JSON file."""
        data = read_json(path, "extrinsics JSON")
        try:
            matrix = data["base_from_camera"]
        except (TypeError, KeyError) as e:
            raise InputError(f"{path} is not an extrinsics JSON with a 'base_from_camera' 4×4 matrix ({e})") from None
        return cls(matrix)

    def save(self, path: str | Path) -> None:
        """Write the JSON :meth:`load` reads, one matrix row a line (atomically)."""
        rows = ",\n  ".join(json.dumps(row) for row in self.base_from_camera.tolist())
        atomic_write_text(path, f'{{"base_from_camera": [\n  {rows}\n]}}\n')

    @property
    def camera_from_base(self) -> np.ndarray:
        """4×4 float64: the inverse transform (base-frame points to the camera frame)."""
        R, t = self.base_from_camera[:3, :3], self.base_from_camera[:3, 3]
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R.T, -R.T @ t
        return T

    def base_from_table(self, camera_from_table: np.ndarray) -> np.ndarray:
        """4×4: table-frame points to the base frame, given the belief's ``camera_from_table``."""
        return self.base_from_camera @ np.asarray(camera_from_table, np.float64)

    def points_to_base(self, points_camera: np.ndarray) -> np.ndarray:
        """Camera-frame points (…×3, metres) in the base frame."""
        T = self.base_from_camera
        return np.asarray(points_camera, np.float64) @ T[:3, :3].T + T[:3, 3]

    def to_base(self, push: Push, camera_from_table: np.ndarray | None = None) -> Push:
        """``push`` (frame ``"camera"``, or ``"table"`` with the belief's ``camera_from_table``) in the base frame
        (frame ``"base"``)."""
        if push.frame == "base":
            return push
        if push.frame == "camera":
            return push.transformed(self.base_from_camera, "base")
        if push.frame != "table":
            raise InputError(f"cannot take a push in the {push.frame!r} frame to the base frame")
        if camera_from_table is None:
            raise InputError("a push in the table frame needs the belief's camera_from_table to reach the base frame")
        return push.transformed(self.base_from_table(camera_from_table), "base")


__all__ = ["Extrinsics", "MAX_CAMERA_DISTANCE_M", "ORTHONORMAL_TOLERANCE"]
