"""The checks at the public boundary: numbers, images, depth, random keys, input files and the plausibility of the
depth's units. Each raises a typed error (:mod:`eos_pomdp.errors`) that says what was expected and what came.

The camera builds on these (:class:`~eos_pomdp.camera.Intrinsics` validates itself with :func:`number` and
:func:`integer`; :func:`~eos_pomdp.camera.validate_rgbd` is :func:`rgb_image` + :func:`depth_image` + the intrinsics);
the table fit checks its plane with :func:`table_distance`. Configuration dataclasses validate themselves.
"""

from __future__ import annotations

import json
import math
import numbers
from pathlib import Path

import numpy as np

from eos_pomdp.errors import DepthUnitsError, EmptyDepthError, InputError

#: A median depth above this (in the units given) is no tabletop in metres: almost surely millimetres.
MAX_PLAUSIBLE_MEDIAN_DEPTH_M = 10.0
#: Depth beyond this (m) is no sensor's reading: RGB-D cameras return a few metres at most, and a far-plane value
#: of a renderer or a bit pattern read as a float is far larger. Missing returns are 0, NaN or inf.
MAX_SENSOR_RANGE_M = 100.0
#: The fitted table plane's distance from the camera above which the depth's units are taken to be wrong: tabletop
#: cameras see the table from 0.2–1.5 m (a head or wrist camera); 2.5 m is a camera on the ceiling.
MAX_TABLE_DISTANCE_M = 2.5


def _shown(value) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def is_real(value) -> bool:
    """Whether ``value`` is a real number, Python's or NumPy's (not a bool, a string or None); NaN and inf are."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (numbers.Real, np.floating, np.integer))


def number(value, name: str, *, positive: bool = False) -> float:
    """``value`` as a finite float (a Python or NumPy real; not a bool or a string); ``positive``: also > 0."""
    if not is_real(value):
        raise InputError(f"{name} must be a number, got {_shown(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"{name} must be finite, got {value}")
    if positive and not value > 0:
        raise InputError(f"{name} must be > 0, got {value}")
    return value


def integer(value, name: str, *, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum`` (an int, or a float with an integral value such as JSON's ``640.0``)."""
    as_float = number(value, name)
    if as_float != int(as_float):
        raise InputError(f"{name} must be a whole number, got {as_float}")
    if int(as_float) < minimum:
        raise InputError(f"{name} must be >= {minimum}, got {int(as_float)}")
    return int(as_float)


def seed(value, name: str = "seed") -> int:
    """``value`` as a seed of numpy's and JAX's generators: a whole number >= 0 (not a bool or a string)."""
    return integer(value, name, minimum=0)


