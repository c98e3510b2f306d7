"""Compare the figures of two benchmark result files, ignoring timings (``eos-pomdp bench compare A.json B.json``).

Every number, string and flag of the two summaries is compared by its path (``methods.eos.F_n_per_scene[3][1]``),
and, when both files have their per-scene rows beside them (``A.jsonl``, :mod:`eos_pomdp.bench.results`), every row
by its scene. Keys that hold timings (their name says seconds, time, or ends in ``_s``) are left out: a rerun on a
shared machine changes them and nothing else; so are the counts of ``compilations``, which change with what the
process compiled before (a scene run after others, or in another Ray worker). A key present in one file only is
listed apart; when its value equals that of a key present only in the other (a renamed key), the pair is named.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

from eos_pomdp.bench.results import jsonl_path, read_rows
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.validate import read_json

#: Keys whose values are timings, not figures.
TIMING = re.compile(r"second|time|(^|_)s$|_ms$")
#: Keys that count what a process compiled (its warm caches: a scene run after others, or in another worker,
#: compiles less), not figures.
COMPILATIONS = re.compile(r"^compilations$")


@dataclasses.dataclass(frozen=True)
class Comparison:
    """``compared``: values compared; ``differences``: ``"path: A vs B"`` for each that differs; ``only_a`` /
    ``only_b``: paths present in one file only; ``renamed``: ``(path in A, path in B)`` pairs of such keys with equal
    values; ``ignored``: the timing keys left out."""

    compared: int
    differences: list[str]
    only_a: list[str]
    only_b: list[str]
    renamed: list[tuple[str, str]]
    ignored: list[str]

    @property
    def identical(self) -> bool:
        """Some values were compared and none differs (keys present in one file only do not count)."""
        return self.compared > 0 and not self.differences


def _walk(value, path: str, out: dict, ignored: set) -> None:
    """Flatten ``value`` into ``out[path] = leaf``, leaving out timing keys (recorded in ``ignored``)."""
    if isinstance(value, dict):
        for k, v in value.items():
            if TIMING.search(str(k)) or COMPILATIONS.search(str(k)):
                ignored.add(str(k))
                continue
            _walk(v, f"{path}.{k}" if path else str(k), out, ignored)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _walk(v, f"{path}[{i}]", out, ignored)
        if not value:
            out[path] = []
    else:
        out[path] = value


def figures(value) -> dict:
    """The leaves of a JSON value by path (``methods.eos.F_n[1]``), timing and compilation keys left out."""
    out: dict = {}
    _walk(value, "", out, set())
    return out


def _equal(a, b, tolerance: float) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return a == b or (math.isfinite(a) and math.isfinite(b) and abs(a - b) <= tolerance)
    return a == b


def _documents(path: Path) -> dict:
    """The summary of a result file, and its per-scene rows keyed by scene when they are beside it."""
    doc = {"summary": read_json(path, "result file")}
    if not isinstance(doc["summary"], dict):
        raise InputError(f"result file {path} holds a {type(doc['summary']).__name__}, not a benchmark's summary "
                         "(a JSON object)")
    rows = jsonl_path(path)
    if rows.is_file() and rows != path:
        run, scene_rows, _ = read_rows(rows)
        doc["rows"] = {"run": run} | {f"scene {json.dumps(r['scene'])}": r for r in scene_rows}
    return doc


def compare(a: str | Path, b: str | Path, *, tolerance: float = 0.0) -> Comparison:
    """Compare result files ``a`` and ``b``: numbers equal within ``tolerance`` (absolute), everything else equal."""
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance >= 0):
        raise ConfigError(f"the tolerance must be a finite number >= 0, got {tolerance!r}")
    docs = [_documents(Path(p)) for p in (a, b)]
    if ("rows" in docs[0]) != ("rows" in docs[1]):
        for d in docs:
            d.pop("rows", None)  # only one has per-scene rows: compare the summaries
    flat, ignored = ({}, {}), set()
    for d, f in zip(docs, flat):
        _walk(d, "", f, ignored)
    fa, fb = flat
    common = [p for p in fa if p in fb]
    differences = [f"{p}: {fa[p]!r} vs {fb[p]!r}" for p in common if not _equal(fa[p], fb[p], tolerance)]
    only_a = [p for p in fa if p not in fb]
    only_b = [p for p in fb if p not in fa]
    renamed = _renamed(docs, only_a, only_b)
    return Comparison(len(common), differences, only_a, only_b, renamed, sorted(ignored))


def _renamed(docs: list[dict], only_a: list[str], only_b: list[str]) -> list[tuple[str, str]]:
    """Pairs of top-level summary keys, one only in each file, whose values are equal."""
    def tops(paths):
        return {p.split(".")[1].split("[")[0] for p in paths if p.startswith("summary.")}

    sa, sb = docs[0]["summary"], docs[1]["summary"]
    return [(f"summary.{x}", f"summary.{y}") for x in sorted(tops(only_a) - set(sb))
            for y in sorted(tops(only_b) - set(sa)) if sa[x] == sb[y]]


def format_comparison(result: Comparison, a: str | Path, b: str | Path) -> str:
    """The comparison as text: a verdict line, then the differences and the keys of one file only."""
    lines = [f"A: {a}", f"B: {b}",
             f"{result.compared} values compared (timing keys ignored: {', '.join(result.ignored) or 'none'}): "
             + ("identical" if result.identical else f"{len(result.differences)} differ")]
    lines += [f"  differs  {d}" for d in result.differences]
    renamed_a = {x for x, _ in result.renamed}
    renamed_b = {y for _, y in result.renamed}
    lines += [f"  renamed  {x} (A) = {y} (B), same value" for x, y in result.renamed]
    lines += [f"  only A   {p}" for p in result.only_a if not any(p.startswith(r) for r in renamed_a)]
    lines += [f"  only B   {p}" for p in result.only_b if not any(p.startswith(r) for r in renamed_b)]
    return "\n".join(lines)


__all__ = ["COMPILATIONS", "Comparison", "TIMING", "compare", "figures", "format_comparison"]
