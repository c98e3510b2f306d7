"""Domain-randomised training views for the learned segmenter: many renderings of each settled scene.

Physics settling is the cost of a scene (about 1.5 s); rendering is cheap. So :func:`training_views` settles one
scene drawn with a wide :class:`~eos_pomdp.sim.config.SceneConfig` (1–20 objects, revolved shapes such as cans,
bottles and bowls, large and thin objects) and renders it ``views`` times, each view with its own

- camera: distance, elevation, azimuth, look-at point and focal length;
- light: direction, colour and level of each light, ambient and headlight;
- appearance: every textured part gets a procedural texture (noise, stripes, printed-label-like patches) or a
  crop of one of scikit-image's sample photographs; colours are jittered;
- surroundings: the table's extents (a round table at times), and furniture and a wall beyond it (static boxes,
  background in the labels), as the chairs, shelves and walls behind a real table;
- sensor: the depth-noise model with randomised magnitudes plus holes of real structured-light sensors (blobs,
  dark and glossy surfaces, far borders of the table).

Each view is returned with its ground-truth labels, intrinsics and the table plane in the camera frame (for
training targets only: the segmenter itself fits the plane). Everything is a pure function of ``seed``.
"""

from __future__ import annotations

import dataclasses
import time
from functools import lru_cache
from pathlib import Path

import cv2
import mujoco
import numpy as np

from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError, EmptySceneError
from eos_pomdp.sim.config import CameraConfig, NoiseConfig, SceneConfig
from eos_pomdp.sim.generate import generate_scene
from eos_pomdp.sim.model import SceneModel, _rotation_quat
from eos_pomdp.sim.noise import apply_depth_noise, apply_outline_artefacts, apply_rgb_noise
from eos_pomdp.sim.pushed import pushed_views, table_plane
from eos_pomdp.sim.spec import BackdropBox, CameraPose, SceneSpec, TableSpec, TextureSpec

#: Scenes of the randomised development views: denser and more varied than the benchmark's, with revolved shapes,
#: seen from a wider range of viewpoints; the benchmark's mix of groups.
RANDOMIZED_SCENES = SceneConfig(p_clutter=0.55, clutter_objects=(2, 20), sparse_groups=(1, 6),
                                shape_weights=(0.3, 0.15, 0.2, 0.35), size_scale=(0.8, 2.2), p_textured=0.75,
                                workspace_half=(0.2, 0.16), clutter_half=(0.17, 0.14),
                                camera_distance=(0.4, 1.0), camera_elevation_deg=(30.0, 85.0),
                                camera_azimuth_deg=(-160.0, -20.0), view_margin=0.0, min_visible_rays=1)
#: Scenes for training: the same with more flush pairs, of one colour more often (and then alike through every
#: randomisation), so that a large box is not always one object, with open containers (half the cans and bowls) and
#: thin flat objects (docs/segmenter.md).
TRAINING_SCENES = dataclasses.replace(RANDOMIZED_SCENES, group_weights=(0.25, 0.35, 0.2, 0.2), p_flush_same_colour=0.7,
                                      flush_same_look=True, p_hollow=0.5, p_flat=0.08)
#: Scenes of the plain share of the training views (``TrainingDataConfig.p_plain``): the benchmark's object sizes
#: and mix of groups, on the benchmark's table with nothing beyond it, as the shipped weights' views were drawn.
PLAIN_TRAINING_SCENES = dataclasses.replace(RANDOMIZED_SCENES, size_scale=(1.0, 1.0))


