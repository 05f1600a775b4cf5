"""verify's schema-2 checks (robust, attenuation, amplitude, observer) and the independent model rebuild.

Expected values never come from the checks under test:

* the lifted model is compared with the closed formulas of the method
  (docs/verify.md, "Lifted model"), written out here with numpy;
* scenario plants are rebuilt through the production route
  (``local_loop`` + ``lift_design`` on ``perturbed_spec``) and judged by numpy
  eigenvalues;
* the attenuation bound is compared with python-control's H-infinity norm
  (``control.norm``, SLICOT ab13dd) and with a long time response to the
  constant load; the amplitude bounds with simulations started on the
  ellipsoid's worst points, run with the runtime local controllers
  (``LocalControllerState``) under a worst-case persistent load;
* the observer's joint loop is compared with the predictor's equations as
  the method states them (docs/method.md §4.3, docs/verify.md).

The designs on main carry no attenuation/amplitude certificate, so the test
builds one for the rig's own gain F: the ellipsoid is the design's X scaled
(``c X``: the ellipsoid LMI holds for large c when ``1 - alpha`` exceeds the
design's decay factor), gamma the smallest value for which the bounded-real
matrix with that X is positive definite (bisection on numpy eigenvalues),
plus a stated margin.  That X is shaped for the decay rate, not for the load:
its ellipsoid around what the coin drives reaches hundreds of volts, so the
amplitude tests raise the actuators' voltage_limit (:data:`TEST_VOLTAGE_LIMIT`)
where they need the certificate to pass; a real design shapes X for it.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg as sla
from typer.testing import CliRunner

from maglevctl.certify import deployed
from maglevctl.certify.rebuild import simulate_lifted
from maglevctl.cli.main import app
from maglevctl.domain.controllers import LocalControllerState
from maglevctl.io.design_h5 import read_design

#: Two computations of the same lifted matrix (closed formula, fast-rate
#: simulation) agree to rounding: a few hundred eps of the largest entry.
REBUILD_AGREEMENT = 1e-12

#: Margin the test certificate puts on gamma, r_max and v_max above the values it computed (a design
#: stores its bounds with a margin over the solver's numbers, see docs/verify.md).
CERTIFICATE_MARGIN = 1.02

#: The H-infinity norm by SLICOT and the sweep's refined peak agree to this
#: relative tolerance (the sweep is a lower bound refined to ~1e-9 in omega).
NORM_AGREEMENT = 1e-4

#: Slow periods simulated for a "steady state" / invariance run: the lifted
#: closed loop contracts by ~0.6 per period, so 400 periods are far past any transient.
PERIODS = 400

#: Float slack of "inside the ellipsoid" along a simulated trajectory.
ELLIPSOID_SLACK = 1e-9

#: voltage_limit [V] of the test certificate's spec (module docstring).
TEST_VOLTAGE_LIMIT = 1e4


ROOT = Path(__file__).resolve().parent.parent


def _dmax(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


@pytest.fixture(scope="module")
def rig(paper_design, triple_spec):
    return triple_spec, read_design(paper_design)


@pytest.fixture(scope="module")
def rig_integral(paper_design_integral, triple_spec):
    return triple_spec, read_design(paper_design_integral)


def _production_family(spec, design):
    """The lifted family by the production route (what design-remote does), for cross-checks."""
    from maglevctl.local.design import local_loop
    from maglevctl.remote.family import lift_design

    loop = local_loop(spec, design.local)
    return loop, lift_design(spec, loop)


def _load_input(spec, loop) -> np.ndarray:
    """E_w's load column by the method's formula: sum_{j<N} A0^j E0 in the chi rows, 0 in the r rows."""
    from maglevctl.plant.model import load_generalised_force, platform_matrices, zoh_disturbance

    m = platform_matrices(spec)
    Ed = zoh_disturbance(m.A, m.E, spec.sampling.T0) @ load_generalised_force(spec)
    E0 = np.concatenate([Ed, np.zeros(loop.A0.shape[0] - Ed.size)])
    El = sum(np.linalg.matrix_power(loop.A0, j) @ E0 for j in range(spec.sampling.N))
    return np.concatenate([El, np.zeros(spec.n_actuators)])


def _scaled_min_eig(S: np.ndarray) -> float:
    d = 1.0 / np.sqrt(np.diag(S))
    Ss = S * d[:, None] * d[None, :]
    return float(np.linalg.eigvalsh(0.5 * (Ss + Ss.T))[0])


def _brl(Acl, X, E, Cz, gamma):
    n, nw, nz = X.shape[0], E.shape[1], Cz.shape[0]
    return np.block([[X, Acl @ X, E, np.zeros((n, nz))],
                     [(Acl @ X).T, X, np.zeros((n, nw)), X @ Cz.T],
                     [E.T, np.zeros((nw, n)), gamma * np.eye(nw), np.zeros((nw, nz))],
                     [np.zeros((nz, n)), Cz @ X, np.zeros((nz, nw)), gamma * np.eye(nz)]])


def _ellipsoid(Acl, X, E, alpha):
    n, nw = X.shape[0], E.shape[1]
    return np.block([[(1 - alpha) * X, np.zeros((n, nw)), (Acl @ X).T],
                     [np.zeros((nw, n)), alpha * np.eye(nw), E.T],
                     [Acl @ X, E, X]])


def _fast_run(spec, design, psi0, F, periods, delays, load_sign):
    """Fast-rate run of plant + runtime local controllers + state feedback r_k = -F Psi_k, from Psi_0.

    Returns the lifted states at the period starts, the references and the coil voltages.
    Independent of verify's rebuild: runtime controllers, python-control's ZOH plant.
    """
    from maglevctl.plant.model import discretise, load_generalised_force, platform_matrices, zoh_disturbance

    m = platform_matrices(spec)
    T0 = spec.sampling.T0
    sysd = discretise(control.ss(m.A, m.B, m.C, 0), T0)
    Ad, Bd, C = (np.asarray(M) for M in (sysd.A, sysd.B, sysd.C))
    Ed = zoh_disturbance(m.A, m.E, T0) @ load_generalised_force(spec)
    n_x, n = Bd.shape
    ctrls = [LocalControllerState(c) for c in design.local]
    offs = np.cumsum([0] + [c.order for c in design.local])
    x = psi0[:n_x].copy()
    for k, c in enumerate(ctrls):
        c.x = psi0[n_x + offs[k]:n_x + offs[k + 1]].copy()
    r_prev = psi0[-n:].copy()
    psis, refs, volts = [], [], []
    for k in range(periods):
        psi = np.concatenate([x] + [c.x for c in ctrls] + [r_prev])
        psis.append(psi)
        r = -F @ psi
        refs.append(r)
        d = delays[k % len(delays)]
        for j in range(spec.sampling.N):
            u = r_prev if j < d else r
            y = C @ x
            v = np.array([c.step(float(u[i] - y[i])) for i, c in enumerate(ctrls)])
            volts.append(v)
            x = Ad @ x + Bd @ v + Ed * load_sign(k)
        r_prev = r
    return np.array(psis), np.array(refs), np.array(volts)


@pytest.fixture(scope="module")
def certified(rig):
    """The rig's design with an attenuation and amplitude certificate for its own F (module docstring)."""
    spec, design = rig
    r = design.remote
    loop, fam = _production_family(spec, design)
    E = _load_input(spec, loop)[:, None]
    K3 = np.array([a.K3 for a in spec.actuators])
    Cz = fam.C_star / K3[:, None]
    D = np.zeros((spec.n_actuators, 1))
    Acl = {d: fam.A_star[d] - fam.B_star[d] @ r.F for d in r.delays}
    alpha = 0.5 * (1.0 - r.lam)
    c = 1.0
    while min(_scaled_min_eig(_ellipsoid(Acl[d], c * r.X, E, alpha)) for d in r.delays) <= 1e-6:
        c *= 2.0
    X = 4.0 * c * r.X  # a factor 4 inside the feasible set, so the exact check has room
    lo, hi = 0.0, 1.0
    while min(_scaled_min_eig(_brl(Acl[d], X, E, Cz, hi)) for d in r.delays) <= 0:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if min(_scaled_min_eig(_brl(Acl[d], X, E, Cz, mid)) for d in r.delays) > 0 else (mid, hi)
    gamma = CERTIFICATE_MARGIN * hi
    r_max = CERTIFICATE_MARGIN * np.sqrt(np.diag(r.F @ X @ r.F.T))
    # v_max from the runtime loop: v_j is linear in Psi and w, so unit-state runs of one period give its
    # rows, and a run from rest under the unit load gives the load's direct effect J_j w.
    n_psi = X.shape[0]
    v_max = np.zeros(spec.n_actuators)
    for d in r.delays:
        rows = np.array([_fast_run(spec, design, np.eye(n_psi)[i], r.F, 1, [d], lambda k: 0.0)[2]
                         for i in range(n_psi)])  # (n_psi, N, n)
        Jw = _fast_run(spec, design, np.zeros(n_psi), r.F, 1, [d], lambda k: 1.0)[2]  # (N, n)
        for j in range(spec.sampling.N):
            G = rows[:, j, :].T  # (n, n_psi): v_j = G Psi under r = -F Psi
            v_max = np.maximum(v_max, np.sqrt(np.einsum("ij,jk,ik->i", G, X, G)) + np.abs(Jw[j]))
    v_max = CERTIFICATE_MARGIN * v_max
    remote = dataclasses.replace(
        r, X=X, gamma=float(gamma), E_w=E, C_z=Cz, D_zw=D, w_names=("load",),
        z_names=tuple(f"gap_{a.name}" for a in spec.actuators), alpha=float(alpha), r_max=r_max, v_max=v_max)
    roomy = spec.model_copy(update={"actuators": [a.model_copy(update={"voltage_limit": TEST_VOLTAGE_LIMIT})
                                                  for a in spec.actuators]})
    return roomy, dataclasses.replace(design, remote=remote), Acl


