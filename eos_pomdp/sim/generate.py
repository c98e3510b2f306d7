"""Procedural tabletop scenes with genuine, resolvable segmentation ambiguity.

:func:`generate_scene` is a pure function of ``(seed, config, camera)``: it samples groups (isolated objects,
flush pairs, stacks, two-part objects), places them, settles the physics, drops objects that fell off the
table or are out of view (then settles again), and tags each object and the scene with the ambiguities that
survived settling. The returned spec holds the settled poses.
"""

from __future__ import annotations

import colorsys
import dataclasses

import mujoco
import numpy as np
from scipy.spatial import ConvexHull

from eos_pomdp.camera import project
from eos_pomdp.errors import EmptySceneError
from eos_pomdp.sim.config import CameraConfig, SceneConfig
from eos_pomdp.sim.model import SceneModel
from eos_pomdp.sim.spec import (AMBIGUITY_TAGS, CLUTTER, FLUSH, ISOLATED, STACK, TWO_PART, CameraPose, LightSpec,
                                ObjectSpec, PartSpec, SceneSpec, TableSpec, TextureSpec)

GROUP_KINDS = (ISOLATED, FLUSH, STACK, TWO_PART)
TOUCH_DISTANCE = 0.003  # m: closer than this counts as touching (a flush pair's hair-line seam is <= 1.5 mm)
MAX_PENETRATION = 0.004  # m: a settled scene deeper than this is re-sampled
MAX_FILTER_ROUNDS = 4
SETTLE_TIME = 3.0  # s of simulated time at most


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))


# --- appearance ---------------------------------------------------------------------------------------------

def _random_hsv(rng) -> np.ndarray:
    return np.array([rng.uniform(), rng.uniform(0.25, 0.9), rng.uniform(0.35, 0.95)])


def _shade(hsv, rng, amount: float) -> np.ndarray:
    """A similar colour: value (and a little hue) moved by up to ``amount``, always by at least a third of it."""
    dv = rng.uniform(amount / 3, amount) * rng.choice([-1.0, 1.0])
    return np.array([(hsv[0] + rng.uniform(-0.01, 0.01)) % 1.0, hsv[1], np.clip(hsv[2] + dv, 0.2, 1.0)])


def _rgb(hsv) -> tuple[float, float, float]:
    return tuple(float(c) for c in colorsys.hsv_to_rgb(*hsv))


def _part_look(rng, hsv, cfg: SceneConfig, texturable: bool) -> dict:
    texture = None
    if texturable and rng.uniform() < cfg.p_textured:
        other = _shade(hsv, rng, 0.25) if rng.uniform() < 0.7 else _random_hsv(rng)
        texture = TextureSpec(builtin=str(rng.choice(["checker", "gradient"])), rgb1=_rgb(hsv), rgb2=_rgb(other),
                              random=float(rng.uniform(0.0, 0.05)), markrgb=_rgb(_shade(hsv, rng, 0.3)),
                              repeat=(float(rng.integers(1, 5)),) * 2)
    return dict(rgba=_rgb(hsv) + (1.0,), texture=texture, specular=float(rng.uniform(0.05, 0.6)),
                shininess=float(rng.uniform(0.05, 0.8)))


# --- single parts (body frame, centred) ------------------------------------------------------------------

def _box(rng, hsv, cfg, half=None, pos=(0.0, 0.0, 0.0)) -> PartSpec:
    half = half if half is not None else (rng.uniform(0.02, 0.05), rng.uniform(0.02, 0.05), rng.uniform(0.015, 0.05))
    return PartSpec("box", size=half, pos=pos, **_part_look(rng, hsv, cfg, True))


def _cylinder(rng, hsv, cfg, radius=None, half_h=None, pos=(0.0, 0.0, 0.0)) -> PartSpec:
    radius = radius if radius is not None else rng.uniform(0.02, 0.04)
    half_h = half_h if half_h is not None else rng.uniform(0.02, 0.055)
    return PartSpec("cylinder", size=(radius, half_h), pos=pos, **_part_look(rng, hsv, cfg, True))


