"""The motion steps: ``track`` every object's mask from t−1 to t, and ``register`` its points to fit and score its
motion.

The step score s^t says how well the depth at t confirms η^{t−1} moved by the fitted motion
(:func:`~eos_pomdp.tracking.seen_agreement`: of the points the camera could see, the share it sees where they
should be; hidden points count for nothing, so a rigid object that turns a face away keeps s^t ≈ 1, while a "whole"
whose parts moved apart puts points where the camera sees through). The weight is the object's observed
displacement (m), 0 below ``min_displacement``: a push that did not move an object tells nothing about it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.camera import backproject
from eos_pomdp.posterior.config import RegisterConfig
from eos_pomdp.posterior.context import UpdateContext, camera_points, flow_displacement, step_score
from eos_pomdp.tracking import MaskTracker, TrackResult, apply_transform


@dataclasses.dataclass(frozen=True)
class TrackInfo:
    """What ``track`` did: ``layers``, the number of layers of disjoint masks tracked (:func:`track_layers`)."""

    layers: int


@dataclasses.dataclass(frozen=True)
class RegisterInfo:
    """What ``register`` did: ``moved``, the objects that moved (weight > 0) and were scored."""

    moved: tuple[int, ...]


def track_layers(belief: B.FactoredBelief) -> list[np.ndarray]:
    """Object indices in layers of disjoint masks: layer 0 holds the confident objects and every region's
    hypothesis 0, layer j the objects of hypothesis j not in an earlier layer. Alternative hypotheses cover the
    same pixels, and a tracker gives each pixel to one object, so each layer is tracked on its own."""
    valid = np.asarray(belief.object_valid)
    layers = [list(np.flatnonzero(valid & np.asarray(belief.confident)))]
    seen = set(layers[0])
    for r in np.flatnonzero(np.asarray(belief.region_valid)):
        for j, objs in enumerate(belief.region_hypotheses(int(r))):
            while len(layers) <= j:
                layers.append([])
            new = [o for o in objs if o not in seen]
            layers[j] += new
            seen.update(new)
    rest = [o for o in np.flatnonzero(valid) if o not in seen]  # objects of no hypothesis (kept, tracked too)
    if rest:
        layers.append(rest)
    return [np.array(sorted(int(o) for o in layer), np.int64) for layer in layers if layer]


def _concat_tracks(results: list[TrackResult]) -> TrackResult:
    """One result over all layers: per-object fields concatenated, the flow (shared) from the first."""
    fields = {f.name: (results[0].flow if f.name == "flow" else np.concatenate([getattr(r, f.name) for r in results]))
              for f in dataclasses.fields(TrackResult)}
    return TrackResult(**fields)


def track(ctx: UpdateContext, *, tracker: MaskTracker) -> tuple[UpdateContext, TrackInfo]:
    """Track every valid object's mask from t−1 to t, confident ones too, layer by layer (:func:`track_layers`)
    → ``ctx.tracked``, ``ctx.track``."""
    masks = np.asarray(ctx.belief.masks)
    layers = track_layers(ctx.belief)
    if not layers:
        empty = np.zeros((0,) + masks.shape[1:], bool)
        return ctx.replace(tracked=np.zeros(0, np.int64), track=tracker.track(
            ctx.prev_rgb, ctx.prev_depth, ctx.rgb, ctx.depth, ctx.K, empty)), TrackInfo(0)
    results = [tracker.track(ctx.prev_rgb, ctx.prev_depth, ctx.rgb, ctx.depth, ctx.K, masks[layer])
               for layer in layers]
    return ctx.replace(tracked=np.concatenate(layers), track=_concat_tracks(results)), TrackInfo(len(layers))


def register(ctx: UpdateContext, config: RegisterConfig) -> tuple[UpdateContext, RegisterInfo]:
    """Step scores, displacement weights and refined transforms of every tracked object → ``ctx.scores``,
    ``ctx.weights``, ``ctx.transforms`` (identity, 0 and 0 for an unmoved object)."""
    O = ctx.belief.capacity.objects
    transforms, scores, weights = np.tile(np.eye(4), (O, 1, 1)), np.zeros(O), np.zeros(O)
    tr = ctx.track
    prev_masks = np.asarray(ctx.belief.masks)
    for k, i in enumerate(ctx.tracked):
        moved = flow_displacement(prev_masks[i], ctx.prev_depth, ctx.depth, ctx.K, tr.flow)
        if moved < config.min_displacement and not tr.moved[k]:
            continue  # no information: score 0 with weight 0
        prev_pts = camera_points(ctx.belief, i)
        next_pts = backproject(ctx.depth, ctx.K, tr.masks_next[k])
        transforms[i], scores[i] = step_score(prev_pts, next_pts, tr.transforms[k], ctx.depth, ctx.K, config)
        weights[i] = max(moved, float(np.linalg.norm(apply_transform(transforms[i], prev_pts) - prev_pts,
                                                     axis=1).mean()) if len(prev_pts) else 0.0)
    info = RegisterInfo(tuple(int(i) for i in np.flatnonzero(weights > 0)))
    return ctx.replace(transforms=transforms, scores=scores, weights=weights), info


__all__ = ["TrackInfo", "RegisterInfo", "track_layers", "track", "register"]