# --------------------------------------------------------------------------
# the lifted model, rebuilt independently


def test_rebuild_equals_the_closed_lifting_formula(rig):
    spec, design = rig
    loop, _ = _production_family(spec, design)
    A0, B0, N = loop.A0, loop.B0, spec.sampling.N
    fam = simulate_lifted(spec, design.local, [0, 1, 2, 3])
    n_chi, n = B0.shape
    P = [np.linalg.matrix_power(A0, k) for k in range(N + 1)]
    for d in (0, 1, 2, 3):
        B1 = P[N - d] @ sum((P[j] @ B0 for j in range(d)), np.zeros_like(B0))
        B2 = sum((P[i] @ B0 for i in range(N - d)), np.zeros_like(B0))
        A_star = np.block([[P[N], B1], [np.zeros((n, n_chi + n))]])
        B_star = np.vstack([B2, np.eye(n)])
        assert _dmax(fam.A_star[d], A_star) < REBUILD_AGREEMENT
        assert _dmax(fam.B_star[d], B_star) < REBUILD_AGREEMENT
    assert _dmax(fam.A0, A0) < REBUILD_AGREEMENT and _dmax(fam.B0, B0) < REBUILD_AGREEMENT
    assert _dmax(fam.E_load, _load_input(spec, loop)) < REBUILD_AGREEMENT


