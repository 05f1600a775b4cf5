"""The compiled simulation kernel against the numpy reference integrator.

The expected values come from ``run_batch(..., engine="numpy")``: the
array-at-a-time loop the engine had before the kernel, kept callable for
this purpose, on the same fixed seeds.  Both evaluate the same expressions
in the same order (no fast-math), so they should agree to rounding.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from maglevctl.simulate.engine import Experiment, monte_carlo, rk4_substeps, run_batch
from tests.test_simulate import _exp, triple  # noqa: F401  (module fixture reused)

#: Relative agreement of outcomes and traces: the two paths perform the same
#: IEEE operations in the same order, so the only allowed differences are
#: from a compiler's choice of instruction (none expected); 1e-12 of the
#: signal's scale leaves room for that without hiding a wrong formula (a
#: wrong term changes the 2 s outcomes by >= 1e-6 relative).
KERNEL_REL_TOL = 1e-12


def _close(a: np.ndarray, b: np.ndarray) -> None:
    a, b = np.asarray(a), np.asarray(b)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    fin = ~np.isnan(a)
    scale = max(float(np.max(np.abs(b[fin]), initial=0.0)), 1e-300)
    np.testing.assert_allclose(a[fin], b[fin], rtol=0, atol=KERNEL_REL_TOL * scale)


def _compare(exp, runs, seed, keep_traces=True):
    new = run_batch(exp, runs, seed, keep_traces=keep_traces, engine="numba")
    ref = run_batch(exp, runs, seed, keep_traces=keep_traces, engine="numpy")
    np.testing.assert_array_equal(new.fall_time, ref.fall_time)
    _close(new.peak_error, ref.peak_error)
    _close(new.final_error, ref.final_error)
    assert new.traces.keys() == ref.traces.keys()
    for key in ref.traces:
        _close(new.traces[key], ref.traces[key])
    return new, ref


def test_nonlinear_local_only_with_spreads_matches_numpy(triple):
    exp = _exp(triple, duration=1.0, uncertainty=True)
    new, _ = _compare(exp, [0, 1, 2, 3], seed=5)
    assert np.all(np.isnan(new.fall_time))  # the rig stays up: the statistics were compared, not NaNs


@pytest.mark.parametrize("plant_model", ["nonlinear", "linear"])
def test_hierarchical_with_delays_matches_numpy(triple, plant_model):
    exp = _exp(triple, integral=True, duration=1.0, plant_model=plant_model, uncertainty=plant_model == "nonlinear")
    _compare(exp, [0, 1, 2], seed=11)


def test_falling_runs_match_numpy(triple):
    # A start 12 mm below the operating gap (~45 % of it, near the fall
    # criterion's 50 %) with the actuators' spreads: some runs fall, at
    # different steps, and their traces are masked after the fall.
    x0 = np.zeros(9)
    x0[3] = 0.012
    exp = _exp(triple, integral=False, duration=0.4, uncertainty=True, x0=tuple(x0))
    _, ref = _compare(exp, [0, 1, 2, 3, 4, 5], seed=2)
    assert np.any(~np.isnan(ref.fall_time)), "the scenario must exercise the fall path"


def test_kernel_results_do_not_depend_on_the_batch(triple):
    exp = _exp(triple, integral=True, duration=0.5, uncertainty=True)
    together = monte_carlo(exp, 5, seed=3, chunk=5)
    apart = monte_carlo(exp, 5, seed=3, chunk=2)
    for name in ("fall_time", "peak_error", "final_error"):
        np.testing.assert_array_equal(getattr(together, name), getattr(apart, name))


def test_unknown_engine_is_refused(triple):
    with pytest.raises(ValueError, match="engine"):
        run_batch(dataclasses.replace(_exp(triple, duration=0.01)), [0], seed=0, engine="fortran")


def test_threads_do_not_change_the_numbers(triple):
    exp = _exp(triple, duration=0.5, uncertainty=True)
    one = run_batch(exp, range(64), seed=4, threads=1, keep_traces=True)
    two = run_batch(exp, range(64), seed=4, threads=2, keep_traces=True)
    for name in ("fall_time", "peak_error", "final_error"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))
    for key in one.traces:
        np.testing.assert_array_equal(one.traces[key], two.traces[key])


@pytest.mark.parametrize("probs", [[0.2, 0.5, 0.3], [1.0], [0.05, 0.0, 0.9, 0.05]])
def test_delay_draws_equal_generator_choice(probs):
    from maglevctl.simulate.engine import delay_cdf, draw_delay_indices, run_generator

    p = np.array(probs) / np.sum(probs)
    cdf = delay_cdf(p)
    for run in range(50):
        ours, theirs = run_generator(9, run), run_generator(9, run)
        np.testing.assert_array_equal(draw_delay_indices(ours, cdf, 37), theirs.choice(len(p), size=37, p=p))
        assert ours.standard_normal() == theirs.standard_normal()  # the streams continue alike


def test_monte_carlo_threads_do_not_change_the_numbers(triple):
    exp = _exp(triple, integral=True, duration=0.3, uncertainty=True)
    one = monte_carlo(exp, 7, seed=8, chunk=2, threads=1)
    two = monte_carlo(exp, 7, seed=8, chunk=2, threads=2)
    for name in ("fall_time", "peak_error", "final_error"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))


def test_buffered_policy_with_late_packets_matches_numpy(triple, buffered_design):
    """The buffered slaves (r applied at d_max, a late packet's period keeps the held r) in the compiled
    engine's remote step, against the reference loop, with a late probability high enough that most
    runs see several dropouts."""
    from maglevctl.io.design_h5 import read_design

    d = read_design(buffered_design)
    loaded, _, _ = triple
    exp = Experiment(spec=loaded.spec, local=d.local, remote=d.remote, kalman=d.kalman, duration=1.0,
                     uncertainty=True, late_probability=0.2, substeps=rk4_substeps(loaded.spec))
    new, _ = _compare(exp, [0, 1, 2], seed=13)
    delays = new.traces["delays"]
    assert np.any(delays == d.remote.N) and np.any(delays == d.remote.d_max)  # dropouts and on-time periods
