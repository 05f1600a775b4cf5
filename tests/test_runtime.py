"""The runtime layer (spec ``runtime``; docs/method.md, section 9) in the simulator and the fallback check.

Expected values come from elsewhere than the code under test: the traces without the layer (bit for bit when
nothing saturates), the numpy engine (the array-at-a-time reference of the compiled kernel), the hold /
ramp / blend formula of the spec's policy applied to the traces, brute-force simulation of loss and
reconnection cycles against the fallback check's bounds, and windup shown by the Monte Carlo.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest


@pytest.fixture(scope="module")
def single_integral(single_spec):
    from maglevctl.simulate.scenarios import PAPER_INTEGRAL_W1, local_with_weight

    return local_with_weight(single_spec, PAPER_INTEGRAL_W1)


@pytest.fixture(scope="module")
def rig_integral(paper_design_integral):
    from maglevctl.io.specs import spec_of_design
    from maglevctl.io.design_h5 import read_design

    d = read_design(paper_design_integral)
    return spec_of_design(d), d


def _exp(spec, local, remote=None, kalman=None, **kw):
    from maglevctl.simulate.engine import Experiment, rk4_substeps

    kw.setdefault("duration", 2.0)
    return Experiment(spec=spec, local=local, remote=remote, kalman=kalman, substeps=rk4_substeps(spec), **kw)


def test_runtime_layer_without_saturation_keeps_the_traces(single_spec, single_integral, rig_integral):
    """Nothing saturates, nothing is lost: the layer changes no bit of the traces (local-only and hierarchical)."""
    from maglevctl.simulate.engine import run_batch

    spec, d = rig_integral
    for args in ((single_spec, single_integral), (spec, d.local, d.remote, d.kalman)):
        a = run_batch(_exp(*args), [0, 1], 3, keep_traces=True)
        b = run_batch(_exp(*args, runtime=True), [0, 1], 3, keep_traces=True)
        assert np.nanmax(np.abs(a.traces["controls"])) < min(x.voltage_limit for x in args[0].actuators)
        for key in ("states", "controls", "references"):
            assert np.array_equal(a.traces[key], b.traces[key], equal_nan=True), key


def test_compiled_kernel_matches_numpy_under_the_runtime_layer(single_spec, single_integral, rig_integral):
    """Anti-windup on saturated steps, a bumpless switch, link loss and late packets: numba == numpy to rounding."""
    from maglevctl.simulate.engine import run_batch
    from maglevctl.simulate.scenarios import CONSTANT_W1, local_with_weight

    spec, d = rig_integral
    low = spec.model_copy(update={"actuators": [a.model_copy(update={"voltage_limit": 2.5}) for a in spec.actuators],
                                  "runtime": spec.runtime.model_copy(update={"reference_limit": 0.05})})
    const = local_with_weight(single_spec, CONSTANT_W1)
    cases = [
        _exp(low, d.local, d.remote, d.kalman, runtime=True, link_loss=(1.2, 0.3), late_probability=0.2),
        _exp(single_spec, const, runtime=True, switch_time=1.5, switch_local=single_integral),
    ]
    first = None
    for exp in cases:
        a = run_batch(exp, [0, 1, 2], 5, keep_traces=True, engine="numba")
        first = a if first is None else first
        b = run_batch(exp, [0, 1, 2], 5, keep_traces=True, engine="numpy")
        for key in ("states", "controls", "references"):
            x, y = a.traces[key], b.traces[key]
            assert np.array_equal(np.isnan(x), np.isnan(y)), key
            ok = ~np.isnan(x)
            assert np.max(np.abs(x[ok] - y[ok])) <= 1e-9 * max(1.0, np.max(np.abs(y[ok]))), key
    # the first case saturated the amplifiers (the anti-windup term acted) and clipped the references
    assert np.any(np.abs(first.traces["controls"]) >= 2.5)
    assert np.nanmax(np.abs(first.traces["references"])) <= 0.05 * (1 + 1e-14)  # a blend of clipped values: rounding


def test_link_loss_follows_the_hold_ramp_blend_policy(rig_integral):
    """The applied references during and after a loss, against the policy's formula (spec runtime K, M)."""
    from maglevctl.simulate.engine import run_batch

    spec, d = rig_integral
    K, M = spec.runtime.hold_periods, spec.runtime.ramp_periods
    N, T = spec.sampling.N, spec.remote_period
    start, length = 1.5, 1.0
    res = run_batch(_exp(spec, d.local, d.remote, d.kalman, duration=3.5, runtime=True, link_loss=(start, length)),
                    [0], 0, keep_traces=True)
    r = res.traces["references"][0]
    k0 = int(round(start / T))  # the first silent period
    per = lambda k: r[k * N]  # noqa: E731 - the reference at period k's FREEZE (before any new packet)
    held = r[k0 * N - 1]  # applied at the end of the last connected period
    for m in range(0, K + M + 3):
        c = 1.0 if m <= K else max(0.0, 1.0 - (m - K) / M)
        np.testing.assert_allclose(per(k0 + m), c * held, rtol=1e-12, atol=1e-15)
    assert np.all(r[(k0 + K + M) * N:int(round((start + length) / T)) * N] == 0.0)  # local level alone
    # reconnection: the first packets are blended in; no step larger than the new reference's 1/M share
    k1 = int(round((start + length) / T))
    steps = np.abs(np.diff(r[k1 * N - 1:(k1 + M) * N], axis=0))
    assert np.max(steps) <= np.max(np.abs(r[(k1 + M) * N:(k1 + M + 5) * N])) / M * 3 + 1e-12
    assert res.stays_up[0]


