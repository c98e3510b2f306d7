"""Frozen configurations of the simulated tabletop: scene generation, the RGB-D sensor, its noise, the pusher.

Every threshold and range lives here with its default and unit, so a benchmark can state exactly what it ran.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import ConfigError


def _check_range(name: str, lo_hi, lo_min: float = -np.inf, hi_max: float = np.inf) -> None:
    lo, hi = lo_hi
    if not (lo_min <= lo <= hi <= hi_max):
        raise ConfigError(f"{name} must be an interval ({lo_min} <= lo <= hi <= {hi_max}), got {lo_hi}")


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """How :func:`~eos_pomdp.sim.generate.generate_scene` samples a scene.

    A scene is either *clutter* (probability ``p_clutter``: ``clutter_objects`` objects packed densely) or
    *sparse* (``sparse_groups`` well separated groups). A group is an isolated object, a flush pair, a stack of
    2–3 or a two-part object, drawn with the relative weights ``group_weights``
    (isolated, flush, stack, two_part). Shapes of single parts are drawn with ``shape_weights`` (box, cylinder,
    convex mesh, solid of revolution: can, bottle, bowl). ``size_scale``: each group is scaled by a factor drawn
    log-uniformly from this range (the sizes above are those of scale 1: parts of 4–11 cm), at most so far that the
    group stays within ``max_group_size`` (half-width, height) metres; a flush pair's seam stays the hair-line it was
    drawn as at every scale. ``p_flush_same_colour``: probability that a flush pair's boxes share one colour (else
    the second is a shade off); with ``flush_same_look`` such a pair shares its whole look (texture and gloss
    too), and the training views' randomisation keeps it shared; without, each box keeps a look of its own.
    ``p_hollow``: probability that a can or bowl is an open container whose inside
    shows (a cup, a bowl; it collides as its hull). ``p_flat``: probability that a single part is a thin flat
    object instead (3–12 mm thick at scale 1: a book, a plate). Both 0 by default, which draws nothing, so the
    benchmark's scenes do not change.
    """

    p_clutter: float = 0.3
    clutter_objects: tuple[int, int] = (3, 15)
    sparse_groups: tuple[int, int] = (1, 4)
    group_weights: tuple[float, float, float, float] = (0.3, 0.25, 0.2, 0.25)
    shape_weights: tuple[float, float, float, float] = (0.4, 0.25, 0.35, 0.0)
    size_scale: tuple[float, float] = (1.0, 1.0)
    max_group_size: tuple[float, float] = (0.13, 0.3)
    p_flush_same_colour: float = 0.4
    flush_same_look: bool = False
    p_hollow: float = 0.0
    p_flat: float = 0.0
    p_textured: float = 0.35  # probability that a box or cylinder part carries a procedural texture
    max_hull_vertices: int = 24  # random convex meshes sample this many points at most (MuJoCo needs <= 64)
    table_height: float = 0.75  # m
    workspace_half: tuple[float, float] = (0.16, 0.13)  # m, half extents of the area where objects are placed
    clutter_half: tuple[float, float] = (0.14, 0.12)  # m, the same for clutter scenes
    camera_distance: tuple[float, float] = (0.5, 0.9)  # m from the look-at point
    camera_elevation_deg: tuple[float, float] = (40.0, 65.0)
    camera_azimuth_deg: tuple[float, float] = (-135.0, -45.0)  # the camera stands on the -y side of the table
    lookat_jitter: float = 0.03  # m, uniform jitter of the look-at point around the table centre
    view_margin: float = 0.06  # fraction of the image border an object's centre must keep clear of
    min_visible_rays: int = 3  # an object must be hit by at least this many of the 80×60 visibility rays
    max_attempts: int = 8  # re-samples (seeded by (seed, attempt)) before giving up on an empty scene

    def __post_init__(self):
        if not 0.0 <= self.p_clutter <= 1.0:
            raise ConfigError(f"p_clutter must be in [0, 1], got {self.p_clutter}")
        _check_range("clutter_objects", self.clutter_objects, 1, 30)
        _check_range("sparse_groups", self.sparse_groups, 1, 10)
        for name, n in (("group_weights", 4), ("shape_weights", 4)):
            w = np.asarray(getattr(self, name), dtype=float)
            if w.shape != (n,):
                raise ConfigError(f"{name} must have {n} weights, got {tuple(w)}")
            if (w < 0).any() or w.sum() <= 0:
                raise ConfigError(f"{name} must be non-negative with a positive sum, got {tuple(w)}")
        _check_range("size_scale", self.size_scale, 0.2, 5.0)
        for name in ("p_flush_same_colour", "p_textured", "p_hollow", "p_flat"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if min(self.max_group_size) <= 0:
            raise ConfigError(f"max_group_size must be positive, got {self.max_group_size}")
        if not 4 <= self.max_hull_vertices <= 64:
            raise ConfigError(f"max_hull_vertices must be in [4, 64], got {self.max_hull_vertices}")
        _check_range("camera_distance", self.camera_distance, 0.2, 3.0)
        _check_range("camera_elevation_deg", self.camera_elevation_deg, 1.0, 90.0)
        _check_range("camera_azimuth_deg", self.camera_azimuth_deg)
        if self.max_attempts < 1:
            raise ConfigError(f"max_attempts must be >= 1, got {self.max_attempts}")


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """The RGB-D sensor: a RealSense-D435-like pinhole with square pixels and the principal point at the centre.

    ``focal_px_480``: focal length in pixels for a 480-pixel-high image (the D435 colour stream has ~615); it
    scales with ``height`` so the vertical field of view stays the same at every resolution.
    """

    width: int = 640
    height: int = 480
    focal_px_480: float = 615.0
    near: float = 0.05  # m, clipping planes of the renderer
    far: float = 4.0  # m; beyond it the depth is missing (0)

    def __post_init__(self):
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ConfigError(f"image size must be 16..4096 pixels, got {self.width}x{self.height}")
        if self.focal_px_480 <= 0:
            raise ConfigError(f"focal_px_480 must be positive, got {self.focal_px_480}")
        if not 0 < self.near < self.far:
            raise ConfigError(f"need 0 < near < far, got near={self.near}, far={self.far}")

    @property
    def focal_px(self) -> float:
        return self.focal_px_480 * self.height / 480.0

    @property
    def fovy_deg(self) -> float:
        """MuJoCo's vertical field of view: ``fy = (H / 2) / tan(fovy / 2)``."""
        return float(np.degrees(2.0 * np.arctan(0.5 * self.height / self.focal_px)))

    @property
    def intrinsics(self) -> Intrinsics:
        """OpenCV intrinsics of the rendered image: pixel centres at integers, so the optical axis meets
        the image at ((W - 1) / 2, (H - 1) / 2)."""
        f = self.focal_px
        return Intrinsics(f, f, (self.width - 1) / 2.0, (self.height - 1) / 2.0, self.width, self.height)


