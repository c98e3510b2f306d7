"""The depth observation model fitted by maximum likelihood (``eos-pomdp fit update``): the robust likelihood's noise
scale σ, outlier weight ε and temperature τ (:class:`~eos_pomdp.tracking.LikelihoodConfig`) chosen so that the
update's ranking of hypotheses puts probability on the right one.

Data: pushes recorded by ``eos-pomdp bench predict --record DIR`` (:data:`FIELDS`) on fitting seeds of the seed
protocol. Each has the observed depth after the push, every simulated world's depth,
each world's hypothesis of the pushed region, the hypotheses' objective before the push (``prior``) and after the
rigidity update (``rigidity``), and their closeness to the ground truth: the ground truth is the label, as it is for
a trained network, and never reaches the method.

Model: the update ranks hypothesis h of the region by

    s_h = b_h + c · max_{w holding h} log p(D | w; σ, ε, τ)   (:func:`~eos_pomdp.tracking.depth_log_likelihood`)

with b = ``prior`` for the ``likelihood`` observation and b = ``rigidity`` for ``both`` (c: the belief's
``weight_coef``, as the update weighs it). softmax(s) is its probability that h is right; the fit minimises the mean
log score, −log Σ_{h closest} softmax(s)_h (ties for closest share), a proper scoring rule, over log σ, logit ε and
log τ: the best point of a coarse grid (:data:`GRID`; the score is not convex in σ and ε), refined with optax's Adam
on all pushes at once (deterministic). The loss, the gradient and the per-push likelihoods
are one jit-compiled function of the parameters; ``jax.vmap`` over pushes is the one batch.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.errors import CheckpointError, ConfigError, InputError
from eos_pomdp.eval.fidelity import first_place_credit
from eos_pomdp.tracking.likelihood import FIT_FORMAT_VERSION, LikelihoodConfig, depth_log_likelihood, read_fit

#: What the record of one push holds (``bench predict --record`` writes it: :func:`eos_pomdp.bench.predict.push_row`):
#: the observed depth (h, w) and what each of the W simulated worlds expects to see after the push (W, h, w; the
#: planner's render size, which the likelihood step scores), each world's hypothesis of the pushed region (index
#: into the H simulated hypotheses), the hypotheses' objective before the push (``prior``) and after the default
#: update (``rigidity``: +inf resolved to it, −inf dropped), their closeness to the ground truth (scoring only) and
#: the belief's weight of log-likelihoods in its objective.
FIELDS = ("observed", "predicted", "world_reading", "prior", "rigidity", "closeness", "weight_coef")
#: The base of the ranking per fitted observation (module docstring).
BASES = {"likelihood": "prior", "both": "rigidity"}
#: Objectives beyond this many nats count as decided (rigidity's ±inf: resolved to the hypothesis or dropped).
DECIDED = 1e3


@dataclasses.dataclass(frozen=True)
class Pushes:
    """N recorded pushes, padded to W worlds and H hypotheses: ``observed`` (N, h, w), ``predicted`` (N, W, h, w),
    ``reading`` (N, W) int (−1: padding), ``base`` (N, H) the ranking's base (:data:`BASES`), ``closest`` (N, H)
    bool, ``valid`` (N, H) bool, ``weight_coef`` (N,), and ``episodes``: the episode seed of each push."""

    observed: np.ndarray
    predicted: np.ndarray
    reading: np.ndarray
    base: np.ndarray
    closest: np.ndarray
    valid: np.ndarray
    weight_coef: np.ndarray
    episodes: tuple[int, ...]

    def __len__(self) -> int:
        return len(self.observed)


def _load(path: Path) -> dict:
    try:
        with np.load(path) as z:
            missing = [k for k in FIELDS if k not in z.files]
            if missing:
                raise InputError(f"{path} is not a recorded push (bench predict --record): it lacks {missing}")
            return {k: z[k] for k in FIELDS}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise InputError(f"{path} is not a recorded push (bench predict --record): {e}") from None


def load_pushes(folder: str | Path, observation: str = "likelihood") -> Pushes:
    """Every recorded push (``*.npz``) under ``folder``, padded into one :class:`Pushes` with the base of
    ``observation`` (:data:`BASES`). Raises :class:`InputError` on a missing or empty folder, a file that is not a
    record, or records of different image sizes."""
    if observation not in BASES:
        raise ConfigError(f"observation must be one of {sorted(BASES)}, got {observation!r}")
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder of recorded pushes (bench predict --record DIR)")
    paths = sorted(folder.rglob("*.npz"))
    if not paths:
        raise InputError(f"no recorded pushes (*.npz) under {folder}: run eos-pomdp bench predict --record {folder}")
    records = [_load(p) for p in paths]
    for p, r in zip(paths, records):
        reading = np.asarray(r["world_reading"])
        if reading.shape != (len(r["predicted"]),) or ((reading < 0) | (reading >= len(r["closeness"]))).any():
            raise InputError(f"{p}: each simulated world must name one of the record's {len(r['closeness'])} "
                             f"hypotheses (world_reading {reading.tolist()})")
        if not np.isfinite(r["predicted"]).any():
            raise InputError(f"{p}: no simulated world predicts a finite depth")
    shapes = {r["observed"].shape for r in records}
    if len(shapes) != 1 or any(r["predicted"].shape[1:] != r["observed"].shape for r in records):
        raise InputError(f"the recorded pushes under {folder} have different image sizes {sorted(shapes)}")
    W = max(len(r["predicted"]) for r in records)
    H = max(len(r["closeness"]) for r in records)
    n, (h, w) = len(records), shapes.pop()
    out = {"observed": np.zeros((n, h, w), np.float32), "predicted": np.zeros((n, W, h, w), np.float32),
           "reading": np.full((n, W), -1, np.int32), "base": np.zeros((n, H), np.float32),
           "closest": np.zeros((n, H), bool), "valid": np.zeros((n, H), bool), "weight_coef": np.zeros(n, np.float32)}
    for i, r in enumerate(records):
        k, m = len(r["predicted"]), len(r["closeness"])
        out["observed"][i], out["predicted"][i, :k], out["reading"][i, :k] = r["observed"], r["predicted"], \
            r["world_reading"]
        base = np.nan_to_num(r[BASES[observation]], nan=-DECIDED, posinf=DECIDED, neginf=-DECIDED)
        out["base"][i, :m] = np.clip(base, -DECIDED, DECIDED)
        out["closest"][i, :m] = r["closeness"] >= r["closeness"].max() - 1e-9
        out["valid"][i, :m] = True
        out["weight_coef"][i] = r["weight_coef"]
    episodes = tuple(int(m.group(1)) if (m := re.search(r"episode(\d+)_", p.name)) else -1 for p in paths)
    return Pushes(**out, episodes=episodes)


def _params(config: LikelihoodConfig) -> dict:
    eps = config.outlier_prob
    return {"log_sigma": jnp.log(config.sigma), "logit_outlier": jnp.log(eps / (1 - eps)),
            "log_temperature": jnp.log(config.temperature)}


def _config(params: dict, max_range: float) -> LikelihoodConfig:
    return LikelihoodConfig(sigma=float(jnp.exp(params["log_sigma"])),
                            outlier_prob=float(jax.nn.sigmoid(params["logit_outlier"])),
                            max_range=max_range, temperature=float(jnp.exp(params["log_temperature"])))


def _scores(params: dict, batch: dict, max_range: float) -> jax.Array:
    """(N, H) the ranking s of every push's hypotheses (−inf for padding)."""
    def one(observed, predicted, reading, base, valid, coef):
        ll = depth_log_likelihood(observed, predicted, sigma=jnp.exp(params["log_sigma"]),
                                  outlier_prob=jax.nn.sigmoid(params["logit_outlier"]), max_range=max_range,
                                  temperature=jnp.exp(params["log_temperature"]))
        hit = reading[:, None] == jnp.arange(base.shape[0])[None]  # (W, H)
        best = jnp.max(jnp.where(hit, ll[:, None], -jnp.inf), axis=0)
        return jnp.where(valid & jnp.isfinite(best), base + coef * best, -jnp.inf)

    return jax.vmap(one)(batch["observed"], batch["predicted"], batch["reading"], batch["base"], batch["valid"],
                         batch["weight_coef"])


