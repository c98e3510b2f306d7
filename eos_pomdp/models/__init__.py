"""eos_pomdp.models: world models for the planner.

Reconstruction of objects from partial point clouds (:mod:`.reconstruction`), one batched physics model for all
worlds (:mod:`.scene`), physics engines behind one interface (:mod:`.engines`), ray-cast depth rendering in JAX
(:mod:`.render`), and one simulated push as a pure function (:mod:`.simulate`).
"""

from eos_pomdp.models.engines import ENGINES, MjxEngine, NativeEngine, PhysicsEngine, default_engine_name, make_engine
from eos_pomdp.models.reconstruction import (ObjectModel, Observation, ReconstructionConfig, box_object, hull_planes,
                                             hull_vertices, object_from_parts, reconstruct_object, support_floor)
from eos_pomdp.models.render import PartGeometry, camera_arrays, look_at, render_depth, table_depth, tile_size
from eos_pomdp.models.scene import BatchedScene, SimConfig
from eos_pomdp.models.simulate import PushBatch, PushSimulator, WorldState

__all__ = [
    "ENGINES", "MjxEngine", "NativeEngine", "PhysicsEngine", "default_engine_name", "make_engine",
    "ObjectModel", "Observation", "ReconstructionConfig", "box_object", "hull_planes", "hull_vertices",
    "object_from_parts", "reconstruct_object", "support_floor",
    "PartGeometry", "camera_arrays", "look_at", "render_depth", "table_depth", "tile_size",
    "BatchedScene", "SimConfig", "PushBatch", "PushSimulator", "WorldState",
]
