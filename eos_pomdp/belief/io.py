"""Saving and loading a belief: a robot program can stop and resume, or hand a belief to another process.

The file is :meth:`FactoredBelief.save`'s compressed ``.npz`` (every array field, the frame it carries, and the
configuration as JSON), written atomically: to a temporary file in the same folder, flushed to disk, then renamed
over ``path``, so a reader never sees half a file and an interrupted save leaves the previous file as it was.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

from eos_pomdp.belief.state import FactoredBelief, check_belief
from eos_pomdp.errors import ConfigError, InputError, OutputError
from eos_pomdp.io import atomic_path


class BeliefFileError(InputError):
    """A belief file is missing, unreadable, or not a saved :class:`FactoredBelief`."""


def save_belief(path: str | Path, belief: FactoredBelief) -> Path:
    """Write ``belief`` to ``path`` atomically (the name is kept as given; ``.npz`` is the customary suffix) and
    return the path. Raises :class:`BeliefFileError` when the folder does not exist or cannot be written, and
    :class:`InputError` for something other than a belief."""
    check_belief(belief, "save_belief")
    path = Path(path)
    if not path.parent.is_dir():
        raise BeliefFileError(f"cannot save the belief to {path}: folder {path.parent} does not exist")
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            belief.save(f)
            f.flush()
            os.fsync(f.fileno())
    except OutputError as e:
        raise BeliefFileError(f"cannot save the belief to {path}: {e}") from None
    return path


def load_belief(path: str | Path) -> FactoredBelief:
    """The belief saved at ``path`` by :func:`save_belief` (or :meth:`FactoredBelief.save`). Raises
    :class:`BeliefFileError` for a missing, truncated or foreign file."""
    if not isinstance(path, (str, Path)):
        raise BeliefFileError(f"a belief file's path is a str or Path, got {type(path).__name__}")
    path = Path(path)
    if not path.is_file():
        raise BeliefFileError(f"belief file {path} does not exist")
    try:
        return FactoredBelief.load(path)
    except (InputError, ConfigError) as e:
        raise BeliefFileError(f"{path} is not a saved belief: {e}") from None
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError, TypeError) as e:
        raise BeliefFileError(f"{path} is not a readable saved belief (corrupt or truncated?): "
                              f"{type(e).__name__}: {e}") from None


__all__ = ["BeliefFileError", "load_belief", "save_belief"]
