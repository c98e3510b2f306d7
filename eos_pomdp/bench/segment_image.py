"""The ``segment`` command: UncOS on one RGB-D image from disk, an overlay PNG and a JSON summary (a tool of the lab:
it writes pictures, so it lives beside the benchmarks, not in perception)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from eos_pomdp.camera import Intrinsics
from eos_pomdp.errors import InputError
from eos_pomdp.io import atomic_paths, check_output_file
from eos_pomdp.perception.base import DEFAULT_SEGMENTER
from eos_pomdp.perception.uncos import UncOS, UncOSConfig
from eos_pomdp.validate import input_file
from eos_pomdp.viz.segmentation import hypotheses_panel


def read_rgbd(rgb_path: str | Path, depth_path: str | Path, camera_path: str | Path):
    """Read a colour image, a 16-bit depth PNG and a camera JSON (intrinsics + ``depth_scale``, metres per unit).
    Returns ``(rgb H×W×3 uint8, depth H×W float32 metres, K)``. Raises :class:`InputError` (a missing or unreadable
    file, malformed camera JSON)."""
    rgb_path, depth_path = input_file(rgb_path, "colour image"), input_file(depth_path, "depth image")
    K, scale = Intrinsics.load(camera_path)
    bgr = cv2.imread(str(rgb_path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"cannot read the colour image {rgb_path} (expected a PNG or JPEG file)")
    raw = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.ndim != 2 or raw.dtype != np.uint16:
        got = "an unreadable file" if raw is None else f"{raw.dtype} with shape {raw.shape}"
        raise InputError(f"{depth_path}: depth must be a single-channel 16-bit PNG, got {got}")
    return np.ascontiguousarray(bgr[:, :, ::-1]), raw.astype(np.float32) * np.float32(scale), K


def summarize(result) -> dict:
    """A JSON-able summary of a :class:`SegmentationHypotheses`: image size, confident masks (area, bounding box
    x0, y0, x1, y1 in pixels) and, per uncertain region, its area and hypotheses (objects, weight, score)."""
    def box(m):
        v, u = np.nonzero(m)
        return [int(u.min()), int(v.min()), int(u.max()), int(v.max())] if len(u) else None

    return {
        "shape": list(result.shape),
        "confident": [{"area": int(m.sum()), "bbox": box(m)} for m in result.confident],
        "regions": [{"area": int(r.area.sum()), "bbox": box(r.area),
                     "hypotheses": [{"objects": h.num_objects, "weight": round(float(h.weight), 4),
                                     "score": round(float(h.score), 4)} for h in r.hypotheses]}
                    for r in result.regions],
        "num_segmentations": result.num_segmentations(),
    }


def run_segment(rgb_path: str | Path, depth_path: str | Path, camera_path: str | Path, out_dir: str | Path = ".",
                *, segmenter=DEFAULT_SEGMENTER, topdown=DEFAULT_SEGMENTER, seed: int = 0,
                config: UncOSConfig = UncOSConfig(raise_on_empty=True)) -> dict:
    """Segment one image with UncOS; write ``<out_dir>/<stem>_overlay.png`` (most likely segmentation, then each
    uncertain region's alternatives with their weights), ``<stem>_segmentation.json`` (the summary) and
    ``<stem>_hypotheses.npz`` (the full result, :meth:`SegmentationHypotheses.load`). Returns the summary with
    the written paths and the seconds taken. The three files are written together (:func:`eos_pomdp.io.atomic_paths`)
    or not at all; a table with nothing on it raises :class:`~eos_pomdp.errors.EmptySceneError`."""
    out = Path(out_dir)
    stem = Path(rgb_path).stem.replace("-color", "")
    paths = {"overlay": out / f"{stem}_overlay.png", "summary": out / f"{stem}_segmentation.json",
             "hypotheses": out / f"{stem}_hypotheses.npz"}
    for path in paths.values():  # before the seconds of work
        check_output_file(path, "output")
    rgb, depth, K = read_rgbd(rgb_path, depth_path, camera_path)
    t = time.perf_counter()
    result = UncOS(config, segmenter=segmenter, topdown=topdown)(rgb, depth, K, seed=seed)
    seconds = time.perf_counter() - t
    summary = {**summarize(result), "seconds": round(seconds, 3), "files": {k: str(v) for k, v in paths.items()}}
    panel = hypotheses_panel(rgb, result)
    with atomic_paths(*paths.values()) as (overlay, summary_json, hypotheses):
        Image.fromarray(panel).save(overlay, format="PNG")
        result.save(hypotheses)
        summary_json.write_text(json.dumps(summary, indent=1))
    return summary


__all__ = ["run_segment", "read_rgbd", "summarize"]