def _hull(rng, hsv, cfg) -> PartSpec:
    """A random convex mesh: the hull of up to ``max_hull_vertices`` points in an ellipsoid, flat face down."""
    n = int(rng.integers(8, cfg.max_hull_vertices + 1))
    radii = rng.uniform([0.02, 0.02, 0.015], [0.045, 0.045, 0.04])
    d = rng.normal(size=(n, 3))
    pts = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.6, 1.0, (n, 1)) * radii
    hull = ConvexHull(pts)
    # Rest it on its largest facet so it settles quickly instead of rolling.
    normal = hull.equations[np.argmax(_facet_areas(hull)), :3]
    R = _rotation_onto(normal, np.array([0.0, 0.0, -1.0]))
    v = pts[hull.vertices] @ R.T
    v -= v.mean(axis=0)
    return PartSpec("mesh", vertices=v, **_part_look(rng, hsv, cfg, False))


def _facet_areas(hull: ConvexHull) -> np.ndarray:
    tri = hull.points[hull.simplices]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def _rotation_onto(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation matrix taking unit vector ``a`` onto unit vector ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -0.999999:
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


_RING = 10  # vertices of a ring of a solid of revolution


def _revolved(rng, hsv, cfg) -> PartSpec:
    """A solid of revolution as a mesh: a can, a bottle with a neck, or a bowl widening upwards, 10 vertices a ring.
    With probability ``cfg.p_hollow`` a can or bowl is an open container (a cup, a bowl) whose inside renders;
    otherwise its hull is the collision and the rendered shape."""
    kind = rng.integers(3)
    r, h = rng.uniform(0.025, 0.06), rng.uniform(0.04, 0.2)
    if kind == 0:  # can
        profile = [(0.0, r), (h, r)]
    elif kind == 1:  # bottle: body, shoulder, neck
        neck = r * rng.uniform(0.3, 0.6)
        profile = [(0.0, r), (0.6 * h, r), (0.8 * h, neck), (h, neck)]
    else:  # bowl
        h = min(h, 1.2 * r)
        profile = [(0.0, r * rng.uniform(0.4, 0.7)), (0.5 * h, r * 0.9), (h, r * rng.uniform(1.2, 1.6))]
    faces = ()
    if kind != 1 and cfg.p_hollow > 0 and rng.uniform() < cfg.p_hollow:
        wall = rng.uniform(0.003, min(0.008, 0.4 * profile[0][1]))
        profile = profile + [(max(z, wall), rad - wall) for z, rad in reversed(profile)]
        faces = _open_surface(len(profile))
    a = np.linspace(0, 2 * np.pi, _RING, endpoint=False)
    v = np.array([(rad * np.cos(t), rad * np.sin(t), z) for z, rad in profile for t in a])
    if faces:
        v = np.concatenate([v, [(0.0, 0.0, 0.0), (0.0, 0.0, profile[-1][0])]])
    v -= [0.0, 0.0, 0.5 * h]
    return PartSpec("mesh", vertices=v, faces=faces, **_part_look(rng, hsv, cfg, False))


def _open_surface(rings: int) -> tuple[tuple[int, int, int], ...]:
    """Triangles of a container open at the top, from ``rings`` rings of ``_RING`` vertices (the outer wall from the
    bottom up, then the inner wall from the rim down) and two centres after them (the outer and the inner floor):
    the band between each ring and the next (the rim is the band from the outer to the inner top) and the two
    floors."""
    n, bottom, floor = _RING, rings * _RING, rings * _RING + 1
    faces = []
    for k in range(rings - 1):
        for i in range(n):
            j = (i + 1) % n
            p, q, r, s = k * n + i, k * n + j, (k + 1) * n + i, (k + 1) * n + j
            faces += [(p, q, s), (p, s, r)]
    for i in range(n):
        j = (i + 1) % n
        faces += [(bottom, j, i), (floor, (rings - 1) * n + i, (rings - 1) * n + j)]
    return tuple(faces)


def _flat(rng, hsv, cfg) -> PartSpec:
    """A thin flat object, 3–12 mm thick: a box (a book, a phone, a tray) or a disc (a plate, a coaster)."""
    half_h = rng.uniform(0.0015, 0.006)
    if rng.uniform() < 0.6:
        return _box(rng, hsv, cfg, half=(rng.uniform(0.025, 0.06), rng.uniform(0.02, 0.05), half_h))
    return _cylinder(rng, hsv, cfg, radius=rng.uniform(0.025, 0.055), half_h=half_h)


def _single(rng, hsv, cfg) -> PartSpec:
    if cfg.p_flat > 0 and rng.uniform() < cfg.p_flat:
        return _flat(rng, hsv, cfg)
    shape = rng.choice(4, p=np.asarray(cfg.shape_weights) / np.sum(cfg.shape_weights))
    return (_box, _cylinder, _hull, _revolved)[shape](rng, hsv, cfg)


def _xy_radius(part: PartSpec) -> float:
    if part.shape == "mesh":
        return float(np.max(np.linalg.norm(np.asarray(part.vertices)[:, :2], axis=1)))
    r = np.hypot(part.size[0], part.size[1]) if part.shape == "box" else part.size[0]
    return float(r + np.hypot(part.pos[0], part.pos[1]))


# --- groups (group frame: origin on the table top, z up) ------------------------------------------------

def _group_isolated(rng, cfg):
    part = _single(rng, _random_hsv(rng), cfg)
    return [([part], (0.0, 0.0, part.extent_below() + 0.002), ISOLATED)]


def _group_flush(rng, cfg):
    """Two boxes face to face with a hair-line seam, the same or a similar colour, similar sizes."""
    hsv = _random_hsv(rng)
    hy, hz = rng.uniform(0.025, 0.05), rng.uniform(0.02, 0.05)
    a = _box(rng, hsv, cfg, half=(rng.uniform(0.02, 0.045), hy, hz))
    same = rng.uniform() < cfg.p_flush_same_colour
    b = _box(rng, hsv if same else _shade(hsv, rng, 0.08), cfg,
             half=(rng.uniform(0.02, 0.045), hy * rng.uniform(0.85, 1.0), hz + rng.uniform(-0.012, 0.012)))
    if same and cfg.flush_same_look:
        b = dataclasses.replace(b, texture=a.texture, specular=a.specular, shininess=a.shininess)
    gap = rng.uniform(0.0005, 0.0015)
    off = rng.uniform(-0.008, 0.008)
    return [([a], (-a.size[0] - gap / 2, 0.0, a.size[2] + 0.001), FLUSH),
            ([b], (b.size[0] + gap / 2, off, b.size[2] + 0.001), FLUSH)]


def _group_stack(rng, cfg):
    """2–3 boxes or cylinders, each resting on the one below, slightly offset, shrinking upwards."""
    out, z = [], 0.0
    top_half = (rng.uniform(0.035, 0.055), rng.uniform(0.035, 0.055))
    for _ in range(int(rng.integers(2, 4))):
        hsv = _random_hsv(rng)
        hz = rng.uniform(0.012, 0.035)
        if rng.uniform() < 0.7:
            part = _box(rng, hsv, cfg, half=(top_half[0], top_half[1], hz))
        else:
            part = _cylinder(rng, hsv, cfg, radius=min(top_half), half_h=hz)
        off = rng.uniform(-0.006, 0.006, 2)
        out.append(([part], (off[0], off[1], z + hz + 0.001), STACK))
        z += 2 * hz + 0.001
        top_half = (top_half[0] * rng.uniform(0.6, 0.95), top_half[1] * rng.uniform(0.6, 0.95))
    return out


def _group_two_part(rng, cfg):
    """One rigid body of two differently coloured parts: a lid on a box, a cap on a can, or two fused blocks."""
    hsv = _random_hsv(rng)
    other = np.array([(hsv[0] + rng.uniform(0.25, 0.75)) % 1.0, rng.uniform(0.3, 0.9), rng.uniform(0.35, 0.95)])
    variant = rng.integers(3)
    if variant == 0:  # lid on a box: same footprint, thin top
        hx, hy = rng.uniform(0.025, 0.05), rng.uniform(0.025, 0.05)
        hz, lid = rng.uniform(0.02, 0.045), rng.uniform(0.004, 0.012)
        parts = [_box(rng, hsv, cfg, half=(hx, hy, hz), pos=(0, 0, -lid)),
                 _box(rng, other, cfg, half=(hx, hy, lid), pos=(0, 0, hz))]
    elif variant == 1:  # cap on a can
        r, hz = rng.uniform(0.02, 0.04), rng.uniform(0.025, 0.055)
        cap_r, cap_h = r * rng.uniform(0.5, 1.0), rng.uniform(0.006, 0.015)
        parts = [_cylinder(rng, hsv, cfg, radius=r, half_h=hz, pos=(0, 0, -cap_h)),
                 _cylinder(rng, other, cfg, radius=cap_r, half_h=cap_h, pos=(0, 0, hz))]
    else:  # two fused blocks side by side, like a flush pair that never comes apart
        hy, hz = rng.uniform(0.025, 0.045), rng.uniform(0.02, 0.045)
        ha, hb = rng.uniform(0.02, 0.04), rng.uniform(0.02, 0.04)
        parts = [_box(rng, hsv, cfg, half=(ha, hy, hz), pos=(-ha, 0, 0)),
                 _box(rng, other, cfg, half=(hb, hy, hz), pos=(hb, 0, 0))]
    below = max(p.extent_below() for p in parts)
    return [(parts, (0.0, 0.0, below + 0.002), TWO_PART)]


_GROUPS = {ISOLATED: _group_isolated, FLUSH: _group_flush, STACK: _group_stack, TWO_PART: _group_two_part}


def _group_radius(members) -> float:
    """The xy radius (m) of a group around its origin."""
    return max(max(_xy_radius(p) for p in parts) + np.hypot(*pos[:2]) for parts, pos, _ in members)


def _part_top(part: PartSpec) -> float:
    if part.shape == "mesh":
        return float(np.max(np.asarray(part.vertices)[:, 2]) + part.pos[2])
    return (part.size[2] if part.shape == "box" else part.size[1]) + part.pos[2]


def _scaled_part(part: PartSpec, s: float) -> PartSpec:
    return dataclasses.replace(part, size=tuple(s * v for v in part.size), pos=tuple(s * v for v in part.pos),
                               vertices=np.asarray(part.vertices) * s if part.shape == "mesh" else ())


def _scaled_group(rng, members, cfg: SceneConfig):
    """``members`` scaled by a log-uniform factor of ``cfg.size_scale`` (capped by ``cfg.max_group_size``); the
    default range (1, 1) draws nothing, so scenes of the default configuration do not change."""
    lo, hi = cfg.size_scale
    if lo == hi == 1.0:
        return members
    s = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    half = _group_radius(members)
    top = max(max(_part_top(p) for p in parts) + pos[2] for parts, pos, _ in members)
    s = min(s, max(1.0, cfg.max_group_size[0] / half), max(1.0, cfg.max_group_size[1] / top))
    scaled = [([_scaled_part(p, s) for p in parts], tuple(s * v for v in pos), tag) for parts, pos, tag in members]
    return _with_seam(scaled, _seam(members)) if members[0][2] == FLUSH else scaled


def _seam(members) -> float:
    """The gap (m) between a flush pair's facing sides (the pair lies along the group's x axis)."""
    (a,), pos_a, _ = members[0]
    (b,), pos_b, _ = members[1]
    return (pos_b[0] - b.size[0]) - (pos_a[0] + a.size[0])


def _with_seam(pair, seam: float):
    """The flush ``pair`` moved together along x so that its seam is ``seam`` metres (the unscaled one): a
    hair-line at every size, not a gap that grows with the boxes."""
    shift = (_seam(pair) - seam) / 2
    return [(parts, (pos[0] + (shift if k == 0 else -shift),) + tuple(pos[1:]), tag)
            for k, (parts, pos, tag) in enumerate(pair)]


# --- whole scene ----------------------------------------------------------------------------------------

def _sample_environment(rng, cfg: SceneConfig) -> dict:
    th = cfg.table_height
    if rng.uniform() < 0.6:  # wood
        table_hsv = np.array([rng.uniform(0.05, 0.11), rng.uniform(0.3, 0.6), rng.uniform(0.4, 0.75)])
    else:  # grey to white laminate
        table_hsv = np.array([rng.uniform(), rng.uniform(0.0, 0.1), rng.uniform(0.45, 0.9)])
    texture = None
    if rng.uniform() < 0.7:
        texture = TextureSpec(builtin=str(rng.choice(["checker", "flat"])), rgb1=_rgb(table_hsv),
                              rgb2=_rgb(_shade(table_hsv, rng, 0.06)), random=float(rng.uniform(0.01, 0.08)),
                              markrgb=_rgb(_shade(table_hsv, rng, 0.2)), repeat=(float(rng.integers(2, 12)),) * 2)
    table = TableSpec(height=th, rgba=_rgb(table_hsv) + (1.0,), texture=texture,
                      floor_rgba=_rgb([rng.uniform(), rng.uniform(0, 0.3), rng.uniform(0.15, 0.4)]) + (1.0,))
    lookat = (float(rng.uniform(-1, 1) * cfg.lookat_jitter), float(rng.uniform(-1, 1) * cfg.lookat_jitter), th)
    camera = CameraPose(lookat=lookat, distance=float(rng.uniform(*cfg.camera_distance)),
                        azimuth_deg=float(rng.uniform(*cfg.camera_azimuth_deg)),
                        elevation_deg=float(rng.uniform(*cfg.camera_elevation_deg)))
    lights = []
    for k in range(1 + int(rng.uniform() < 0.5)):
        az, el = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(50, 85))
        direction = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        pos = np.array([0.0, 0.0, th]) - 1.5 * direction
        warmth = rng.uniform(-0.08, 0.08)
        level = rng.uniform(0.45, 0.85) if k == 0 else rng.uniform(0.15, 0.35)
        lights.append(LightSpec(pos=pos, dir=direction, diffuse=(level + warmth, level, level - warmth),
                                specular=(rng.uniform(0.1, 0.3),) * 3, castshadow=k == 0))
    return dict(table=table, camera=camera, lights=tuple(lights), ambient=(float(rng.uniform(0.1, 0.3)),) * 3,
                headlight=(float(rng.uniform(0.1, 0.35)),) * 3)


