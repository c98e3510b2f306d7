"""Push feasibility as planner constraints: a workspace box, the table's edge, clearance from objects not pushed.

:func:`~eos_pomdp.planner.plan` simulates every candidate push, then masks the infeasible ones before the choice, so
an infeasible push is never chosen (the candidate count, and so the compiled shapes, stay as they are). When no
candidate is feasible it raises :class:`InfeasiblePushError` (an :class:`~eos_pomdp.errors.EmptySceneError`: there
is nothing the robot may push), whose message counts the candidates each constraint rejected.

A push's path is the segment its stick's tip sweeps, from ``start`` to ``start + distance·direction`` at ``height``
above the table. The constraints, each off when set to ``None``:

- ``workspace``: a :class:`Workspace` box (base frame, which needs the robot's
  :class:`~eos_pomdp.frames.Extrinsics`, or table frame) that holds the whole path (a box is convex, so both ends
  inside suffice);
- ``table_margin`` (m): the path stays this far inside the convex hull of the table's visible top (the points of
  the observed depth on the fitted plane, see :func:`table_hull`), so the stick rests over the table and a pushed
  object is not driven over the edge;
- ``clearance`` (m): the stick passes at least this far (beyond its radius) from the footprint of every object that
  is not a target of the push and whose top is above the tip (the stick would sweep it along).

All three are off in :class:`PushConstraints`' default, the setting of the simulated benchmarks; a robot program
turns on what its cell needs.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from eos_pomdp.camera import Intrinsics, backproject
from eos_pomdp.errors import ConfigError, EmptySceneError, InputError
from eos_pomdp.models.reconstruction import ObjectModel
from eos_pomdp.planner.candidates import Candidates


class InfeasiblePushError(EmptySceneError):
    """Every candidate push violates a constraint of :class:`PushConstraints`; the message says which, how often."""


@dataclasses.dataclass(frozen=True)
class Workspace:
    """An axis-aligned box ``lower`` ≤ p ≤ ``upper`` (3-vectors, metres) in ``frame`` (``"base"`` or ``"table"``)
    that the pusher's tip must stay in."""

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]
    frame: str = "base"

    def __post_init__(self):
        lower, upper = (np.asarray(v, np.float64).reshape(-1) for v in (self.lower, self.upper))
        if lower.shape != (3,) or upper.shape != (3,) or not (np.isfinite(lower).all() and np.isfinite(upper).all()):
            raise ConfigError(f"Workspace bounds must be finite 3-vectors, got {self.lower} and {self.upper}")
        if not (lower < upper).all():
            raise ConfigError(f"Workspace needs lower < upper on every axis, got {lower.tolist()} and {upper.tolist()}")
        if self.frame not in ("base", "table"):
            raise ConfigError(f"Workspace.frame must be 'base' or 'table', got {self.frame!r}")
        object.__setattr__(self, "lower", tuple(lower.tolist()))
        object.__setattr__(self, "upper", tuple(upper.tolist()))

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: which points (N×3, this box's frame) lie inside."""
        return ((points >= self.lower) & (points <= self.upper)).all(axis=-1)


@dataclasses.dataclass(frozen=True)
class Feasibility:
    """Per candidate (K,) bool: inside the ``workspace``, inside the ``table`` hull with its margin, ``clear`` of
    objects not pushed (True where the constraint is off); ``feasible``: all three."""

    workspace: np.ndarray
    table: np.ndarray
    clear: np.ndarray

    @property
    def feasible(self) -> np.ndarray:
        return self.workspace & self.table & self.clear

    def explain(self) -> str:
        """Which constraint rejected how many of the candidates, e.g. for an error message."""
        k = len(self.workspace)
        return ", ".join(f"{name} rejects {int((~ok).sum())} of {k}" for name, ok in
                         (("the workspace", self.workspace), ("the table edge", self.table),
                          ("clearance", self.clear)))


@dataclasses.dataclass(frozen=True)
class PushConstraints:
    """What a push must satisfy besides the candidates' own feasibility (see the module docstring); ``None`` turns
    a constraint off. ``table_tolerance``: points of the observed depth within this distance (m) of the fitted plane
    count as the table's top when its hull is taken from the depth."""

    workspace: Workspace | None = None
    table_margin: float | None = None
    clearance: float | None = None
    table_tolerance: float = 0.008

    def __post_init__(self):
        if self.workspace is not None and not isinstance(self.workspace, Workspace):
            raise ConfigError(f"PushConstraints.workspace must be a Workspace or None, got {self.workspace!r}")
        for name in ("table_margin", "clearance"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"PushConstraints.{name} must be None or a finite distance >= 0 m, got {value}")
        if not self.table_tolerance > 0:
            raise ConfigError(f"PushConstraints.table_tolerance must be > 0 m, got {self.table_tolerance}")

    @property
    def needs_extrinsics(self) -> bool:
        return self.workspace is not None and self.workspace.frame == "base"

    def table_hull_of(self, belief, depth: np.ndarray | None) -> np.ndarray | None:
        """The table hull ``table_margin`` needs (see :func:`table_hull`), from ``depth`` (H×W m, the belief's
        camera); ``None`` when ``table_margin`` is off. Raises :class:`~eos_pomdp.errors.InputError` without depth."""
        if self.table_margin is None:
            return None
        if depth is None:
            raise InputError("PushConstraints.table_margin needs the observed depth: pass depth= or a belief with a "
                             "frame")
        return table_hull(depth, belief.camera(), np.asarray(belief.table_from_camera), self.table_tolerance)

    def check(self, candidates: Candidates, objects: list[ObjectModel], targets: np.ndarray, *,
              pusher_radius: float, base_from_table: np.ndarray | None = None,
              table_hull: np.ndarray | None = None) -> Feasibility:
        """The feasibility of each candidate (table frame) among ``objects`` of which ``targets`` (indices) may be
        pushed. ``base_from_table`` (4×4) is needed by a base-frame workspace, ``table_hull`` (M×2, table-frame xy,
        e.g. :func:`table_hull`) by ``table_margin``; raises :class:`~eos_pomdp.errors.InputError` without them."""
        start = candidates.start + np.c_[np.zeros((len(candidates), 2)), candidates.height]
        end = start + candidates.distance[:, None] * candidates.direction
        ones = np.ones(len(candidates), bool)
        workspace = table = clear = ones
        if self.workspace is not None:
            if self.needs_extrinsics and base_from_table is None:
                raise InputError("a workspace in the base frame needs the robot's extrinsics: pass extrinsics=")
            T = np.eye(4) if self.workspace.frame == "table" else np.asarray(base_from_table, np.float64)
            workspace = self.workspace.contains(start @ T[:3, :3].T + T[:3, 3]) & \
                self.workspace.contains(end @ T[:3, :3].T + T[:3, 3])
        if self.table_margin is not None:
            if table_hull is None:
                raise InputError("table_margin needs the table's hull: plan with the observed depth")
            eq = ConvexHull(table_hull).equations  # n·xy + c <= 0 inside
            inside = [(p[:, :2] @ eq[:, :2].T + eq[:, 2]).max(axis=1) <= -self.table_margin for p in (start, end)]
            table = inside[0] & inside[1]
        if self.clearance is not None:
            reach = pusher_radius + self.clearance
            # an object lower than the tip is passed over; a target may be swept along
            feet = [(objects[o].height, ConvexHull(objects[o].vertices_table[:, :2]))
                    for o in np.setdiff1d(np.arange(len(objects)), np.asarray(targets, np.int64))]
            clear = np.array([all(top <= h or _segment_polygon_distance(a[:2], b[:2], hull) >= reach
                                  for top, hull in feet) for a, b, h in zip(start, end, candidates.height)], bool)
        return Feasibility(workspace, table, clear)


def _segment_polygon_distance(a: np.ndarray, b: np.ndarray, hull: ConvexHull) -> float:
    """Distance (m) between the segment a–b (2-vectors) and a convex polygon; 0 where they meet."""
    eq = hull.equations  # n·x + c <= 0 inside
    # Cyrus–Beck clipping: the part a + t(b − a), t in [0, 1], inside every half-plane
    num, den = -(eq[:, :2] @ a + eq[:, 2]), eq[:, :2] @ (b - a)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    if np.max(t[den < 0], initial=0.0) <= np.min(t[den > 0], initial=1.0) and not (num[den == 0] < 0).any():
        return 0.0
    poly = hull.points[hull.vertices]
    return float(min(_point_segment_distance(np.array([a, b]), poly, np.roll(poly, -1, axis=0)).min(),
                     _point_segment_distance(poly, a[None], b[None]).min()))


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) distances from points p (N×2) to segments a–b (M×2 each)."""
    ab = b - a
    t = np.clip(((p[:, None] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-24)[None], 0.0, 1.0)
    return np.linalg.norm(a[None] + t[..., None] * ab[None] - p[:, None], axis=-1)


def table_hull(depth: np.ndarray, K: Intrinsics, table_from_camera: np.ndarray, tolerance: float = 0.008,
               stride: int = 2) -> np.ndarray:
    """(M, 2) table-frame xy of the convex hull of the table's visible top: the pixels of ``depth`` (H×W metres,
    camera ``K``) within ``tolerance`` (m) of the plane z = 0 of ``table_from_camera``, every ``stride``-th pixel.
    Raises :class:`~eos_pomdp.errors.InputError` when too few pixels lie on the plane."""
    depth = np.asarray(depth, np.float32)
    every = np.zeros(depth.shape, bool)
    every[::stride, ::stride] = True
    pts = backproject(depth, K, every)
    T = np.asarray(table_from_camera, np.float64)
    table = pts @ T[:3, :3].T + T[:3, 3]
    xy = table[np.abs(table[:, 2]) < tolerance, :2]
    try:
        return xy[ConvexHull(xy).vertices]
    except (QhullError, ValueError):  # fewer than 3 points, or all on a line
        raise InputError(f"the depth holds {len(xy)} points on the table plane: too few, or collinear, to find "
                         "the table's edge") from None


__all__ = ["Feasibility", "InfeasiblePushError", "PushConstraints", "Workspace", "table_hull"]
