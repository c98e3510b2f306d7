"""Scene specifications: plain, frozen, JSON-serialisable descriptions of a simulated tabletop.

A :class:`SceneSpec` fully determines the MuJoCo model that :mod:`eos_pomdp.sim.model` builds and, with a
:class:`~eos_pomdp.sim.config.CameraConfig`, every image the simulator renders. Frames: the simulator's world frame
has z up and the table top at ``z = table.height``; lengths in metres, quaternions ``(w, x, y, z)``.

Ground-truth instance ids are positional: object ``i`` of ``SceneSpec.objects`` has label ``i + 1``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from eos_pomdp.errors import InputError

SHAPES = ("box", "cylinder", "mesh")
TEXTURE_BUILTINS = ("checker", "gradient", "flat")

# Ambiguity tags a scene (and each object) can carry; a dataset counts scenes per tag.
ISOLATED = "isolated"  # the object touches no other object
FLUSH = "flush"  # two boxes side by side, faces (nearly) touching, same or similar colour
STACK = "stack"  # the object rests on, or carries, another object of its stack
TWO_PART = "two_part"  # one rigid body made of two differently coloured parts
CLUTTER = "clutter"  # scene-level: 3–15 objects packed in a small area
AMBIGUITY_TAGS = (ISOLATED, FLUSH, STACK, TWO_PART, CLUTTER)


def _floats(x, n: int | None = None, what: str = "value") -> tuple[float, ...]:
    t = tuple(float(v) for v in np.asarray(x, dtype=np.float64).reshape(-1))
    if n is not None and len(t) != n:
        raise InputError(f"{what} must have {n} numbers, got {len(t)}")
    if not all(np.isfinite(t)):
        raise InputError(f"{what} must be finite, got {t}")
    return t


@dataclasses.dataclass(frozen=True)
class TextureSpec:
    """A MuJoCo procedural texture: ``builtin`` pattern between ``rgb1`` and ``rgb2``, optional random speckle."""

    builtin: str = "checker"
    rgb1: tuple[float, float, float] = (0.5, 0.5, 0.5)
    rgb2: tuple[float, float, float] = (0.4, 0.4, 0.4)
    random: float = 0.0  # fraction of texels replaced by ``markrgb`` speckle
    markrgb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    repeat: tuple[float, float] = (1.0, 1.0)  # material texrepeat

    def __post_init__(self):
        if self.builtin not in TEXTURE_BUILTINS:
            raise InputError(f"texture builtin must be one of {TEXTURE_BUILTINS}, got {self.builtin!r}")
        for f in ("rgb1", "rgb2", "markrgb"):
            object.__setattr__(self, f, _floats(getattr(self, f), 3, f"texture {f}"))
        object.__setattr__(self, "repeat", _floats(self.repeat, 2, "texture repeat"))
        object.__setattr__(self, "random", float(self.random))


@dataclasses.dataclass(frozen=True)
class PartSpec:
    """One geom of a rigid body, posed in the body frame.

    ``size``: box half-extents (3,), cylinder (radius, half-height), mesh () — a mesh's shape is ``vertices``
    (V×3, body-frame metres, V <= 64, their convex hull is the collision shape, and the visual one unless
    ``faces`` are given). ``faces``: a mesh's triangles (F×3 vertex indices), the surface that renders: a hollow
    container's inside shows, while it still collides as its hull (nothing rests inside it).
    ``collide``: False for purely visual parts (a flat sticker), which still render and share the body's label.
    """

    shape: str
    size: tuple[float, ...] = ()
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)
    vertices: tuple[tuple[float, float, float], ...] = ()
    faces: tuple[tuple[int, int, int], ...] = ()
    texture: TextureSpec | None = None
    specular: float = 0.3
    shininess: float = 0.3
    collide: bool = True

    def __post_init__(self):
        if self.shape not in SHAPES:
            raise InputError(f"part shape must be one of {SHAPES}, got {self.shape!r}")
        n_size = {"box": 3, "cylinder": 2, "mesh": 0}[self.shape]
        object.__setattr__(self, "size", _floats(self.size, n_size, f"{self.shape} size"))
        if any(s <= 0 for s in self.size):
            raise InputError(f"{self.shape} size must be positive, got {self.size}")
        object.__setattr__(self, "pos", _floats(self.pos, 3, "part pos"))
        object.__setattr__(self, "quat", _floats(self.quat, 4, "part quat"))
        object.__setattr__(self, "rgba", _floats(self.rgba, 4, "part rgba"))
        verts = np.asarray(self.vertices, dtype=np.float64).reshape(-1, 3) if len(self.vertices) else np.zeros((0, 3))
        if self.shape == "mesh" and not (4 <= len(verts) <= 64):
            raise InputError(f"a mesh part needs 4..64 vertices, got {len(verts)}")
        object.__setattr__(self, "vertices", tuple(tuple(float(c) for c in v) for v in verts))
        faces = np.asarray(self.faces, dtype=np.int64).reshape(-1, 3) if len(self.faces) else np.zeros((0, 3), int)
        if len(faces) and (self.shape != "mesh" or faces.min() < 0 or faces.max() >= len(verts)):
            raise InputError(f"faces belong to a mesh part and index its {len(verts)} vertices")
        object.__setattr__(self, "faces", tuple(tuple(int(i) for i in f) for f in faces))
        if isinstance(self.texture, dict):
            object.__setattr__(self, "texture", TextureSpec(**self.texture))

    def extent_below(self) -> float:
        """Metres from the body origin down to the part's lowest point, for an upright body and an unrotated
        part (``quat`` is ignored)."""
        if self.shape == "mesh":
            return -float(np.min(np.asarray(self.vertices)[:, 2]) + self.pos[2])
        half_h = self.size[2] if self.shape == "box" else self.size[1]
        return half_h - self.pos[2]


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """One rigid object: a free body made of one or more parts, posed in the world frame.

    ``group``: index of the generated group (flush pair, stack, ...) the object belongs to.
    ``tags``: this object's ambiguity tags after settling (see :data:`AMBIGUITY_TAGS`).
    """

    name: str
    parts: tuple[PartSpec, ...]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    density: float = 400.0  # kg/m^3: cardboard-and-plastic household objects
    friction: float = 0.6
    group: int = 0
    tags: tuple[str, ...] = ()

    def __post_init__(self):
        parts = tuple(PartSpec(**p) if isinstance(p, dict) else p for p in self.parts)
        if not parts:
            raise InputError(f"object {self.name!r} has no parts")
        object.__setattr__(self, "parts", parts)
        object.__setattr__(self, "pos", _floats(self.pos, 3, "object pos"))
        object.__setattr__(self, "quat", _floats(self.quat, 4, "object quat"))
        object.__setattr__(self, "tags", tuple(self.tags))
        unknown = set(self.tags) - set(AMBIGUITY_TAGS)
        if unknown:
            raise InputError(f"unknown ambiguity tags {sorted(unknown)}; known: {AMBIGUITY_TAGS}")


@dataclasses.dataclass(frozen=True)
class CameraPose:
    """An orbit camera looking at ``lookat`` (world, metres) from ``distance`` metres.

    ``elevation_deg``: angle of the line of sight below the horizontal; ``azimuth_deg``: direction from the
    look-at point to the camera, counter-clockwise from world +x.
    """

    lookat: tuple[float, float, float] = (0.0, 0.0, 0.75)
    distance: float = 0.7
    azimuth_deg: float = -90.0
    elevation_deg: float = 55.0

    def __post_init__(self):
        object.__setattr__(self, "lookat", _floats(self.lookat, 3, "camera lookat"))
        if not (0.05 < float(self.distance) < 10.0):
            raise InputError(f"camera distance must be in (0.05, 10) m, got {self.distance}")
        if not (0.0 < float(self.elevation_deg) <= 90.0):
            raise InputError(f"camera elevation must be in (0, 90] degrees, got {self.elevation_deg}")
        object.__setattr__(self, "distance", float(self.distance))
        object.__setattr__(self, "azimuth_deg", float(self.azimuth_deg))
        object.__setattr__(self, "elevation_deg", float(self.elevation_deg))

    @property
    def matrix(self) -> np.ndarray:
        """4×4 camera->world transform; camera frame x right, y down, z forward (OpenCV)."""
        az, el = np.radians(self.azimuth_deg), np.radians(self.elevation_deg)
        lookat = np.asarray(self.lookat)
        eye = lookat + self.distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        z = (lookat - eye) / self.distance
        # At 90 degrees elevation "right" is undefined from world up; use the azimuth's tangent instead.
        x = np.cross(z, [0.0, 0.0, 1.0]) if el < np.radians(89.9) else np.array([-np.sin(az), np.cos(az), 0.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        T = np.eye(4)
        T[:3, :3] = np.stack([x, y, z], axis=1)
        T[:3, 3] = eye
        return T


@dataclasses.dataclass(frozen=True)
class LightSpec:
    """A directional-ish spot light at ``pos`` (world) shining along ``dir``; ``diffuse`` is an RGB intensity."""

    pos: tuple[float, float, float]
    dir: tuple[float, float, float]
    diffuse: tuple[float, float, float] = (0.7, 0.7, 0.7)
    specular: tuple[float, float, float] = (0.2, 0.2, 0.2)
    castshadow: bool = True

    def __post_init__(self):
        for f in ("pos", "dir", "diffuse", "specular"):
            object.__setattr__(self, f, _floats(getattr(self, f), 3, f"light {f}"))


@dataclasses.dataclass(frozen=True)
class TableSpec:
    """The table: a box whose top is at ``height``; ``half_size`` (x, y) metres; the floor is at z = 0.
    ``round``: a round top of radius ``min(half_size)`` instead."""

    height: float = 0.75
    half_size: tuple[float, float] = (0.6, 0.45)
    round: bool = False
    rgba: tuple[float, float, float, float] = (0.6, 0.5, 0.4, 1.0)
    texture: TextureSpec | None = None
    floor_rgba: tuple[float, float, float, float] = (0.3, 0.3, 0.32, 1.0)

    def __post_init__(self):
        object.__setattr__(self, "height", float(self.height))
        object.__setattr__(self, "half_size", _floats(self.half_size, 2, "table half_size"))
        object.__setattr__(self, "rgba", _floats(self.rgba, 4, "table rgba"))
        object.__setattr__(self, "floor_rgba", _floats(self.floor_rgba, 4, "floor rgba"))
        if isinstance(self.texture, dict):
            object.__setattr__(self, "texture", TextureSpec(**self.texture))


@dataclasses.dataclass(frozen=True)
class BackdropBox:
    """A static box standing on the floor beyond the table (furniture, a wall): seen by the camera, never an object
    (label 0). ``pos``: its centre (m, world); ``half_size`` (m); ``yaw`` (rad) about the vertical; a textured
    surface when ``texture`` is given."""

    pos: tuple[float, float, float]
    half_size: tuple[float, float, float]
    yaw: float = 0.0
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)
    texture: TextureSpec | None = None

    def __post_init__(self):
        object.__setattr__(self, "pos", _floats(self.pos, 3, "backdrop pos"))
        object.__setattr__(self, "half_size", _floats(self.half_size, 3, "backdrop half_size"))
        object.__setattr__(self, "yaw", float(self.yaw))
        object.__setattr__(self, "rgba", _floats(self.rgba, 4, "backdrop rgba"))
        if isinstance(self.texture, dict):
            object.__setattr__(self, "texture", TextureSpec(**self.texture))
        if min(self.half_size) <= 0:
            raise InputError(f"backdrop half_size must be positive, got {self.half_size}")


@dataclasses.dataclass(frozen=True)
class SceneSpec:
    """A whole scene. ``tags``: the scene's ambiguity tags (sorted); ``settled``: poses are at rest already.

    ``ambient`` and ``headlight``: RGB of MuJoCo's global ambient and camera headlight diffuse light.
    ``backdrop``: static boxes beyond the table (the domain-randomised views' furniture and walls).
    """

    objects: tuple[ObjectSpec, ...]
    camera: CameraPose = CameraPose()
    table: TableSpec = TableSpec()
    lights: tuple[LightSpec, ...] = (LightSpec(pos=(0.3, -0.3, 2.0), dir=(-0.15, 0.15, -1.0)),)
    ambient: tuple[float, float, float] = (0.25, 0.25, 0.25)
    headlight: tuple[float, float, float] = (0.25, 0.25, 0.25)
    tags: tuple[str, ...] = ()
    seed: int | None = None
    settled: bool = False
    backdrop: tuple[BackdropBox, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "backdrop", tuple(BackdropBox(**b) if isinstance(b, dict) else b
                                                   for b in self.backdrop))
        objs = tuple(ObjectSpec(**o) if isinstance(o, dict) else o for o in self.objects)
        names = [o.name for o in objs]
        if len(set(names)) != len(names):
            raise InputError(f"object names must be unique, got {names}")
        object.__setattr__(self, "objects", objs)
        if isinstance(self.camera, dict):
            object.__setattr__(self, "camera", CameraPose(**self.camera))
        if isinstance(self.table, dict):
            object.__setattr__(self, "table", TableSpec(**self.table))
        object.__setattr__(self, "lights", tuple(LightSpec(**x) if isinstance(x, dict) else x for x in self.lights))
        object.__setattr__(self, "ambient", _floats(self.ambient, 3, "ambient"))
        object.__setattr__(self, "headlight", _floats(self.headlight, 3, "headlight"))
        object.__setattr__(self, "tags", tuple(sorted(set(self.tags))))
        unknown = set(self.tags) - set(AMBIGUITY_TAGS)
        if unknown:
            raise InputError(f"unknown ambiguity tags {sorted(unknown)}; known: {AMBIGUITY_TAGS}")

    def to_dict(self) -> dict:
        """A JSON-ready dict (nested lists and numbers); :meth:`from_dict` rebuilds an equal spec."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, d: dict) -> "SceneSpec":
        try:
            return cls(**d)
        except TypeError as e:
            raise InputError(f"not a scene specification: {e}") from None

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict()))

    @classmethod
    def load(cls, path: str | Path) -> "SceneSpec":
        return cls.from_dict(json.loads(Path(path).read_text()))