def _log_score(params: dict, batch: dict, max_range: float) -> jax.Array:
    """The mean of −log Σ_{h closest} softmax(s)_h over the pushes."""
    logp = jax.nn.log_softmax(_scores(params, batch, max_range), axis=-1)
    right = jax.nn.logsumexp(jnp.where(batch["closest"], logp, -jnp.inf), axis=-1)
    return -jnp.mean(right)


_SCORES = jax.jit(_scores, static_argnums=2)
_LOG_SCORE = jax.jit(_log_score, static_argnums=2)


def _batch(pushes: Pushes) -> dict:
    return {k: jnp.asarray(getattr(pushes, k)) for k in ("observed", "predicted", "reading", "base", "closest",
                                                          "valid", "weight_coef")}


def evaluate(pushes: Pushes, config: LikelihoodConfig) -> dict:
    """How ``config`` ranks ``pushes``: ``log_score`` (mean nats, lower is better) and ``identification`` (the mean
    credit of the first place, :func:`~eos_pomdp.eval.fidelity.first_place_credit`), with ``chance``."""
    batch, params = _batch(pushes), _params(config)
    scores = np.asarray(_SCORES(params, batch, config.max_range), np.float64)
    credit, chance = [], []
    for s, c, v in zip(scores, pushes.closest, pushes.valid):
        credit.append(first_place_credit(c[v].astype(float), s[v]))
        chance.append(first_place_credit(c[v].astype(float), np.zeros(int(v.sum()))))
    return {"log_score": float(_LOG_SCORE(params, batch, config.max_range)), "identification": float(np.mean(credit)),
            "chance": float(np.mean(chance)), "pushes": len(pushes)}


