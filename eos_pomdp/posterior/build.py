"""The update chain from an :class:`~eos_pomdp.posterior.config.UpdateConfig`: the steps in order, each with its
settings bound, a step whose config is ``None`` kept in the chain as switched off.

The steps (paper Sec. "Belief update", plus what DESIGN.md's "Where the method is thin" asks):
``track`` → ``register`` (:mod:`~eos_pomdp.posterior.motion`) → ``split`` → ``join`` → ``wholeness``
(:mod:`~eos_pomdp.posterior.structure`) → ``fuse`` → ``coherence`` → ``likelihood``
(:mod:`~eos_pomdp.posterior.evidence`) → ``perceive`` → ``refresh`` (:mod:`~eos_pomdp.posterior.resegment`) →
``merge`` → ``fresh`` → ``coverage`` → ``forget`` → ``reveal`` → ``rebase`` (:mod:`~eos_pomdp.posterior.rebase`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from eos_pomdp.models.rollout import RolloutConfig
from eos_pomdp.perception.hypotheses import SegmentationHypotheses
from eos_pomdp.posterior import evidence, motion, rebase, resegment, structure
from eos_pomdp.posterior.config import UpdateConfig
from eos_pomdp.posterior.context import UpdateChain, UpdateStep, chain
from eos_pomdp.tracking import FlowTracker, MaskTracker


def _step(name: str, fn: Callable, config, **bound) -> UpdateStep:
    """Step ``name`` running ``fn(ctx, config, **bound)``; switched off when ``config`` is None."""
    return UpdateStep(name, None if config is None else functools.partial(fn, config=config, **bound))


def make_update(config: UpdateConfig = UpdateConfig(), *, segment: Callable[..., SegmentationHypotheses],
                tracker: MaskTracker | None = None, world: RolloutConfig = RolloutConfig()) -> UpdateChain:
    """The update chain of ``config``. ``segment``: UncOS (or any callable ``(rgb, depth, K, seed=) ->
    SegmentationHypotheses``) for the frame at t; ``tracker``: the mask tracker (default
    :class:`~eos_pomdp.tracking.FlowTracker`); ``world``: the world models of the likelihood step (the planner's
    ``rollout``)."""
    tracker = tracker or FlowTracker()
    c = config
    shared = {"register": c.register}
    return chain(
        UpdateStep("track", functools.partial(motion.track, tracker=tracker)),
        _step("register", motion.register, c.register),
        _step("split", structure.split, c.split, tracker=tracker, **shared),
        _step("join", structure.join, c.join, comotion=c.comotion, fuse=c.fuse, seed=c.seed, **shared),
        _step("wholeness", structure.wholeness, c.wholeness),
        _step("fuse", evidence.fuse, c.fuse, seed=c.seed),
        _step("coherence", evidence.coherence, c.coherence, comotion=c.comotion, **shared),
        _step("likelihood", evidence.likelihood, c.likelihood, world=world),
        _step("perceive", resegment.perceive, c.perceive, segment=segment, seed=c.seed),
        _step("refresh", resegment.refresh, c.refresh),
        _step("merge", structure.merge, c.merge),
        _step("fresh", evidence.fresh, c.fresh),
        _step("coverage", evidence.coverage, c.coverage),
        _step("forget", resegment.forget, c.forget),
        _step("reveal", resegment.reveal, c.reveal),
        _step("rebase", rebase.rebase, c.rebase, coherence=c.coherence, comotion=c.comotion, **shared),
    )


__all__ = ["make_update"]
