"""The single-image segmentation benchmark: UncOS, its ablations and the baselines of the paper's Table I.

``run_bench_segment(data_dir)`` reads a dataset (:func:`eos_pomdp.eval.datasets.open_dataset`), runs every method
on every frame with one shared embedding per frame (:func:`eos_pomdp.perception.baselines.run_methods`), scores the
label images (:func:`eos_pomdp.eval.metrics.segmentation_metrics`), prints a table and returns

``{"dataset": str, "images": int, "methods": {name: {"P_n", "R_n", "F_n", "P", "R", "F", "seconds_per_image"}},
"median_seconds_per_image": {name: float}}`` with scores in percent (means over frames) and seconds as the mean
(and median) wall time per image of each method including the shared stages it needs.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
from tqdm import tqdm

from eos_pomdp.errors import InputError
from eos_pomdp.eval.datasets import open_dataset
from eos_pomdp.eval.metrics import mean_metrics, segmentation_metrics
from eos_pomdp.perception.baselines import METHODS, run_methods
from eos_pomdp.perception.uncos import UncOS, UncOSConfig

log = logging.getLogger(__name__)

SCORES = ("P_n", "R_n", "F_n", "P", "R", "F")


def run_bench_segment(data_dir: str | Path, limit: int | None = None, methods=None, json_out: str | Path | None = None,
                      segmenter="embedded", topdown="embedded", progress: bool = True, seed: int = 0,
                      config: UncOSConfig = UncOSConfig()) -> dict:
    """Benchmark ``methods`` (default all of :data:`~eos_pomdp.perception.baselines.METHODS`) on the first
    ``limit`` frames of the dataset at ``data_dir``; frames without ground truth are an error. Writes the result to
    ``json_out`` when given. ``segmenter`` / ``topdown``: backend names or instances; ``seed``: UncOS's seed."""
    methods = tuple(METHODS if methods is None else methods)
    ds = open_dataset(data_dir, limit=limit)
    if len(ds) == 0:
        raise InputError(f"the dataset at {data_dir} holds no frame")
    uncos = UncOS(config, segmenter=segmenter, topdown=topdown)
    scores: dict[str, list] = {m: [] for m in methods}
    seconds: dict[str, list] = {m: [] for m in methods}
    for frame in tqdm(ds, total=len(ds), desc="bench segment", unit="image", disable=not progress):
        if frame.label is None:
            raise InputError(f"frame {frame.name} has no ground-truth label; the benchmark needs one")
        out = run_methods(uncos, frame.rgb, frame.depth, frame.K, methods=methods, seed=seed, gt_label=frame.label)
        for m, (label, secs) in out.items():
            scores[m].append(segmentation_metrics(label, frame.label))
            seconds[m].append(secs)
    result = {"dataset": str(data_dir), "images": len(ds), "methods": {}, "median_seconds_per_image": {}}
    for m in methods:
        mean = mean_metrics(scores[m])
        result["methods"][m] = {k: 100.0 * mean[k] for k in SCORES}
        result["methods"][m]["seconds_per_image"] = float(np.mean(seconds[m]))
        result["median_seconds_per_image"][m] = float(np.median(seconds[m]))
    print(format_table(result))
    if json_out:
        Path(json_out).parent.mkdir(parents=True, exist_ok=True)
        Path(json_out).write_text(json.dumps(result, indent=1))
    return result


def format_table(result: dict) -> str:
    """The benchmark result as a plain-text table (scores in percent, seconds per image)."""
    head = f"{'method':<27}" + "".join(f"{k:>7}" for k in SCORES) + f"{'s/img':>8}{'median':>8}"
    lines = [f"{result['dataset']}: {result['images']} images", head, "-" * len(head)]
    for m, row in result["methods"].items():
        med = result.get("median_seconds_per_image", {}).get(m, float("nan"))
        lines.append(f"{m:<27}" + "".join(f"{row[k]:7.1f}" for k in SCORES)
                     + f"{row['seconds_per_image']:8.2f}{med:8.2f}")
    return "\n".join(lines)


__all__ = ["run_bench_segment", "format_table"]
