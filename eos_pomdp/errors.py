"""Typed errors. Every error says what was wrong and what was expected.

Each class maps to an exit code of the ``eos-pomdp`` command line (:data:`EXIT_CODES`, :func:`exit_code`): the
command prints ``error: <ClassName>: <message>`` on one line of stderr and exits with the code of the nearest class
in the error's ancestry. An interrupted run (Ctrl-C) exits with :data:`INTERRUPTED`.
"""


class EOSError(Exception):
    """Base class of every error raised on purpose by eos_pomdp."""


class InputError(EOSError, ValueError):
    """An input array, file or argument has the wrong shape, dtype, range or content."""


class DepthUnitsError(InputError):
    """Depth looks like millimetres (or another unit) where metres are expected."""


class EmptyDepthError(InputError):
    """The depth image has no valid reading."""


class NoTablePlaneError(EOSError):
    """No supporting plane could be fitted to the depth image."""


class EmptySceneError(EOSError):
    """Nothing stands on the table: there is no object to segment or push."""


class CapacityError(EOSError, ValueError):
    """A scene exceeds a fixed capacity of the belief; the message names the capacity to raise."""


class ConfigError(EOSError, ValueError):
    """A configuration value is out of its documented range."""


class CheckpointError(EOSError, FileNotFoundError):
    """A model checkpoint (or the package that reads it) is missing or does not match its config."""


class BackendUnavailableError(EOSError, ImportError):
    """An optional backend's package is not installed; the message names what to install."""


class OutputError(EOSError, OSError):
    """An output path cannot be written: a folder that is a file, a read-only or missing location, a full disk."""


#: Exit code of the command line per error class; a subclass takes the code of its nearest listed ancestor.
EXIT_CODES: dict[type, int] = {
    EOSError: 1,
    InputError: 2,
    DepthUnitsError: 2,
    EmptyDepthError: 2,
    ConfigError: 2,
    NoTablePlaneError: 3,
    EmptySceneError: 4,
    CapacityError: 5,
    CheckpointError: 6,
    BackendUnavailableError: 7,
    OutputError: 8,
}

#: Exit code of a run interrupted by Ctrl-C (128 + SIGINT, the shell's convention).
INTERRUPTED = 130


def exit_code(error: BaseException) -> int:
    """The exit code of ``error``: that of the first class of its method resolution order in :data:`EXIT_CODES`."""
    for cls in type(error).__mro__:
        if cls in EXIT_CODES:
            return EXIT_CODES[cls]
    return 1
