"""eos_pomdp: segment unknown tabletop objects with explicit uncertainty, and push to resolve it.

    import jax
    import eos_pomdp as eos

    loop = eos.EOS(seed=0)                          # UncOS + belief + planner + update; no download needed
    loop.observe(rgb, depth, K)                     # rgb H×W×3 uint8, depth H×W float32 metres, K intrinsics
    result = loop.plan(jax.random.key(0))           # result.push_camera / result.push (table frame)
    loop.update(result.push_camera, rgb2, depth2)   # after the robot pushed
    labels = loop.most_likely()                     # H×W int32 instance labels

What a robot script needs, by stage of the loop (observe → plan → act → update):

- the loop in one object: ``EOS`` (observe, plan, update, most_likely); ``run_episode`` runs it against an
  environment with ``observe()``/``push(push)`` (the simulator, or a robot wrapped alike);
- perceive: ``UncOS`` / ``UncOSConfig`` (one RGB-D image → ``SegmentationHypotheses``), ``fit_table``;
- believe: ``belief_from`` (segmentation + frame → ``FactoredBelief``), ``BeliefConfig``, ``most_likely`` (the
  belief's most likely segmentation as H×W int32 labels);
- plan: ``plan`` (→ ``PlanResult``: the push in the table and camera frames, and in the robot's base frame
  given ``Extrinsics``; ``.gain`` and ``.worth_pushing``, the stopping rule), ``random_push`` (the baseline),
  ``PlannerConfig`` (``horizon``, ``objective``), ``Task`` (a target pixel: ``plan(..., task=)``),
  ``PushConstraints`` / ``Workspace`` (feasibility; ``InfeasiblePushError`` when nothing is);
- batch: ``stack_beliefs`` / ``unstack_beliefs`` (B beliefs as one pytree with a leading axis B, for
  ``jax.vmap`` of the belief operations and of ``eos_pomdp.planner.plan_inputs``; ``plan`` itself takes one);
- grasp and resume: ``object_confidence`` (per most likely object, the probability that it is whole and alone),
  ``reading_confidence`` (per uncertain region, the calibrated probability that its top reading is right;
  ``shipped_calibration(segmenter)``: the map for beliefs on another segmenter's readings than the network's),
  ``save_belief`` / ``load_belief`` (atomic ``.npz``; ``BeliefFileError``);
- act and update: ``Push`` (start, direction, distance, height, frame), ``update`` (belief, push, new frame →
  posterior belief; pure);
- inputs and errors: ``Intrinsics``, ``backproject``, ``validate_rgbd`` (the checks: :mod:`eos_pomdp.validate`);
  every error is an ``EOSError``, with a command-line exit code per class (``eos_pomdp.errors.EXIT_CODES``);
- seeds and keys: a ``seed`` argument is an int (``EOS(seed=)``, ``run_episode(seed=)``, UncOS's ``seed=``); a
  ``key`` argument (``plan``, ``random_push``, ``EOS.plan``) is a ``jax.random`` key, and an int there means
  ``jax.random.key(int)``;
- to try it without a robot: ``TabletopSim`` and ``generate_scene`` (the simulated tabletop with ground truth),
  ``segmentation_metrics`` (scores against ground truth).

The heavier names (``EOS``, ``UncOS``, ``plan``, ...) are imported on first use, so ``import eos_pomdp`` stays light.
"""

import os as _os

# Offscreen rendering without a display: EGL (Mesa's software EGL on a CPU machine, the driver's on a GPU one).
_os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])

from eos_pomdp.camera import Intrinsics, backproject, validate_rgbd  # noqa: E402
from eos_pomdp.errors import (  # noqa: E402
    BackendUnavailableError,
    CapacityError,
    CheckpointError,
    ConfigError,
    DepthUnitsError,
    EmptyDepthError,
    EmptySceneError,
    EOSError,
    InputError,
    NoTablePlaneError,
    OutputError,
)
from eos_pomdp.push import Push  # noqa: E402

__version__ = "0.1.0"

# name -> (module, attribute), imported on first access (PEP 562)
_LAZY = {
    "EOS": ("eos_pomdp.loop", "EOS"),
    "run_episode": ("eos_pomdp.loop", "run_episode"),
    "update": ("eos_pomdp.loop", "update"),
    "UncOS": ("eos_pomdp.perception", "UncOS"),
    "UncOSConfig": ("eos_pomdp.perception", "UncOSConfig"),
    "SegmentationHypotheses": ("eos_pomdp.perception", "SegmentationHypotheses"),
    "fit_table": ("eos_pomdp.perception", "fit_table"),
    "BeliefConfig": ("eos_pomdp.belief", "BeliefConfig"),
    "FactoredBelief": ("eos_pomdp.belief", "FactoredBelief"),
    "belief_from": ("eos_pomdp.belief", "from_segmentation"),
    "plan": ("eos_pomdp.planner", "plan"),
    "random_push": ("eos_pomdp.planner", "random_push"),
    "PlannerConfig": ("eos_pomdp.planner", "PlannerConfig"),
    "PlanResult": ("eos_pomdp.planner", "PlanResult"),
    "Task": ("eos_pomdp.planner", "Task"),
    "PushConstraints": ("eos_pomdp.planner.constraints", "PushConstraints"),
    "Workspace": ("eos_pomdp.planner.constraints", "Workspace"),
    "InfeasiblePushError": ("eos_pomdp.planner.constraints", "InfeasiblePushError"),
    "Extrinsics": ("eos_pomdp.frames", "Extrinsics"),
    "object_confidence": ("eos_pomdp.belief", "object_confidence"),
    "reading_confidence": ("eos_pomdp.belief.reading_confidence", "reading_confidence"),
    "shipped_calibration": ("eos_pomdp.belief.reading_confidence", "shipped"),
    "save_belief": ("eos_pomdp.belief.io", "save_belief"),
    "load_belief": ("eos_pomdp.belief.io", "load_belief"),
    "BeliefFileError": ("eos_pomdp.belief.io", "BeliefFileError"),
    "most_likely": ("eos_pomdp.belief", "most_likely_labels"),
    "stack_beliefs": ("eos_pomdp.belief", "stack_beliefs"),
    "unstack_beliefs": ("eos_pomdp.belief", "unstack_beliefs"),
    "TabletopSim": ("eos_pomdp.sim", "TabletopSim"),
    "generate_scene": ("eos_pomdp.sim", "generate_scene"),
    "segmentation_metrics": ("eos_pomdp.eval", "segmentation_metrics"),
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attribute = _LAZY[name]
        value = getattr(importlib.import_module(module), attribute)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'eos_pomdp' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "Intrinsics", "Push", "backproject", "validate_rgbd",
    "EOSError", "InputError", "DepthUnitsError", "EmptyDepthError", "NoTablePlaneError", "EmptySceneError",
    "CapacityError", "ConfigError", "CheckpointError", "BackendUnavailableError", "OutputError", *_LAZY,
]
