"""eos_pomdp.sim: the simulated tabletop "real world" — procedural ambiguous scenes, an RGB-D camera with
sensor noise and ground-truth instance labels, and a pusher.

    from eos_pomdp.sim import generate_scene, TabletopSim
    spec = generate_scene(seed=3)
    with TabletopSim(spec) as sim:
        obs = sim.observe()                  # rgb, depth, K, label (ground truth), camera_pose, table_height
        obs = sim.push(Push(start, direction, 0.05, 0.02, frame="world"))
"""

from eos_pomdp.sim.config import CameraConfig, NoiseConfig, PusherConfig, SceneConfig
from eos_pomdp.sim.fixtures import (box_with_flat_label, single_box, stack, two_flush_boxes, two_part_object,
                                    two_separate_boxes)
from eos_pomdp.sim.generate import ambiguity_counts, generate_scene
from eos_pomdp.sim.noise import apply_depth_noise, apply_outline_artefacts, apply_rgb_noise
from eos_pomdp.sim.preview import observation_panel, overlay_labels, render_preview
from eos_pomdp.sim.spec import (AMBIGUITY_TAGS, BackdropBox, CameraPose, LightSpec, ObjectSpec, PartSpec, SceneSpec,
                                TableSpec, TextureSpec)
from eos_pomdp.sim.world import Observation, TabletopSim

__all__ = [
    "SceneConfig", "CameraConfig", "NoiseConfig", "PusherConfig",
    "SceneSpec", "ObjectSpec", "PartSpec", "CameraPose", "LightSpec", "TableSpec", "TextureSpec", "BackdropBox",
    "AMBIGUITY_TAGS",
    "generate_scene", "ambiguity_counts",
    "single_box", "two_separate_boxes", "two_flush_boxes", "box_with_flat_label", "two_part_object", "stack",
    "TabletopSim", "Observation", "apply_depth_noise", "apply_outline_artefacts", "apply_rgb_noise",
    "render_preview", "observation_panel", "overlay_labels",
]
