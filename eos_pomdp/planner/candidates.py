"""Candidate pushes as in the paper, with feasibility.

A candidate picks an object among all hypotheses of the target region, a direction in the table plane, and a
line through that object's centroid. The pusher starts on that line outside the object (``clearance`` from its
footprint), moves towards the centroid and pushes ``min_push``–``max_push`` past first contact, its tip at
``height_fraction`` of the object's height. A start is feasible when the stick, lowered there, clears every
object's footprint and every observed point above its tip; an infeasible start is moved back along the line in
``clearance`` steps a few times before the candidate is dropped.

Frames: table frame (z up, metres). Randomness: one ``jax.random`` key, split once per quantity drawn.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from eos_pomdp.errors import ConfigError, EmptySceneError
from eos_pomdp.models.reconstruction import ObjectModel
from eos_pomdp.push import Push


@dataclasses.dataclass(frozen=True)
class CandidateConfig:
    """``min_push``/``max_push``: travel after contact (m, the paper's 2–5 cm). ``height_fraction``: tip height as a
    fraction of the pushed object's height above the table, and at least ``min_height`` (m: a stick lower than that
    would scrape the table; a robot's and the simulator's pusher refuse it). ``pusher_radius``: stick radius (m).
    ``clearance``: gap between the stick and the footprint at the start (m), also the step when the start is moved
    back. ``retries``: moves back.
    ``oversample``: candidates drawn per wanted one, before the infeasible are dropped."""

    min_push: float = 0.02
    max_push: float = 0.05
    height_fraction: float = 0.4
    min_height: float = 0.005
    pusher_radius: float = 0.01
    clearance: float = 0.005
    retries: int = 3
    oversample: int = 4

    def __post_init__(self):
        if not 0 < self.min_push <= self.max_push:
            raise ConfigError(f"need 0 < min_push <= max_push, got {self.min_push}, {self.max_push}")
        if not 0 < self.height_fraction < 1:
            raise ConfigError(f"height_fraction must be in (0, 1), got {self.height_fraction}")
        if not self.min_height > 0:
            raise ConfigError(f"min_height must be > 0, got {self.min_height}")
        if not (self.pusher_radius > 0 and self.clearance > 0 and self.oversample >= 1 and self.retries >= 0):
            raise ConfigError("pusher_radius and clearance must be > 0, oversample >= 1, retries >= 0")

    @property
    def longest(self) -> float:
        """The longest travel a candidate can have (m): approach gap plus push."""
        return self.clearance * (self.retries + 1) + self.max_push


@dataclasses.dataclass(frozen=True)
class Candidates:
    """K candidate pushes (table frame): ``start`` (K, 3), ``direction`` (K, 3) unit, ``distance`` (K,) total
    travel, ``height`` (K,) tip height, ``object`` (K,) index of the pushed object, ``push`` (K,) travel after
    contact (m)."""

    start: np.ndarray
    direction: np.ndarray
    distance: np.ndarray
    height: np.ndarray
    object: np.ndarray
    push: np.ndarray

    def __len__(self) -> int:
        return len(self.distance)

    def as_push(self, i: int) -> Push:
        """Candidate ``i`` as a :class:`~eos_pomdp.push.Push` (table frame, the start at the tip's height)."""
        return Push(self.start[i] + np.array([0.0, 0.0, self.height[i]]), self.direction[i], self.distance[i],
                    self.height[i], "table")


def _footprints(objects: list[ObjectModel]) -> list[ConvexHull]:
    """Per object, the convex hull of its xy footprint (table frame)."""
    return [ConvexHull(o.vertices_table[:, :2]) for o in objects]


def _distance(xy: np.ndarray, hull: ConvexHull) -> float:
    """Distance (m) from a point to a convex polygon; 0 inside."""
    if (hull.equations[:, :2] @ xy + hull.equations[:, 2]).max() <= 0:
        return 0.0
    a = hull.points[hull.vertices]
    b = np.roll(a, -1, axis=0)
    ab = b - a
    t = np.clip(((xy - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(a + t[:, None] * ab - xy, axis=1).min())


def sample_candidates(key: jax.Array, objects: list[ObjectModel], targets: np.ndarray, obstacles: np.ndarray,
                      count: int, config: CandidateConfig = CandidateConfig()) -> Candidates:
    """Up to ``count`` feasible candidates pushing objects ``targets`` (indices into ``objects``).

    ``obstacles``: (P, 3) observed points (table frame) the stick must not hit. Raises :class:`EmptySceneError`
    when no target is given or no candidate is feasible.
    """
    targets = np.asarray(targets, np.int64)
    if len(targets) == 0:
        raise EmptySceneError("no object to push: the target region has no object")
    n = count * config.oversample
    k_obj, k_dir, k_push = jax.random.split(key, 3)
    pick = targets[np.asarray(jax.random.randint(k_obj, (n,), 0, len(targets)))]
    theta = np.asarray(jax.random.uniform(k_dir, (n,), maxval=2 * np.pi), np.float64)
    travel = np.asarray(jax.random.uniform(k_push, (n,), minval=config.min_push, maxval=config.max_push), np.float64)
    feet = _footprints(objects)
    obstacles = np.asarray(obstacles, np.float64).reshape(-1, 3)
    tree = cKDTree(obstacles[:, :2]) if len(obstacles) else None
    reach = config.pusher_radius + 0.5 * config.clearance
    out = []
    for o, th, e in zip(pick, theta, travel):
        d = np.array([np.cos(th), np.sin(th)])
        c = objects[o].vertices_table[:, :2].mean(axis=0)
        eq = feet[o].equations
        back = eq[:, :2] @ -d  # the ray c − s·d leaves the footprint through the edges it faces
        exit_s = np.min(-(eq[back > 0, :2] @ c + eq[back > 0, 2]) / back[back > 0])
        height = max(config.height_fraction * objects[o].height, config.min_height)
        for retry in range(config.retries + 1):
            s = exit_s + config.pusher_radius + config.clearance * (retry + 1)
            xy = c - s * d
            clear = all(_distance(xy, f) > reach for f in feet)
            if clear and tree is not None:
                near = tree.query_ball_point(xy, reach)
                clear = not (obstacles[near, 2] > height).any()
            if clear:
                out.append((np.r_[xy, 0.0], np.r_[d, 0.0], s - exit_s - config.pusher_radius + e, height, o, e))
                break
        if len(out) == count:
            break
    if not out:
        raise EmptySceneError("no feasible push: every sampled start collides with an object or observed points")
    start, direction, distance, height, obj, push = (np.array(v) for v in zip(*out))
    return Candidates(start, direction, distance, height, obj, push)


__all__ = ["CandidateConfig", "Candidates", "sample_candidates"]
