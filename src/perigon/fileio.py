"""Files in and out: every output appears whole or not at all, and nothing the user had is lost.

This module is the one place that owns those guarantees:

* **Files** (`atomic_write_bytes`): written to a temporary file beside the destination, fsync'ed
  and renamed into place (`os.replace`, atomic on POSIX): an interrupted run leaves the old file or
  the new one, never a mix. The new file gets the mode any tool would give it (0666 minus the
  umask; a replaced file keeps its mode).
* **Folders** (`staged_folder`): every file of a folder output (a simulated session, a report) is
  first written into a temporary folder; a new folder is then renamed into place in one step, an
  existing one gets its files replaced one by one with the signals held back, its marker file
  (e.g. report.html) last.
* **Temporaries** are registered while they exist and removed on any exit: an exception, Ctrl-C,
  SIGTERM (the command line turns it into `Terminated`, handled as Ctrl-C is), or a normal exit
  that somehow left one (`remove_temporaries`, also run at interpreter exit).
* **Locks** (`claim_output`): an advisory lock (flock) on an output while a run writes it, so a
  second perigon process writing the same --out is refused instead of interleaved.
* **Inputs** (`open_input`, `read_input_text`): a missing, unreadable, special (FIFO, device) or
  non-UTF-8 input is an InputError naming it, never a hang or a traceback.

Any OSError while writing is turned into an `OutputError` naming the output (exit status 1) after
the temporary has been removed.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import shutil
import signal
import stat
import tempfile
import threading
from pathlib import Path
from typing import IO, Any, Iterable, Iterator

# ---------------------------------------------------------------------------------------------- signals

#: signals held back during a critical section (SIGTERM and SIGHUP end a run as Ctrl-C does)
DEFERRED_SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP"))
                         if s is not None)


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread like KeyboardInterrupt for Ctrl-C, so that every
    ``finally`` and ``except KeyboardInterrupt`` clean-up runs; the command line exits 128 + signum."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)


def raise_terminated(signum: int, frame: Any) -> None:
    """Signal handler: SIGTERM/SIGHUP -> `Terminated` (installed by the command line)."""
    raise Terminated(signum)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold back SIGINT, SIGTERM and SIGHUP for a short critical section, then deliver the first
    one that arrived to the handler that was in place (KeyboardInterrupt, `Terminated`, or the
    default action).

    For steps that must not stop half-way: owning a temporary file just created, the renames that
    put a whole folder in place. Outside the main thread (where Python cannot install a handler)
    it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = {}
    for s in DEFERRED_SIGNALS:
        try:
            previous[s] = signal.signal(s, lambda signum, frame: received.append(signum))
        except (ValueError, OSError):       # not settable here
            pass
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
    if received:
        signal.raise_signal(received[0])


# ---------------------------------------------------------------------------------------------- temporaries

_TEMPORARIES: set[str] = set()
_TEMP_LOCK = threading.Lock()


def _register(path: str | Path) -> None:
    with _TEMP_LOCK:
        _TEMPORARIES.add(str(path))


def _forget(path: str | Path) -> None:
    with _TEMP_LOCK:
        _TEMPORARIES.discard(str(path))


def _remove(path: str | Path) -> None:
    p = str(path)
    try:
        if os.path.isdir(p) and not os.path.islink(p):
            shutil.rmtree(p, ignore_errors=True)
        else:
            os.unlink(p)
    except FileNotFoundError:
        pass
    except OSError:
        pass
    _forget(p)


def remove_temporaries() -> list[str]:
    """Remove every temporary file or folder this process created and still owns; returns them.
    Called by the command line on any exit (and at interpreter exit)."""
    with _TEMP_LOCK:
        left = sorted(_TEMPORARIES)
    for p in left:
        _remove(p)
    return left


# ---------------------------------------------------------------------------------------------- modes


def current_umask() -> int:
    """The process umask, read without changing it where the system allows (Linux /proc)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def new_file_mode(path: str | Path | None = None) -> int:
    """Mode for a file written at ``path``: an existing regular file's own mode, else 0666 minus the
    umask (what `open(..., "w")` or a shell redirection gives)."""
    if path is not None:
        try:
            st = os.stat(path)
            if stat.S_ISREG(st.st_mode):
                return stat.S_IMODE(st.st_mode)
        except OSError:
            pass
    return 0o666 & ~current_umask()


# ---------------------------------------------------------------------------------------------- files


def _fsync_dir(path: str | Path) -> None:
    """Make a rename durable (best effort: some file systems refuse fsync on a folder)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (see module docstring).
    An OSError becomes an `OutputError` naming ``path``; the old file is then unchanged."""
    from .errors import OutputError

    path = Path(path)
    tmp = None
    fh = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        mode = new_file_mode(path)
        # a signal between mkstemp and owning its file would leave the temporary file behind
        with signals_deferred():
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            _register(tmp)
            fh = os.fdopen(fd, "wb")
        os.fchmod(fh.fileno(), mode)
        with fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _forget(tmp)
        tmp = None
    except BaseException as exc:
        if fh is not None and not fh.closed:
            try:
                fh.close()
            except OSError:
                pass
        if tmp is not None:
            _remove(tmp)
        if isinstance(exc, OSError):
            raise OutputError(str(path), exc) from exc
        raise
    _fsync_dir(path.parent)


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


