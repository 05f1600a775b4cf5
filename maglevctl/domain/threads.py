"""BLAS threads for the library's small dense work (docs/performance.md).

Every matrix maglevctl factorises has tens of rows.  A multithreaded
OpenBLAS only oversubscribes the cores on such work (measured: one SB10AD
call 0.5 s threaded, 3 ms single-threaded on a loaded 2-core machine; the
Python API's example ran 5 min of CPU in design_remote instead of 22 s).
The stage entry points therefore run under :func:`small_dense_blas`, which
sets the BLAS pools to ``MAGLEVCTL_BLAS_THREADS`` (default 1) through
threadpoolctl for the duration of the call and gives the caller its own
setting back afterwards, whatever the caller's environment says.
Forked workers (:mod:`maglevctl.domain.parallel`) inherit the setting.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from contextlib import contextmanager
from typing import Iterator, ParamSpec, TypeVar

from threadpoolctl import threadpool_limits

__all__ = ["small_dense_blas", "blas_threads", "blas_thread_limit", "ENV_BLAS_THREADS"]

#: Environment variable that sets the library's BLAS thread count.
ENV_BLAS_THREADS = "MAGLEVCTL_BLAS_THREADS"

#: One thread: the measured best for matrices of tens of rows (see above).
DEFAULT_BLAS_THREADS = 1

P = ParamSpec("P")
R = TypeVar("R")


def blas_thread_limit() -> int:
    """The thread count the library's BLAS calls run with (``MAGLEVCTL_BLAS_THREADS``, default 1)."""
    raw = os.environ.get(ENV_BLAS_THREADS, "").strip()
    if not raw:
        return DEFAULT_BLAS_THREADS
    try:
        value = int(raw)
    except ValueError:
        raise ValueError(f"{ENV_BLAS_THREADS} must be a positive integer, got {raw!r}") from None
    if value < 1:
        raise ValueError(f"{ENV_BLAS_THREADS} must be a positive integer, got {raw!r}")
    return value


@contextmanager
def blas_threads(limit: int | None = None) -> Iterator[None]:
    """Run the block with the BLAS pools at ``limit`` threads (default :func:`blas_thread_limit`); restore after."""
    with threadpool_limits(limits=blas_thread_limit() if limit is None else limit, user_api="blas"):
        yield


def small_dense_blas(fn: Callable[P, R]) -> Callable[P, R]:
    """Decorator: ``fn`` runs under :func:`blas_threads` (a stage entry point's small dense work)."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with blas_threads():
            return fn(*args, **kwargs)

    return wrapper
