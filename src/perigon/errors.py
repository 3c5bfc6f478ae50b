"""The project's own error types.

`InputError` is bad input from a user: the CLI prints its one-line message and exits 2.
`SolverError` is a numerical failure the user must know about (no convergence): exit 1.
`OutputError` is an output that could not be written once the work was done (disk full, file too
large, the folder vanished): exit 1; the previous file, if any, is unchanged and no temporary is left.
"""
from __future__ import annotations


class PerigonError(Exception):
    """Base class of every error perigon raises on purpose."""


class InputError(PerigonError, ValueError):
    """A file, flag or value the user gave is unusable.

    The message names the file, row and column (or field) where that applies, so that it can be
    printed as one line.
    """

    def __init__(self, message: str, *, path: str | None = None, row: int | None = None,
                 column: str | None = None):
        where = []
        if path is not None:
            where.append(str(path))
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column!r}" if path is not None or row is not None else str(column))
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)
        self.path, self.row, self.column = path, row, column


class SolverError(PerigonError, RuntimeError):
    """A numerical procedure did not reach a trustworthy answer."""


class OutputError(PerigonError, RuntimeError):
    """An output could not be written (an OSError while writing, e.g. no space left on the device).

    Raised by `perigon.fileio` after it has removed its temporary file or folder, so the message
    can say that nothing was changed. ``path`` is the output the user named."""

    def __init__(self, path: str, exc: OSError | str):
        reason = exc if isinstance(exc, str) else (exc.strerror or str(exc))
        super().__init__(f"cannot write {path}: {reason}")
        self.path, self.reason = path, reason


class AcquisitionError(PerigonError, RuntimeError):
    """The acquisition procedure could not record a pose (names the set and station)."""


class DeviceError(AcquisitionError):
    """A device of the rig failed: timed out, disconnected, refused a command or sent a garbled frame.

    ``device`` names the device as the user configured it (e.g. ``psd2 (KPA101 on /dev/ttyUSB1)``);
    the acquisition procedure adds the step (set, station, pose) when it reports the error.
    """

    def __init__(self, device: str, message: str):
        super().__init__(f"{device}: {message}")
        self.device, self.message = device, message