@dataclasses.dataclass(frozen=True)
class TrainingDataConfig:
    """How training views are drawn. ``views``: renderings per settled scene; ``width``/``height``: image size;
    ``focal_scale``: range of the focal length relative to the D435-like default; ``depth_noise_scale``: range of
    the factor on the noise model's magnitudes; ``correlated_fraction``: range of the share of the depth noise that
    is spatially correlated and ``correlation_angle`` of its length (:class:`~eos_pomdp.sim.config.NoiseConfig`;
    both drawn per view from a generator of their own, so that the rest of a view is the same whatever the
    ranges); ``p_holes``: probability of blob-shaped holes in a view;
    ``table_half``: ranges of the table's half extents (x, y), ``p_round``: probability of a round table;
    ``backdrop``: the range of the number of pieces of furniture beyond the table; ``p_wall``: probability of a
    wall behind it; ``p_plain``: probability that a scene is drawn plain instead
    (:data:`PLAIN_TRAINING_SCENES` on the benchmark's table, with no surroundings; views, appearance and sensor
    randomised as for the others), decided by a generator of its own so that the other scenes stay as drawn;
    ``p_contact_shadow``: probability that a view darkens the seams where two objects touch (the thin shadow a
    real contact shows and a rasteriser does not: a hair-line gap is narrower than a pixel), drawn by a generator
    of its own; ``p_benchmark``: probability that a scene is drawn as ``bench embodied`` draws and observes its
    scenes instead, and seen before and after each of ``benchmark_pushes`` random pushes
    (:func:`~eos_pomdp.sim.pushed.pushed_views`: the benchmark's look, not randomised; ``benchmark_pushes + 1``
    views), decided by a generator of its own; ``flying_px``: the range (inclusive) of the width in pixels of
    each view's band of flying pixels, ``flying_share`` of their probability and ``skirt_px`` of the width of its
    skirts (:class:`~eos_pomdp.sim.config.NoiseConfig`), drawn by a generator of their own (the default draws
    none)."""

    views: int = 8
    width: int = 320
    height: int = 240
    scene: SceneConfig = TRAINING_SCENES
    focal_scale: tuple[float, float] = (0.8, 1.25)
    depth_noise_scale: tuple[float, float] = (0.5, 3.0)
    correlated_fraction: tuple[float, float] = (0.8, 1.0)
    correlation_angle: tuple[float, float] = (0.011, 0.02)
    p_holes: float = 0.5
    table_half: tuple[tuple[float, float], tuple[float, float]] = ((0.35, 0.7), (0.3, 0.55))
    p_round: float = 0.3
    backdrop: tuple[int, int] = (0, 4)
    p_wall: float = 0.4
    p_plain: float = 0.0
    p_contact_shadow: float = 0.7
    p_benchmark: float = 0.0
    benchmark_pushes: int = 3
    flying_px: tuple[int, int] = (0, 0)
    flying_share: tuple[float, float] = (0.3, 1.0)
    skirt_px: tuple[int, int] = (0, 0)

    def __post_init__(self):
        if not 0 <= self.flying_px[0] <= self.flying_px[1] or not 0 <= self.skirt_px[0] <= self.skirt_px[1] or not (
                0 <= self.flying_share[0] <= self.flying_share[1] <= 1):
            raise ConfigError("TrainingDataConfig.flying_px and skirt_px must be ranges of widths >= 0 and "
                              f"flying_share one of probabilities, got {self.flying_px}, {self.skirt_px}, "
                              f"{self.flying_share}")
        if self.views < 1:
            raise ConfigError(f"TrainingDataConfig.views must be >= 1, got {self.views}")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ConfigError(f"training image size must be 16..4096 pixels, got {self.width}x{self.height}")
        if not 0 <= self.backdrop[0] <= self.backdrop[1] or not (0 <= self.p_wall <= 1 and 0 <= self.p_round <= 1):
            raise ConfigError("TrainingDataConfig.backdrop must be a range of counts >= 0, p_wall and p_round in "
                              "[0, 1]")
        if not 0 <= self.p_contact_shadow <= 1:
            raise ConfigError(f"TrainingDataConfig.p_contact_shadow must lie in [0, 1], got {self.p_contact_shadow}")
        if not 0 <= self.p_benchmark <= 1 or self.benchmark_pushes < 0:
            raise ConfigError("TrainingDataConfig.p_benchmark (the share of scenes seen as the benchmark sees them) "
                              f"must lie in [0, 1] and benchmark_pushes be >= 0, got {self.p_benchmark}, "
                              f"{self.benchmark_pushes}")
        if not 0 <= self.p_plain <= 1:
            raise ConfigError(f"TrainingDataConfig.p_plain (the plain share of the scenes) must lie in [0, 1], got "
                              f"{self.p_plain}")
        if any(not 0.3 <= lo <= hi for lo, hi in self.table_half):
            raise ConfigError("TrainingDataConfig.table_half must be ranges from 0.3 m up (the objects stand within "
                              f"about 0.3 m of the centre), got {self.table_half}")
        for name in ("focal_scale", "depth_noise_scale"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ConfigError(f"TrainingDataConfig.{name} must be an interval of positive numbers")
        if not 0 <= self.correlated_fraction[0] <= self.correlated_fraction[1] <= 1 or not (
                0 < self.correlation_angle[0] <= self.correlation_angle[1]):
            raise ConfigError("TrainingDataConfig.correlated_fraction must be a range within [0, 1] and "
                              f"correlation_angle one of positive angles, got {self.correlated_fraction}, "
                              f"{self.correlation_angle}")


@dataclasses.dataclass(frozen=True, eq=False)
class TrainingView:
    """``rgb`` H×W×3 uint8, ``depth`` H×W float32 metres (noisy, 0 = missing), ``label`` H×W uint8 instance ids
    (0 = background), ``K``, ``plane`` (4,): the table plane ``n·p + d = 0`` in the camera frame (n towards the
    camera), ground truth for the training targets."""

    rgb: np.ndarray
    depth: np.ndarray
    label: np.ndarray
    K: Intrinsics
    plane: np.ndarray


# --- appearance ---------------------------------------------------------------------------------------------

@lru_cache(maxsize=1)
def _photos() -> tuple[np.ndarray, ...]:
    from skimage import data

    out = []
    for name in ("astronaut", "coffee", "chelsea", "rocket", "hubble_deep_field", "immunohistochemistry",
                 "colorwheel", "camera", "coins", "page", "text", "brick", "grass", "gravel", "moon"):
        im = getattr(data, name)()
        out.append(np.repeat(im[..., None], 3, axis=2) if im.ndim == 2 else im[..., :3])
    return tuple(out)


def _pattern(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """One h×w×3 uint8 texture: a photo crop, stripes, smooth noise, or a label-like print on a base colour."""
    kind = rng.integers(4)
    base = rng.uniform(0, 255, 3)
    if kind == 0:
        photo = _photos()[rng.integers(len(_photos()))]
        ph, pw = photo.shape[:2]
        s = rng.uniform(0.2, 1.0)
        ch, cw = max(8, int(ph * s)), max(8, int(pw * s))
        y, x = rng.integers(0, ph - ch + 1), rng.integers(0, pw - cw + 1)
        img = cv2.resize(photo[y:y + ch, x:x + cw], (w, h), interpolation=cv2.INTER_AREA).astype(np.float64)
    elif kind == 1:
        period = rng.uniform(4, 40)
        angle = rng.uniform(0, np.pi)
        yy, xx = np.mgrid[0:h, 0:w]
        t = (np.cos(angle) * xx + np.sin(angle) * yy) / period
        other = rng.uniform(0, 255, 3)
        img = np.where((t % 1.0 < rng.uniform(0.2, 0.8))[..., None], base, other)
    elif kind == 2:
        small = rng.uniform(-1, 1, (int(rng.integers(2, 12)), int(rng.integers(2, 12)), 3))
        img = base + rng.uniform(20, 90) * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    else:
        img = np.broadcast_to(base, (h, w, 3)).copy()
        for _ in range(int(rng.integers(1, 6))):
            y0, x0 = rng.integers(0, h), rng.integers(0, w)
            y1, x1 = min(h, y0 + rng.integers(h // 8, h // 2 + 2)), min(w, x0 + rng.integers(w // 8, w // 2 + 2))
            img[y0:y1, x0:x1] = rng.uniform(0, 255, 3)
            for _ in range(int(rng.integers(0, 8))):  # lines of "text"
                ty = rng.integers(y0, max(y0 + 1, y1))
                img[ty:ty + 2, x0:x1] = rng.uniform(0, 80, 3)
    img = img + rng.normal(0, rng.uniform(0, 8), img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _randomise_textures(model: mujoco.MjModel, rng: np.random.Generator, skip: set[int]) -> None:
    """Overwrite every texture's texels (except ``skip``) with a random pattern, before any renderer uploads
    them."""
    for t in range(model.ntex):
        if t in skip or model.tex_nchannel[t] != 3:
            continue
        h, w = int(model.tex_height[t]), int(model.tex_width[t])
        adr = int(model.tex_adr[t])
        model.tex_data[adr:adr + h * w * 3] = _pattern(rng, h, w).ravel()


def _jitter_colours(model: mujoco.MjModel, rng: np.random.Generator) -> None:
    rgb = model.mat_rgba[:, :3]
    gain = rng.uniform(0.75, 1.25, (len(rgb), 1)) * rng.uniform(0.9, 1.1, (len(rgb), 3))
    model.mat_rgba[:, :3] = np.clip(rgb * gain, 0, 1)
    model.mat_specular[:] = rng.uniform(0.0, 0.8, model.nmat)
    model.mat_shininess[:] = rng.uniform(0.0, 0.9, model.nmat)


def _look_groups(model: mujoco.MjModel, spec: SceneSpec) -> list[list[int]]:
    """Materials of object parts that share one look (a flush pair of one colour): lists of material ids, the
    first of each the one the others copy."""
    groups: dict = {}
    for obj in spec.objects:
        for j, part in enumerate(obj.parts):
            key = (part.rgba, part.texture, part.specular, part.shininess)
            groups.setdefault(key, []).append(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL,
                                                                f"{obj.name}_p{j}_mat"))
    return [g for g in groups.values() if len(g) > 1]


def _share_texels(model: mujoco.MjModel, groups: list[list[int]]) -> None:
    """Give every material of a group the randomised texels of its first (before a renderer uploads them)."""
    role = mujoco.mjtTextureRole.mjTEXROLE_RGB
    for first, *rest in groups:
        src = int(model.mat_texid[first, role])
        for m in rest:
            dst = int(model.mat_texid[m, role])
            if src >= 0 and dst >= 0:
                n = int(model.tex_height[src] * model.tex_width[src] * model.tex_nchannel[src])
                model.tex_data[model.tex_adr[dst]:model.tex_adr[dst] + n] = model.tex_data[
                    model.tex_adr[src]:model.tex_adr[src] + n]


def _share_colours(model: mujoco.MjModel, groups: list[list[int]]) -> None:
    """Give every material of a group the jittered colour and gloss of its first."""
    for first, *rest in groups:
        model.mat_rgba[rest] = model.mat_rgba[first]
        model.mat_specular[rest], model.mat_shininess[rest] = model.mat_specular[first], model.mat_shininess[first]


def _randomise_lights(model: mujoco.MjModel, rng: np.random.Generator, table_height: float) -> None:
    for k in range(model.nlight):
        az, el = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(35, 89))
        d = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        model.light_dir[k] = d
        model.light_pos[k] = np.array([0.0, 0.0, table_height]) - rng.uniform(1.0, 2.5) * d
        level = rng.uniform(0.2, 0.9)
        model.light_diffuse[k] = np.clip(level * rng.uniform(0.85, 1.15, 3), 0, 1)
    model.vis.headlight.ambient[:] = rng.uniform(0.05, 0.4)
    model.vis.headlight.diffuse[:] = rng.uniform(0.05, 0.45)


def _place_camera(model: mujoco.MjModel, cam: int, rng: np.random.Generator, cfg: TrainingDataConfig,
                  table_height: float) -> tuple[np.ndarray, Intrinsics]:
    """A random viewpoint: camera->world 4×4 and the intrinsics of the view."""
    sc = cfg.scene
    jitter = np.array([*rng.uniform(-0.08, 0.08, 2), 0.0])
    pose = CameraPose(lookat=tuple(np.array([0.0, 0.0, table_height]) + jitter),
                      distance=float(rng.uniform(*sc.camera_distance)),
                      azimuth_deg=float(rng.uniform(*sc.camera_azimuth_deg)),
                      elevation_deg=float(rng.uniform(*sc.camera_elevation_deg)))
    T = pose.matrix
    roll = rng.uniform(-0.08, 0.08)  # a slightly rolled camera
    c, s = np.cos(roll), np.sin(roll)
    T[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    f = CameraConfig(width=cfg.width, height=cfg.height).focal_px * rng.uniform(*cfg.focal_scale)
    model.cam_pos[cam] = T[:3, 3]
    model.cam_quat[cam] = _rotation_quat(T[:3, :3] @ np.diag([1.0, -1.0, -1.0]))
    model.cam_fovy[cam] = np.degrees(2.0 * np.arctan(0.5 * cfg.height / f))
    K = Intrinsics(f, f, (cfg.width - 1) / 2.0, (cfg.height - 1) / 2.0, cfg.width, cfg.height)
    return T, K


def _surroundings(rng: np.random.Generator, table: TableSpec, cfg: TrainingDataConfig
                  ) -> tuple[TableSpec, tuple[BackdropBox, ...]]:
    """The table's extents and shape (a round one of the drawn x half extent as its radius), and what stands
    beyond it (:func:`_backdrop`)."""
    (x0, x1), (y0, y1) = cfg.table_half
    half = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
    is_round = bool(rng.uniform() < cfg.p_round)
    table = dataclasses.replace(table, half_size=(half[0],) * 2 if is_round else half, round=is_round)
    return table, _backdrop(rng, table, cfg)


def _backdrop(rng: np.random.Generator, table: TableSpec, cfg: TrainingDataConfig) -> tuple[BackdropBox, ...]:
    """Furniture (boxes 0.2–1.2 m tall, some above the table top) beyond the far side and the ends of the table,
    and maybe a wall behind it: the cameras look from the near side (negative y), so none stands in front."""
    hx, hy = table.half_size
    tex = TextureSpec(builtin="flat")  # a texture for _randomise_textures to paint
    boxes = []
    for _ in range(int(rng.integers(cfg.backdrop[0], cfg.backdrop[1] + 1))):
        half = np.array([*rng.uniform(0.1, 0.4, 2), 0.5 * rng.uniform(0.2, table.height + 0.45)])
        reach = float(np.hypot(half[0], half[1])) + rng.uniform(0.02, 0.5)  # clear of the table at any yaw
        side = rng.integers(3)
        x, y = ((rng.uniform(-hx, hx), hy + reach) if side == 0 else
                ((1 if side == 1 else -1) * (hx + reach), rng.uniform(-hy, hy + 0.5)))
        boxes.append(BackdropBox(pos=(x, y, half[2]), half_size=tuple(half), yaw=rng.uniform(-np.pi, np.pi),
                                 rgba=(*rng.uniform(0, 1, 3), 1.0), texture=tex))
    if rng.uniform() < cfg.p_wall:
        boxes.append(BackdropBox(pos=(0.0, hy + rng.uniform(0.4, 1.5), 1.5), half_size=(3.0, 0.02, 1.5),
                                 rgba=(*rng.uniform(0.3, 1, 3), 1.0), texture=tex))
    return tuple(boxes)


# --- sensor ---------------------------------------------------------------------------------------------------

def _sensor_holes(depth: np.ndarray, rgb: np.ndarray, rng: np.random.Generator, p_holes: float) -> np.ndarray:
    """Holes of a structured-light sensor beyond the noise model: blobs, dark surfaces, a far border."""
    h, w = depth.shape
    out = depth.copy()
    if rng.uniform() < p_holes:
        small = rng.uniform(size=(max(2, h // 16), max(2, w // 16)))
        blobs = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC) > rng.uniform(0.85, 0.98)
        out[blobs] = 0.0
    dark = rgb.mean(axis=2) < rng.uniform(0, 40)
    out[dark & (rng.uniform(size=(h, w)) < rng.uniform(0.2, 0.9))] = 0.0
    if rng.uniform() < 0.3:
        valid = out[out > 0]
        if valid.size:
            out[out > np.quantile(valid, rng.uniform(0.85, 0.99))] = 0.0
    return out


def _contact_shadows(rgb: np.ndarray, depth: np.ndarray, label: np.ndarray, rng: np.random.Generator,
                     p: float) -> np.ndarray:
    """``rgb`` with, with probability ``p``, the seams between touching objects darkened: pixels next to a pixel of
    another object whose (noise-free) depth differs by less than 5 mm, widened to 1–2 pixels, times 0.5–0.9."""
    if not rng.uniform() < p:
        return rgb
    seam = np.zeros(label.shape, bool)
    later, earlier = slice(1, None), slice(None, -1)
    for one, other in (((later,), (earlier,)), ((slice(None), later), (slice(None), earlier))):
        a, b = label[one], label[other]  # each pixel against its neighbour above, then to its left
        touch = (a > 0) & (b > 0) & (a != b) & (np.abs(depth[one] - depth[other]) < 0.005)
        seam[one] |= touch
        seam[other] |= touch
    if rng.uniform() < 0.5:
        seam = cv2.dilate(seam.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & (label > 0)
    out = rgb.astype(np.float32)
    out[seam] *= rng.uniform(0.5, 0.9)
    return np.clip(out, 0, 255).astype(np.uint8)


def _drawn(rng: np.random.Generator, bounds: tuple, integer: bool):
    """A value within ``bounds`` (inclusive integers, or a float interval), drawing nothing when it is one value."""
    lo, hi = bounds
    if lo == hi:
        return lo
    return int(rng.integers(lo, hi + 1)) if integer else float(rng.uniform(lo, hi))


def _noise_config(rng: np.random.Generator, field_rng: np.random.Generator, cfg: TrainingDataConfig,
                  flying_rng: np.random.Generator) -> NoiseConfig:
    """A view's sensor: magnitudes and drop-outs from ``rng``, the correlated share and its length from
    ``field_rng`` (the generator that also draws the correlated field), the flying pixels from ``flying_rng``
    (nothing is drawn where their ranges are one value)."""
    px, share, skirt = (_drawn(flying_rng, cfg.flying_px, integer=True),
                        _drawn(flying_rng, cfg.flying_share, integer=False),
                        _drawn(flying_rng, cfg.skirt_px, integer=True))
    s = rng.uniform(*cfg.depth_noise_scale)
    return NoiseConfig(sigma_base=0.0005 * s, sigma_quadratic=0.0015 * s, edge_dropout=float(rng.uniform(0.3, 0.9)),
                       edge_width_px=int(rng.integers(1, 3)), grazing_deg=float(rng.uniform(70, 85)),
                       random_dropout=float(rng.uniform(0.0, 0.01)), rgb_sigma=float(rng.uniform(0.5, 5.0)),
                       correlated_fraction=float(field_rng.uniform(*cfg.correlated_fraction)),
                       correlation_angle=float(field_rng.uniform(*cfg.correlation_angle)),
                       flying_px=px, flying_share=share, skirt_px=skirt)


# --- views ----------------------------------------------------------------------------------------------------

def training_scene(seed: int, config: TrainingDataConfig = TrainingDataConfig()) -> SceneSpec:
    """The scene of seed ``seed`` with its table and surroundings, before settling: ``config.scene`` with
    :func:`_surroundings`, or with probability ``config.p_plain`` :data:`PLAIN_TRAINING_SCENES` on the
    benchmark's table with nothing beyond it. Raises :class:`EmptySceneError` when the seed yields no scene."""
    camera = CameraConfig(width=config.width, height=config.height)
    plain = np.random.default_rng(np.random.SeedSequence([int(seed), 0x91A1])).uniform() < config.p_plain
    spec = generate_scene(seed, PLAIN_TRAINING_SCENES if plain else config.scene, camera)
    if not spec.objects:
        raise EmptySceneError(f"scene {seed} has no objects")
    if plain:
        return spec
    table, backdrop = _surroundings(np.random.default_rng(np.random.SeedSequence([int(seed), 0xBAC])), spec.table,
                                    config)
    return dataclasses.replace(spec, table=table, backdrop=backdrop)


def _benchmark_views(seed: int, config: TrainingDataConfig) -> list[TrainingView]:
    """The benchmark's scene of seed ``seed`` before and after random pushes (``p_benchmark``)."""
    camera = CameraConfig(width=config.width, height=config.height)
    return [TrainingView(rgb=o.rgb, depth=o.depth, label=o.label.astype(np.uint8), K=o.K,
                         plane=table_plane(o.camera_pose, o.table_height))
            for o in pushed_views(seed, config.benchmark_pushes, camera)]


def training_views(seed: int, config: TrainingDataConfig = TrainingDataConfig()) -> list[TrainingView]:
    """``config.views`` randomised views of :func:`training_scene` (settled once), or with probability
    ``config.p_benchmark`` the benchmark's views before and after random pushes. Raises :class:`EmptySceneError`
    when the seed yields no scene."""
    if np.random.default_rng(np.random.SeedSequence([int(seed), 0xBE4C])).uniform() < config.p_benchmark:
        return _benchmark_views(seed, config)
    camera = CameraConfig(width=config.width, height=config.height)
    spec = training_scene(seed, config)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7EA1]))
    sm = SceneModel(spec, camera)
    sm.settle(0.5)
    model, th = sm.model, spec.table.height
    table_tex = {int(model.mat_texid[m, mujoco.mjtTextureRole.mjTEXROLE_RGB]) for m in range(model.nmat)
                 if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MATERIAL, m) in ("table_mat", "floor_mat")}
    if rng.uniform() < 0.5:
        table_tex = set()  # the table gets a random pattern too
    _randomise_textures(model, rng, table_tex)
    shared = _look_groups(model, spec) if config.scene.flush_same_look else []
    _share_texels(model, shared)
    views = []
    with mujoco.Renderer(model, config.height, config.width) as renderer:
        for view in range(config.views):
            _jitter_colours(model, rng)
            _share_colours(model, shared)
            _randomise_lights(model, rng, th)
            T, K = _place_camera(model, sm.camera_id, rng, config, th)
            mujoco.mj_forward(model, sm.data)
            renderer.update_scene(sm.data, camera=sm.camera_id)
            rgb = renderer.render().copy()
            renderer.enable_depth_rendering()
            depth = renderer.render().astype(np.float32)
            renderer.disable_depth_rendering()
            renderer.enable_segmentation_rendering()
            seg = renderer.render()
            renderer.disable_segmentation_rendering()
            depth[depth >= 0.999 * camera.far] = 0.0
            is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
            label = np.where(is_geom, sm.geom_label[np.clip(seg[..., 0], 0, None)], 0).astype(np.uint8)
            shadow_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EA3, view]))
            rgb = _contact_shadows(rgb, depth, label, shadow_rng, config.p_contact_shadow)
            field_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC022, view]))
            flying_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xFA77, view]))
            noise = _noise_config(rng, field_rng, config, flying_rng)
            depth = _sensor_holes(apply_depth_noise(depth, K, noise, rng, field_rng), rgb, rng, config.p_holes)
            depth = apply_outline_artefacts(depth, noise, flying_rng)
            rgb = apply_rgb_noise(rgb, noise, rng)
            views.append(TrainingView(rgb=rgb, depth=depth, label=label, K=K, plane=table_plane(T, th)))
    return views


