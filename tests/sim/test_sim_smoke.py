"""Smoke test over every scene type (as MuJoCo Playground does over its environments): build, settle,
render, check shapes, dtypes, finiteness, contacts; and the generator's tags and counts."""

import dataclasses

import numpy as np
import pytest

from eos_pomdp.sim import (AMBIGUITY_TAGS, SceneConfig, TabletopSim, ambiguity_counts, box_with_flat_label,
                           generate_scene, single_box, stack, two_flush_boxes, two_part_object, two_separate_boxes)
from eos_pomdp.sim.model import SceneModel

from sim_helpers import SMALL

ONLY = {kind: SceneConfig(p_clutter=0.0, group_weights=tuple(float(k == kind) for k in AMBIGUITY_TAGS[:4]))
        for kind in AMBIGUITY_TAGS[:4]}
SCENES = {
    "single_box": lambda: single_box(),
    "two_separate_boxes": lambda: two_separate_boxes(),
    "two_flush_boxes": lambda: two_flush_boxes(),
    "box_with_flat_label": lambda: box_with_flat_label(),
    "two_part_object": lambda: two_part_object(),
    "two_part_side_by_side": lambda: two_part_object(half_top=(0.03, 0.035, 0.03), side_by_side=True),
    "stack3": lambda: stack(3),
    **{f"generated_{k}": (lambda k=k: generate_scene(21, ONLY[k])) for k in ONLY},
    "generated_clutter": lambda: generate_scene(21, SceneConfig(p_clutter=1.0)),
    "generated_meshes": lambda: generate_scene(21, SceneConfig(shape_weights=(0.0, 0.0, 1.0, 0.0))),
    "generated_revolved": lambda: generate_scene(22, SceneConfig(shape_weights=(0.0, 0.0, 0.0, 1.0))),
    "generated_large": lambda: generate_scene(23, SceneConfig(size_scale=(2.0, 2.0))),
    "generated_hollow_and_flat": lambda: generate_scene(24, SceneConfig(shape_weights=(0.0, 0.0, 0.0, 1.0),
                                                                        p_hollow=1.0, p_flat=0.3)),
}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_scene_builds_settles_and_renders(name):
    spec = SCENES[name]()
    with TabletopSim(spec, camera=SMALL, seed=1) as sim:
        obs = sim.observe()
        poses = sim.object_poses()
        penetration = sim.physics.object_contacts()[1]
        speed = sim.physics.max_speed()
    assert obs.rgb.shape == (120, 160, 3) and obs.rgb.dtype == np.uint8
    assert obs.depth.shape == (120, 160) and obs.depth.dtype == np.float32 and np.isfinite(obs.depth).all()
    assert obs.label.dtype == np.uint16 and obs.label.max() == len(spec.objects)
    assert (obs.depth > 0).mean() > 0.5 and obs.rgb.std() > 5
    assert len(poses) == len(spec.objects)
    for T in poses.values():
        assert np.isfinite(T).all() and T[2, 3] > spec.table.height
    assert penetration < 0.004 and speed == (0.0, 0.0)


@pytest.mark.parametrize("kind", sorted(ONLY))
def test_forced_group_kind_yields_its_tag(kind):
    tags = [generate_scene(s, ONLY[kind]).tags for s in range(3)]
    assert sum(kind in t for t in tags) >= 2, tags


def test_clutter_scenes_have_3_to_15_objects():
    cfg = SceneConfig(p_clutter=1.0)
    sizes = [len(generate_scene(s, cfg).objects) for s in range(5)]
    assert all(3 <= n <= 15 for n in sizes) and max(sizes) > 5, sizes


def test_settled_spec_is_at_rest_when_rebuilt():
    spec = generate_scene(4)
    sm = SceneModel(spec)
    before = sm.object_poses()
    sm.settle()
    np.testing.assert_allclose(sm.object_poses()[:, :3], before[:, :3], atol=1e-3)


