"""Helpers of the perception tests (a module of its own name: several test folders have a conftest)."""

import numpy as np

from eos_pomdp import sim


def observe(spec, width=320, height=240):
    """One simulated observation of ``spec`` (seeded)."""
    with sim.TabletopSim(spec, camera=sim.CameraConfig(width=width, height=height), seed=0) as s:
        return s.observe()


def best_iou(mask: np.ndarray, label: np.ndarray) -> tuple[int, float]:
    """The ground-truth id whose mask overlaps ``mask`` best, and that IoU."""
    ids = [i for i in np.unique(label) if i > 0]
    ious = [(m & mask).sum() / max((m | mask).sum(), 1) for m in (label == i for i in ids)]
    k = int(np.argmax(ious))
    return int(ids[k]), float(ious[k])
