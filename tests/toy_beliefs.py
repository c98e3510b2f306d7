"""A hand-built belief and hand-placed candidate pushes for tests of several packages (a module of its own name, not
imported from a conftest)."""

import numpy as np

from eos_pomdp import belief as B
from eos_pomdp.camera import Intrinsics
from eos_pomdp.planner.candidates import Candidates


def toy_belief():
    """Objects 0 (a whole) and 1, 2 (its parts) in one region [[0], [1, 2]], plus confident object 3; 12×16 masks."""
    masks = np.zeros((4, 12, 16), bool)
    masks[0, 2:8, 2:10] = masks[1, 2:8, 2:6] = masks[2, 2:8, 6:10] = masks[3, 2:8, 12:15] = True
    rng = np.random.default_rng(0)
    points = [rng.normal(size=(20, 3)) * 0.01 for _ in range(4)]
    return B.make_belief(B.BeliefConfig(max_objects=8, max_regions=2, max_hypotheses=4, max_parts=4,
                                        points_per_object=16),
                         points=points, masks=masks, confident=[False, False, False, True],
                         hypotheses=[[[0], [1, 2]]], weights=[[0.5, 0.5]], intrinsics=Intrinsics(20, 20, 8, 6, 16, 12))


def line_candidates(lines, objects=None):
    """Candidates for given (start xy, direction xy) lines (table frame) on given objects (default object 0), 4 cm
    past contact, 2 cm high."""
    n = len(lines)
    return Candidates(np.array([[x, y, 0.0] for (x, y), _ in lines]),
                      np.array([[dx, dy, 0.0] for _, (dx, dy) in lines]), np.full(n, 0.055), np.full(n, 0.02),
                      np.zeros(n, int) if objects is None else np.asarray(objects), np.full(n, 0.04))
