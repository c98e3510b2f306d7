"""Scenes, beliefs and contexts for the tests of the update after a push (a module of its own name, not imported
from a conftest)."""

from __future__ import annotations

import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.camera import Intrinsics
from eos_pomdp.loop import EOS, update_context
from eos_pomdp.perception.hypotheses import Hypothesis, Region, SegmentationHypotheses
from eos_pomdp.posterior import UpdateConfig, UpdateContext, foreground_pixels
from sim_pushes import CAMERA, pushed  # noqa: F401  (the update tests take them from here)

#: The rigidity update without its last step, ``rebase``, which rebuilds the belief on the look at t: the steps
#: before it keep every object's index, which these tests follow.
TRACKED = UpdateConfig.for_observation("rigidity", rebase=None)


def run_update(case, config=TRACKED):
    """(loop, belief before, final context, infos) of the loop updating after the case's push."""
    before, after, push, _ = case
    eos = EOS(update=config, seed=0)
    eos.observe(before.rgb, before.depth, before.K)
    prior = eos.belief
    ctx, info = eos.update(push, after.rgb, after.depth)
    return eos, prior, ctx, info


def start(case, belief):
    """The update's first context on ``belief`` (read from the case's first frame), before any step."""
    before, after, _, _ = case
    return UpdateContext(belief, belief, before.rgb, before.depth, after.rgb, after.depth, before.K)


def still_context(belief, depth=None, rgb=None, **fields):
    """A context on a 12×16 ``belief`` whose frames at t−1 and t are the same (``depth`` default zeros, ``rgb``
    black); its foreground is that of ``depth`` unless given."""
    depth = np.zeros((12, 16), np.float32) if depth is None else depth
    rgb = np.zeros((12, 16, 3), np.uint8) if rgb is None else rgb
    fields.setdefault("foreground", foreground_pixels(belief, depth, belief.camera(),
                                                      TRACKED.perceive.foreground_height))
    return UpdateContext(belief, belief, rgb, depth, rgb, depth, belief.camera(), **fields)


def confident_pair(config=B.BeliefConfig(max_objects=4, max_regions=1, max_hypotheses=2, max_parts=2,
                                         points_per_object=8)):
    """A belief of two confident objects, A (48 px) and its neighbour B (18 px), and a context maker: the update's
    context on it with ``fresh`` masks from UncOS at t."""
    masks = np.zeros((2, 12, 16), bool)
    masks[0, 2:8, 2:10] = masks[1, 2:8, 10:13] = True
    rng = np.random.default_rng(0)
    b = B.make_belief(config, points=[rng.normal(size=(10, 3)) * 0.01 for _ in range(2)], masks=masks,
                      confident=[True, True], hypotheses=[], weights=[], intrinsics=Intrinsics(20, 20, 8, 6, 16, 12))

    def context(fresh, belief=b):
        return still_context(belief, fresh=SegmentationHypotheses(np.stack(fresh), (), (12, 16)))

    return b, masks, context


def moved(b, scores, shifts):
    """A context on ``b`` where object i moved by ``shifts[i]`` (m, along x) with step score ``scores[i]``."""
    O = b.capacity.objects
    T = np.tile(np.eye(4), (O, 1, 1))
    T[: len(shifts), 0, 3] = shifts
    weights = np.zeros(O)
    weights[: len(shifts)] = np.abs(shifts)
    sc = np.zeros(O)
    sc[: len(scores)] = scores
    return still_context(b, transforms=T, scores=sc, weights=weights)


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def halves(box):
    """A mask cut at its median column: (left, right)."""
    left = box & (np.arange(box.shape[1]) < np.median(np.nonzero(box)[1]))[None, :]
    return left, box & ~left


def confident(*pieces):
    """A segmentation of confident objects ``pieces`` (masks)."""
    return SegmentationHypotheses(np.stack(pieces), (), pieces[0].shape)


def updated(case, seg, update_chain, config=B.BeliefConfig()):
    """The case's first frame read as ``seg`` (built by hand from its labels: a test of the update, not of
    perception), updated by ``update_chain`` after the case's push: the chain's (final context, infos)."""
    before, after, push, _ = case
    belief = B.from_segmentation(seg, before.rgb, before.depth, before.K, config)
    return update_context(belief, push, after.rgb, after.depth, update_chain)


def two_readings(case, first, second, config=B.BeliefConfig()):
    """Update a belief of one region read as one object or as two (``first``, ``second``), 0.5 each, after the
    case's push: (final context, infos)."""
    seg = SegmentationHypotheses(np.zeros((0,) + first.shape, bool), [Region(first | second, (
        Hypothesis((first | second)[None], 0.5), Hypothesis(np.stack([first, second]), 0.5)))], first.shape)
    return updated(case, seg, EOS(update=TRACKED, seed=0).chain, config)


def belief_arrays(b):
    return {f.name: np.asarray(getattr(b, f.name)) for f in b.__dataclass_fields__.values() if f.name != "config"}
