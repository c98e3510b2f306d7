"""A robot script for eos_pomdp, run against the simulator or on a recorded RGB-D image.

The robot program in the middle is the README's: segment, build the belief, then plan pushes in the robot's base
frame within its workspace, stop when nothing is worth pushing, update after each push, and end with the most likely
segmentation, each object's confidence and the saved belief.

What stands in for the robot:
- the simulator (default): `observe()` is the RGB-D camera, `push()` the arm; its world frame is the robot's base
  frame, its camera pose the hand-eye calibration. The script never reads the simulator's ground truth; it only
  prints the score at the end.
- `--image DIR` (a folder of `NNNNNN-color.png`, `NNNNNN-depth.png`, `camera.json` and `base_from_camera.json`,
  e.g. `examples/data`): an arm that does not move, so the camera sees the same frame after each push.

    .venv/bin/python examples/robot_loop.py [--seed 0] [--steps 3] [--image examples/data] [--out out/robot]
"""

import argparse
from pathlib import Path

import jax

import eos_pomdp as eos
from eos_pomdp.eval import open_dataset
from eos_pomdp.push import Push


def robot_program(rgb, depth, K, execute, extrinsics, workspace, *, steps, seed, out):
    """The README's robot script: returns the labels and the per-object confidence."""
    planner = eos.PlannerConfig(constraints=eos.PushConstraints(workspace=workspace, table_margin=0.03,
                                                                clearance=0.01))
    segmentation = eos.UncOS()(rgb, depth, K, seed=seed)
    belief = eos.belief_from(segmentation, rgb, depth, K)
    for step in range(steps):
        try:
            result = eos.plan(belief, jax.random.key(seed + step), planner, extrinsics=extrinsics)
        except eos.InfeasiblePushError as e:  # no region has a push within reach that keeps clear of its neighbours
            print(f"step {step}: no feasible push ({e})")
            break
        if not result.worth_pushing:  # the stopping rule
            print(f"step {step}: nothing worth pushing (gain {result.gain * 1e3:.3f} mm, "
                  f"entropy {result.entropy:.3f} nats)")
            break
        push = result.push_base
        print(f"push {step}: start {push.start.round(3)} direction {push.direction.round(2)} (base frame) "
              f"{push.distance * 100:.1f} cm, {push.height * 100:.1f} cm high; gain {result.gain * 1e3:.2f} mm")
        rgb, depth = execute(push)
        belief = eos.update(belief, result.push, rgb, depth)
    labels = eos.most_likely(belief)
    confidence = eos.object_confidence(belief)
    out.mkdir(parents=True, exist_ok=True)
    eos.save_belief(out / "belief.npz", belief)
    sure = sorted(label for label, p in confidence.items() if p > 0.9)
    print(f"{len(confidence)} objects segmented, {len(sure)} of them whole and alone with probability > 0.9: "
          f"labels {sure}")
    return labels, confidence


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--image", type=Path, help="a folder with a recorded RGB-D image instead of the simulator")
    parser.add_argument("--out", type=Path, default=Path("out/robot"), help="where the belief is saved")
    args = parser.parse_args()
    run = dict(steps=args.steps, seed=args.seed, out=args.out)

    if args.image is not None:
        frame = open_dataset(args.image)[0]
        extrinsics = eos.Extrinsics.load(args.image / "base_from_camera.json")
        workspace = eos.Workspace((0.2, -0.5, -0.05), (1.0, 0.5, 0.4))  # base frame, metres
        robot_program(frame.rgb, frame.depth, frame.K, lambda push: (frame.rgb, frame.depth), extrinsics, workspace,
                      **run)
        return

    from eos_pomdp.bench.embodied import ambiguous_scenes
    from eos_pomdp.sim import CameraConfig, TabletopSim

    camera_config = CameraConfig(width=640, height=480)
    (_, scene), = ambiguous_scenes(1, args.seed, camera=camera_config)
    with TabletopSim(scene, camera=camera_config, seed=args.seed) as robot:
        first = robot.observe()
        extrinsics = eos.Extrinsics(first.camera_pose)  # the simulator's world frame is the robot's base frame
        top = first.table_height
        workspace = eos.Workspace((-0.5, -0.4, top - 0.05), (0.5, 0.4, top + 0.4))

        def execute(push):  # the arm takes base-frame pushes; the simulator calls its base frame "world"
            frame = robot.push(Push(push.start, push.direction, push.distance, push.height, "world"))
            return frame.rgb, frame.depth

        labels, _ = robot_program(first.rgb, first.depth, first.K, execute, extrinsics, workspace, **run)
        score = eos.segmentation_metrics(labels, robot.observe().label)  # ground truth only for this printout
        print(f"against ground truth F = {100 * score.F:.1f}, F_n = {100 * score.F_n:.1f}")


if __name__ == "__main__":
    main()
