"""The Bayesian observation model: how likely an observed depth image is under each world's predicted depth.

Beyond the paper (which scores rigidity only): after a push, each hypothesised world simulates the push and renders
its depth; the observed depth then reweights the worlds by

    log p(D | world) = temperature · Σ_pixels log[(1 − ε) · N(z; ẑ, σ²) + ε / max_range]

a Gaussian around the predicted depth ẑ mixed with a uniform outlier on (0, max_range] (sensor dropouts, unmodelled
friction, the pusher). Pixels are not independent: neighbours share one rendering or physics error, so the plain sum
would count one discrepancy hundreds of times and let a single mis-simulated edge decide; ``temperature`` (< 1)
discounts the sum to about one independent observation per 1/temperature pixels (a "tempered" or "power"
likelihood). Every world is scored on the same pixels (observed valid and ``valid``), so the sums compare.
A world that predicts no surface (ẑ = 0) where one is observed gets the outlier density only.

:func:`depth_log_likelihood` is pure ``jax.numpy``: the caller may ``jax.jit``/``jax.vmap`` it (the parameters are
traced arguments, so changing them does not recompile); :func:`world_log_likelihoods` is the jitted numpy-facing
entry point with a :class:`LikelihoodConfig`.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.io import read_fitted

#: The parameters fitted by maximum likelihood on fitting seeds (``eos-pomdp fit update``, with the seeds and the
#: scores before and after): the defaults of :class:`LikelihoodConfig`.
FITTED = Path(__file__).with_name("likelihood_fit.json")
#: The version of the file ``eos-pomdp fit update`` writes.
FIT_FORMAT_VERSION = 1
_PARAMETERS = ("sigma", "outlier_prob", "max_range", "temperature")


def read_fit(path: str | Path = FITTED) -> dict:
    """The likelihood parameters (``sigma``, ``outlier_prob``, ``max_range``, ``temperature``) of a file
    ``eos-pomdp fit update`` wrote. Raises :class:`CheckpointError` naming the path when it is missing, not JSON,
    of another version or without the parameters (:func:`~eos_pomdp.io.read_fitted`)."""
    return read_fitted(path, FIT_FORMAT_VERSION, "observation model", "eos-pomdp fit update",
                       lambda content: {k: float(content["likelihood"][k]) for k in _PARAMETERS})


_FIT = read_fit()


@dataclasses.dataclass(frozen=True)
class LikelihoodConfig:
    """``sigma`` (m): the Gaussian's spread (sensor noise plus simulation error). ``outlier_prob``: the uniform
    component's weight ε. ``max_range`` (m): the outlier's support. ``temperature``: the pixel-correlation discount
    (1/temperature pixels of the render carry about one independent reading). The defaults are fitted
    (:data:`FITTED`): a spread under a millimetre with a third of outliers counts the pixels a world predicts right,
    and a temperature under 0.001 makes the whole image worth a nat or two, as reliable as it proved."""

    sigma: float = _FIT["sigma"]
    outlier_prob: float = _FIT["outlier_prob"]
    max_range: float = _FIT["max_range"]
    temperature: float = _FIT["temperature"]

    def __post_init__(self):
        if not (self.sigma > 0 and self.max_range > 0 and self.temperature > 0):
            raise ConfigError("LikelihoodConfig.sigma, max_range and temperature must be > 0")
        if not 0 < self.outlier_prob < 1:
            raise ConfigError(f"LikelihoodConfig.outlier_prob must be in (0, 1), got {self.outlier_prob}")

    def kwargs(self) -> dict:
        """The parameters as keyword arguments of :func:`depth_log_likelihood`."""
        return dataclasses.asdict(self)


_DEFAULT = LikelihoodConfig()


def depth_log_likelihood(
    observed: jax.Array, predicted: jax.Array, valid: jax.Array | None = None, *,
    sigma=_DEFAULT.sigma, outlier_prob=_DEFAULT.outlier_prob, max_range=_DEFAULT.max_range,
    temperature=_DEFAULT.temperature,
) -> jax.Array:
    """Tempered log-likelihood (W,) of ``observed`` depth (h×w metres, 0 = missing) under each of W worlds'
    ``predicted`` depth (W×h×w, 0 = no surface). ``valid`` (h×w bool, optional) restricts the scored pixels further
    (e.g. to the table's region). Pure and jittable; vmap over a leading axis of ``observed``/``predicted``."""
    observed = jnp.asarray(observed, jnp.float32)
    predicted = jnp.asarray(predicted, jnp.float32)
    scored = observed > 0
    if valid is not None:
        scored = scored & jnp.asarray(valid, bool)
    log_outlier = jnp.log(outlier_prob) - jnp.log(max_range)
    resid = (observed[None] - predicted) / sigma
    log_gauss = jnp.log1p(-outlier_prob) - 0.5 * resid**2 - jnp.log(sigma) - 0.5 * jnp.log(2 * jnp.pi)
    per_pixel = jnp.where(predicted > 0, jnp.logaddexp(log_gauss, log_outlier), log_outlier)
    return temperature * jnp.sum(jnp.where(scored[None], per_pixel, 0.0), axis=(-2, -1))


_depth_log_likelihood_jit = jax.jit(depth_log_likelihood)


def world_log_likelihoods(
    observed: np.ndarray, predicted: np.ndarray, valid: np.ndarray | None = None, *,
    config: LikelihoodConfig = LikelihoodConfig(),
) -> np.ndarray:
    """:func:`depth_log_likelihood` compiled once per image shape, with ``config``'s parameters; numpy in and out.
    Raises :class:`InputError` when the shapes disagree."""
    observed, predicted = np.asarray(observed), np.asarray(predicted)
    if observed.ndim != 2 or predicted.ndim != 3 or predicted.shape[1:] != observed.shape:
        raise InputError(
            f"observed must be h×w and predicted W×h×w of the same h×w, got {observed.shape}, {predicted.shape}")
    if valid is not None and np.shape(valid) != observed.shape:
        raise InputError(f"valid must be h×w like observed {observed.shape}, got {np.shape(valid)}")
    out = _depth_log_likelihood_jit(observed, predicted, valid, **config.kwargs())
    return np.asarray(out, np.float64)


def downsample_depth(depth: np.ndarray, K: Intrinsics, shape: tuple[int, int], *, mode: str = "min"
                     ) -> tuple[np.ndarray, Intrinsics]:
    """Pool a depth image (H×W metres, 0 = missing) to ``shape`` = (h, w), e.g. the planner's 80×60 render as
    (60, 80); H/h and W/w must be whole numbers. Each output pixel is the ``"min"`` (nearest surface) or
    ``"median"`` of its block's valid pixels; a block with none stays missing (0).

    Also returns the intrinsics of the pooled image in the OpenCV pixel-centre convention: a block's centre is
    pixel ((u' + 0.5)·f − 0.5) at full resolution, so ``cx' = (cx + 0.5)/f − 0.5`` (``Intrinsics.scaled`` gives
    ``cx/f``, half a full-resolution pixel less a half pooled pixel off).
    """
    depth = np.asarray(depth, np.float32)
    h, w = shape
    H, W = depth.shape
    if h < 1 or w < 1 or H % h or W % w:
        raise InputError(f"depth {W}x{H} does not pool to {w}x{h} by whole factors")
    if (K.height, K.width) != (H, W):
        raise InputError(f"intrinsics are for {K.width}x{K.height} but the depth is {W}x{H}")
    fy, fx = H // h, W // w
    blocks = np.where(depth > 0, depth, np.nan).reshape(h, fy, w, fx).transpose(0, 2, 1, 3).reshape(h, w, fy * fx)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-missing blocks: NaN, turned into 0 below
        if mode == "min":
            pooled = np.nanmin(blocks, axis=-1)
        elif mode == "median":
            pooled = np.nanmedian(blocks, axis=-1)
        else:
            raise ConfigError(f"downsample mode must be 'min' or 'median', got {mode!r}")
    small = Intrinsics(K.fx / fx, K.fy / fy, (K.cx + 0.5) / fx - 0.5, (K.cy + 0.5) / fy - 0.5, w, h)
    return np.nan_to_num(pooled, nan=0.0).astype(np.float32), small
