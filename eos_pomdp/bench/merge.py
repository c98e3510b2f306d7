"""Partial runs of one benchmark merged into one summary (``eos-pomdp bench merge A.jsonl B.jsonl --json OUT``).

Runs of a benchmark with the same arguments — interrupted at different points, or run on several machines — each
hold the rows of some scenes (:mod:`eos_pomdp.bench.results`). Merged, they are one run: their run lines must be
equal, a scene found in several files must have the same figures in each (timings and compilation counts aside,
:func:`~eos_pomdp.bench.compare.figures`; the first file's row is kept), and the rows are sorted by scene. The
summary is computed by the function the benchmark computes its own with, so merged parts give the whole run's.

Shards (``--shards``) are runs that differ only in their seed and number of scenes, e.g. the six report shards of
Table II (docs/seeds.md): pooled, each scene is named ``[seed, scene]`` and the summary is over all of them.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from eos_pomdp.bench.compare import figures
from eos_pomdp.bench.results import jsonl_path, read_rows, succeeded, write_json
from eos_pomdp.errors import InputError
from eos_pomdp.io import atomic_write_text


#: The run-line keys shards may differ in (``--shards``).
SHARD_KEYS = ("seed", "scenes")


def merge_rows(paths: Sequence[str | Path], *, shards: bool = False) -> tuple[dict, list[dict]]:
    """``(run, rows)`` of the per-scene files ``paths`` (``A.jsonl``, or ``A.json`` for the file beside it): their
    common run line and every scene's row once, sorted by scene id. Raises :class:`InputError` when the run lines
    differ or a scene's figures differ between files. ``shards``: the run lines may differ in :data:`SHARD_KEYS`;
    each scene is then named ``[seed, scene]``, and the run line holds ``seeds`` and the pooled ``scenes``."""
    if not paths:
        raise InputError("merge needs at least one per-scene results file")
    run, rows, seeds = None, {}, set()
    for path in paths:
        part_run, part, _ = read_rows(jsonl_path(path))
        if shards:
            seeds.add(part_run.get("seed"))
            part = [r | {"scene": [part_run.get("seed"), r["scene"]]} for r in part]
            part_run = {k: v for k, v in part_run.items() if k not in SHARD_KEYS}
        if run is None:
            run = part_run
        elif part_run != run:
            also = "" if shards else " (runs of other seeds pool with --shards)"
            raise InputError(f"{path} holds a run with other arguments ({part_run}) than {paths[0]} ({run}); only "
                             f"runs of the same arguments merge{also}")
        for row in part:
            kept = rows.setdefault(json.dumps(row["scene"]), row)
            if kept is not row:
                _same_figures(kept, row, path)
    if shards:
        run = run | {"seeds": sorted(seeds), "scenes": len(rows)}
    return run, sorted(rows.values(), key=lambda r: (isinstance(r["scene"], str), r["scene"]))


def _same_figures(kept: dict, row: dict, path) -> None:
    a, b = figures(kept), figures(row)
    differ = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    if differ:
        raise InputError(f"scene {row['scene']!r} has other figures in {path} than in an earlier file "
                         f"({', '.join(differ[:5])}); the runs do not agree")


def _benchmark(name: str):
    """``(result, format)`` of the benchmark ``name``: its summary from its run line and rows, and its table."""
    from eos_pomdp.bench import embodied, headroom, oracle, predict, segment

    known = {"embodied": (embodied.embodied_result, embodied.format_table),
             "headroom": (headroom.headroom_result, headroom.format_headroom),
             "segment": (segment.segment_result, segment.format_table),
             "oracle": (oracle.oracle_result, embodied.format_table),
             "pushes": (oracle.pushes_result, oracle.format_pushes),
             "predict": (predict.predict_result, predict.format_predict)}
    if name not in known:
        raise InputError(f"no merge for benchmark {name!r}; merge knows {', '.join(known)}")
    return known[name]


def merge_results(paths: Sequence[str | Path], json_out: str | Path | None = None, *, shards: bool = False) -> dict:
    """Merge the per-scene files ``paths`` (:func:`merge_rows`; ``shards``: runs of several seeds pooled) and
    summarize them as their benchmark does: prints its table, writes the summary to ``json_out`` and the merged rows
    to its ``.jsonl``; returns the summary."""
    run, rows = merge_rows(paths, shards=shards)
    result_of, table = _benchmark(run.get("benchmark"))
    if not succeeded(rows):
        raise InputError(f"{', '.join(map(str, paths))}: no scene ran to the end; nothing to summarize")
    try:
        result = result_of(run, rows)
    except (KeyError, TypeError, AttributeError, IndexError, ValueError) as err:  # a file edited or of another kind
        raise InputError(f"{', '.join(map(str, paths))}: its rows lack the {run.get('benchmark')} benchmark's "
                         f"figures ({type(err).__name__}: {err})") from None
    print(table(result))
    if json_out is not None:
        atomic_write_text(jsonl_path(json_out), "".join(json.dumps(line) + "\n" for line in [{"run": run}] + rows))
        write_json(json_out, result)
    return result


__all__ = ["SHARD_KEYS", "merge_results", "merge_rows"]
