"""What flows through the update chain, the chain itself, and the motion helpers its steps share.

A step is a pure function ``(ctx, config, ...) -> (ctx, info)``: it reads what earlier steps left in the
:class:`UpdateContext` and returns a new one (``.replace``) together with a small frozen record of what it did (as
Blackjax kernels return ``(state, info)``; the info is not carried forward). :class:`UpdateChain` applies named
steps in order and keeps every step's info by name (as Optax's named chain keeps each sub-state); a step that is
switched off records :class:`Skipped`. Frames: belief points in the table frame; transforms camera frame at
t−1 → t.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from typing import Any

import cv2
import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.perception.hypotheses import SegmentationHypotheses
from eos_pomdp.perception.masks import intersections
from eos_pomdp.posterior.config import CoMotionConfig, RegisterConfig
from eos_pomdp.push import Push
from eos_pomdp.tracking import TrackResult, apply_transform, flow_correspondences, register, seen_agreement


@dataclasses.dataclass(frozen=True)
class UpdateContext:
    """The state of one update. O = the belief's object capacity.

    Inputs: ``belief`` (updated by the steps) and ``prior`` (the belief at t−1, read-only); ``prev_rgb``/
    ``prev_depth`` and ``rgb``/``depth`` (H×W×3 uint8, H×W float32 m) at t−1 and t; ``K``; ``push`` (table frame,
    the executed push; None: unknown, the likelihood step does nothing).
    Filled by the steps, for the steps after them: ``tracked`` (object indices the tracker tracked) and ``track``
    (its result over them); ``transforms`` (O, 4, 4) camera-frame motion t−1 → t; ``scores`` (O,) step scores in
    [0, 1]; ``weights`` (O,) displacements (m, 0 = unmoved); ``splits``: (object, part_a, part_b) triples added (a
    split object is at t already); ``fresh``: UncOS on the frame at t; ``foreground``: H×W bool, the pixels at t
    above the table; ``refreshed``: indices of objects whose mask a fresh one replaced."""

    belief: B.FactoredBelief
    prior: B.FactoredBelief
    prev_rgb: np.ndarray
    prev_depth: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray
    K: Intrinsics
    push: Push | None = None
    tracked: np.ndarray | None = None
    track: TrackResult | None = None
    transforms: np.ndarray | None = None
    scores: np.ndarray | None = None
    weights: np.ndarray | None = None
    splits: tuple[tuple[int, int, int], ...] = ()
    fresh: SegmentationHypotheses | None = None
    foreground: np.ndarray | None = None
    refreshed: tuple[int, ...] = ()

    def replace(self, **changes) -> UpdateContext:
        return dataclasses.replace(self, **changes)

    def fitted(self) -> UpdateContext:
        """The context after a step grew the belief to a larger bucket: ``prior`` padded to the belief's capacity
        (:func:`~eos_pomdp.belief.grow`: new slots invalid), ``transforms``/``scores``/``weights`` to its object
        capacity (new slots: identity, 0, 0), so that the later steps index both alike."""
        ctx = self
        if ctx.prior.capacity != ctx.belief.capacity:
            ctx = ctx.replace(prior=B.grow(ctx.prior, ctx.belief.capacity))
        if ctx.scores is None:
            return ctx
        transforms, scores, weights = fit_objects(ctx.belief, ctx.transforms, ctx.scores, ctx.weights)
        return ctx.replace(transforms=transforms, scores=scores, weights=weights)

    def require_foreground(self) -> np.ndarray:
        """``foreground``, which the ``perceive`` step sets; raises :class:`InputError` before it."""
        if self.foreground is None:
            raise InputError("the update context has no foreground yet: the perceive step sets it")
        return self.foreground


@dataclasses.dataclass(frozen=True)
class Skipped:
    """The info of a step that is switched off (its config ``None``): it left the context as it was."""


@dataclasses.dataclass(frozen=True)
class UpdateStep:
    """One named step: ``fn(ctx) -> (ctx, info)`` with its settings bound; ``fn`` None: switched off (the step
    returns the context unchanged and :class:`Skipped`)."""

    name: str
    fn: Callable[[UpdateContext], tuple[UpdateContext, Any]] | None

    @property
    def enabled(self) -> bool:
        return self.fn is not None

    def __call__(self, ctx: UpdateContext) -> tuple[UpdateContext, Any]:
        return (ctx, Skipped()) if self.fn is None else self.fn(ctx)


@dataclasses.dataclass(frozen=True)
class UpdateInfo:
    """Every step's info, by name, in chain order: ``info["split"]``, ``info.names``, ``dict(info.items())``."""

    names: tuple[str, ...]
    infos: tuple[Any, ...]

    def __getitem__(self, name: str) -> Any:
        if name not in self.names:
            raise KeyError(f"no update step named {name!r}; the chain's steps: {self.names}")
        return self.infos[self.names.index(name)]

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def items(self) -> Iterator[tuple[str, Any]]:
        return iter(zip(self.names, self.infos))


@dataclasses.dataclass(frozen=True)
class UpdateChain:
    """Named steps applied in order: ``chain(ctx)`` is ``steps[-1](… steps[0](ctx))`` and returns the final context
    with an :class:`UpdateInfo` of every step's info."""

    steps: tuple[UpdateStep, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.steps)

    @property
    def enabled(self) -> tuple[str, ...]:
        """The names of the steps that are switched on."""
        return tuple(s.name for s in self.steps if s.enabled)

    def __call__(self, ctx: UpdateContext) -> tuple[UpdateContext, UpdateInfo]:
        infos = []
        for step in self.steps:
            ctx, info = step(ctx)
            ctx = ctx.fitted()
            infos.append(info)
        return ctx, UpdateInfo(self.names, tuple(infos))


