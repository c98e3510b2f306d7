"""Writing output files atomically, and checking output locations before a computation starts.

Every file the command line writes goes through :func:`atomic_paths`: it is written under a temporary name in its
own folder (``.<stem>.<random>.tmp<suffix>``, the suffix kept so that writers choosing a format by it still work)
and renamed onto its name only when the writing succeeded (``os.replace``, atomic on POSIX). An error or Ctrl-C on
the way removes the temporaries, so a reader never sees a half-written file and an interrupted run leaves none.

:func:`read_fitted` reads back the small versioned JSON files of fitted parameters that ``eos-pomdp fit ...``
writes and the package ships.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from eos_pomdp.errors import CheckpointError, OutputError


def _nearest_existing(path: Path) -> Path:
    for p in (path, *path.parents):
        if p.exists():
            return p
    return Path(".")


def check_output_folder(path: str | Path, flag: str = "output folder") -> Path:
    """Raise :class:`OutputError` unless ``path`` is a folder that exists and is writable, or can be made (its
    nearest existing ancestor is a writable folder). Makes nothing: a run that fails later leaves no empty folder.
    ``flag`` names the argument in the message (``--out``)."""
    path = Path(path)
    existing = _nearest_existing(path.absolute())
    if not existing.is_dir():
        what = "is a file" if existing == path.absolute() else f"lies under {existing}, which is a file"
        raise OutputError(f"{flag} {path} {what}; expected a folder")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as e:
        raise OutputError(f"{flag} {path}: cannot write in {existing} ({e.strerror or e})") from None
    return path


def check_output_file(path: str | Path, flag: str = "output file") -> Path:
    """Raise :class:`OutputError` unless ``path`` can be written as a file: it is not a folder and its folder passes
    :func:`check_output_folder`."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{flag} {path} is a folder; expected a file name")
    check_output_folder(path.parent, f"{flag} {path}: its folder")
    return path


@contextlib.contextmanager
def atomic_paths(*paths: str | Path) -> Iterator[list[Path]]:
    """Temporary paths to write ``paths`` under; on leaving the block without error each is renamed onto its path,
    all of them or none: a rename that fails puts back the files the earlier ones replaced. Else (any exception,
    KeyboardInterrupt included) the temporaries are removed and ``paths`` left as they were. Folders are made as
    needed. An ``OSError`` while writing or renaming raises :class:`OutputError`."""
    finals = [Path(p) for p in paths]
    token = secrets.token_hex(4)
    temps = [p.with_name(f".{p.stem}.{token}.tmp{p.suffix}") for p in finals]
    try:
        for p in finals:
            p.parent.mkdir(parents=True, exist_ok=True)
        yield temps
        _replace_all(temps, finals, token)
    except BaseException as e:
        for tmp in temps:
            with contextlib.suppress(OSError):
                tmp.unlink()
        if isinstance(e, OSError) and not isinstance(e, OutputError):
            raise OutputError(f"cannot write {', '.join(map(str, finals))}: {e.strerror or e}") from e
        raise


def _replace_all(temps: list[Path], finals: list[Path], token: str) -> None:
    """Rename each of ``temps`` onto its final path, all or none: each file replaced is kept aside until every
    rename has succeeded, and put back (the new files removed) when one fails."""
    done = []  # (final, its former file set aside or None)
    try:
        for tmp, final in zip(temps, finals):
            if final.is_dir():
                raise IsADirectoryError(21, "is a folder", str(final))
            former = None
            if final.exists():
                former = final.with_name(f".{final.stem}.{token}.old{final.suffix}")
                os.replace(final, former)
            done.append((final, former))
            os.replace(tmp, final)
    except BaseException:
        for final, former in reversed(done):
            with contextlib.suppress(OSError):
                final.unlink()  # absent when its own rename failed
            if former is not None:
                with contextlib.suppress(OSError):
                    os.replace(former, final)
        raise
    for _, former in done:
        if former is not None:
            with contextlib.suppress(OSError):
                former.unlink()


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """:func:`atomic_paths` of one path: ``with atomic_path(p) as tmp: fig.savefig(tmp)``."""
    with atomic_paths(path) as (tmp,):
        yield tmp


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | Path, obj, *, indent: int | None = 1, default=None) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=indent, default=default))


def atomic_write_png(path: str | Path, image) -> Path:
    """An H×W×3 (RGB) or H×W uint8 image as PNG."""
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")
    return Path(path)


def atomic_save_figure(path: str | Path, fig) -> Path:
    """A matplotlib figure as PNG."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)


def read_fitted(path: str | Path, version: int, what: str, command: str, values: Callable[[dict], object]):
    """``values(content)`` of the fitted-parameter file ``path`` (JSON with a ``version``), written by ``command``.
    Raises :class:`CheckpointError` naming the path, and ``what`` it should hold, when the file is missing, is not
    JSON, is of another version than ``version``, or lacks what ``values`` reads (its KeyError, TypeError, ValueError
    or AttributeError)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no fitted {what} there ({command})")
    try:
        content = json.loads(path.read_text())
        found = content.get("version")
        out = values(content)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise CheckpointError(f"{path} is not a fitted {what} ({command}): {e}") from None
    if found != version:
        raise CheckpointError(f"{path}: fitted {what} of version {found!r}, expected {version}")
    return out


__all__ = ["atomic_path", "atomic_paths", "atomic_save_figure", "atomic_write_bytes", "atomic_write_json",
           "atomic_write_png", "atomic_write_text", "check_output_file", "check_output_folder", "read_fitted"]
