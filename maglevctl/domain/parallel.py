"""Independent evaluations spread over forked worker processes.

The numerical loops this serves (a scenario plant's checks, a delay's own
rate search) are many small NumPy calls: threads would serialise on the GIL,
so the work is split over processes instead.  The workers are forked, so they
inherit the function and its data (closures included) without pickling them;
only the results travel back.  Each item is evaluated exactly as in a serial
loop, so the results do not depend on the number of workers.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import TypeVar
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

T = TypeVar("T")
R = TypeVar("R")

#: The function and items of the map in progress, inherited by the forked workers.
_TASK: tuple[Callable, Sequence] | None = None


def _run_slice(bounds: tuple[int, int]) -> list:
    assert _TASK is not None
    fn, items = _TASK
    return [fn(x) for x in items[bounds[0]:bounds[1]]]


def default_workers() -> int:
    """The machine's cores."""
    return os.cpu_count() or 1


#: Speculative work (a search's look-ahead) runs side by side only while the 1-minute load
#: average is below the cores plus this: the search's own two processes count in it, other
#: jobs' do too, and on a machine already busy a guess that is thrown away only takes a core
#: from useful work.
SPECULATION_LOAD_MARGIN = 0.5


def spare_workers(workers: int | None = None) -> int:
    """Workers worth using for speculative work now: ``workers`` (default the cores), or 1 on a busy machine.

    Busy: the 1-minute load average at or above the cores plus SPECULATION_LOAD_MARGIN.  What the
    speculation computes never depends on this (its results are the serial ones), only how much of
    it runs side by side.
    """
    w = default_workers() if workers is None else int(workers)
    try:
        load = os.getloadavg()[0]
    except (OSError, AttributeError):  # no load average on this platform: do not speculate
        return 1
    return w if load < default_workers() + SPECULATION_LOAD_MARGIN else 1


def fork_map(fn: Callable[[T], R], items: Sequence[T], workers: int) -> list[R]:
    """``[fn(x) for x in items]`` over ``workers`` processes (this one included).

    The items are cut into ``workers`` consecutive slices; this process
    evaluates the last one while forked workers evaluate the others.  Where
    processes cannot be forked (no ``fork`` on the platform, no resources),
    the whole map runs here.  An exception raised by ``fn`` propagates.
    """
    global _TASK
    items = list(items)
    w = max(1, min(int(workers), len(items)))
    if w == 1:
        return [fn(x) for x in items]

    edges = [len(items) * i // w for i in range(w + 1)]
    slices = list(zip(edges[:-1], edges[1:]))
    # a map inside a map's worker, or in a daemonic process (a multiprocessing or Dask worker, which
    # may not have children): run it here
    if _TASK is not None or multiprocessing.current_process().daemon:
        return [fn(x) for x in items]
    _TASK = (fn, items)
    try:
        try:
            pool = ProcessPoolExecutor(max_workers=w - 1, mp_context=multiprocessing.get_context("fork"))
        except (OSError, ValueError, RuntimeError):  # no fork on this platform
            return [fn(x) for x in items]
        with pool:
            try:
                futures = [pool.submit(_run_slice, sl) for sl in slices[:-1]]
            except (OSError, RuntimeError, AssertionError):  # no process could be started
                return [fn(x) for x in items]
            last = _run_slice(slices[-1])
            try:
                parts = [f.result() for f in futures]
            except BrokenProcessPool:  # a worker died (e.g. killed for memory): redo its share here
                parts = [_run_slice(sl) for sl in slices[:-1]]
    finally:
        _TASK = None
    return [r for part in parts for r in part] + last
