"""The public API: the names a robot script uses, imported lazily from `import eos_pomdp as eos`."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import eos_pomdp as eos


def test_import_is_light_and_names_resolve():
    code = "import sys, eos_pomdp; print(any(m in sys.modules for m in ('jax', 'open3d', 'mujoco', 'torch')))"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"
    for name in ("EOS", "UncOS", "belief_from", "plan", "random_push", "most_likely", "TabletopSim", "Push"):
        assert callable(getattr(eos, name)), name
    assert set(eos.__all__) <= set(dir(eos))


def test_robot_script_through_the_public_api():
    """The README's loop against the simulator: observe, plan, execute in the camera frame, update, answer."""
    import jax

    from eos_pomdp.sim import CameraConfig, TabletopSim, two_flush_boxes

    with TabletopSim(two_flush_boxes(), camera=CameraConfig(320, 240), seed=0) as robot:
        frame = robot.observe()
        loop = eos.EOS(seed=0)
        belief = loop.observe(frame.rgb, frame.depth, frame.K)
        labels0 = eos.most_likely(belief)
        result = eos.plan(belief, jax.random.key(0), depth=frame.depth)
        assert result.push_camera.frame == "camera" and result.push.frame == "table"
        frame = robot.push(result.push_camera)
        loop.update(result.push_camera, frame.rgb, frame.depth)
        labels1 = loop.most_likely()
    assert labels0.shape == labels1.shape == (240, 320) and labels1.dtype == np.int32
    confidence = loop.confidence()  # through the network's shipped map, the default segmenter's
    np.testing.assert_array_equal(confidence, np.asarray(eos.reading_confidence(loop.belief)))
    assert labels1.max() >= 1


@pytest.mark.slow
def test_example_robot_loop_runs():
    script = Path(__file__).resolve().parent.parent / "examples" / "robot_loop.py"
    # seed 1: a scene whose first plan finds a push within the example's 1 cm clearance (seed 0's does not, and the
    # program stops there with "no feasible push")
    out = subprocess.run([sys.executable, str(script), "--steps", "1", "--seed", "1"], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "push 0:" in out.stdout and "objects segmented" in out.stdout
