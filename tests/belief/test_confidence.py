"""Per-object confidence: the probability that a most likely object is whole and alone."""

import jax.numpy as jnp
import numpy as np
import pytest

import eos_pomdp as eos
from eos_pomdp import belief as B


def test_confident_objects_are_sure_and_region_objects_carry_their_hypotheses_mass(two_boxes):
    # o0 confident; region: h0 = o1 (w 0.4, S 0.5 wins under the paper's rule), h1 = o2 + o3 (w 0.6)
    assert eos.object_confidence(two_boxes) == pytest.approx({1: 1.0, 2: 0.4})
    mass = np.asarray(B.whole_and_alone(two_boxes))
    np.testing.assert_allclose(mass[:4], [1.0, 0.4, 0.6, 0.6], atol=1e-6)
    assert (mass[4:] == 0).all()  # empty slots
    # evidence for the halves: their mass grows and the whole's shrinks
    after, _ = B.reweight(two_boxes, jnp.zeros((4, 4)).at[0, 1].set(2.0))
    grown = np.asarray(B.whole_and_alone(after))
    assert grown[2] > 0.6 > 0.4 > grown[1] and grown[1] + grown[2] == pytest.approx(1.0, abs=1e-6)


def test_an_object_shared_by_two_hypotheses_sums_their_mass(two_boxes):
    # a third reading that keeps o1 and adds nothing: o1 appears as one object in two hypotheses
    b = B.add_hypothesis(two_boxes, 0, [1], 0.2)
    mass = np.asarray(B.whole_and_alone(b))
    w = np.exp(np.asarray(b.log_weight[0]))
    np.testing.assert_allclose(mass[1], w[0] + w[2], atol=1e-6)
    np.testing.assert_allclose(mass[2], w[1], atol=1e-6)