def test_model_match_reports_the_rebuild_and_catches_a_changed_entry(rig):
    from maglevctl.certify.stage import _model_match

    spec, design = rig
    mm = _model_match(design, spec, None)[0]
    assert mm.passed and "fast-rate simulation" in mm.method
    A = {d: M.copy() for d, M in design.remote.A_star.items()}
    i, j = np.unravel_index(np.argmax(np.abs(A[2])), A[2].shape)
    A[2][i, j] *= 1.0 + 1e-7
    bad = dataclasses.replace(design, remote=dataclasses.replace(design.remote, A_star=A))
    res = _model_match(bad, spec, None)[0]
    assert not res.passed and any("remote/A_star/2" in p for p in res["problems"])


# --------------------------------------------------------------------------
# robust


@pytest.fixture(scope="module")
def decay_rate_design(tmp_path_factory):
    """The remote design before the deployable one, with the integrator: the decay-rate gain at
    theta_design 25 1/s (no robustness, attenuation or amplitude), and verify's run on it:
    (plant path, design path, verify's CliRunner result, certificate)."""
    tmp = tmp_path_factory.mktemp("decay_rate")
    text = (ROOT / "plants" / "triple_maglev.yaml").read_text()
    assert "  integral: false\n" in text
    plant = tmp / "plant.yaml"
    plant.write_text(text.replace("  integral: false\n", "  integral: true\n  theta_design: 25\n"))
    path = tmp / "design.h5"
    runner = CliRunner()
    assert runner.invoke(app, ["design-local", str(plant), "-o", str(path)]).exit_code == 0
    out = runner.invoke(app, ["design-remote", str(plant), str(path)])
    assert out.exit_code == 0, out.output
    out = runner.invoke(app, ["verify", str(path), "--plant", str(plant), "-o", str(tmp / "c.json")])
    return plant, path, out, json.loads((tmp / "c.json").read_text())


