"""Interfaces of the perception backends and their registries.

A *promptable segmenter* (like SAM's predictor) embeds an image once in :meth:`set_image` and then answers cheap
point prompts with up to three nested masks (part / object / group); :meth:`generate` prompts densely and
de-duplicates (like SAM's automatic mask generator). A *top-down detector* returns only masks it is sure of.

Backends are chosen by name from the plain dicts :data:`SEGMENTERS` and :data:`DETECTORS` (name -> factory taking
keyword options). The network with weights shipped in the package (``net``, the default) and the weight-free
``embedded`` ones register themselves; learned ones from a user's checkpoint (``sam``, ``sam2``) are added by their
own modules behind the same interface and load weights from a local path only.

All masks are at the resolution of the image given to ``set_image`` / ``detect``. Point prompts are pixel
coordinates ``(x, y)`` = (column, row), as SAM's ``point_coords``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from eos_pomdp.errors import ConfigError
from eos_pomdp.perception.table import TablePlane


@runtime_checkable
class PromptableSegmenter(Protocol):
    """``set_image`` then any number of ``predict_point`` / ``generate`` calls on that image."""

    def set_image(self, rgb: np.ndarray, depth: np.ndarray, K, *, table: TablePlane | None = None) -> None:
        """Embed one image: ``rgb`` H×W×3 uint8, ``depth`` H×W float32 metres (0 = missing), ``K`` intrinsics.
        ``table``: a plane already fitted to this image, which a backend may reuse instead of fitting its own."""

    def predict_point(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Masks containing the pixel ``xy`` = (x, y): ``masks`` k×H×W bool (k <= 3, nested, smallest first) and
        ``scores`` (k,) in [0, 1]. k = 0 where the point is on no object."""

    def generate(self) -> tuple[np.ndarray, np.ndarray]:
        """Every distinct mask of the image by dense prompting: ``masks`` M×H×W bool, ``scores`` (M,),
        best score first."""


@runtime_checkable
class TopDownDetector(Protocol):
    """A high-precision object detector: few masks, each very likely a whole object."""

    def detect(self, rgb: np.ndarray, depth: np.ndarray, K, *, table: TablePlane | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """``masks`` D×H×W bool (pairwise disjoint) and ``scores`` (D,) in [0, 1]."""


DEFAULT_SEGMENTER = "net"
"""The segmenter and top-down detector UncOS uses unless told otherwise: the network with the shipped weights,
chosen on development seeds (docs/seeds.md) against the weight-free "embedded" one."""

SEGMENTERS: dict[str, Callable[..., PromptableSegmenter]] = {}
"""Promptable segmenters by name: ``SEGMENTERS[name](**options)`` builds one."""

DETECTORS: dict[str, Callable[..., TopDownDetector]] = {}
"""Top-down detectors by name: ``DETECTORS[name](**options)`` builds one."""


def image_key(rgb: np.ndarray, depth: np.ndarray, K, table: TablePlane | None = None) -> str:
    """A digest of everything that determines a backend's embedding of an image: colour, depth, intrinsics and the
    table plane given with them (a cache keyed on less would answer a new image with an old one's masks)."""
    h = hashlib.blake2b(digest_size=16)
    for a in (rgb, depth, np.array([K.fx, K.fy, K.cx, K.cy, K.width, K.height], np.float64)):
        h.update(str(np.asarray(a).shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    if table is not None:
        h.update(np.asarray([*table.normal, table.offset], np.float64).tobytes())
    return h.hexdigest()


def _make(registry: dict, kind: str, protocol, spec, options: dict):
    if isinstance(spec, str):
        if spec not in registry:
            raise ConfigError(f"unknown {kind} {spec!r}; known: {', '.join(sorted(registry))}")
        return registry[spec](**options)
    if not isinstance(spec, protocol):
        raise ConfigError(f"a {kind} must be a registered name or implement {protocol.__name__}, got {type(spec)}")
    return spec


def backend_label(backend) -> str:
    """A backend's name for a benchmark's run line: the name given, or an instance's class with the files of its
    weights and cluster-score fit where it reads some, and its stress test (so that a resumed run cannot mix two
    networks' rows)."""
    if isinstance(backend, str):
        return backend
    config = getattr(backend, "config", None)
    files = [f"{k}={Path(str(v)).name}" for k in ("weights", "quality") if (v := getattr(config, k, None)) is not None]
    if (stress := getattr(config, "short_votes", None)) is not None:
        files.append(f"short_votes={stress[0]:g},{stress[1]:g}")
    return type(backend).__name__ + (f"({', '.join(files)})" if files else "")


def make_segmenter(spec: str | PromptableSegmenter = DEFAULT_SEGMENTER, **options) -> PromptableSegmenter:
    """A segmenter from a registered name (built with ``options``) or an instance (returned as is)."""
    return _make(SEGMENTERS, "segmenter", PromptableSegmenter, spec, options)


def make_detector(spec: str | TopDownDetector = DEFAULT_SEGMENTER, **options) -> TopDownDetector:
    """A top-down detector from a registered name (built with ``options``) or an instance (returned as is)."""
    return _make(DETECTORS, "top-down detector", TopDownDetector, spec, options)


__all__ = ["image_key", "backend_label", "DEFAULT_SEGMENTER", "PromptableSegmenter", "TopDownDetector", "SEGMENTERS",
           "DETECTORS", "make_segmenter", "make_detector"]