def test_ambiguity_counts_add_up():
    counts = ambiguity_counts(range(4))
    specs = [generate_scene(s) for s in range(4)]
    assert counts["scenes"] == 4 and counts["objects"] == sum(len(s.objects) for s in specs)
    for tag in AMBIGUITY_TAGS:
        assert counts[tag] == sum(tag in s.tags for s in specs)


def test_scene_config_changes_the_scene():
    base = generate_scene(5)
    other = generate_scene(5, dataclasses.replace(SceneConfig(), table_height=0.8))
    assert other.table.height == 0.8 and other != base


def test_render_preview_writes_one_row_per_scene(tmp_path):
    from PIL import Image

    from eos_pomdp.sim import render_preview

    path = render_preview(tmp_path / "p.png", seeds=(0, 1), camera=SMALL)
    img = np.asarray(Image.open(path))
    assert img.shape == (2 * 120, 3 * 160, 3) and img.std() > 10


def _part_extent(part) -> float:
    """The largest half-extent of a part (metres)."""
    if part.shape == "mesh":
        v = np.asarray(part.vertices)
        return float((v.max(0) - v.min(0)).max() / 2)
    return float(max(part.size))


def test_size_scale_grows_objects_within_the_group_cap():
    base, large = SceneConfig(p_clutter=0.0), SceneConfig(p_clutter=0.0, size_scale=(2.0, 2.0))
    sizes = {name: [_part_extent(p) for s in range(4) for o in generate_scene(s, cfg).objects for p in o.parts]
             for name, cfg in (("base", base), ("large", large))}
    assert np.mean(sizes["large"]) > 1.5 * np.mean(sizes["base"])
    assert max(sizes["large"]) <= max(large.max_group_size) + 1e-6


def test_a_scaled_flush_pair_keeps_its_hair_line_seam():
    from eos_pomdp.sim import generate

    cfg = SceneConfig(size_scale=(2.0, 2.0))
    members = generate._group_flush(np.random.default_rng(5), cfg)
    scaled = generate._scaled_group(np.random.default_rng(0), members, cfg)
    (a,), _, _ = members[0]
    (a2,), _, _ = scaled[0]
    scale = a2.size[0] / a.size[0]  # 2, or less where the group cap binds
    assert scale > 1.2 and np.allclose(a2.size, scale * np.asarray(a.size))
    assert 0.0005 <= generate._seam(members) <= 0.0015
    assert np.isclose(generate._seam(scaled), generate._seam(members))
    assert np.allclose(scaled[0][1][1:], scale * np.asarray(members[0][1][1:]))  # only the x of the pair moved together


def test_an_open_container_shows_its_inside_and_collides_as_its_hull():
    # Straight down into an open bowl or cup: its floor lies deeper than its rim, while the solid drawn from the same
    # seed is filled to the rim; both rest on the table at the same height (the hull collides, not the faces).
    hollow, solid = (SceneConfig(p_clutter=0.0, sparse_groups=(1, 1), group_weights=(1.0, 0.0, 0.0, 0.0),
                                 shape_weights=(0.0, 0.0, 0.0, 1.0), p_hollow=p) for p in (1.0, 0.0))
    seed = next(s for s in range(50) if generate_scene(s, hollow).objects[0].parts[0].faces)
    found = {}
    for name, cfg in (("hollow", hollow), ("solid", solid)):
        spec = generate_scene(seed, cfg)
        spec = dataclasses.replace(spec, camera=dataclasses.replace(spec.camera, lookat=spec.objects[0].pos,
                                                                    elevation_deg=89.9, distance=0.5))
        with TabletopSim(spec, camera=SMALL, seed=1) as sim:
            obs, z = sim.observe(), sim.object_poses()[1][2, 3]
        rim = np.percentile(obs.depth[obs.label == 1], 5)
        found[name] = (float(obs.depth[60, 80] - rim), float(z))
    assert found["hollow"][0] > 0.01 and found["solid"][0] < 0.005, found
    assert abs(found["hollow"][1] - found["solid"][1]) < 0.002, found