def test_design_made_without_robustness_is_refused_on_the_rig(decay_rate_design):
    """verify refuses the decay-rate design for robustness; its worst sample is unstable by numpy on the
    production lifting of that plant, and the CLI prints it with its factors."""
    from maglevctl.io.specs import load_spec
    from maglevctl.plant.uncertainty import perturbed_spec, sample_scenarios

    plant, path, out, cert = decay_rate_design
    spec, design = load_spec(plant), read_design(path)
    assert design.remote.integral and design.remote.scenarios is None
    assert out.exit_code == 1
    failed = out.stderr.strip().removeprefix("Error: verification failed: ").split(" (")[0].split(", ")
    assert "robust_sampled" in failed
    robust = next(c for c in cert["checks"] if c["name"] == "robust_sampled")
    worst = robust["numbers"]["failures"][0]
    assert worst["worst_radius"] > 1.0
    scenario = next(s for s in sample_scenarios(spec, deployed.ROBUST_SAMPLES, deployed.ROBUST_SEED)
                    if s.name == worst["scenario"])
    np.testing.assert_array_equal(scenario.factors["R"], worst["factors"]["R"])
    _, fam = _production_family(perturbed_spec(spec, scenario), design)
    A, B = fam.pairs(True)
    rho = max(max(abs(np.linalg.eigvals(A[d] - B[d] @ design.remote.F))) for d in design.remote.delays)
    assert rho > 1.0
    assert rho == pytest.approx(worst["worst_radius"], rel=1e-9)
    assert f"fails: {worst['scenario']}: rho {worst['worst_radius']:.4f}" in out.stdout
    assert "R=[" in out.stdout and "mass=" in out.stdout


def test_robust_check_agrees_with_numpy_on_plants_outside_the_design_set(rig):
    """With the spec's spreads shrunk tenfold the default design holds on every sample and corner (none of
    them is the nominal plant it was designed on) with its own P, as numpy confirms on a few.  (A design
    that fails at the spec's own spreads: test_design_made_without_robustness_is_refused_on_the_rig.)"""
    from maglevctl.plant.uncertainty import axis_corners, perturbed_spec, sample_scenarios

    spec, design = rig
    unc = spec.uncertainty
    small = spec.model_copy(update={"uncertainty": unc.model_copy(
        update={k: 0.1 * getattr(unc, k) for k in ("R", "L", "K1", "K2", "Q", "mass")})})
    res = deployed.robust_check(small, design)
    assert res.passed and res["scenarios_checked"] == deployed.ROBUST_SAMPLES + 32
    P = np.linalg.inv(design.remote.X)
    for sc in sample_scenarios(small, 3, deployed.ROBUST_SEED) + list(axis_corners(small))[:3]:
        _, fam = _production_family(perturbed_spec(small, sc), design)
        for d in design.remote.delays:
            Acl = fam.A_star[d] - fam.B_star[d] @ design.remote.F
            assert max(abs(np.linalg.eigvals(Acl))) < 1.0
            w = sla.eigh(Acl.T @ P @ Acl, P, eigvals_only=True)
            assert w[-1] < 1.0  # ||Acl||_P < 1: P decreases


# --------------------------------------------------------------------------
# attenuation


