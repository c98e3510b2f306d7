"""eos_pomdp.perception.learned: learned backends behind the perception interfaces.

- ``SEGMENTERS["sam"]`` — Segment Anything (:mod:`.sam`), ``SEGMENTERS["sam2"]`` — SAM 2 / 2.1 (:mod:`.sam2`);
- ``DETECTORS["grounded"]`` — GroundingDINO boxes prompting SAM / SAM 2 (:mod:`.grounded`).

SAM 2's video predictor as a mask tracker lives with the trackers (:mod:`eos_pomdp.tracking.sam2`).

Importing this package registers the names only: ``torch`` and the model packages are imported when a factory
runs, and a missing one raises :class:`~eos_pomdp.errors.BackendUnavailableError` naming the extra to install
(``pip install 'eos_pomdp[learned]'``). Weights always come from local paths. :mod:`.select` builds the
backends from keyword options or the CLI flags.
"""

from __future__ import annotations

from eos_pomdp.perception.base import DETECTORS, SEGMENTERS
from eos_pomdp.perception.learned.select import (
    LEARNED_SEGMENTERS, add_backend_arguments, make_learned_segmenter, make_perception, perception_from_args,
    tracker_from_args,
)


def _sam(**options):
    from eos_pomdp.perception.learned.sam import make_sam
    return make_sam(**options)


def _sam2(**options):
    from eos_pomdp.perception.learned.sam2 import make_sam2
    return make_sam2(**options)


def _grounded(**options):
    from eos_pomdp.perception.learned.grounded import make_grounded
    return make_grounded(**options)


SEGMENTERS["sam"] = _sam
SEGMENTERS["sam2"] = _sam2
DETECTORS["grounded"] = _grounded

__all__ = ["LEARNED_SEGMENTERS", "add_backend_arguments", "make_learned_segmenter", "make_perception",
           "perception_from_args", "tracker_from_args"]
