"""Fixtures of the belief tests; the helpers live in belief_helpers.py."""

import dataclasses

import numpy as np
import pytest

from belief_helpers import SMALL, box

from eos_pomdp.belief import make_belief
from eos_pomdp.camera import Intrinsics


@pytest.fixture
def two_boxes():
    """One confident object (o0) and one region over a 10×10 patch: h0 = one object (o1), h1 = its two halves
    (o2 left, o3 right). Bootstrap weights 0.4 / 0.6. The paper's penalty of λ = 0.1 per extra object (the default
    is 0), so that the tests see it act: S = 0.5 and 0.4."""
    shape = (24, 32)
    K = Intrinsics(30.0, 30.0, 16.0, 12.0, 32, 24)
    masks = np.stack([box(shape, 0, 5, 0, 5), box(shape, 10, 20, 0, 10), box(shape, 10, 20, 0, 5),
                      box(shape, 10, 20, 5, 10)])
    rng = np.random.default_rng(0)
    points = [rng.normal(size=(30, 3)) for _ in range(4)]
    return make_belief(dataclasses.replace(SMALL, lam=0.1), points=points, masks=masks,
                       confident=[True, False, False, False],
                       hypotheses=[[[1], [2, 3]]], weights=[[0.4, 0.6]], intrinsics=K)
