"""One BLAS thread for perigon's small linear algebra.

perigon's least-squares problems are small (hundreds to a few thousand rows, tens of columns): a
BLAS call on them takes microseconds to milliseconds, less than handing work to a second thread
costs. With OpenBLAS's default of one thread per core, two threads contend with whatever else
runs on the machine and a solve that takes 17 ms on one thread took anywhere up to 229 ms. The
limit is set only around the calls that need it and restored afterwards (threadpoolctl), so a
program that imports perigon keeps its own BLAS settings.
"""
from __future__ import annotations

import functools
from contextlib import nullcontext
from typing import Any, Callable, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_controller = None


def limit(threads: int = 1):
    """Context manager: BLAS limited to ``threads`` threads inside, the previous limits restored on
    exit; a few microseconds. Covers NumPy's and SciPy's BLAS (they may be two libraries: SciPy's
    is loaded first, so that the controller, made once, sees both). A no-op where threadpoolctl
    is not installed."""
    global _controller
    if _controller is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:                  # pragma: no cover - threadpoolctl is a dependency
            return nullcontext()
        import scipy.linalg  # noqa: F401    (loads SciPy's BLAS)

        _controller = ThreadpoolController()
    return _controller.limit(limits=threads, user_api="blas")


def one_thread(fn: F) -> F:
    """Decorator: run ``fn`` with one BLAS thread (see the module docstring)."""
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with limit(1):
            return fn(*args, **kwargs)
    return wrapper  # type: ignore[return-value]
