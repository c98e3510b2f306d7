"""The single-image segmentation benchmark: UncOS, its ablations and the baselines of the paper's Table I.

``run_bench_segment(data_dir)`` reads a dataset (:func:`eos_pomdp.eval.datasets.open_dataset`), runs every method
on every frame with one shared embedding per frame (:func:`eos_pomdp.perception.baselines.run_methods`), scores the
label images (:func:`eos_pomdp.eval.metrics.segmentation_metrics`), prints a table and returns

``{"dataset": str, "images": int, "methods": {name: {"P_n", "R_n", "F_n", "P", "R", "F", "seconds_per_image"}},
"median_seconds_per_image": {name: float}, "failed": [{"scene", "error"}], "whole_by_size": {"bins_cm",
"objects", "whole_iou", "frames", "methods": {name: [%]}}, "outcomes": {"frames", "objects", "methods": {name:
{outcome: count}}, "segments": {name: {outcome: count}}}}`` with scores in percent (means over the frames that did
not fail), seconds as the mean wall time per image of each method including the shared stages it needs, and as the
median over the frames that were not the first of their process (``"timed_cold"`` in its row: its times carry the
compilation; all frames when every one was), per size bin of the ground-truth objects the share each method reads
whole (:mod:`eos_pomdp.eval.sizes`), how many objects each method reads whole, merges, splits, misses or covers in
part (:func:`~eos_pomdp.eval.sizes.object_outcomes`), and how many of its segments are an object's, fragments of one
or false (:func:`~eos_pomdp.eval.sizes.segment_outcomes`). Each frame's scores are one row of the run's
``.jsonl``, and the summary is computed from those rows.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np

from eos_pomdp.bench.distributed import map_scenes
from eos_pomdp.bench.results import SceneLog, failed, report, succeeded
from eos_pomdp.camera import validate_rgbd
from eos_pomdp.errors import InputError
from eos_pomdp.eval.datasets import open_dataset
from eos_pomdp.eval.metrics import best_iou, segmentation_metrics
from eos_pomdp.eval.sizes import (OUTCOMES, SEGMENT_OUTCOMES, WHOLE_IOU, object_lengths, object_outcomes,
                                  outcome_counts, segment_outcomes, size_bin_names, whole_by_size)
from eos_pomdp.perception.baselines import METHODS, run_methods
from eos_pomdp.perception.base import DEFAULT_SEGMENTER, backend_label
from eos_pomdp.perception.uncos import UncOS, UncOSConfig

log = logging.getLogger(__name__)

SCORES = ("P_n", "R_n", "F_n", "P", "R", "F")


def run_bench_segment(data_dir: str | Path, limit: int | None = None, methods=None, json_out: str | Path | None = None,
                      segmenter=DEFAULT_SEGMENTER, topdown=DEFAULT_SEGMENTER, progress: bool = True, seed: int = 0,
                      config: UncOSConfig = UncOSConfig(), resume: bool = False, workers: int = 0,
                      address: str | None = None) -> dict:
    """Benchmark ``methods`` (default all of :data:`~eos_pomdp.perception.baselines.METHODS`) on the first
    ``limit`` frames of the dataset at ``data_dir``; frames without ground truth are an error. Writes the result to
    ``json_out`` when given, and each frame's scores as it finishes to its ``.jsonl`` (:mod:`eos_pomdp.bench.results`;
    ``resume``: frames already there are not run again). A frame whose segmentation fails is recorded with its error
    and counted in ``"failed"``. ``segmenter`` / ``topdown``: backend names or instances; ``seed``: UncOS's seed.
    ``workers`` / ``address``: the frames run on Ray workers (:func:`~eos_pomdp.bench.distributed.map_scenes`), each
    building its own backends from the names (an instance is pickled to every worker)."""
    methods = tuple(METHODS if methods is None else methods)
    ds = open_dataset(data_dir, limit=limit).check(labels=True)
    if len(ds) == 0:
        raise InputError(f"the dataset at {data_dir} holds no frame")
    first = ds[0]  # a wrong depth scale or camera fails every frame: found before the results file is begun
    validate_rgbd(first.rgb, first.depth, first.K)
    scores = _FrameScores(config, segmenter, topdown, methods, seed)
    run = {"benchmark": "segment", "data": str(data_dir), "limit": limit, "methods": list(methods), "seed": seed,
           "segmenter": backend_label(segmenter), "topdown": backend_label(topdown), "config": repr(config)}
    log = SceneLog(json_out, run, resume=resume)
    rows = map_scenes(scores, ((frame.name, frame) for frame in ds), log, workers=workers, address=address,
                      total=len(ds), progress="bench segment" if progress else None)
    result = segment_result(log.run, rows)
    return report(result, format_table(result), json_out)


class _FrameScores:
    """One frame's scores of every method: a frame's row of :func:`run_bench_segment`. Pickled, it carries its
    arguments, and unpickled (in a Ray worker) it builds its own :class:`UncOS`."""

    def __init__(self, config: UncOSConfig, segmenter, topdown, methods: tuple[str, ...], seed: int):
        self.args = (config, segmenter, topdown, methods, seed)
        self.uncos = UncOS(config, segmenter=segmenter, topdown=topdown)
        self.methods, self.seed = methods, seed
        self.frames = 0  # frames this process has scored: the first one's times carry the compilation

    def __reduce__(self):
        return _FrameScores, self.args

    def __call__(self, frame) -> dict:
        if not (frame.label > 0).any():  # recorded as the frame's failure, never scored as F = 0
            raise InputError(f"frame {frame.name}: its label holds no object, so its F-measures are undefined")
        out = run_methods(self.uncos, frame.rgb, frame.depth, frame.K, methods=self.methods, seed=self.seed,
                          gt_label=frame.label)
        lengths = object_lengths(frame.label, frame.depth, frame.K)
        ious = {m: best_iou(label, frame.label) for m, (label, _) in out.items()}
        outcomes = {m: object_outcomes(label, frame.label) for m, (label, _) in out.items()}
        objects = {"length": [round(v, 4) for v in lengths.values()],
                   "iou": {m: [round(iou[k], 4) for k in lengths] for m, iou in ious.items()},
                   "outcome": {m: [o[k] for k in lengths] for m, o in outcomes.items()},
                   "segments": {m: segment_outcomes(label, frame.label) for m, (label, _) in out.items()}}
        row = {"methods": {m: dataclasses.asdict(segmentation_metrics(label, frame.label)) | {"seconds": secs}
                           for m, (label, secs) in out.items()}, "objects": objects}
        self.frames += 1
        return row | {"timed_cold": True} if self.frames == 1 else row


def segment_result(run: dict, rows: list[dict]) -> dict:
    """The result of :func:`run_bench_segment` from its run line and frame rows: means over the frames that did not
    fail; raises :class:`InputError` when every frame failed."""
    ok = succeeded(rows)
    if not ok:
        raise InputError(f"every frame failed: {failed(rows)}")
    result = {"dataset": run["data"], "images": len(ok), "methods": {}, "median_seconds_per_image": {},
              "failed": failed(rows)}
    for m in run["methods"]:
        result["methods"][m] = {k: 100.0 * float(np.mean([r["methods"][m][k] for r in ok])) for k in SCORES}
        result["methods"][m]["seconds_per_image"] = float(np.mean([r["methods"][m]["seconds"] for r in ok]))
        warm = [r for r in ok if not r.get("timed_cold")] or ok
        result["median_seconds_per_image"][m] = float(np.median([r["methods"][m]["seconds"] for r in warm]))
    sized = [r["objects"] for r in ok if "objects" in r]
    if sized and run["methods"]:
        lengths = [v for o in sized for v in o["length"]]
        shares = {}
        for m in run["methods"]:
            counts, share = whole_by_size(lengths, [v for o in sized for v in o["iou"][m]])
            shares[m] = [None if np.isnan(x) else round(100.0 * x, 2) for x in share]
        # rows of older runs hold no sizes: "frames" says how many do
        result["whole_by_size"] = {"bins_cm": size_bin_names(), "objects": counts, "whole_iou": WHOLE_IOU,
                                   "frames": len(sized), "methods": shares}
    told = [o for o in sized if "outcome" in o]  # rows of older runs hold no outcomes
    if told and run["methods"]:
        result["outcomes"] = {"frames": len(told), "objects": sum(len(o["length"]) for o in told),
                              "methods": {m: outcome_counts([v for o in told for v in o["outcome"][m]])
                                          for m in run["methods"]},
                              "segments": {m: outcome_counts([v for o in told for v in o["segments"][m]],
                                                             SEGMENT_OUTCOMES) for m in run["methods"]}}
    return result


def format_table(result: dict) -> str:
    """The benchmark result as a plain-text table (scores in percent, seconds per image)."""
    head = f"{'method':<27}" + "".join(f"{k:>7}" for k in SCORES) + f"{'s/img':>8}{'median':>8}"
    lines = [f"{result['dataset']}: {result['images']} images", head, "-" * len(head)]
    if result.get("failed"):
        lines.insert(1, f"failed, not scored: {len(result['failed'])} frames ("
                        + "; ".join(f"{f['scene']}: {f['error']}" for f in result["failed"]) + ")")
    for m, row in result["methods"].items():
        med = result.get("median_seconds_per_image", {}).get(m, float("nan"))
        lines.append(f"{m:<27}" + "".join(f"{row[k]:7.1f}" for k in SCORES)
                     + f"{row['seconds_per_image']:8.2f}{med:8.2f}")
    sizes = result.get("whole_by_size")
    if sizes:
        lines += ["", f"objects read whole (IoU >= {sizes['whole_iou']}), % by visible length (cm), "
                      f"{sizes.get('frames', result['images'])} images:",
                  f"{'':<27}" + "".join(f"{b:>8}" for b in sizes["bins_cm"]),
                  f"{'objects':<27}" + "".join(f"{n:8d}" for n in sizes["objects"])]
        for m, share in sizes["methods"].items():
            lines.append(f"{m:<27}" + "".join(f"{'-':>8}" if x is None else f"{x:8.1f}" for x in share))
    outcomes = result.get("outcomes")
    if outcomes:
        lines += ["", f"ground-truth objects by outcome, {outcomes['objects']} objects in {outcomes['frames']} images:",
                  f"{'':<27}" + "".join(f"{k:>8}" for k in OUTCOMES)]
        for m, counts in outcomes["methods"].items():
            lines.append(f"{m:<27}" + "".join(f"{counts[k]:8d}" for k in OUTCOMES))
        lines += ["", "predicted segments by outcome:", f"{'':<27}" + "".join(f"{k:>9}" for k in SEGMENT_OUTCOMES)]
        for m, counts in outcomes["segments"].items():
            lines.append(f"{m:<27}" + "".join(f"{counts[k]:9d}" for k in SEGMENT_OUTCOMES))
    return "\n".join(lines)


__all__ = ["format_table", "run_bench_segment", "segment_result"]