#: The grid a fit starts from (the log score is not convex in σ and ε): σ (m), ε and τ.
GRID = {"sigma": (0.002, 0.005, 0.01, 0.02, 0.05, 0.1), "outlier_prob": (0.01, 0.05, 0.1, 0.3, 0.6),
        "temperature": (0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0)}


def fit_likelihood(pushes: Pushes, start: LikelihoodConfig = LikelihoodConfig(), *, steps: int = 300,
                   lr: float = 0.05) -> LikelihoodConfig:
    """The :class:`LikelihoodConfig` (``start``'s ``max_range``) that minimises the log score on ``pushes``: the best
    of ``start`` and the points of :data:`GRID`, refined by ``steps`` full-batch Adam steps at rate ``lr``."""
    import optax

    if steps < 1 or not lr > 0:
        raise ConfigError(f"fit_likelihood needs steps >= 1 and lr > 0, got {steps}, {lr}")
    batch = _batch(pushes)
    points = [start] + [LikelihoodConfig(sigma=s, outlier_prob=e, max_range=start.max_range, temperature=t)
                        for s, e, t in itertools.product(*GRID.values())]
    losses = [float(_LOG_SCORE(_params(c), batch, start.max_range)) for c in points]
    params = _params(points[int(np.nanargmin(losses))])
    optimizer = optax.adam(lr)
    loss_grad = jax.jit(jax.value_and_grad(_log_score), static_argnums=2)
    state = optimizer.init(params)
    best = (float("inf"), params)
    for _ in range(steps):
        value, grads = loss_grad(params, batch, start.max_range)
        if float(value) < best[0]:
            best = (float(value), params)
        updates, state = optimizer.update(grads, state)
        params = optax.apply_updates(params, updates)
    return _config(best[1], start.max_range)


def fit_update(episodes: str | Path, observation: str = "likelihood", *, steps: int = 300, lr: float = 0.05,
               start: LikelihoodConfig = LikelihoodConfig(), check: str | Path | None = None) -> dict:
    """Fit the observation model on the pushes recorded under ``episodes``: the content of the file
    ``eos-pomdp fit update`` writes, with the episode seeds used and the log score and identification
    (:func:`evaluate`) before and after; ``check``: pushes recorded on other (development) seeds, evaluated the same
    way under ``held_out``."""
    pushes = load_pushes(episodes, observation)
    fitted = fit_likelihood(pushes, start, steps=steps, lr=lr)
    held_out = {}
    if check is not None:
        dev = load_pushes(check, observation)
        held_out = {"held_out": {"episode_seeds": sorted(set(dev.episodes)), "before": evaluate(dev, start),
                                 "after": evaluate(dev, fitted)}}
    return {"version": FIT_FORMAT_VERSION, "observation": observation, "likelihood": dataclasses.asdict(fitted),
            "fitted_on": {"pushes": len(pushes), "episode_seeds": sorted(set(pushes.episodes))},
            "optimiser": {"name": "adam", "steps": steps, "lr": lr},
            "before": evaluate(pushes, start), "after": evaluate(pushes, fitted)} | held_out


def load_fit(path: str | Path) -> LikelihoodConfig:
    """The fitted :class:`LikelihoodConfig` of a file :func:`fit_update` wrote
    (:func:`~eos_pomdp.tracking.likelihood.read_fit`). Raises :class:`CheckpointError` naming the path when it is
    missing, not JSON, of another version or without valid parameters."""
    values = read_fit(path)
    try:
        return LikelihoodConfig(**values)
    except ConfigError as e:
        raise CheckpointError(f"{path} is not a fitted observation model (eos-pomdp fit update): {e}") from None


__all__ = ["BASES", "GRID", "Pushes", "evaluate", "fit_likelihood", "fit_update", "load_fit", "load_pushes"]