def test_saturation_winds_up_without_anti_windup_in_the_monte_carlo(rig_integral):
    """The saturation scenario: over runs with noise and parameter spread, the wound-up integrator holds the
    platform off after the lift-off; with anti-windup it returns (the scenario's own metric)."""
    from maglevctl.simulate.engine import monte_carlo, time_axis
    from maglevctl.simulate.scenarios import SATURATION_LOAD_S, build_runtime_scenario, windup_error
    from maglevctl.simulate.scenarios import run_scenario

    spec, d = rig_integral
    sc = build_runtime_scenario("saturation", spec, d)
    dur = sc.min_duration - 1.0
    res = run_scenario(sc, spec, dur, seed=1)
    t_off = spec.disturbances.load.time + SATURATION_LOAD_S
    errs = {}
    for vr in res.variants:
        exp = dataclasses.replace(vr.experiment, uncertainty=True)
        mc = monte_carlo(exp, 6, 1, keep_traces=True, threads=1)
        t = time_axis(exp)
        zc = spec.n_actuators
        errs[vr.variant.label] = [windup_error(t, mc.traces["states"][i][:, zc], t_off) for i in range(6)]
        assert mc.stays_up_share == 1.0
    wound, free = np.array(errs["no anti-windup"]), np.array(errs["anti-windup"])
    assert np.all(wound > 1.5 * free), (wound, free)


def test_fallback_bounds_hold_on_simulated_cycles(rig_integral):
    """Brute force: random loss lengths and delay sequences through the loss / reconnection model; the
    P-norm after loss + blending never exceeds the check's cycle bound, and the check passes on the rig."""
    from maglevctl.certify.fallback import fallback_check, loss_factors
    from maglevctl.certify.rebuild import simulate_lifted

    spec, d = rig_integral
    r = d.remote
    fam = simulate_lifted(spec, d.local, sorted(r.delays))
    C_int = r.integrator_map
    A, B = fam.pairs(C_int)
    P = np.linalg.inv(r.X)
    K, M = spec.runtime.hold_periods, spec.runtime.ramp_periods
    res = fallback_check(A, B, r.F, P, fam.A0, fam.B0, fam.N, K, M, r.T, C_int.shape[0])
    assert res.passed, res.numbers["problems"]
    n_chi, n = fam.B0.shape
    n_xi = A[r.delays[0]].shape[0]
    AN = np.linalg.matrix_power(fam.A0, fam.N)
    SB = sum(np.linalg.matrix_power(fam.A0, i) for i in range(fam.N)) @ fam.B0
    rng = np.random.default_rng(29)
    worst = 0.0
    for _ in range(200):
        xi = rng.standard_normal(n_xi)
        v0 = np.sqrt(xi @ P @ xi)
        m = int(rng.integers(1, K + M + 30))
        x = xi.copy()
        c_prev = 1.0
        for j in range(1, m + 1):  # the loss: hold, ramp, local alone; integrator frozen
            c = loss_factors(K, M, j)
            chi, rr = x[:n_chi], x[n_chi:n_chi + n]
            x = np.concatenate([AN @ chi + SB @ rr, (c / c_prev if c_prev > 0 else 0.0) * rr, x[n_chi + n:]])
            c_prev = c
        r_base = x[n_chi:n_chi + n].copy()
        for j in range(1, M + 1):  # reconnection: blended references, random delays
            dd = int(rng.choice(sorted(r.delays)))
            w = j / M
            x = A[dd] @ x + B[dd] @ ((1 - w) * r_base - w * (r.F @ x))
        worst = max(worst, np.sqrt(x @ P @ x) / v0)
    assert worst <= res.numbers["cycle_gain_bound"]
    assert res.numbers["dwell_periods"] >= 1