def _sample_objects(rng, cfg: SceneConfig) -> tuple[list[ObjectSpec], bool]:
    """Objects in world poses (not yet settled), and whether the scene is clutter."""
    clutter = rng.uniform() < cfg.p_clutter
    weights = np.asarray(cfg.group_weights) / np.sum(cfg.group_weights)
    if clutter:  # groups until the object count is reached, packed closely
        target = int(rng.integers(cfg.clutter_objects[0], cfg.clutter_objects[1] + 1))
        max_groups, half, sep = 2 * target, cfg.clutter_half, 0.004  # spare groups for placement failures
    else:  # a few well separated groups
        max_groups = int(rng.integers(cfg.sparse_groups[0], cfg.sparse_groups[1] + 1))
        target, half, sep = 3 * max_groups, cfg.workspace_half, 0.03  # a group has <= 3 objects: no cap
    placed: list[tuple[np.ndarray, float]] = []
    objects: list[ObjectSpec] = []
    for g in range(max_groups):
        if len(objects) >= target:
            break
        kind = GROUP_KINDS[rng.choice(len(GROUP_KINDS), p=weights)]
        members = _GROUPS[kind](rng, cfg)
        if len(objects) + len(members) > target:
            members = _GROUPS[ISOLATED](rng, cfg)
        members = _scaled_group(rng, members, cfg)
        yaw = rng.uniform(0, 2 * np.pi)
        radius = _group_radius(members)
        centre = None
        for _ in range(200):
            c = rng.uniform(-1, 1, 2) * np.asarray(half)
            if all(np.linalg.norm(c - pc) > radius + pr + sep for pc, pr in placed):
                centre = c
                break
        if centre is None:
            continue
        placed.append((centre, radius))
        cz, sz = np.cos(yaw), np.sin(yaw)
        for parts, (x, y, z), tag in members:
            world = (centre[0] + cz * x - sz * y, centre[1] + sz * x + cz * y, cfg.table_height + z)
            objects.append(ObjectSpec(name=f"obj{len(objects):02d}", parts=tuple(parts), pos=world,
                                      quat=_yaw_quat(yaw), density=float(rng.uniform(250, 700)),
                                      friction=float(rng.uniform(0.45, 0.8)), group=g, tags=(tag,)))
    return objects, clutter


