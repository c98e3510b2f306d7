"""A robot script for eos_pomdp, run against the simulator.

The simulator stands in for the robot: `camera()` returns what an RGB-D camera gives (rgb, depth in metres,
intrinsics) and `execute(push)` moves a stick along a push given in the camera frame, as an arm controller with a
calibrated camera would. The script never reads the simulator's ground truth; it only prints the score at the end.

    .venv/bin/python examples/robot_loop.py [--seed 0] [--steps 3]
"""

import argparse

import jax
import numpy as np

import eos_pomdp as eos
from eos_pomdp.bench.embodied import ambiguous_scenes
from eos_pomdp.sim import CameraConfig, TabletopSim


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=3)
    args = parser.parse_args()

    camera_config = CameraConfig(width=640, height=480)
    (_, scene), = ambiguous_scenes(1, args.seed, camera=camera_config)
    with TabletopSim(scene, camera=camera_config, seed=args.seed) as robot:
        camera, execute = robot.observe, robot.push  # the robot's camera and arm

        # --- the robot program: ten lines ---------------------------------------------------------------------
        frame = camera()
        segmentation = eos.UncOS()(frame.rgb, frame.depth, frame.K, seed=args.seed)  # weight-free default
        belief = eos.belief_from(segmentation, frame.rgb, frame.depth, frame.K)      # carries the frame
        for step in range(args.steps):
            push = eos.plan(belief, jax.random.key(step)).push_camera  # also .push: the table frame
            print(f"push {step}: start {push.start.round(3)} direction {push.direction.round(2)} "
                  f"{push.distance * 100:.1f} cm, {push.height * 100:.1f} cm high")
            frame = execute(push)                                      # the arm moves the stick
            belief = eos.update(belief, push, frame.rgb, frame.depth)  # track, register, score, reweight
        labels = eos.most_likely(belief)  # H×W int32 instance labels
        # -------------------------------------------------------------------------------------------------------

        score = eos.segmentation_metrics(labels, frame.label)  # ground truth only for this printout
        print(f"{len(np.unique(labels)) - 1} objects segmented; against ground truth F = {100 * score.F:.1f}, "
              f"F_n = {100 * score.F_n:.1f}")


if __name__ == "__main__":
    main()
