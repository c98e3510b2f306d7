"""The motion steps: tracking layers of disjoint masks, and the registered motion against the simulator's."""

from __future__ import annotations

import numpy as np
from posterior_helpers import TRACKED, run_update, start
from scipy.spatial.transform import Rotation
from toy_beliefs import toy_belief

from eos_pomdp.camera import backproject
from eos_pomdp.loop import EOS
from eos_pomdp.posterior import RegisterInfo, TrackInfo, register, track, track_layers
from eos_pomdp.tracking import FlowTracker


def test_track_layers_keep_alternative_hypotheses_apart():
    layers = track_layers(toy_belief())
    assert [layer.tolist() for layer in layers] == [[0, 3], [1, 2]]


def test_tracked_transform_matches_the_simulator(single):
    before, after, push, truth = single
    _, _, ctx, info = run_update(single)
    T, true = ctx.transforms[0], truth[1]
    pts = backproject(before.depth, before.K, before.label == 1)
    err = np.linalg.norm(pts @ T[:3, :3].T + T[:3, 3] - (pts @ true[:3, :3].T + true[:3, 3]), axis=1).mean()
    deg = np.degrees(Rotation.from_matrix(T[:3, :3] @ true[:3, :3].T).magnitude())
    assert np.linalg.norm(true[:3, 3]) > 0.02  # the push did move it
    assert err < 0.005 and deg < 5.0
    assert info["track"] == TrackInfo(1) and info["register"] == RegisterInfo((0,))


def test_an_unmoved_object_is_not_scored(single):
    """The frame at t is the frame at t−1: nothing moved, so nothing is scored (weight 0, identity motion)."""
    before = single[0]
    eos = EOS(update=TRACKED, seed=0)
    eos.observe(before.rgb, before.depth, before.K)
    ctx, _ = track(start((before, before, None, None), eos.belief), tracker=FlowTracker())
    out, info = register(ctx, TRACKED.register)
    assert info == RegisterInfo(()) and not out.weights.any() and not out.scores.any()
    np.testing.assert_array_equal(out.transforms, np.tile(np.eye(4), (len(out.weights), 1, 1)))