def test_attenuation_certificate_against_hinf_norm_and_time_response(certified):
    spec, design, Acl = certified
    r = design.remote
    fam = simulate_lifted(spec, design.local, r.delays)
    res = deployed.attenuation_check(spec, design, fam)
    assert res.passed, res["problems"]
    assert all(res["brl_exact"].values())
    for d in r.delays:
        sys = control.ss(Acl[d], r.E_w, r.C_z, r.D_zw, r.T)
        hinf = float(control.norm(sys, p="inf"))
        assert hinf < r.gamma
        assert res["sweep_peak"][d] == pytest.approx(hinf, rel=NORM_AGREEMENT)
        # Time response to the constant load (w = 1: the spec's load): the offset it settles at.
        xi = np.zeros(Acl[d].shape[0])
        for _ in range(PERIODS):
            xi = Acl[d] @ xi + r.E_w[:, 0]
        assert np.linalg.norm(r.C_z @ xi) <= r.gamma
        assert np.linalg.norm(r.C_z @ xi) == pytest.approx(res["dc_gain"][d], rel=1e-6)


def test_attenuation_fails_below_the_hinf_norm_and_for_a_wrong_load_column(certified):
    spec, design, Acl = certified
    r = design.remote
    fam = simulate_lifted(spec, design.local, r.delays)
    hinf = max(float(control.norm(control.ss(Acl[d], r.E_w, r.C_z, r.D_zw, r.T), p="inf")) for d in r.delays)
    low = dataclasses.replace(design, remote=dataclasses.replace(r, gamma=0.999 * hinf))
    res = deployed.attenuation_check(spec, low, fam)
    assert not res.passed and not all(res["brl_exact"].values())
    wrong = dataclasses.replace(design, remote=dataclasses.replace(r, E_w=1.01 * r.E_w, gamma=10 * r.gamma))
    res = deployed.attenuation_check(spec, wrong, fam)
    assert not res.passed and any("load column" in p for p in res["problems"])


def test_design_without_certificate_fails_attenuation_and_amplitude_with_the_reason(decay_rate_design):
    from maglevctl.io.specs import load_spec

    plant, path, out, cert = decay_rate_design
    spec, design = load_spec(plant), read_design(path)
    assert design.remote.gamma is None and design.remote.alpha is None
    fam = simulate_lifted(spec, design.local, design.remote.delays)
    for check, what in ((deployed.attenuation_check, "attenuation"), (deployed.amplitude_check, "amplitude")):
        res = check(spec, design, fam)
        assert not res.passed
        assert res["reason"] == f"design carries no {what} certificate (made before schema 2)"
    assert out.exit_code == 1
    assert "FAIL  attenuation      (required)  design carries no attenuation certificate (made before schema 2)" \
        in out.stdout
    assert cert["schema_version"] == 2
    assert {"attenuation", "amplitude", "robust_sampled"} <= set(cert["verdict"]["failed_required"])
    assert "observer" not in cert["verdict"]["failed_required"]


# --------------------------------------------------------------------------
# amplitude


def test_amplitude_certificate_passes_and_holds_in_simulation_from_the_worst_points(certified):
    spec, design, Acl = certified
    r = design.remote
    fam = simulate_lifted(spec, design.local, r.delays)
    res = deployed.amplitude_check(spec, design, fam)
    assert res.passed, res["problems"]
    P = np.linalg.inv(r.X)
    for i in range(spec.n_actuators):
        # The point of the ellipsoid where |r_i| is largest, then the worst persistent load for it.
        g = r.F[i]
        xi0 = r.X @ g / np.sqrt(g @ r.X @ g)
        assert xi0 @ P @ xi0 == pytest.approx(1.0, rel=1e-9)
        psis, refs, volts = _fast_run(spec, design, xi0, r.F, 60, [2, 3, 1, 2], lambda k: (-1.0) ** k)
        inside = np.einsum("kj,ji,ki->k", psis, P, psis)
        assert np.all(inside <= 1.0 + ELLIPSOID_SLACK)
        assert np.all(np.abs(refs) <= r.r_max * (1 + ELLIPSOID_SLACK))
        assert abs(refs[0][i]) == pytest.approx(np.sqrt(g @ r.X @ g), rel=1e-9)
        assert np.all(np.abs(volts) <= r.v_max * (1 + ELLIPSOID_SLACK))