def write_training_shard(path, seeds, config: TrainingDataConfig = TrainingDataConfig()) -> dict:
    """Render the views of every scene in ``seeds`` into one compressed ``.npz`` shard at ``path`` (written to a
    temporary name and renamed, so a reader never sees half a shard). Seeds that yield no scene are counted."""
    rgb, depth, label, K, plane, failed = [], [], [], [], [], []
    for s in seeds:
        try:
            views = training_views(int(s), config)
        except EmptySceneError:
            failed.append(int(s))
            continue
        for v in views:
            rgb.append(v.rgb)
            depth.append(np.round(v.depth * 1000).astype(np.uint16))
            label.append(v.label)
            K.append([v.K.fx, v.K.fy, v.K.cx, v.K.cy])
            plane.append(v.plane)
    path = Path(path)
    tmp = path.with_name(path.name + ".part.npz")
    np.savez_compressed(tmp, rgb=np.asarray(rgb, np.uint8), depth=np.asarray(depth, np.uint16),
                        label=np.asarray(label, np.uint8), K=np.asarray(K, np.float32),
                        plane=np.asarray(plane, np.float32), seeds=np.asarray(list(seeds), np.int64))
    tmp.replace(path)
    return {"path": str(path), "images": len(rgb), "failed_seeds": failed}


__all__ = ["RANDOMIZED_SCENES", "TRAINING_SCENES", "PLAIN_TRAINING_SCENES", "TrainingDataConfig", "TrainingView",
           "training_scene", "training_views", "write_training_shard"]