# ---------------------------------------------------------------------------------------------- folders


class StagedFolder:
    """The temporary folder a folder output is written into (see `staged_folder`).

    ``path(name)`` is where file ``name`` goes while staged; ``write(name, data)`` writes it."""

    def __init__(self, out: Path):
        self.out = out
        self.existing = out.is_dir()
        with signals_deferred():
            if self.existing:
                stage = tempfile.mkdtemp(prefix=".perigon-stage-", dir=out)
            else:
                out.parent.mkdir(parents=True, exist_ok=True)
                stage = tempfile.mkdtemp(prefix=f".{out.name}.perigon-stage-", dir=out.parent)
            _register(stage)
        self.stage = Path(stage)
        if not self.existing:           # mkdtemp makes 0700; the folder a user gets honours the umask
            os.chmod(self.stage, 0o777 & ~current_umask())
        self.names: list[str] = []

    def path(self, name: str) -> Path:
        if not name or "/" in name or name in (".", ".."):
            raise ValueError(f"not a file name: {name!r}")
        if name not in self.names:
            self.names.append(name)
        return self.stage / name

    def write(self, name: str, data: bytes | str) -> Path:
        raw = data.encode("utf-8") if isinstance(data, str) else data
        p = self.path(name)
        with open(p, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        return p

    def commit(self, last: Iterable[str] = ()) -> list[Path]:
        """Put the staged files in place: a new folder in one rename; an existing one file by file,
        the names in ``last`` last. Signals are held back until it is done."""
        last = [n for n in last if n in self.names]
        order = [n for n in self.names if n not in last] + last
        present = [n for n in order if (self.stage / n).exists()]
        for n in present:
            _fsync_file(self.stage / n)
        with signals_deferred():
            if not self.existing:
                _fsync_dir(self.stage)
                os.rename(self.stage, self.out)
                _forget(self.stage)
            else:
                for n in present:
                    os.replace(self.stage / n, self.out / n)
                shutil.rmtree(self.stage, ignore_errors=True)
                _forget(self.stage)
        _fsync_dir(self.out if self.existing else self.out.parent)
        return [self.out / n for n in present]

    def discard(self) -> None:
        _remove(self.stage)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def staged_folder(out: str | Path, last: Iterable[str] = ()) -> Iterator[StagedFolder]:
    """Write a folder output as a whole: yields a `StagedFolder`; on leaving the block normally its
    files are put in place (`StagedFolder.commit`), on any exception (Ctrl-C, SIGTERM included) the
    stage is removed and ``out`` is as it was. An OSError becomes an `OutputError` naming ``out``."""
    from .errors import OutputError

    out = Path(out)
    staged = None
    try:
        staged = StagedFolder(out)
        yield staged
        staged.commit(last)
    except OSError as exc:
        raise OutputError(str(out), exc) from exc
    finally:
        if staged is not None:
            staged.discard()


# ---------------------------------------------------------------------------------------------- locks


class OutputLock:
    """An advisory lock (flock) on an output path, held while a run writes it.

    The lock is a hidden file ``.NAME.perigon-lock`` beside the output holding the owner's pid; it
    is removed when released (under the lock, and a new owner checks that the file it locked is
    still the one at that path, so removing it is race-free). Where the output is an existing
    folder whose parent cannot be written, the folder itself is locked."""

    def __init__(self, out: Path, fd: int, lock_file: Path | None, created: list[Path] | None = None):
        self.out, self._fd, self.lock_file = out, fd, lock_file
        self.created = created or []          # folders made to hold the output, deepest first

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            if self.lock_file is not None:
                with contextlib.suppress(OSError):
                    os.unlink(self.lock_file)
        finally:
            os.close(self._fd)
            self._fd = None
        for d in self.created:                  # a run that wrote nothing leaves no empty folder
            with contextlib.suppress(OSError):
                d.rmdir()


def _lock_path(out: Path) -> Path:
    return out.parent / f".{out.name}.perigon-lock"


def _busy(out: Path, holder: str) -> "InputError":  # noqa: F821
    from .errors import InputError

    who = f"perigon process {holder}" if holder else "perigon process"
    return InputError(f"another {who} is writing it right now; wait until it has finished, or choose "
                      "another --out", path=str(out))


def lock_output(out: str | Path) -> OutputLock:
    """Take the lock on ``out`` or raise InputError (another process holds it; or the folder the
    output goes into cannot be written: read-only file system, no permission)."""
    from .errors import InputError

    out = Path(out)
    parent = out.parent
    missing = []
    p = parent
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    if p.exists() and not p.is_dir():
        raise InputError(f"{p} is not a folder", path=str(out))
    if missing:
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create the folder {parent}: {exc.strerror}", path=str(out)) from None
    # one lock per file, however it is named (a symbolic link, "." or "../x" included)
    real = Path(os.path.realpath(out))
    lock_file = _lock_path(real) if real.name else _lock_path(out)
    try:
        return _take_lock(out, lock_file, missing)
    except BaseException:
        for d in missing:                           # leave no folder we made
            with contextlib.suppress(OSError):
                d.rmdir()
        raise


def _take_lock(out: Path, lock_file: Path, missing: list[Path]) -> OutputLock:
    from .errors import InputError

    for _ in range(50):
        try:
            fd = os.open(lock_file, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            if out.is_dir() and exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
                return _lock_folder_itself(out, exc)
            raise InputError(f"cannot write into {out.parent}: {exc.strerror}", path=str(out)) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = ""
            with contextlib.suppress(OSError, ValueError):
                text = os.pread(fd, 32, 0).decode("ascii").strip()
                holder = f"(pid {int(text)})" if text else ""
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise _busy(out, holder) from None
            raise InputError(f"cannot lock {lock_file}: {exc.strerror}", path=str(out)) from None
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(lock_file))
        except FileNotFoundError:
            same = False
        if not same:                    # the previous owner removed it as we opened it: try again
            os.close(fd)
            continue
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        return OutputLock(out, fd, lock_file, missing)
    raise InputError("cannot take the lock (it keeps changing hands)", path=str(out))


def _lock_folder_itself(out: Path, why: OSError) -> OutputLock:
    from .errors import InputError

    try:
        fd = os.open(out, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        raise InputError(f"cannot write into {out.parent}: {why.strerror}", path=str(out)) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise _busy(out, "") from None
    return OutputLock(out, fd, None)


_CLAIMS: list[OutputLock] = []


def claim_output(out: str | Path) -> OutputLock:
    """`lock_output` for the rest of the command: released by `release_claims` (the command line
    calls it on any exit). Claiming the same output twice in one process is a no-op."""
    out = Path(out)
    for c in _CLAIMS:
        if c.out == out:
            return c
    lock = lock_output(out)
    _CLAIMS.append(lock)
    return lock


def release_claims() -> None:
    while _CLAIMS:
        _CLAIMS.pop().release()


# ---------------------------------------------------------------------------------------------- inputs


def refuse_overwrite_input(out: str | Path, *inputs: str | Path | None) -> None:
    """Raise InputError if ``out`` is one of the input files (an input is never overwritten)."""
    from .errors import InputError

    out_p = Path(out)
    for src in inputs:
        if src is None:
            continue
        if same_file(out_p, Path(src)):
            raise InputError(f"refusing to overwrite the input file {src} with an output", path=str(out))


def same_file(a: Path, b: Path) -> bool:
    """Whether two paths name the same existing file (hard links and symbolic links included)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_input_file(path: str | Path, kind: str) -> Path:
    """The path of a file the user gave, or an InputError naming it: missing, a folder, or not a
    regular file (a FIFO or a device would block or never end)."""
    from .errors import InputError

    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError("file not found", path=str(path)) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=str(path)) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"is a directory, expected {kind}", path=str(path))
    if not stat.S_ISREG(st.st_mode):
        what = "a FIFO (named pipe)" if stat.S_ISFIFO(st.st_mode) else "a device or socket"
        raise InputError(f"is {what}, not a regular file; give {kind}", path=str(path))
    return path


def open_input(path: str | Path, kind: str) -> IO[bytes]:
    """A file the user gave, opened for reading in binary (see `check_input_file`)."""
    from .errors import InputError

    path = check_input_file(path, kind)
    try:
        return open(path, "rb")
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=str(path)) from None


def read_input_text(path: str | Path, kind: str) -> str:
    """The text of a file the user gave, or an InputError naming it (missing, a folder, a FIFO or
    device, unreadable, not UTF-8, empty). ``kind`` names what was expected, e.g. "a CSV file"."""
    from .errors import InputError

    with open_input(path, kind) as fh:
        try:
            raw = fh.read()
        except OSError as exc:
            raise InputError(f"cannot read: {exc.strerror}", path=str(path)) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("not a text (UTF-8) file", path=str(path)) from None
    if not text.strip():
        raise InputError("file is empty", path=str(path))
    return text


def toml_dumps(doc: dict[str, Any]) -> str:
    """TOML text for a document of plain types (deterministic: same input, same bytes)."""
    import re
    import tomllib

    import tomli_w

    text = tomli_w.dumps(doc, multiline_strings=False)
    # tomli-w writes every array one item per line; put short arrays of plain values on one line
    # (e.g. ``limits = [-170.0, 170.0]``) and keep the result only if it parses to the same document.
    pattern = re.compile(r"\[\n((?:[ \t]+[^\[\]{}\n\"]+,\n)+)[ \t]*\]")
    compact = pattern.sub(lambda m: "[" + ", ".join(x.strip().rstrip(",") for x in m.group(1).splitlines()) + "]",
                          text)
    return compact if tomllib.loads(compact) == tomllib.loads(text) else text


import atexit  # noqa: E402

atexit.register(remove_temporaries)
