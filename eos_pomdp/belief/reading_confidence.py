"""How sure the belief may be of each uncertain region's most likely reading: its weight, recalibrated.

A region's posterior weights are the bootstrap weights of UncOS's readings times what the pushes showed; they are
not probabilities of being right as they stand (``bench embodied`` measures them: the ``ece`` of the region
posteriors). The probability that a region's most likely reading (highest weight) is the one closest to the truth is
modelled as a logistic function of the logit of that weight, p' = σ(a·logit(p) + b) (Platt scaling), with (a, b)
fitted by a proper scoring rule, the Brier score (or the log score), on the (p, hit) pairs of ``bench embodied`` runs
on fitting seeds (``eos-pomdp fit calibration``). A segmenter's weights are sure in their own way, so each
segmenter with a shipped fit has its own (:data:`FITTED_BY_SEGMENTER`; :func:`shipped` reads them). The map is
monotone: it changes no answer, only how sure the answer says it is.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from eos_pomdp.belief.state import FactoredBelief
from eos_pomdp.errors import CheckpointError, InputError
from eos_pomdp.io import read_fitted

#: The shipped fit for the network's readings (``eos-pomdp fit calibration``, fitting seeds; the file names them).
FITTED = Path(__file__).with_name("reading_calibration.json")
#: The shipped fits by the segmenter whose readings the belief holds (UncOS's ``segmenter``), each fitted on runs of
#: ``bench embodied`` with that segmenter and its own top-down detector.
FITTED_BY_SEGMENTER = {"net": FITTED, "embedded": FITTED.with_name("reading_calibration_embedded.json")}
#: The format of a fit file.
CALIBRATION_FORMAT_VERSION = 1
#: Weights are clipped to [EPS, 1 − EPS] before the logit.
EPS = 1e-6
#: The fit's smallest slope: the map stays increasing, so that it changes no ranking.
MIN_SLOPE = 1e-3


@dataclasses.dataclass(frozen=True)
class ReadingCalibration:
    """p' = σ(``slope``·logit(p) + ``offset``); the identity is (1, 0)."""

    slope: float = 1.0
    offset: float = 0.0

    def __call__(self, p):
        """The recalibrated probabilities of weights ``p`` (any shape, in [0, 1]); traceable."""
        q = jnp.clip(jnp.asarray(p, jnp.float32), EPS, 1.0 - EPS)
        return jax.nn.sigmoid(self.slope * (jnp.log(q) - jnp.log1p(-q)) + self.offset)

    @classmethod
    def read(cls, path: str | Path = FITTED) -> "ReadingCalibration":
        """The map a file of ``eos-pomdp fit calibration`` holds. Raises :class:`CheckpointError` naming the path
        when it is missing, not JSON, of another version (:func:`~eos_pomdp.io.read_fitted`) or without a finite
        slope > 0 and a finite offset."""
        slope, offset = read_fitted(path, CALIBRATION_FORMAT_VERSION, "calibration", "eos-pomdp fit calibration",
                                    lambda c: (float(c["calibration"]["slope"]), float(c["calibration"]["offset"])))
        if not (math.isfinite(slope) and math.isfinite(offset)) or slope <= 0:
            raise CheckpointError(f"{path}: the calibration needs a finite slope > 0 and a finite offset, got "
                                  f"{slope}, {offset}")
        return cls(slope, offset)


#: The proper scoring rules a calibration is fitted by: the mean of each over the (p, hit) pairs.
SCORES = ("brier", "log")


def fit_reading_calibration(p, hit, score: str = "brier") -> tuple[ReadingCalibration, dict]:
    """(slope, offset) minimising the mean ``score`` of N (p, hit) pairs (weights of regions' top readings, whether
    each was the closest): the Brier score (p' − hit)² or the log score −[hit·log p' + (1 − hit)·log(1 − p')], by
    L-BFGS-B from the identity with the slope kept at ``MIN_SLOPE`` or more, so that the map stays increasing (SciPy;
    deterministic). Returns the map and ``{"pairs", "score", "before", "after"}`` (the mean score of the identity and
    of the fit)."""
    from scipy.optimize import minimize

    from eos_pomdp.eval.calibration import check_pairs

    if score not in SCORES:
        raise InputError(f"a calibration is fitted by one of the scores {', '.join(SCORES)}, not {score!r}")
    p, hit = check_pairs(p, hit)
    q = np.clip(p, EPS, 1 - EPS)
    logit = np.log(q) - np.log1p(-q)

    def mean_score(x):
        z = x[0] * logit + x[1]
        if score == "brier":
            return float(np.mean((1.0 / (1.0 + np.exp(-z)) - hit) ** 2))
        # −log σ(z) = log(1 + e^−z), −log(1 − σ(z)) = log(1 + e^z)
        return float(np.mean(hit * np.logaddexp(0, -z) + (1 - hit) * np.logaddexp(0, z)))

    best = minimize(mean_score, np.array([1.0, 0.0]), method="L-BFGS-B", bounds=[(MIN_SLOPE, None), (None, None)])
    calibration = ReadingCalibration(float(best.x[0]), float(best.x[1]))
    return calibration, {"pairs": int(p.size), "score": score, "before": mean_score([1.0, 0.0]),
                         "after": mean_score(best.x)}


def top_reading_weight(belief: FactoredBelief) -> jax.Array:
    """[R] float32: the normalised weight of each region's highest-weight reading; NaN for a region that is not
    uncertain (invalid, or a single valid reading). Traceable."""
    valid = belief.hyp_valid & belief.region_valid[:, None]
    w = jax.nn.softmax(jnp.where(valid, belief.log_weight, -jnp.inf), axis=-1)  # NaN rows: no valid reading
    return jnp.where(valid.sum(-1) >= 2, jnp.where(valid, w, 0.0).max(axis=-1), jnp.nan)


def reading_confidence(belief: FactoredBelief, calibration: ReadingCalibration | None = None) -> jax.Array:
    """[R] float32: the probability that each uncertain region's highest-weight reading is the one closest to the
    truth, its weight through ``calibration`` (default: the network's shipped fit, :func:`shipped`; a belief built
    on another segmenter's readings takes that segmenter's, ``shipped(name)``, as :meth:`eos_pomdp.EOS.confidence`
    does); NaN for a region that is not uncertain. Traceable (``jax.vmap`` over stacked beliefs)."""
    return (calibration or shipped())(top_reading_weight(belief))


@functools.cache
def shipped(segmenter: str = "net") -> ReadingCalibration:
    """The shipped fit for beliefs built on ``segmenter``'s readings (a key of :data:`FITTED_BY_SEGMENTER`), read on
    first use. Raises :class:`InputError` for a segmenter with no shipped fit: fit one on its runs (``eos-pomdp fit
    calibration``) and pass ``ReadingCalibration.read(FILE)``."""
    if segmenter not in FITTED_BY_SEGMENTER:
        raise InputError(f"no reading calibration is shipped for the segmenter {segmenter!r} (only for "
                         f"{', '.join(FITTED_BY_SEGMENTER)}); fit one on bench embodied runs with it (eos-pomdp fit "
                         f"calibration --runs ...) and pass ReadingCalibration.read(FILE)")
    return ReadingCalibration.read(FITTED_BY_SEGMENTER[segmenter])

__all__ = ["FITTED", "FITTED_BY_SEGMENTER", "CALIBRATION_FORMAT_VERSION", "SCORES", "ReadingCalibration",
           "fit_reading_calibration", "shipped", "top_reading_weight", "reading_confidence"]
