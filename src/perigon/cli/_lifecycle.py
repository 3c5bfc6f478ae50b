"""How a command-line run ends, whatever ends it: signals, output locks, temporaries, worker processes.

`guarded()` wraps one run of `perigon.cli.main`:

* SIGTERM and SIGHUP raise `perigon.fileio.Terminated` in the main thread (a KeyboardInterrupt), so
  they clean up exactly as Ctrl-C does (exit status 128 + signal: 143 for SIGTERM);
* SIGXFSZ (a file-size limit, ``ulimit -f``) is ignored, so that the write that crosses the limit
  fails with an OSError (EFBIG) that is reported in one line, instead of killing the process;
* processes forked during the run (worker pools) die with it: SIGTERM and SIGHUP take their default
  action in the child, the child lets go of the parent's locks and temporaries, and on Linux the
  kernel sends the child SIGTERM if the parent dies (even by SIGKILL);
* on leaving, for any reason: child processes the run started and left alive are terminated (killed
  after 3 s), the output locks released, the temporaries removed.
"""
from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from typing import Iterator

from .. import fileio

_STATE = {"active": 0, "fork_from_main": False, "parent": 0}
_HOOKED = False
PR_SET_PDEATHSIG = 1
CHILD_GRACE_S = 3.0


def _before_fork() -> None:
    _STATE["fork_from_main"] = threading.current_thread() is threading.main_thread()
    _STATE["parent"] = os.getpid()


def _after_fork_in_child() -> None:
    if not _STATE["active"]:
        return
    for name in ("SIGTERM", "SIGHUP"):
        with contextlib.suppress(ValueError, OSError, AttributeError):
            signal.signal(getattr(signal, name), signal.SIG_DFL)
    # the parent's locks and temporaries are the parent's: never released or removed from here
    for claim in fileio._CLAIMS:
        with contextlib.suppress(OSError, TypeError):
            if claim._fd is not None:
                os.close(claim._fd)
                claim._fd = None
    fileio._CLAIMS.clear()
    with fileio._TEMP_LOCK:
        fileio._TEMPORARIES.clear()
    # the kernel's "parent death signal" follows the thread that forked: only from the main thread
    if _STATE["fork_from_main"] and sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            return
        if os.getppid() != _STATE["parent"]:        # the parent died before prctl took effect
            os._exit(1)


def _install_fork_hooks() -> None:
    global _HOOKED
    if not _HOOKED and hasattr(os, "register_at_fork"):
        os.register_at_fork(before=_before_fork, after_in_child=_after_fork_in_child)
        _HOOKED = True


def _children() -> set[int]:
    mp = sys.modules.get("multiprocessing")
    return set() if mp is None else {p.pid for p in mp.active_children()}


def stop_children(grace_s: float = CHILD_GRACE_S, keep: set[int] = frozenset()) -> int:
    """Terminate the multiprocessing children still alive that the run started (a worker pool it
    left behind; those in ``keep``, alive before the run, are not its own), then kill those that do
    not stop within ``grace_s``; returns how many there were."""
    mp = sys.modules.get("multiprocessing")
    if mp is None:
        return 0
    kids = [p for p in mp.active_children() if p.is_alive() and p.pid not in keep]
    if kids:
        _quiet_broken_pools()
    for p in kids:
        with contextlib.suppress(Exception):
            p.terminate()
    import time

    deadline = time.monotonic() + grace_s
    for p in kids:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)
    return len(kids)


def _quiet_broken_pools() -> None:
    """A process pool whose workers we stop is "broken" to its manager thread, which (Python 3.11)
    then fails on the futures that were cancelled already; that is expected here, not a fault to
    print."""
    previous = threading.excepthook
    if getattr(previous, "_perigon", False):
        return

    def hook(args) -> None:
        if args.exc_type is not None and args.exc_type.__name__ == "InvalidStateError" and \
                args.exc_type.__module__.startswith("concurrent.futures"):
            return
        previous(args)

    hook._perigon = True  # type: ignore[attr-defined]
    threading.excepthook = hook


@contextlib.contextmanager
def _signals_ignored() -> Iterator[None]:
    """Let nothing cut the final clean-up short (it is brief: at most CHILD_GRACE_S)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for s in fileio.DEFERRED_SIGNALS:
        with contextlib.suppress(ValueError, OSError):
            previous[s] = signal.signal(s, signal.SIG_IGN)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


@contextlib.contextmanager
def guarded() -> Iterator[None]:
    """One command-line run (see module docstring)."""
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            s = getattr(signal, name, None)
            if s is not None:
                previous[s] = signal.signal(s, fileio.raise_terminated)
        if hasattr(signal, "SIGXFSZ"):
            previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    _install_fork_hooks()
    before = _children()                # a caller's own pool or cluster is not ours to stop
    _STATE["active"] += 1
    try:
        yield
    finally:
        _STATE["active"] -= 1
        with _signals_ignored():
            stop_children(keep=before)
            fileio.release_claims()
            fileio.remove_temporaries()
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
