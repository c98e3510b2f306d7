"""Shared scenes for the perception tests: simulator fixtures rendered once per session, and the synthetic renderer."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the synth helper module

from eos_pomdp import sim  # noqa: E402
from eos_pomdp.perception.uncos import UncOS  # noqa: E402
from perception_helpers import observe  # noqa: E402


@pytest.fixture(scope="session")
def separate_boxes():
    return observe(sim.two_separate_boxes())


@pytest.fixture(scope="session")
def flush_boxes():
    # A 2 mm hair-line seam between two equal red boxes, at the benchmark's resolution (a 3 mm seam reads as two
    # objects, a 1 mm one as one: the doubt lies in between).
    return observe(sim.two_flush_boxes(gap=0.002, shade=0.0), 640, 480)


@pytest.fixture(scope="session")
def labelled_box():
    return observe(sim.box_with_flat_label())


@pytest.fixture(scope="session")
def uncos():
    return UncOS()
