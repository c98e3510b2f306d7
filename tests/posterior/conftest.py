"""Simulated pushes shared by the tests of the update after a push."""

import pytest
from posterior_helpers import pushed

from eos_pomdp.sim import single_box, two_flush_boxes


@pytest.fixture(scope="session")
def flush():
    """Two flush boxes, the push at one of them parting them."""
    return pushed(two_flush_boxes(), 0.031)


@pytest.fixture(scope="session")
def single():
    """One box, pushed as one body."""
    return pushed(single_box(), 0.0)