def test_amplitude_fails_for_a_slightly_wrong_bound_or_X(certified):
    spec, design, Acl = certified
    r = design.remote
    fam = simulate_lifted(spec, design.local, r.delays)
    form = np.sqrt(np.diag(r.F @ r.X @ r.F.T))
    tight = dataclasses.replace(design, remote=dataclasses.replace(r, r_max=0.99 * form))
    res = deployed.amplitude_check(spec, tight, fam)
    assert not res.passed and not any(res["r_bound_exact"])
    # Half the ellipsoid no longer contains what the load drives: numpy sees it, the check must too.
    small = 0.5 * r.X / 4.0 / 2.0 ** 6
    assert min(_scaled_min_eig(_ellipsoid(Acl[d], small, r.E_w, r.alpha)) for d in r.delays) < 0
    res = deployed.amplitude_check(spec, dataclasses.replace(design, remote=dataclasses.replace(r, X=small)), fam)
    assert not res.passed and not all(res["ellipsoid_exact"].values())
    # v_max above the actuators' voltage limit.
    limit = np.full(spec.n_actuators, TEST_VOLTAGE_LIMIT)
    over = dataclasses.replace(design, remote=dataclasses.replace(r, v_max=1.01 * limit))
    res = deployed.amplitude_check(spec, over, fam)
    assert not res.passed and any("exceeds its voltage_limit" in p for p in res["problems"])


def test_amplitude_counts_the_loads_direct_effect_inside_the_period(certified):
    """A v_max that covers the ellipsoid's part of the coil voltage but not the load's direct effect
    J_j w inside the period fails; J is the voltage a run from rest under the unit load meets."""
    spec, design, Acl = certified
    r = design.remote
    fam = simulate_lifted(spec, design.local, r.delays)
    n_psi = r.X.shape[0]
    for d in r.delays:
        # independent: the runtime local controllers and python-control's ZOH plant, r = 0, w = 1
        Jw = _fast_run(spec, design, np.zeros(n_psi), r.F, 1, [d], lambda k: 1.0)[2]
        np.testing.assert_allclose(fam.J[d], Jw, rtol=1e-9, atol=1e-12 * np.max(np.abs(Jw)))
    res = deployed.amplitude_check(spec, design, fam)
    assert res.passed, res["problems"]
    assert np.all(np.asarray(res["v_load_direct"]) > 0)  # the rig carries a load: its direct effect is not nothing
    # On the rig the ellipsoid's part peaks where the direct effect is small; a platform whose load
    # were a thousand times heavier inside the period (the family's J scaled) has its bound set by it.
    heavy = dataclasses.replace(fam, J={d: 1e3 * J for d, J in fam.J.items()})
    res = deployed.amplitude_check(spec, design, heavy)
    v_form, v_bound = np.asarray(res["v_form"]), np.asarray(res["v_bound"])
    assert np.all(v_bound > v_form)
    between = 0.5 * (v_form + v_bound)  # above the ellipsoid's part alone, below it plus the direct effect
    res = deployed.amplitude_check(spec, dataclasses.replace(design, remote=dataclasses.replace(r, v_max=between)),
                                   heavy)
    assert not res.passed
    assert any("load's direct effect" in p for p in res["problems"])
    res = deployed.amplitude_check(spec, dataclasses.replace(design, remote=dataclasses.replace(r, v_max=1.01 * v_bound)),
                                   heavy)
    assert not any("fast step" in p for p in res["problems"])


def test_loaded_operating_voltage_of_the_integral_design_is_the_force_balance(rig_integral):
    """With integral action the gaps return to zero under the load: the coil carries the load's share
    through K1 alone, v_i = R_i dP_i / |K1_i| (the load's weight shares, least norm, as the nonlinear model)."""
    from maglevctl.plant.model import load_generalised_force, sensor_map

    spec, design = rig_integral
    fam = simulate_lifted(spec, design.local, design.remote.delays)
    J = sensor_map(np.array([a.position for a in spec.actuators]))
    dP = np.linalg.pinv(J.T) @ load_generalised_force(spec)
    R = np.array([a.R for a in spec.actuators])
    K1 = np.array([a.K1 for a in spec.actuators])
    np.testing.assert_allclose(deployed.loaded_operating_voltage(spec, design, fam), R * np.abs(dP / K1), rtol=1e-6)