def _keep_mask(sm: SceneModel, camera: CameraConfig, cfg: SceneConfig) -> np.ndarray:
    """Which objects stay: on the table top, centred well inside the image, and visible."""
    scene, poses = sm.scene, sm.object_poses()
    t = scene.table
    on_table = ((poses[:, 2] > t.height) & (np.abs(poses[:, 0]) < t.half_size[0])
                & (np.abs(poses[:, 1]) < t.half_size[1]))
    T_wc = np.linalg.inv(scene.camera.matrix)
    pc = poses[:, :3] @ T_wc[:3, :3].T + T_wc[:3, 3]
    K = camera.intrinsics
    uv = project(np.where(pc[:, 2:3] > 0.05, pc, [[0.0, 0.0, 1.0]]), K) / [K.width, K.height]
    in_view = (pc[:, 2] > 0.05) & np.all((uv > cfg.view_margin) & (uv < 1 - cfg.view_margin), axis=1)
    visible = sm.visible_counts(camera)[1:] >= cfg.min_visible_rays
    return on_table & in_view & visible


def _object_distance(sm: SceneModel, i: int, j: int) -> float:
    m, d = sm.model, sm.data
    geoms_i = [g for g in range(m.ngeom) if sm.geom_label[g] == i + 1 and m.geom_contype[g]]
    geoms_j = [g for g in range(m.ngeom) if sm.geom_label[g] == j + 1 and m.geom_contype[g]]
    return min(mujoco.mj_geomDistance(m, d, a, b, 0.05, None) for a in geoms_i for b in geoms_j)