def fit_objects(belief: B.FactoredBelief, transforms: np.ndarray, scores: np.ndarray, weights: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-object ``transforms`` (n, 4, 4), ``scores`` (n,) and ``weights`` (n,) padded to the belief's object
    capacity O >= n (identity, 0, 0 in the new slots): a step that adds objects may grow the belief."""
    pad = belief.capacity.objects - len(scores)
    if pad <= 0:
        return transforms, scores, weights
    return (np.concatenate([transforms, np.tile(np.eye(4), (pad, 1, 1))]), np.pad(scores, (0, pad)),
            np.pad(weights, (0, pad)))


def chain(*steps: UpdateStep) -> UpdateChain:
    """Compose steps (names must be distinct, so each stays inspectable by name)."""
    names = [s.name for s in steps]
    if len(set(names)) != len(names):
        raise ConfigError(f"update steps need distinct names, got {names}")
    return UpdateChain(tuple(steps))


# -- motion helpers the steps share -------------------------------------------------------------------------------
def camera_points(belief: B.FactoredBelief, i: int) -> np.ndarray:
    """Object i's points η (P'×3) in the camera frame of the belief (host copies, no per-object device op)."""
    pts = np.asarray(belief.points, np.float64)[i][np.asarray(belief.point_valid)[i]]
    return apply_transform(belief.camera_from_table, pts)


def to_table(belief: B.FactoredBelief, points_camera: np.ndarray) -> np.ndarray:
    """Camera-frame points (N×3) in the belief's table frame."""
    return apply_transform(np.asarray(belief.table_from_camera, np.float64), points_camera)


def flow_displacement(mask, prev_depth, depth, K, flow) -> float:
    """Mean 3-D motion (m) of a mask's pixels through the optical flow, whatever rigid fit explains them."""
    _, src, dst = flow_correspondences(mask, prev_depth, depth, K, flow, max_points=600, seed=0)
    return float(np.linalg.norm(dst - src, axis=1).mean()) if len(src) else 0.0


def step_score(prev_pts, next_pts, T, depth: np.ndarray, K: Intrinsics, config: RegisterConfig
               ) -> tuple[np.ndarray, float]:
    """(refined transform, step score) of one object moved from ``T``: its points at t−1 (``prev_pts``, camera
    frame) registered onto ``next_pts``, then checked against the depth at t: of the points the camera could see,
    the share it sees where they should be (:func:`~eos_pomdp.tracking.seen_agreement`)."""
    if len(prev_pts) < 3 or len(next_pts) < 3:
        return T, 0.0
    T = register(prev_pts, next_pts, init=T, config=config.registration).transform
    return T, seen_agreement(prev_pts, T, depth, K, config.seen_tolerance)


def best_step_score(prev_pts, next_pts, starts, depth: np.ndarray, K: Intrinsics, config: RegisterConfig
                    ) -> tuple[np.ndarray, float]:
    """The best (transform, step score) of :func:`step_score` started from each of ``starts`` (4×4 motions; the
    first of equal scores)."""
    return max((step_score(prev_pts, next_pts, T, depth, K, config) for T in starts), key=lambda fit: fit[1])


def touching(masks: np.ndarray, px: int = 2) -> np.ndarray:
    """(N, N) bool: masks within ``px`` pixels of each other (diagonal False)."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1,) * 2)
    grown = np.stack([cv2.dilate(m.astype(np.uint8), k) > 0 for m in masks]) if len(masks) else masks
    near = intersections(grown, masks) > 0
    near = near | near.T
    np.fill_diagonal(near, False)
    return near


def motion_gap(ctx: UpdateContext, a: int, c: int | None) -> float:
    """Mean distance (m) between where the motions of objects ``a`` and ``c`` put their points (at t, camera frame):
    0 when one rigid motion moved both. ``c`` None: an object that stood still, against ``a``'s points alone."""
    pts = np.concatenate([camera_points(ctx.belief, o) for o in (a, c) if o is not None])
    if not len(pts):
        return np.inf
    relative = ctx.transforms[a] @ (np.eye(4) if c is None else np.linalg.inv(ctx.transforms[c]))
    return float(np.linalg.norm(apply_transform(relative, pts) - pts, axis=1).mean())


def moved_as_one(ctx: UpdateContext, comotion: CoMotionConfig, register: RegisterConfig, a: int, c: int,
                 gap: float) -> bool:
    """Did one rigid motion move objects ``a`` and ``c``? Their motions put their points at most
    ``comotion.tolerance`` apart (``gap``, :func:`motion_gap`), or one's motion explains the other's points at t−1
    as well as the other's own motion does, less ``comotion.cross`` (step scores: the smaller part of one object
    registers on its own to a motion a centimetre or two off, which its neighbour's motion corrects)."""
    if gap <= comotion.tolerance:
        return True
    if comotion.cross is None:
        return False
    before = np.asarray(ctx.prior.object_valid)
    for mover, other in ((a, c), (c, a)):
        if before[other] and ctx.scores[other] > 0:
            seen = seen_agreement(camera_points(ctx.prior, other), ctx.transforms[mover], ctx.depth, ctx.K,
                                  register.seen_tolerance)
            if seen >= ctx.scores[other] - comotion.cross:
                return True
    return False


__all__ = ["UpdateContext", "UpdateStep", "UpdateChain", "UpdateInfo", "Skipped", "chain", "fit_objects",
           "camera_points",
           "to_table", "flow_displacement", "step_score", "best_step_score", "touching", "motion_gap",
           "moved_as_one"]