# --------------------------------------------------------------------------
# observer


def test_joint_loop_is_the_predictor_of_the_method(rig):
    """Joint state (Psi, psi_hat, r_prev) after the update; the predictor as the method states it."""
    spec, design = rig
    r, k = design.remote, design.kalman
    fam = simulate_lifted(spec, design.local, r.delays)
    loops, fields, sizes = deployed.runtime_joint_loops(r, k, fam.A_star, fam.B_star, fam.C_star)
    assert fields == ["psi_hat", "r_prev", "s"]
    n = fam.n_psi
    for d in r.delays:
        A, B, C, L, F = fam.A_star[d], fam.B_star[d], fam.C_star, k.L[d], r.F
        ra, rb = r.A_star[d], r.B_star[d]  # the runtime predicts with the stored model
        # Psi+ = A Psi + B r;  psi_hat+ = (I - L C)(ra psi_hat + rb r) + L C (A Psi + B r);  r+ = -F psi_hat+
        IL = np.eye(n) - L @ C
        hat = np.hstack([L @ C @ A, IL @ ra, IL @ rb + L @ C @ B])
        expected = np.block([[A, np.zeros((n, n)), B], [hat], [-F @ hat]])
        got = loops[d][: 2 * n + 3, : 2 * n + 3]
        assert _dmax(got, expected) < REBUILD_AGREEMENT
        np.testing.assert_array_equal(loops[d][2 * n + 3:, :2 * n + 3], 0.0)  # s: unused without integral


@pytest.mark.parametrize("fixture", ["rig", "rig_integral"])
def test_observer_in_the_loop_is_certified_under_switching(request, fixture):
    spec, design = request.getfixturevalue(fixture)
    fam = simulate_lifted(spec, design.local, design.remote.delays)
    res = deployed.observer_check(design, fam)
    assert res.passed and res["switching_certified"] and all(res["decrease_exact"].values())
    assert res["inert_fields"] == ([] if design.remote.integral else ["s"])


def test_observer_fails_with_a_wrong_kalman_gain(rig):
    spec, design = rig
    k = design.kalman
    L = dict(k.L)
    for factor in (3.0, 10.0, 30.0, 100.0):  # the smallest that makes the estimator diverge by numpy
        L[2] = factor * k.L[2]
        E = (np.eye(k.C.shape[1]) - L[2] @ k.C) @ design.remote.A_star[2]
        if max(abs(np.linalg.eigvals(E))) > 1.0:
            break
    assert max(abs(np.linalg.eigvals(E))) > 1.0  # numpy: the estimator diverges at d = 2
    bad = dataclasses.replace(design, kalman=dataclasses.replace(k, L=L))
    res = deployed.observer_check(bad, simulate_lifted(spec, design.local, design.remote.delays))
    assert not res.passed and res["radii"][2] > 1.0


def test_joint_loop_equals_the_runtime_under_switching_delays(rig_integral):
    """A brute-force run of the plant with the runtime controller (RemoteControllerState) under a random
    delay sequence equals the product of the joint matrices, step by step."""
    from maglevctl.domain.controllers import RemoteControllerState

    spec, design = rig_integral
    r, k = design.remote, design.kalman
    fam = simulate_lifted(spec, design.local, r.delays)
    loops, fields, _ = deployed.runtime_joint_loops(r, k, fam.A_star, fam.B_star, fam.C_star)
    rng = np.random.default_rng(15)
    st = RemoteControllerState(r, k, psi_hat=rng.standard_normal(fam.n_psi), r_prev=rng.standard_normal(3),
                               s=rng.standard_normal(3))
    psi = rng.standard_normal(fam.n_psi)
    z = np.concatenate([psi, st.psi_hat, st.r_prev, st.s])
    for d in rng.choice(r.delays, 25):
        psi = fam.A_star[d] @ psi + fam.B_star[d] @ st.r_prev
        st.step(fam.C_star @ psi, int(d))
        z = loops[int(d)] @ z
        np.testing.assert_allclose(z, np.concatenate([psi, st.psi_hat, st.r_prev, st.s]), rtol=1e-9,
                                   atol=1e-9 * np.max(np.abs(z)))
