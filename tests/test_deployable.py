"""The deployable remote design's LMIs, each guarantee checked by an independent route.

* the bounded-real bound gamma against a frequency sweep of every closed loop
  and against the steady response to the worst sinusoid;
* the invariant ellipsoid's amplitude bounds against a simulation started on
  the ellipsoid's worst point, under a worst-case persistent disturbance and
  switching delays;
* the coil-voltage maps against a brute-force fast-rate simulation;
* the physical process noise leaves r_{k-1} unestimated.
"""

from __future__ import annotations

import numpy as np
import pytest

from maglevctl.plant.uncertainty import nominal_scenario
from maglevctl.remote import deployable as dp
from maglevctl.remote.scenario_models import ScenarioModel, voltage_maps

#: The frequency sweep samples the unit circle this finely; the peak of a
#: lightly damped mode could fall between samples, so the sweep is only
#: required to stay below gamma (it may underestimate the true norm).
SWEEP_POINTS = 4000

#: Relative slack of the comparisons against a certified bound: rounding in
#: the simulated responses (~1e-12) and the check's eigenvalue margin.
BOUND_RTOL = 1e-6


def _toy_model(spec, seed: int = 3) -> ScenarioModel:
    """A small two-delay family with the lifted structure's shapes (4 states, 1 input, 1 disturbance)."""
    rng = np.random.default_rng(seed)
    n, m = 4, 1
    base = rng.standard_normal((n, n))
    base *= 0.8 / max(abs(np.linalg.eigvals(base)))
    A = {1: base, 2: base + 0.05 * rng.standard_normal((n, n))}
    B = {1: rng.standard_normal((n, m)), 2: rng.standard_normal((n, m))}
    E = 0.1 * rng.standard_normal((n, 1))
    Cz = rng.standard_normal((2, n))
    G = {d: 0.5 * rng.standard_normal((2, n)) for d in A}
    H = {d: 0.5 * rng.standard_normal((2, m)) for d in A}
    return ScenarioModel(scenario=nominal_scenario(spec), A=A, B=B, E_w=E, C_z=Cz, D_zw=np.zeros((2, 1)),
                         G=G, H=H, J=np.zeros((2, 1)), A0=base, B0=B[1], C0=Cz)


@pytest.fixture(scope="module")
def toy(triple_spec):
    model = _toy_model(triple_spec)
    # 2 voltage rows = 2 fast steps of 1 actuator (v_max per actuator)
    req = dp.Requirements(gamma=20.0, r_max=np.array([50.0]), v_max=np.array([50.0]), alpha=0.2)
    got = dp.solve_at_rate([model], np.ones(4), 1.0, 0.02, req)
    assert got is not None
    F, X, t, _ = got
    assert t > 0
    assert dp.passes(dp.check_design([model], F, X, 1.0, 0.02, req))
    return model, req, F, X


def test_brl_bound_holds_against_frequency_sweep(toy):
    model, req, F, X = toy
    w = np.linspace(0, np.pi, SWEEP_POINTS)
    for d in model.A:
        Acl = model.A[d] - model.B[d] @ F
        gamma_d = dp.brl_gamma(model, d, X, F)
        assert gamma_d <= req.gamma * (1 + BOUND_RTOL)
        peak = 0.0
        for wk in w:
            Tz = model.C_z @ np.linalg.solve(np.exp(1j * wk) * np.eye(4) - Acl, model.E_w)
            peak = max(peak, float(np.linalg.norm(Tz, 2)))
        assert peak <= gamma_d * (1 + BOUND_RTOL)


def test_brl_bound_holds_for_worst_sinusoid(toy):
    """Time response to the sinusoid at the sweep's peak frequency: its steady gain stays below gamma."""
    model, req, F, X = toy
    d = 1
    Acl = model.A[d] - model.B[d] @ F
    w = np.linspace(0, np.pi, 800)
    gains = [np.linalg.norm(model.C_z @ np.linalg.solve(np.exp(1j * wk) * np.eye(4) - Acl, model.E_w), 2) for wk in w]
    wk = w[int(np.argmax(gains))]
    xi = np.zeros(4)
    zs, ws = [], []
    for k in range(4000):
        u = np.cos(wk * k)
        xi = Acl @ xi + model.E_w[:, 0] * u
        zs.append(model.C_z @ xi)
        ws.append(u)
    z = np.array(zs[2000:])
    energy_ratio = np.sqrt(np.sum(z ** 2) / np.sum(np.array(ws[2000:]) ** 2))
    assert energy_ratio <= dp.brl_gamma(model, d, X, F) * (1 + 1e-3)  # finite window: 1e-3 of leakage


def test_amplitude_bound_from_the_worst_point_of_the_ellipsoid(toy):
    """Start on the ellipsoid where a reference row peaks; a persistent |w| <= 1 and switching delays keep it inside."""
    model, req, F, X = toy
    P = np.linalg.inv(X)
    rng = np.random.default_rng(0)
    for d0 in model.A:
        g, h, c = dp.amplitude_rows(model, d0, req)
        for a_row, lim in zip(g - h @ F, c):
            xi = X @ a_row / np.sqrt(a_row @ X @ a_row)  # argmax of a xi on the ellipsoid
            assert abs(a_row @ xi) == pytest.approx(np.sqrt(a_row @ X @ a_row), rel=1e-12)
            for k in range(300):
                assert xi @ P @ xi <= 1 + BOUND_RTOL
                assert abs(a_row @ xi) <= lim * (1 + BOUND_RTOL)
                d = int(rng.choice(list(model.A)))
                Acl = model.A[d] - model.B[d] @ F
                # the worst disturbance for the ellipsoid: push along the gradient of V
                grad = model.E_w.T @ P @ (Acl @ xi)
                w = np.sign(grad) if np.any(grad) else np.ones(1)
                xi = Acl @ xi + model.E_w @ w


