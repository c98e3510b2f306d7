"""Scene specifications: JSON round trip, validation, determinism of generation."""

import dataclasses
import json

import numpy as np
import pytest

from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.sim import (AMBIGUITY_TAGS, BackdropBox, CameraPose, ObjectSpec, PartSpec, SceneConfig, SceneSpec,
                           TableSpec, TextureSpec, box_with_flat_label, generate_scene, single_box)


def test_json_round_trip_is_exact(tmp_path):
    spec = generate_scene(7)
    again = SceneSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again == spec
    spec.save(tmp_path / "s.json")
    assert SceneSpec.load(tmp_path / "s.json") == spec
    # nested parts, textures and meshes survive too
    assert SceneSpec.from_dict(box_with_flat_label().to_dict()) == box_with_flat_label()
    # a round table and the backdrop too
    dressed = dataclasses.replace(spec, table=TableSpec(half_size=(0.4, 0.4), round=True), backdrop=(
        BackdropBox(pos=(0.0, 0.9, 0.4), half_size=(0.3, 0.2, 0.4), yaw=0.3, texture=TextureSpec(builtin="flat")),))
    assert SceneSpec.from_dict(json.loads(json.dumps(dressed.to_dict()))) == dressed
    with pytest.raises(InputError, match="half_size"):
        BackdropBox(pos=(0, 0, 0), half_size=(0.1, 0.0, 0.1))


def test_generation_is_a_function_of_the_seed():
    assert generate_scene(3) == generate_scene(3)
    assert generate_scene(3) != generate_scene(4)


def test_generated_scene_is_tagged_and_settled():
    for seed in range(6):
        spec = generate_scene(seed)
        assert spec.settled and spec.seed == seed and len(spec.objects) >= 1
        assert set(spec.tags) <= set(AMBIGUITY_TAGS)
        object_tags = set().union(*(o.tags for o in spec.objects))
        assert object_tags <= set(spec.tags)
        for o in spec.objects:
            assert o.pos[2] > spec.table.height
            for p in o.parts:
                assert len(p.vertices) <= 64


def test_camera_pose_is_orthonormal_and_looks_at_target():
    pose = CameraPose(lookat=(0.1, -0.05, 0.75), distance=0.8, azimuth_deg=-60, elevation_deg=50)
    T = pose.matrix
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # the optical axis (camera z) passes through the look-at point, 0.8 m away
    np.testing.assert_allclose(T[:3, 3] + 0.8 * R[:, 2], pose.lookat, atol=1e-12)
    # image "down" (camera y) points down in the world: elevation 50 degrees
    assert R[2, 1] < 0 and np.degrees(np.arcsin(-R[2, 2])) == pytest.approx(50.0)


def test_invalid_specs_raise_typed_errors():
    with pytest.raises(InputError):
        PartSpec("sphere", size=(0.1,))
    with pytest.raises(InputError):
        PartSpec("box", size=(0.1, 0.1))
    with pytest.raises(InputError):
        PartSpec("mesh", vertices=np.zeros((70, 3)))
    with pytest.raises(InputError):
        ObjectSpec(name="a", parts=(), pos=(0, 0, 1))
    with pytest.raises(InputError):
        SceneSpec(objects=single_box().objects * 2)
    with pytest.raises(InputError):
        SceneSpec(objects=(), tags=("nonsense",))
    with pytest.raises(InputError):
        SceneSpec.from_dict({"objects": [], "bogus": 1})
    with pytest.raises(ConfigError):
        SceneConfig(clutter_objects=(5, 2))
    with pytest.raises(ConfigError):
        SceneConfig(max_hull_vertices=100)
