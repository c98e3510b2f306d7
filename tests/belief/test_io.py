"""Belief files: a round trip through save_belief/load_belief, atomic writes, typed errors for bad files."""

import dataclasses

import numpy as np
import pytest
from belief_helpers import random_belief

import eos_pomdp as eos
from eos_pomdp.belief import FactoredBelief
from eos_pomdp.belief.io import BeliefFileError


@pytest.fixture
def belief():
    b = random_belief(3)
    rng = np.random.default_rng(0)
    h, w = b.image_shape
    return b.replace(rgb=rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
                     depth=rng.uniform(0.5, 1.0, (h, w)).astype(np.float32))


def assert_same(a: FactoredBelief, b: FactoredBelief):
    assert a.config == b.config
    for name in (f.name for f in dataclasses.fields(a) if f.name != "config"):
        got, want = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=name)


def test_round_trip_keeps_every_field_and_the_name(tmp_path, belief):
    path = eos.save_belief(tmp_path / "state.belief", belief)  # the name as given, no suffix added
    assert path == tmp_path / "state.belief" and [p.name for p in tmp_path.iterdir()] == ["state.belief"]
    loaded = eos.load_belief(path)
    assert_same(loaded, belief)
    assert eos.object_confidence(loaded) == eos.object_confidence(belief)
    np.testing.assert_array_equal(eos.most_likely(loaded), eos.most_likely(belief))


def test_an_interrupted_save_leaves_the_previous_file(tmp_path, belief, monkeypatch):
    path = eos.save_belief(tmp_path / "b.npz", belief)
    before = path.read_bytes()

    def half_then_interrupt(self, f):
        f.write(before[: len(before) // 2])
        raise KeyboardInterrupt

    monkeypatch.setattr(FactoredBelief, "save", half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        eos.save_belief(path, belief.replace(step=belief.step + 1))
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["b.npz"]


@pytest.mark.parametrize("content", ["truncated", "garbage", "foreign", "bad config"])
def test_bad_files_raise_a_typed_error(tmp_path, belief, content):
    path = eos.save_belief(tmp_path / "b.npz", belief)
    if content == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    elif content == "garbage":
        path.write_bytes(b"\x00not a belief" * 20)
    elif content == "foreign":
        np.savez(path, x=np.zeros(3))
    else:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        np.savez(path, **{**arrays, "config": np.array('{"max_objects": "many"}')})
    with pytest.raises(BeliefFileError) as e:
        eos.load_belief(path)
    assert str(path) in str(e.value) and isinstance(e.value, eos.InputError)


def test_missing_file_and_folder(tmp_path, belief):
    with pytest.raises(BeliefFileError, match="does not exist"):
        eos.load_belief(tmp_path / "none.npz")
    with pytest.raises(BeliefFileError, match="does not exist"):
        eos.save_belief(tmp_path / "no" / "such" / "b.npz", belief)