def rgb_image(rgb) -> np.ndarray:
    """An H×W×3 uint8 colour image."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise InputError(f"rgb must be H×W×3, got shape {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise InputError(f"rgb must be uint8 in 0..255, got dtype {rgb.dtype}")
    return rgb


def depth_image(depth, shape: tuple[int, int] | None = None) -> np.ndarray:
    """An H×W float depth image in metres (of ``shape`` when given) as float32, NaN and ±inf read as missing (0).

    Raises :class:`InputError` (shape, dtype, negative values, values beyond :data:`MAX_SENSOR_RANGE_M`),
    :class:`DepthUnitsError` (integer depth units, or a median too far for metres) and :class:`EmptyDepthError`
    (no valid pixel)."""
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise InputError(f"depth must be H×W, got shape {depth.shape}")
    if shape is not None and depth.shape != tuple(shape):
        raise InputError(f"depth shape {depth.shape} does not match the image's {tuple(shape)}")
    if np.issubdtype(depth.dtype, np.integer):
        raise DepthUnitsError(
            f"depth has integer dtype {depth.dtype}: pass float32 metres (e.g. depth_mm.astype(np.float32) * 0.001)"
        )
    if not np.issubdtype(depth.dtype, np.floating):
        raise InputError(f"depth must be float32 metres, got dtype {depth.dtype}")
    finite = np.isfinite(depth)
    if (depth[finite] < 0).any():
        raise InputError(f"depth has negative values (min {float(depth[finite].min()):.3g}); expected metres >= 0 "
                         "with 0 = missing")
    valid = finite & (depth > 0)
    if not valid.any():
        raise EmptyDepthError("depth has no valid (> 0, finite) pixel")
    median = float(np.median(depth[valid]))
    if median > MAX_PLAUSIBLE_MEDIAN_DEPTH_M:
        raise DepthUnitsError(
            f"median depth is {median:.1f}, implausible in metres for a tabletop (expected < "
            f"{MAX_PLAUSIBLE_MEDIAN_DEPTH_M:g}); it is likely in {_likely_unit(median)}"
        )
    farthest = float(depth[valid].max())
    if farthest > MAX_SENSOR_RANGE_M:
        raise InputError(f"depth has values up to {farthest:.3g} m, beyond any RGB-D sensor's range "
                         f"({MAX_SENSOR_RANGE_M:g} m): mark pixels without a return as 0, NaN or inf")
    return np.where(finite, depth, 0.0).astype(np.float32)


def _likely_unit(metres: float) -> str:
    """What a tabletop distance of ``metres`` most likely is, and its remedy."""
    if metres >= 100 * MAX_TABLE_DISTANCE_M:
        return "millimetres: multiply by 0.001 (or the camera's depth_scale)"
    if metres >= 10 * MAX_TABLE_DISTANCE_M:
        return "centimetres: multiply by 0.01 (or the camera's depth_scale)"
    return "units of a wrong depth scale: check the camera's depth_scale (metres per depth unit)"


def table_distance(distance_m: float) -> float:
    """The distance (m) of the fitted table plane from the camera, checked against :data:`MAX_TABLE_DISTANCE_M`:
    a table farther away means the depth is not in metres. Raises :class:`DepthUnitsError` naming the likely unit."""
    if distance_m > MAX_TABLE_DISTANCE_M:
        raise DepthUnitsError(
            f"the fitted table plane is {distance_m:.2f} m from the camera, farther than the "
            f"{MAX_TABLE_DISTANCE_M:g} m a tabletop camera sees it from: the depth is likely in "
            f"{_likely_unit(distance_m)}"
        )
    return distance_m


def prng_key(key):
    """A ``jax.random`` key: a key as it is (new-style ``jax.random.key`` or a legacy uint32[2] ``PRNGKey``), or an
    int seed ``s`` converted as ``jax.random.key(s)``. Anything else raises :class:`InputError`."""
    import jax

    if isinstance(key, (int, np.integer)) and not isinstance(key, (bool, np.bool_)):
        return jax.random.key(int(key))
    if isinstance(key, jax.Array):
        if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key) and key.shape == ():
            return key
        if key.dtype == np.uint32 and key.shape == (2,):
            return key
    raise InputError(f"key must be a jax.random key (jax.random.key(seed)) or an int seed, got {_shown(key)}"
                     + (f" of shape {key.shape}" if hasattr(key, "shape") else ""))


def input_file(path, what: str) -> Path:
    """``path`` as a :class:`Path` to an existing file; ``what`` names it in the error ("camera JSON")."""
    if path is None or not isinstance(path, (str, Path)):
        raise InputError(f"{what}: expected a file path, got {_shown(path)}")
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} {path}: " + ("is a folder, not a file" if path.is_dir() else "no such file"))
    return path


def read_json(path, what: str):
    """The parsed content of the JSON file ``path`` (:func:`input_file`); malformed JSON raises :class:`InputError`
    naming the line and column."""
    path = input_file(path, what)
    try:
        return json.loads(path.read_text())
    except UnicodeDecodeError:
        raise InputError(f"{what} {path} is not text (expected JSON)") from None
    except json.JSONDecodeError as e:
        raise InputError(f"{what} {path} is not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}") from None


__all__ = ["MAX_PLAUSIBLE_MEDIAN_DEPTH_M", "MAX_SENSOR_RANGE_M", "MAX_TABLE_DISTANCE_M", "depth_image", "input_file",
           "integer", "is_real", "number", "prng_key", "read_json", "rgb_image", "seed", "table_distance"]
