"""eos_pomdp.models: the world models, for the planner and for the update's observation model.

:mod:`.rollout` is their one API — simulate these pushes in these worlds, return the predicted depth and motion
(:class:`WorldModel`, :func:`simulate`; on a belief :func:`belief_worlds`, :func:`predict_push`). Under it:
reconstruction of objects from partial point clouds (:mod:`.reconstruction`), one batched physics model for all
worlds (:mod:`.scene`), physics engines behind one interface (:mod:`.engines`), ray-cast depth rendering in JAX
(:mod:`.render`), and one simulated push as a pure function (:mod:`.simulate`).
"""

from eos_pomdp.models.engines import ENGINES, MjxEngine, NativeEngine, PhysicsEngine, default_engine_name, make_engine
from eos_pomdp.models.reconstruction import (DepthView, ObjectModel, ReconstructionConfig, box_object, hull_planes,
                                             hull_vertices, object_from_parts, reconstruct_object, support_floor)
from eos_pomdp.models.render import PartGeometry, camera_arrays, look_at, render_depth, table_depth, tile_size
from eos_pomdp.models.rollout import (BeliefWorlds, Rollout, RolloutConfig, WorldModel, WorldPrediction, belief_worlds,
                                      hypothesis_log_likelihoods, predict_push, simulate)
from eos_pomdp.models.scene import BatchedScene, PhysicsConfig
from eos_pomdp.models.simulate import PushBatch, PushSimulator, WorldState

__all__ = [
    "ENGINES", "MjxEngine", "NativeEngine", "PhysicsEngine", "default_engine_name", "make_engine",
    "DepthView", "ObjectModel", "ReconstructionConfig", "box_object", "hull_planes", "hull_vertices",
    "object_from_parts", "reconstruct_object", "support_floor",
    "PartGeometry", "camera_arrays", "look_at", "render_depth", "table_depth", "tile_size",
    "BatchedScene", "PhysicsConfig", "PushBatch", "PushSimulator", "WorldState",
    "BeliefWorlds", "Rollout", "RolloutConfig", "WorldModel", "WorldPrediction", "belief_worlds",
    "hypothesis_log_likelihoods", "predict_push", "simulate",
]
