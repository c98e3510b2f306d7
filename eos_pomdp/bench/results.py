"""Per-scene results of a benchmark run: one JSON line per scene, written as the scene finishes.

A run with ``--json out.json`` also writes ``out.jsonl``: first a line ``{"run": {...}}`` naming the benchmark and
its arguments, then one line per scene, ``{"scene": id, ...figures}`` or ``{"scene": id, "error": "Type: message"}``
for a scene that failed with an :class:`~eos_pomdp.errors.EOSError`. Lines are appended and flushed one by one, so an
interrupted run keeps every scene it finished; the summary in ``out.json`` is computed from these rows.
``--resume`` reads the file back, drops a torn last line (the scene that was being written when the run stopped),
checks that the run's arguments are the same, and runs only the scenes not in it. With Ray workers
(:mod:`eos_pomdp.bench.distributed`) the process that started the run is still the file's only writer, and the rows
come in the order the scenes finish; files of partial runs merge (:mod:`eos_pomdp.bench.merge`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path

from eos_pomdp.errors import ConfigError, EmptySceneError, EOSError, InputError
from eos_pomdp.io import atomic_write_json, atomic_write_text


def jsonl_path(json_out: str | Path) -> Path:
    """The per-scene file beside a result file: ``out.json`` → ``out.jsonl``."""
    return Path(json_out).with_suffix(".jsonl")


def read_rows(path: str | Path) -> tuple[dict, list[dict], int]:
    """``(run, rows, size)`` of a per-scene file: its run line, its scene rows, and the byte length of its complete
    lines. A last line that does not parse or lacks its newline is torn and left out; any other bad line (not JSON,
    a run line that is no object, a scene row that is no object with a ``"scene"``), and a missing file, raise
    :class:`InputError`."""
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise InputError(f"per-scene results file {path}: {err.strerror or err}") from None
    lines = data.split(b"\n")
    complete = lines[:-1]  # the part after the last newline is torn (or empty)
    parsed, size = [], 0
    for i, line in enumerate(complete):
        try:
            parsed.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(complete) - 1 and not lines[-1]:
                break  # a torn last line that happened to end in a newline
            raise InputError(f"{path}: line {i + 1} is not JSON") from None
        size += len(line) + 1
    if not parsed or not isinstance(parsed[0], dict) or not isinstance(parsed[0].get("run"), dict):
        raise InputError(f"{path}: no run line ({{\"run\": {{...}}}}); not a per-scene results file")
    for i, row in enumerate(parsed[1:], start=2):
        if not isinstance(row, dict) or row.get("scene") is None:
            raise InputError(f"{path}: line {i} is no scene row (an object with a \"scene\")")
    return parsed[0]["run"], parsed[1:], size


def _plain(row: dict) -> dict:
    """The row as it reads back from JSON (tuples become lists, numpy scalars plain numbers)."""
    return json.loads(json.dumps(row, default=_scalar))


def _scalar(value):
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


class SceneLog:
    """The per-scene rows of one run. ``json_out``: the result file (``None``: rows are kept in memory only);
    ``run``: the benchmark's name and arguments (JSON-able), written first and compared on ``resume``."""

    def __init__(self, json_out: str | Path | None, run: dict, *, resume: bool = False):
        self.run = _plain(run)
        self.path = jsonl_path(json_out) if json_out is not None else None
        self.done: dict[str, dict] = {}
        if self.path is None:
            if resume:
                raise ConfigError("resume needs a results file (--json OUT)")
            return
        if resume and self.path.exists():
            run_before, rows, size = read_rows(self.path)
            if run_before != self.run:
                raise ConfigError(f"{self.path} holds a run with other arguments ({run_before}); resume needs the "
                                  f"same ({self.run})")
            os.truncate(self.path, size)  # the torn last line goes, so that appends start on a fresh line
            self.done = {_key(r["scene"]): r for r in rows}
        else:
            atomic_write_text(self.path, json.dumps({"run": self.run}) + "\n")

    def add(self, row: dict) -> dict:
        """Record one scene's row (appended, flushed and synced to the file); returns it as read back from JSON."""
        row = _plain(row)
        if self.path is not None:
            with self.path.open("a") as f:
                f.write(json.dumps(row) + "\n")
                f.flush()
                os.fsync(f.fileno())
        self.done[_key(row["scene"])] = row
        return row

    def get(self, scene_id) -> dict | None:
        """The recorded row of ``scene_id``, or None when it has not run."""
        return self.done.get(_key(scene_id))

    def rows(self, scenes: Iterable[tuple[object, object]], run_scene: Callable[[object], dict]) -> list[dict]:
        """One row per ``(scene id, scene)``, in order, run here one after the other: the recorded row of a scene
        already done, else :func:`scene_row` (recorded as it finishes)."""
        out = []
        for scene_id, scene in scenes:
            row = self.get(scene_id)
            out.append(row if row is not None else self.add(scene_row(run_scene, scene_id, scene)))
        return out


def scene_row(run_scene: Callable[[object], dict], scene_id, scene) -> dict:
    """``{"scene": scene_id} | run_scene(scene)``, or ``{"scene": scene_id, "error": "Type: message"}`` when it raises
    an :class:`EOSError` (a :class:`ConfigError` is the run's, not the scene's, and propagates)."""
    try:
        return {"scene": scene_id} | run_scene(scene)
    except ConfigError:
        raise
    except EOSError as err:
        return {"scene": scene_id, "error": f"{type(err).__name__}: {err}"}


def _key(scene_id) -> str:
    return json.dumps(scene_id)


def succeeded(rows: list[dict]) -> list[dict]:
    """The rows of scenes that ran to the end."""
    return [r for r in rows if "error" not in r]


def failed(rows: list[dict]) -> list[dict]:
    """``{"scene", "error"}`` of every scene that failed."""
    return [{"scene": r["scene"], "error": r["error"]} for r in rows if "error" in r]


def ran(rows: list[dict]) -> list[dict]:
    """:func:`succeeded`'s rows; raises :class:`EmptySceneError` when no scene ran to the end (nothing to
    summarize)."""
    ok = succeeded(rows)
    if not ok:
        raise EmptySceneError(f"every scene failed: {failed(rows)}")
    return ok


def write_json(path: str | Path, result: dict) -> None:
    """Write a benchmark's summary to ``path``, atomically (folders made as needed)."""
    atomic_write_json(path, result, indent=2)


def report(result: dict, table: str, json_out: str | Path | None) -> dict:
    """A benchmark's end: print its ``table``, write ``result`` to ``json_out`` (when given); returns ``result``."""
    print(table)
    if json_out is not None:
        write_json(json_out, result)
    return result


def format_figures(result: dict, title: str) -> str:
    """A benchmark's figures as a two-column table under ``title``: nested dicts flattened to dotted names, floats
    to 4 significant digits (whole numbers from 10⁴)."""
    rows = list(_flatten(result))
    width = max((len(name) for name, _ in rows), default=0)
    return "\n".join([title] + [f"  {name:<{width}}  {_shown(value)}" for name, value in rows])


def _flatten(result: dict, prefix: str = ""):
    for name, value in result.items():
        if isinstance(value, dict) and value:
            yield from _flatten(value, f"{prefix}{name}.")
        else:
            yield f"{prefix}{name}", value


def _shown(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.0f}"
    if isinstance(value, (list, tuple)):
        return ", ".join(_shown(v) for v in value)
    return "-" if value is None else str(value)


__all__ = ["SceneLog", "failed", "format_figures", "jsonl_path", "ran", "read_rows", "report", "scene_row",
           "succeeded", "write_json"]
