"""fork_map against the serial loop it replaces (the expected values are ``[fn(x) for x in items]``)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from maglevctl.domain.parallel import fork_map


@pytest.mark.parametrize("workers", [1, 2, 3, 8])
def test_results_are_the_serial_loops_in_order(workers):
    rng = np.random.default_rng(4)
    mats = [rng.standard_normal((6, 6)) for _ in range(7)]
    scale = 3.0  # a closure: the forked workers inherit it, nothing is pickled but the results
    got = fork_map(lambda a: np.linalg.eigvals(scale * a), mats, workers)
    expect = [np.linalg.eigvals(scale * a) for a in mats]
    assert len(got) == len(expect)
    for g, e in zip(got, expect):
        np.testing.assert_array_equal(g, e)


def test_work_runs_in_other_processes():
    pids = set(fork_map(lambda _: os.getpid(), range(4), 2))
    assert os.getpid() in pids and len(pids) == 2


def test_an_error_in_the_function_propagates():
    def boom(x):
        if x == 3:
            raise ValueError("item 3")
        return x

    with pytest.raises(ValueError, match="item 3"):
        fork_map(boom, range(6), 2)
    with pytest.raises(ValueError, match="item 3"):  # in this process's own slice too
        fork_map(boom, [0, 3], 2)


def test_empty_and_single_item():
    assert fork_map(lambda x: x + 1, [], 4) == []
    assert fork_map(lambda x: x + 1, [1], 4) == [2]


def _in_a_daemon(q):
    q.put(fork_map(lambda x: 2 * x, [1, 2, 3], 2))


def test_a_daemonic_process_runs_the_map_itself():
    # a multiprocessing (or Dask) worker may not start children: the map runs there, serially
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_in_a_daemon, args=(q,), daemon=True)
    p.start()
    got = q.get(timeout=30)
    p.join(timeout=30)
    assert got == [2, 4, 6] and p.exitcode == 0


def test_speculative_work_runs_side_by_side_only_with_a_core_to_spare(monkeypatch):
    from maglevctl.domain import parallel

    cores = parallel.default_workers()
    monkeypatch.setattr(parallel.os, "getloadavg", lambda: (cores + 3.0, 0.0, 0.0))
    assert parallel.spare_workers(4) == 1
    monkeypatch.setattr(parallel.os, "getloadavg", lambda: (0.2, 0.0, 0.0))
    assert parallel.spare_workers(4) == 4
    assert parallel.spare_workers() == cores