@dataclasses.dataclass(frozen=True)
class NoiseConfig:
    """A structured-light depth sensor's errors, applied to the rendered (exact) depth.

    Per-pixel Gaussian noise with ``sigma = sigma_base + sigma_quadratic * z**2`` (metres; D435-like: ~1.2 mm at
    0.7 m), pixels missing along depth discontinuities (``edge_jump`` metres between neighbours, dropped with
    probability ``edge_dropout`` within ``edge_width_px``), at grazing angles (surface normal more than
    ``grazing_deg`` from the viewing ray), at random (``random_dropout``), outside ``[min_range, max_range]``,
    and quantisation to ``quantisation`` metres. ``rgb_sigma``: Gaussian colour noise in 0..255 units.

    ``correlated_fraction``: the share of the noise's variance that is spatially correlated, a white field smoothed
    by a Gaussian of ``correlation_angle`` radians of view (its standard deviation in pixels is that times the
    focal length). A stereo sensor's matcher averages over a window, so its errors come in bumps: on the real
    images of ``real_ucn_dev`` (no labels used) the table's depth residual, its trend at 30 pixels removed,
    correlates 0.64–0.80 at 8 pixels of 640 and 0.22–0.46 at 16, which a smoothing of 7–12 pixels at a focal
    length of 613 reproduces (least squares over both images: 9 pixels, 0.0146 rad). The benchmark's sensor keeps
    white noise (``correlated_fraction`` 0).

    ``flying_px``: flying pixels. A pixel without depth within ``flying_px`` pixels of one with depth takes, with
    probability ``flying_share``, a depth behind the nearest surface there by up to ``flying_reach`` metres
    (:func:`~eos_pomdp.sim.noise.flying_pixels`): points hanging in the air beside an object's outline, where a
    real sensor mixes the object with what lies behind it. On the real images of ``real_ucn_dev`` the depth across
    an outline is intermediate, neither the object's nor the background's, at 77 % of the pixels within two of a
    jump of 5 cm (31 % on the randomised views without them). ``skirt_px``: the band beside an outline over which
    the depth ramps down from the object to what lies behind it (:func:`~eos_pomdp.sim.noise.skirts`; about 8
    pixels of 640 beside a canister on those images). The benchmark's sensor has neither (0).
    """

    enabled: bool = True
    sigma_base: float = 0.0005
    sigma_quadratic: float = 0.0015
    edge_jump: float = 0.015
    edge_dropout: float = 0.6
    edge_width_px: int = 1
    grazing_deg: float = 80.0
    random_dropout: float = 0.002
    quantisation: float = 0.001
    min_range: float = 0.15
    max_range: float = 3.0
    rgb_sigma: float = 1.5
    correlated_fraction: float = 0.0
    correlation_angle: float = 0.0146
    flying_px: int = 0
    flying_share: float = 1.0
    flying_reach: float = 0.3
    skirt_px: int = 0

    def __post_init__(self):
        if self.skirt_px < 0 or self.flying_px < 0 or not 0.0 <= self.flying_share <= 1.0 or self.flying_reach < 0:
            raise ConfigError(f"skirt_px, flying_px and flying_reach must be >= 0 and flying_share a probability, got "
                              f"{self.flying_px}, {self.flying_share}, {self.flying_reach}")
        if not 0.0 <= self.correlated_fraction <= 1.0 or self.correlation_angle <= 0:
            raise ConfigError("correlated_fraction must lie in [0, 1] and correlation_angle be positive, got "
                              f"{self.correlated_fraction}, {self.correlation_angle}")
        if min(self.sigma_base, self.sigma_quadratic, self.edge_jump, self.quantisation, self.rgb_sigma) < 0:
            raise ConfigError("noise magnitudes must be non-negative")
        for name in ("edge_dropout", "random_dropout"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be a probability, got {getattr(self, name)}")
        if not 0.0 < self.grazing_deg <= 90.0:
            raise ConfigError(f"grazing_deg must be in (0, 90], got {self.grazing_deg}")
        if not 0.0 <= self.min_range < self.max_range:
            raise ConfigError(f"need 0 <= min_range < max_range, got {self.min_range}, {self.max_range}")


@dataclasses.dataclass(frozen=True)
class PusherConfig:
    """The kinematic stick that executes pushes: a vertical capsule driven as a MuJoCo mocap body."""

    radius: float = 0.01  # m
    length: float = 0.3  # m, of the cylindrical section
    speed: float = 0.1  # m/s along the push
    lift_speed: float = 0.3  # m/s descending to and retracting from the push
    approach_height: float = 0.15  # m above the push height where the stick descends from and retracts to
    settle_time: float = 2.0  # s, the most simulated time allowed for objects to come to rest afterwards

    def __post_init__(self):
        if min(self.radius, self.length, self.speed, self.lift_speed, self.approach_height, self.settle_time) <= 0:
            raise ConfigError("pusher radius, length, speeds, approach height and settle time must be positive")
