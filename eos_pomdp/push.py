"""A push: the action that the planner chooses, the robot (or the simulator) executes, and the update reads."""

from __future__ import annotations

import dataclasses

import numpy as np

from eos_pomdp.errors import InputError
from eos_pomdp.validate import number

MIN_PUSH_DISTANCE_M = 0.0
MAX_PUSH_DISTANCE_M = 0.30
#: The push's height above the table plane (m): on the table, and at most above the tallest tabletop object.
MIN_PUSH_HEIGHT_M = 0.0
MAX_PUSH_HEIGHT_M = 0.5


@dataclasses.dataclass(frozen=True, eq=False)
class Push:
    """A straight push of a vertical stick.

    ``start``: 3-vector, where the stick's tip starts (metres, in the frame named by ``frame``).
    ``direction``: unit 3-vector of motion, parallel to the table plane.
    ``distance``: metres travelled from ``start``.
    ``height``: metres of the tip above the table plane during the push.
    ``frame``: ``"table"`` (z up, origin on the table plane) or ``"camera"`` (x right, y down, z forward)
    or ``"world"`` (the simulator's frame, whose table top is z = table height) or ``"base"`` (the robot's base
    frame, see :class:`~eos_pomdp.frames.Extrinsics`).
    """

    start: np.ndarray
    direction: np.ndarray
    distance: float
    height: float
    frame: str = "table"

    def __post_init__(self):
        try:
            start = np.asarray(self.start, dtype=np.float64).reshape(-1)
            direction = np.asarray(self.direction, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(f"push start and direction must be 3-vectors of numbers, got {self.start!r} and "
                             f"{self.direction!r}") from None
        if start.shape != (3,) or direction.shape != (3,):
            raise InputError(f"push start and direction must be 3-vectors, got {start.shape} and {direction.shape}")
        if not (np.isfinite(start).all() and np.isfinite(direction).all()):
            raise InputError("push start and direction must be finite")
        norm = np.linalg.norm(direction)
        if norm < 1e-9:
            raise InputError("push direction must be non-zero")
        distance, height = number(self.distance, "push distance"), number(self.height, "push height")
        if not MIN_PUSH_DISTANCE_M <= distance <= MAX_PUSH_DISTANCE_M:
            raise InputError(f"push distance {distance} m outside [{MIN_PUSH_DISTANCE_M}, {MAX_PUSH_DISTANCE_M}] m")
        if not MIN_PUSH_HEIGHT_M <= height <= MAX_PUSH_HEIGHT_M:
            raise InputError(f"push height {height} m above the table outside [{MIN_PUSH_HEIGHT_M}, "
                             f"{MAX_PUSH_HEIGHT_M}] m")
        if self.frame not in ("table", "camera", "world", "base"):
            raise InputError(f"push frame must be 'table', 'camera', 'world' or 'base', got {self.frame!r}")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "direction", direction / norm)
        object.__setattr__(self, "distance", distance)
        object.__setattr__(self, "height", height)

    @property
    def end(self) -> np.ndarray:
        return self.start + self.distance * self.direction

    def transformed(self, T: np.ndarray, frame: str) -> "Push":
        """The same push expressed in another frame; ``T`` (4×4) maps points of this frame to ``frame``."""
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4):
            raise InputError(f"frame transform must be 4×4, got {T.shape}")
        return Push(T[:3, :3] @ self.start + T[:3, 3], T[:3, :3] @ self.direction, self.distance, self.height, frame)

    def to_dict(self) -> dict:
        return {"start": self.start.tolist(), "direction": self.direction.tolist(), "distance": self.distance,
                "height": self.height, "frame": self.frame}

    @classmethod
    def from_dict(cls, d: dict) -> "Push":
        return cls(d["start"], d["direction"], d["distance"], d["height"], d.get("frame", "table"))