def _validated_tags(sm: SceneModel) -> list[tuple[str, ...]]:
    """Each object's tags after settling: a flush pair or stack counts only if its members still touch."""
    objs, poses = sm.scene.objects, sm.object_poses()
    n = len(objs)
    dist = np.full((n, n), np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            if np.linalg.norm(poses[i, :2] - poses[j, :2]) < 0.25:
                dist[i, j] = dist[j, i] = _object_distance(sm, i, j)
    touching = dist < TOUCH_DISTANCE
    tags = []
    for i, o in enumerate(objs):
        mates = [j for j in range(n) if j != i and objs[j].group == o.group and touching[i, j]]
        t = set()
        if FLUSH in o.tags and mates:
            t.add(FLUSH)
        if STACK in o.tags and any(abs(poses[j, 2] - poses[i, 2]) > 0.01 for j in mates):
            t.add(STACK)
        if sum(p.collide for p in o.parts) >= 2:
            t.add(TWO_PART)
        if not touching[i].any():
            t.add(ISOLATED)
        tags.append(tuple(sorted(t)))
    return tags


def _settle_and_filter(draft: SceneSpec, camera: CameraConfig, cfg: SceneConfig) -> SceneSpec | None:
    spec = draft
    for _ in range(MAX_FILTER_ROUNDS):
        if not spec.objects:
            return None
        sm = SceneModel(spec, camera)
        sm.settle(SETTLE_TIME)
        if sm.object_contacts()[1] > MAX_PENETRATION:
            return None
        keep = _keep_mask(sm, camera, cfg)
        settled = sm.with_settled_poses()
        if keep.all():
            tags = _validated_tags(sm)
            objs = tuple(dataclasses.replace(o, tags=t) for o, t in zip(settled.objects, tags))
            clutter = CLUTTER in draft.tags and len(objs) >= cfg.clutter_objects[0]
            scene_tags = set().union(*tags) | ({CLUTTER} if clutter else set())
            return dataclasses.replace(settled, objects=objs, tags=tuple(scene_tags))
        spec = dataclasses.replace(settled, objects=tuple(o for o, k in zip(settled.objects, keep) if k),
                                   settled=False)
    return None


def generate_scene(seed: int, config: SceneConfig = SceneConfig(), camera: CameraConfig = CameraConfig()) -> SceneSpec:
    """A settled random scene, a pure function of its arguments (``camera`` only sets the field of view used
    to drop objects that are out of view). Raises :class:`EmptySceneError` if ``config.max_attempts``
    samples all end empty."""
    for attempt in range(config.max_attempts):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), attempt]))
        env = _sample_environment(rng, config)
        objects, clutter = _sample_objects(rng, config)
        draft = SceneSpec(objects=tuple(objects), tags=(CLUTTER,) if clutter else (), seed=int(seed), **env)
        spec = _settle_and_filter(draft, camera, config)
        if spec is not None:
            return spec
    raise EmptySceneError(f"no valid scene for seed {seed} in {config.max_attempts} attempts")


def ambiguity_counts(seeds, config: SceneConfig = SceneConfig(), camera: CameraConfig = CameraConfig()) -> dict:
    """How many of the scenes generated from ``seeds`` carry each ambiguity tag, plus ``scenes`` and ``objects``
    totals."""
    counts = {"scenes": 0, "objects": 0, **{t: 0 for t in AMBIGUITY_TAGS}}
    for seed in seeds:
        spec = generate_scene(seed, config, camera)
        counts["scenes"] += 1
        counts["objects"] += len(spec.objects)
        for t in spec.tags:
            counts[t] += 1
    return counts
