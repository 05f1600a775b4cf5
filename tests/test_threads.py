"""BLAS threads: the library limits them itself around its stages and gives the caller's setting back.

The expected thread counts come from threadpoolctl's own report of the
loaded BLAS libraries (independent of the code under test).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from threadpoolctl import threadpool_info, threadpool_limits

from maglevctl.domain import threads
from maglevctl.io.specs import validate_spec
from maglevctl.remote import stage as remote_stage

RIG = Path(__file__).resolve().parents[1] / "plants" / "triple_maglev.yaml"


def _blas_threads() -> set[int]:
    """Thread counts of the BLAS pools that can run more than one thread (a single-threaded build,
    such as the OpenBLAS bundled with SCS, reports 1 whatever it is asked)."""
    return {pool["num_threads"] for pool in threadpool_info()
            if pool["user_api"] == "blas" and pool["filepath"] not in _SINGLE}


with threadpool_limits(limits=2, user_api="blas"):
    _SINGLE = {pool["filepath"] for pool in threadpool_info() if pool["num_threads"] < 2}


pytestmark = pytest.mark.skipif(not _blas_threads(), reason="no BLAS library that threadpoolctl can see")


def test_the_limit_holds_inside_and_the_callers_setting_comes_back(monkeypatch):
    monkeypatch.delenv(threads.ENV_BLAS_THREADS, raising=False)
    with threadpool_limits(limits=2, user_api="blas"):
        assert _blas_threads() == {2}
        with threads.blas_threads():
            assert _blas_threads() == {1}
        assert _blas_threads() == {2}


def test_the_environment_variable_sets_the_limit_and_a_bad_value_is_named(monkeypatch):
    monkeypatch.setenv(threads.ENV_BLAS_THREADS, "2")
    with threadpool_limits(limits=1, user_api="blas"):
        with threads.blas_threads():
            assert _blas_threads() == {2}
    monkeypatch.setenv(threads.ENV_BLAS_THREADS, "many")
    with pytest.raises(ValueError, match="MAGLEVCTL_BLAS_THREADS must be a positive integer, got 'many'"):
        threads.blas_thread_limit()


class _Seen(Exception):
    pass


def test_design_remote_runs_its_numerics_under_the_limit(monkeypatch):
    """The API's design_remote (the route the CLI does not set up) runs single-threaded BLAS."""
    monkeypatch.delenv(threads.ENV_BLAS_THREADS, raising=False)
    seen: list[set[int]] = []

    def first_numeric_call(spec, design):
        seen.append(_blas_threads())
        raise _Seen

    monkeypatch.setattr(remote_stage, "local_loop_of", first_numeric_call)
    spec = validate_spec(yaml.safe_load(RIG.read_text()))
    with threadpool_limits(limits=2, user_api="blas"):
        with pytest.raises(_Seen):
            remote_stage.run_design_remote(spec, None)
        assert _blas_threads() == {2}
    assert seen == [{1}]
