"""Lookahead: a push valued by what the planner would learn from it, and from the best push after it.

Sparse sampling over the belief's likely worlds: the search of POMCP (Silver & Veness 2010; pomdp_py's ``POMCP``),
cut to a fixed tree two pushes deep whose every branch is computed at once, so that its simulation budget is fixed
and known before it runs. For a first candidate push a:

1. **Imagined observations.** In each simulated world w (prior probability p(w): the worlds' joint hypothesis
   weights, renormalised over the simulated ones), a's predicted depth is what the camera would see if w were true.
2. **Imagined update.** The hypotheses are reweighted by that observation as the update's ``likelihood`` step
   would: every world's expected observation (its render where the push changes it by more than ``change`` against
   the same world with the stick lowered at the push's start and left still, the previous observation elsewhere)
   is scored under the robust depth likelihood
   (:func:`~eos_pomdp.tracking.likelihood.depth_log_likelihood`, the update's model with a fixed spread for the
   simulation's error, :data:`IMAGINED`), the worlds'
   log-likelihoods become a per-hypothesis table by the update's rule
   (:func:`~eos_pomdp.models.rollout.hypothesis_table`: the best world holding each hypothesis), and
   :func:`~eos_pomdp.belief.ops.reweight` applies it. Compiled once, vmapped over pushes × worlds.
3. **Follow-ups** (horizon 2). M follow-up pushes b — the M candidates of largest one-step value, each moved by
   the mean displacement of its object after a — are simulated in every world from that world's state after a; a
   world in which a moved nothing reuses the first step's table. Under each imagined posterior the best
   follow-up's value counts:

       V(a) = r(a) + γ · Σ_w p(w) · max(0, max_b Q(b | posterior after a in w))

with one reward for r and Q: ``"info_gain"``, the expected reduction of the entropy of the hypotheses' answers
(:func:`~eos_pomdp.planner.task.answer_entropy`: the pushed region's hypotheses, or with a task only the target's
answer), in nats, plus the expected depth discrepancy at 1 nat per metre (:data:`TIE_BREAK`); or ``"discrepancy"``,
the paper's expected depth discrepancy in metres (the first push's over the
worlds alike, as the greedy planner scores it; a follow-up's weighted by the imagined posterior, so that what a
already told apart counts no more). γ (``discount``) < 1 keeps a push that tells now ahead of one that only sets up
the next: a pair of pushes resolves a region whichever goes first, and the robot may stop after one.

Budget: 2·W·K first-step rollouts (the K candidates and their still sticks) and at most W·K·M follow-ups, for W
worlds, K candidates and M = ``follow_ups``; rows that differ only out of a push's reach share one rollout.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief.ops import reweight
from eos_pomdp.belief.state import FactoredBelief
from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError
from eos_pomdp.models.rollout import Rollout, WorldModel, hypothesis_table
from eos_pomdp.models.simulate import PushBatch, WorldState
from eos_pomdp.planner.candidates import Candidates
from eos_pomdp.planner.task import answer_entropy
from eos_pomdp.tracking.likelihood import LikelihoodConfig, depth_log_likelihood, downsample_depth

OBJECTIVES = ("discrepancy", "info_gain")

#: The imagined updates' depth model: a 3 cm spread, 10 % outliers and temperature 0.1 (set by hand, not the update's
#: fitted model, whose temperature makes one observation worth a nat or two). An imagined observation is
#: a render without noise, and what a push really does differs from every world's render by the simulation's error
#: (unknown friction and mass: centimetres, not the sensor's millimetres). With 1 cm, every push that moves an edge
#: by a few pixels settles a region in imagination, and the information gain no longer ranks the candidates: on two
#: flush boxes (``bench.planner.flush_boxes_belief``, 80×60 render) a push along both boxes and one shearing them
#: apart gain 0.62 and 0.69 nats with 1 cm, 0.34 and 0.68 with 3 cm (log 2 = 0.69 settles the region). The
#: temperature is per pixel of the render: at 160×120 the same pushes gain 0.68 and 0.69.
IMAGINED = LikelihoodConfig(sigma=0.03, outlier_prob=0.1, temperature=0.1)

#: Nats of the ``"info_gain"`` reward per metre of expected depth discrepancy. The discrepancy (a millimetre or so)
#: only breaks ties: many candidates settle the region in imagination alike (a region of four readings, all gaining
#: log 4), and among them the one whose worlds differ most is the surest.
TIE_BREAK = 1.0


@dataclasses.dataclass(frozen=True)
class LookaheadConfig:
    """``follow_ups``: M, follow-up pushes simulated after each first push (horizon 2); ``discount``: γ in (0, 1],
    the weight of the follow-up's value; ``likelihood``: the depth observation model of the imagined updates
    (:data:`IMAGINED`); ``change`` (m): a world predicts a change at a pixel where a push moves its rendered depth
    this much (the update's ``likelihood.change``); ``pool``: how the observed depth is pooled to the render size,
    the previous observation of the first imagined update ("median" or "min", the update's)."""

    follow_ups: int = 4
    discount: float = 0.5
    likelihood: LikelihoodConfig = IMAGINED
    change: float = 0.01
    pool: str = "median"

    def __post_init__(self):
        if self.follow_ups < 1:
            raise ConfigError(f"LookaheadConfig.follow_ups must be >= 1, got {self.follow_ups}")
        if not 0 < self.discount <= 1:
            raise ConfigError(f"LookaheadConfig.discount must lie in (0, 1], got {self.discount}")
        if not self.change > 0:
            raise ConfigError(f"LookaheadConfig.change must be > 0 m, got {self.change}")
        if self.pool not in ("median", "min"):
            raise ConfigError(f"LookaheadConfig.pool must be 'median' or 'min', got {self.pool!r}")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Hypotheses:
    """The belief side of an imagined update, for W simulated worlds (R regions, Hmax hypotheses).

    ``belief``: a :class:`~eos_pomdp.belief.FactoredBelief` without its image fields (its hypothesis weights are
    what an imagined observation reweights); ``choice`` [W,R] int32: each world's hypothesis per region (-1:
    invalid region); ``world_valid`` [W] bool; ``answers`` [R,Hmax] int32
    (:func:`~eos_pomdp.planner.task.hypothesis_answers`: what the uncertainty is measured on)."""

    belief: FactoredBelief
    choice: jax.Array
    world_valid: jax.Array
    answers: jax.Array


@dataclasses.dataclass(frozen=True)
class LookaheadInfo:
    """What the imagination found, for K candidates, W worlds and M follow-ups.

    ``gain`` (K,) float: the expected entropy reduction (nats) of the answers from each candidate alone;
    ``one_step`` (K,) float: each candidate's one-step value, the objective's reward; ``follow_value`` (K,) float:
    Σ_w p(w)·max(0, max_b Q), the follow-ups' expected value (the objective's unit; 0
    at horizon 1); ``follow_ups`` (M,) int: the candidates tried as follow-ups; ``best`` (K, W) int: per first push
    and imagined world, the best follow-up (a candidate index; -1: none); ``simulated_rows``: follow-up rollouts
    run; ``reused_rows``: follow-ups read from the first step's table."""

    gain: np.ndarray
    one_step: np.ndarray
    follow_value: np.ndarray
    follow_ups: np.ndarray
    best: np.ndarray
    simulated_rows: int = 0
    reused_rows: int = 0


# -- traceable core --------------------------------------------------------------------------------------------
def _world_probabilities(log_weight: jax.Array, choice: jax.Array, world_valid: jax.Array) -> jax.Array:
    """[W] the valid worlds' probabilities under hypothesis weights ``log_weight`` [R,Hmax], renormalised."""
    R = choice.shape[1]
    picked = jnp.where(choice >= 0, log_weight[jnp.arange(R)[None], jnp.clip(choice, 0)], 0.0)
    return jax.nn.softmax(jnp.where(world_valid, picked.sum(-1), -jnp.inf))


def _expected(after: jax.Array, before: jax.Array, previous: jax.Array, change) -> jax.Array:
    """[W,h,w] each world's expected observation after a push: its render ``after`` where the push moves it more
    than ``change`` against ``before``, the previous observation ``previous`` [h,w] elsewhere."""
    return jnp.where(jnp.abs(after - before) > change, after, previous[None])


def _posteriors(hyp: Hypotheses, log_weight: jax.Array, expected: jax.Array, lik: dict) -> jax.Array:
    """[W,R,Hmax]: the hypotheses' log weights (from ``log_weight``) after observing each world's ``expected``
    [W,h,w] observation, every world's expectation scored under the depth likelihood."""
    belief = hyp.belief.replace(log_weight=log_weight)
    Hm = log_weight.shape[-1]

    def one(observed):
        ll = depth_log_likelihood(observed, expected, **lik)
        return reweight(belief, hypothesis_table(hyp.choice, hyp.world_valid, ll, Hm))[0].log_weight

    return jax.vmap(one)(expected)


def _first_step(hyp: Hypotheses, depth, settled, previous, change, lik):
    """Imagine every candidate's outcome. ``depth`` [K,W,h,w] after each candidate, ``settled`` [K,W,h,w] with its
    stick left still, ``previous`` [h,w] the observation now. Returns (expected [K,W,h,w], posterior log weights
    [K,W,R,Hmax], prior world probabilities [W], one-step gain [K] nats)."""
    answers = hyp.answers
    expected = jax.vmap(lambda d, s: _expected(d, s, previous, change))(depth, settled)
    post = jax.vmap(lambda e: _posteriors(hyp, hyp.belief.log_weight, e, lik))(expected)
    p0 = _world_probabilities(hyp.belief.log_weight, hyp.choice, hyp.world_valid)
    left = jax.vmap(jax.vmap(lambda lw: answer_entropy(lw, answers)))(post)  # [K,W]
    gain = answer_entropy(hyp.belief.log_weight, answers) - jnp.sum(jnp.where(p0 > 0, p0 * left, 0.0), axis=-1)
    return expected, post, p0, gain


def _follow_step(hyp: Hypotheses, follow, depth, expected, post, change, lik):
    """Q of every follow-up under every imagined posterior: ``follow`` [K,M,W,h,w] depth after each follow-up in
    each world, ``depth`` [K,W,h,w] after the first push (the follow-ups' "before"), ``expected`` and ``post`` from
    :func:`_first_step`. Returns (info gain [K,W,M] nats, discrepancy [K,W,M] m); one first push at a time
    (``lax.map``), so that memory stays W²·h·w per follow-up."""
    answers = hyp.answers

    def first_push(args):
        f, d, e, lw = args

        def branch(previous, lw1):  # the world imagined true after the first push
            p1 = _world_probabilities(lw1, hyp.choice, hyp.world_valid)
            left = answer_entropy(lw1, answers)

            def follow_up(fb):
                post2 = _posteriors(hyp, lw1, _expected(fb, d, previous, change), lik)
                after = jax.vmap(lambda x: answer_entropy(x, answers))(post2)
                gain = left - jnp.sum(jnp.where(p1 > 0, p1 * after, 0.0))
                mean = jnp.tensordot(p1, fb, axes=1)
                disc = jnp.sum(p1 * jnp.mean(jnp.abs(fb - mean[None]), axis=(-2, -1)))
                return gain, disc

            return jax.vmap(follow_up)(f)

        return jax.vmap(branch)(e, lw)

    return jax.lax.map(first_push, (follow, depth, expected, post))


#: The imagination compiled: shapes are padded to the planner's configuration (worlds, candidates, follow-ups), so
#: one compilation serves every plan of a belief bucket.
_first_step_jit = jax.jit(_first_step)
_follow_step_jit = jax.jit(_follow_step)


# -- host side -------------------------------------------------------------------------------------------------
def _pad(a: np.ndarray, size: int, axis: int = 0, value=0) -> np.ndarray:
    a = np.asarray(a)
    widths = [(0, 0)] * a.ndim
    widths[axis] = (0, size - a.shape[axis])
    return np.pad(a, widths, constant_values=value)


def previous_observation(depth: np.ndarray | None, K: Intrinsics, settled: np.ndarray,
                         config: LookaheadConfig) -> np.ndarray:
    """[h,w] the observation now at the render size of ``settled`` [W,h,w] (the worlds with a still stick): the
    observed ``depth`` (full resolution, ``K``'s) pooled as the update pools it, or without one the most probable
    world's render."""
    if depth is None:
        return np.asarray(settled[0], np.float32)
    return downsample_depth(np.asarray(depth, np.float32), K, settled.shape[1:], mode=config.pool)[0]


def _follow_up_pushes(cand: Candidates, out: Rollout, model: WorldModel, follow: np.ndarray, p0: np.ndarray
                      ) -> np.ndarray:
    """(K, M, 3) the table-frame shift of follow-up ``follow[m]`` after first push a: the mean displacement (xy) of
    its object after a over the worlds that hold it, weighted by their prior probabilities."""
    W, K2 = out.depth.shape[:2]
    pos = model.positions(out.state).reshape(W, K2, -1, 3)
    moved = pos[:, : K2 // 2] - pos[:, K2 // 2:]  # (W, K, n, 3): against each push's still stick
    holds = model.worlds[:, cand.object[follow]] * p0[:W, None]  # (W, M)
    total = np.maximum(holds.sum(axis=0), 1e-12)[None, :, None]
    shift = np.einsum("wm,wkmd->kmd", holds, moved[:, :, cand.object[follow]]) / total
    shift[..., 2] = 0.0
    return shift


def _simulate_follow_ups(model: WorldModel, cand: Candidates, out: Rollout, follow: np.ndarray, shift: np.ndarray,
                         min_motion: float) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Depth (K, M, W, h, w) and unstable (K, M, W) of every follow-up after every first push in every world; a
    world in which the first push moved nothing by more than ``min_motion`` (and the follow-up is not moved) reuses
    the first step's row. Also returns the rollouts run and the rows reused."""
    W, K2, h, w = out.depth.shape
    K = K2 // 2
    still = out.motion[:, :K].max(axis=-1) <= min_motion  # (W, K)
    unmoved = np.linalg.norm(shift, axis=-1) <= min_motion  # (K, M)
    reuse = still.T[:, None, :] & unmoved[:, :, None]  # (K, M, W)
    depth = np.where(reuse[..., None, None], out.depth[:, follow].transpose(1, 0, 2, 3)[None], 0.0)
    unstable = np.where(reuse, out.unstable[:, follow].T[None], False)
    a, m, wi = np.nonzero(~reuse)
    if len(a):
        rows = wi * K2 + a
        s = out.state
        state = WorldState(np.asarray(s.qpos)[rows], np.asarray(s.qvel)[rows], np.asarray(s.active)[rows])
        b = follow[m]
        pushes = PushBatch(cand.start[b] + shift[a, m], cand.direction[b], cand.distance[b], cand.height[b])
        more = model.advance(state, pushes)
        depth[a, m, wi] = more.depth[:, 0]
        unstable[a, m, wi] = more.unstable[:, 0]
    return depth.astype(np.float32), unstable, len(a), int(reuse.sum())


def _reward(gain, discrepancy, objective: str) -> np.ndarray:
    """The objective's reward from the information gain (nats) and the depth discrepancy (m)."""
    discrepancy = np.asarray(discrepancy, np.float64)
    return discrepancy if objective == "discrepancy" else np.asarray(gain, np.float64) + TIE_BREAK * discrepancy


def evaluate(model: WorldModel, out: Rollout, cand: Candidates, hyp: Hypotheses, depth: np.ndarray | None,
             K: Intrinsics, discrepancy: np.ndarray, eligible: np.ndarray, *, objective: str, horizon: int,
             min_motion: float, worlds: int, actions: int, config: LookaheadConfig = LookaheadConfig()
             ) -> tuple[np.ndarray, LookaheadInfo]:
    """The value (K,) of each of the K candidates ``cand`` over ``horizon`` (1 or 2) pushes, and the diagnostics.

    ``out``: the first step's rollout in ``model`` of the candidates then each one's stick left still at its start
    (2K pushes, with its ``state`` for horizon 2); ``hyp``: the W simulated worlds' :class:`Hypotheses`; ``depth``:
    the observed depth
    (full resolution, ``K``'s; ``None``: see :func:`previous_observation`); ``discrepancy`` (K,): the greedy
    planner's objective; ``eligible`` (K,) bool: candidates that may be chosen (feasible, stable), the only ones
    tried as follow-ups; ``objective``: one of :data:`OBJECTIVES`; ``min_motion`` (m): what counts as moving;
    ``worlds``/``actions``: the padded sizes (the planner's configuration), so that shapes do not vary by scene."""
    if objective not in OBJECTIVES:
        raise ConfigError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    W, K2 = out.depth.shape[:2]
    Kc = K2 // 2
    lik = config.likelihood.kwargs()
    previous = previous_observation(depth, K, out.depth[:, Kc], config)
    hyp = dataclasses.replace(hyp, choice=_pad(hyp.choice, worlds, value=-1),
                              world_valid=_pad(hyp.world_valid, worlds, value=False))
    first, settled = (_pad(_pad(d, worlds), actions, axis=1).transpose(1, 0, 2, 3)  # [K,W,h,w]
                      for d in (out.depth[:, :Kc], out.depth[:, Kc:]))
    expected, post, p0, gain = _first_step_jit(hyp, first, settled, previous, config.change, lik)
    p0, gain = np.asarray(p0, np.float64), np.asarray(gain, np.float64)[:Kc]
    one_step = _reward(gain, discrepancy, objective)
    if horizon == 1:
        return one_step, LookaheadInfo(gain, one_step, np.zeros(Kc), np.zeros(0, int), np.full((Kc, W), -1))
    order = np.argsort(-np.where(eligible, one_step, -np.inf), kind="stable")
    follow = order[: min(config.follow_ups, int(eligible.sum()))]
    M = config.follow_ups
    shift = _follow_up_pushes(cand, out, model, follow, p0)
    fdepth, funstable, ran, reused = _simulate_follow_ups(model, cand, out, follow, shift, min_motion)
    padded = _pad(_pad(_pad(fdepth, worlds, axis=2), M, axis=1), actions)  # [K,M,W,h,w]
    q_gain, q_disc = _follow_step_jit(hyp, padded, first, expected, post, config.change, lik)
    q = _reward(q_gain, q_disc, objective)[:Kc, :W, : len(follow)]
    valid = ~funstable.any(axis=2)  # (K, M): stable in every world
    q = np.where(valid[:, None, :], q, -np.inf)
    best_q = np.maximum(q.max(axis=-1, initial=-np.inf), 0.0)  # (K, W): no push after is worth 0
    follow_value = best_q @ p0[:W]
    best = np.full((Kc, W), -1)
    if len(follow):
        best = np.where(np.isfinite(q).any(-1), follow[np.argmax(q, axis=-1)], -1)
    info = LookaheadInfo(gain, one_step, follow_value, follow, best, ran, reused)
    return one_step + config.discount * follow_value, info


__all__ = ["Hypotheses", "IMAGINED", "LookaheadConfig", "LookaheadInfo", "OBJECTIVES", "TIE_BREAK", "evaluate",
           "previous_observation"]