def test_voltage_maps_match_fast_rate_simulation(triple_spec):
    """v_j = G_j Psi + H_j r_k + J_j w against the local loop stepped at T0 with the delayed switch."""
    from maglevctl.local.design import design_local_controllers, local_loop, to_local_controller
    from maglevctl.remote.scenario_models import controller_output_map, load_input_chi

    spec = triple_spec
    local = [to_local_controller(a.name, dsn, spec) for a, dsn in zip(spec.actuators, design_local_controllers(spec))]
    loop = local_loop(spec, local)
    A0, B0 = loop.A0, loop.B0
    Kc, Dc = controller_output_map(loop.C0, local, loop.n_plant)
    E0 = load_input_chi(spec, A0.shape[0])
    rng = np.random.default_rng(1)
    N = spec.sampling.N
    for d in spec.network.delays:
        G, H, J = voltage_maps(A0, B0, E0, Kc, Dc, N, d)
        chi = rng.standard_normal(A0.shape[0])
        r_old, r_new = rng.standard_normal(3), rng.standard_normal(3)
        w = 0.7
        psi = np.concatenate([chi, r_old])
        x = chi.copy()
        for j in range(N):
            r = r_old if j < d else r_new
            # brute force: v from the controllers' output equation, e = r - y
            y = loop.C0 @ x
            v = Kc @ x + Dc @ r
            assert np.allclose(Dc @ (r - y) + (Kc + Dc @ loop.C0) @ x, v)
            pred = G[j * 3:(j + 1) * 3] @ psi + H[j * 3:(j + 1) * 3] @ r_new + J[j * 3:(j + 1) * 3, 0] * w
            assert np.allclose(pred, v, rtol=1e-10, atol=1e-10)
            x = A0 @ x + B0 @ r + E0[:, 0] * w


def test_physical_process_noise_leaves_the_sent_reference_unestimated(triple_spec):
    from maglevctl.local.design import design_local_controllers, local_loop, to_local_controller
    from maglevctl.remote.family import lift_design
    from maglevctl.remote.kalman import design_kalman, error_decay
    from maglevctl.remote.stage import _physical_noise

    spec = triple_spec
    local = [to_local_controller(a.name, dsn, spec) for a, dsn in zip(spec.actuators, design_local_controllers(spec))]
    loop = local_loop(spec, local)
    fam = lift_design(spec, loop)
    V = _physical_noise(spec, loop)
    n_chi = loop.A0.shape[0]
    assert np.all(V[n_chi:] == 0) and np.all(V[:, n_chi:] == 0)
    kal = design_kalman(fam.A_star, fam.C_star, V, spec.kalman.W * np.eye(3))
    for d in fam.A_star:
        assert np.max(np.abs(kal.L[d][n_chi:])) < 1e-9 * np.max(np.abs(kal.L[d]))
    # the error no longer depends on the delay (r_{k-1} known, A0^N common), and the
    # prediction of a known input does not slow it: it decays at least as fast as the
    # paper's V I filter's
    paper = design_kalman(fam.A_star, fam.C_star, spec.kalman.V * np.eye(n_chi + 3), spec.kalman.W * np.eye(3))
    ours, theirs = error_decay(fam.A_star, kal.C, kal.L), error_decay(fam.A_star, paper.C, paper.L)
    assert max(ours.values()) - min(ours.values()) < 1e-9
    assert max(ours.values()) < max(theirs.values())


def test_the_search_look_ahead_gives_the_serial_search_bit_for_bit(toy, monkeypatch):
    """Probes solved ahead in forked workers (a core to spare or not) change nothing: same probes, same gain."""
    from dataclasses import replace

    model, req, _, _ = toy
    rng = np.random.default_rng(11)
    checks = [replace(model, A={d: a + 0.03 * rng.standard_normal(a.shape) for d, a in model.A.items()})
              for _ in range(6)]
    kw = dict(theta_lo=0.0, tol=2.0, rounds=2, D=np.ones(4), workers=2)
    serial = dp.design_deployable(model, checks, 0.02, req, 40.0, lookahead=False, **kw)
    monkeypatch.setattr(dp, "spare_workers", lambda workers=None: 2)  # look ahead whatever the load
    ahead = dp.design_deployable(model, checks, 0.02, req, 40.0, lookahead=True, **kw)
    assert ahead.steps == serial.steps and ahead.n_solves == serial.n_solves
    assert ahead.theta == serial.theta and ahead.rounds == serial.rounds
    np.testing.assert_array_equal(ahead.F, serial.F)
    np.testing.assert_array_equal(ahead.X, serial.X)
    assert len(serial.steps) >= 3  # a bisection, not a single probe
