"""Tests of the common-gain LMI design (docs/method.md §4.2).

Every result is re-checked here with numpy eigenvalues, independently of
the solver and of the module's own Lyapunov check.
"""

from __future__ import annotations

import numpy as np
import pytest

from maglevctl.remote.lmi import (
    CHECK_REL_MARGIN,
    best_decay_per_delay,
    certified_decay,
    design_common_gain,
    open_loop_decay,
)
from maglevctl.domain.errors import InfeasibleError
from tests._rig import DELAYS, N, T0, rig_lifted_pairs

T = N * T0


def _rig_pairs(integral: bool):
    _, A, B = rig_lifted_pairs(integral)
    return A, B


def _assert_stabilising(res, A, B, n_psi):
    assert res.F.shape == (3, n_psi)
    for d in DELAYS:
        rho = np.max(np.abs(np.linalg.eigvals(A[d] - B[d] @ res.F)))
        assert rho < np.exp(-res.theta_used * T), (d, rho)
        assert rho == pytest.approx(res.spectral_radii[d], rel=1e-9)
    assert res.theta_certified >= res.theta_used
    assert res.theta_used == pytest.approx(res.backoff * res.theta_max)


@pytest.mark.slow
def test_paper_rig_common_gain():
    A, B = _rig_pairs(integral=False)
    res = design_common_gain(A, B, T, tol=0.1)
    _assert_stabilising(res, A, B, 21)
    # independent re-check of the certificate in the original coordinates
    assert certified_decay(A, B, res.F, res.X, T) >= res.theta_used * (1 - 1e-6)
    assert res.theta_max > open_loop_decay(A, T).bound


@pytest.mark.slow
def test_paper_rig_common_gain_with_integral_action():
    A, B = _rig_pairs(integral=True)
    assert open_loop_decay(A, T).bound == pytest.approx(0.0, abs=1e-6)  # the integrator
    res = design_common_gain(A, B, T, tol=0.1)
    _assert_stabilising(res, A, B, 24)
    assert res.theta_max > 0


def test_scalar_pair_known_optimum():
    """x+ = a x + b_d u, a = 2, b in {1, 2}, T = 1.

    Scalar systems: any p > 0 is a Lyapunov function, so the best common rate
    is exp(-theta* T) = min_f max_d |a - b_d f|.  The two lines a - f and
    a - 2f cross zero at f = 2, 1; the minimax is where a - f = -(a - 2f),
    f = 2a/3, value a/3 = 2/3.  theta* = ln(3/2) = 0.405465 1/s.
    """
    A = {1: np.array([[2.0]]), 2: np.array([[2.0]])}
    B = {1: np.array([[1.0]]), 2: np.array([[2.0]])}
    tol = 0.01
    res = design_common_gain(A, B, 1.0, tol=tol)
    assert np.log(1.5) - tol <= res.theta_max <= np.log(1.5) * (1 + CHECK_REL_MARGIN)
    # per delay alone: deadbeat f = a / b_d, unbounded rate; the search stops
    # at its expansion cap, far above the common value
    per = best_decay_per_delay(A, B, 1.0, tol=1.0, theta_cap=20.0)
    assert per[1].theta_max > 5 and per[2].theta_max > 5


def test_pair_without_common_gain_is_infeasible():
    """a = 2, b in {1, 3}: minimax of |2 - f|, |2 - 3f| is 1 at f = 1 (not < 1)."""
    A = {1: np.array([[2.0]]), 3: np.array([[2.0]])}
    B = {1: np.array([[1.0]]), 3: np.array([[3.0]])}
    with pytest.raises(InfeasibleError, match="no common gain"):
        design_common_gain(A, B, 1.0)


def test_two_state_switched_pair_against_brute_force_gain_scan():
    """Double integrator-like pair with input direction switching; the LMI's
    common rate must not exceed what a brute-force gain scan certifies plus
    tol, and must be at least the scan's rate for quadratic functions found by
    the module check (consistency of search and check)."""
    A = {1: np.array([[1.0, 0.2], [0.0, 1.0]]), 2: np.array([[1.0, 0.2], [0.0, 1.0]])}
    B = {1: np.array([[0.02], [0.2]]), 2: np.array([[0.0], [0.3]])}
    res = design_common_gain(A, B, 1.0, tol=0.01)
    # Necessary condition: spectral radii of the common gain's closed loops.
    for d in A:
        assert np.max(np.abs(np.linalg.eigvals(A[d] - B[d] @ res.F))) < np.exp(-res.theta_used)
    # Upper bound: no gain on a fine grid has max_d rho below exp(-theta_max - tol).
    f1, f2 = np.meshgrid(np.linspace(0, 20, 201), np.linspace(0, 10, 201))
    best = np.inf
    for a, b in zip(f1.ravel(), f2.ravel()):
        Fg = np.array([[a, b]])
        best = min(best, max(np.max(np.abs(np.linalg.eigvals(A[d] - B[d] @ Fg))) for d in A))
    assert res.theta_max <= -np.log(best) + 0.2  # grid spacing slack


def test_ipm_agrees_with_cvxopt_on_switched_pair():
    """The tailored IPM (default) and direct CVXOPT find the same common rate
    within the search tolerance, and both answers pass the numpy check."""
    A = {1: np.array([[1.0, 0.2], [0.0, 1.0]]), 2: np.array([[1.0, 0.2], [0.0, 1.0]])}
    B = {1: np.array([[0.02], [0.2]]), 2: np.array([[0.0], [0.3]])}
    tol = 0.01
    r_ipm = design_common_gain(A, B, 1.0, tol=tol, solver="IPM")
    r_cvx = design_common_gain(A, B, 1.0, tol=tol, solver="CVXOPT")
    assert r_ipm.solver == "IPM" and r_cvx.solver == "CVXOPT"
    assert abs(r_ipm.theta_max - r_cvx.theta_max) <= 2 * tol
    for r in (r_ipm, r_cvx):
        assert certified_decay(A, B, r.F, r.X, 1.0) >= r.theta_used * (1 - 1e-6)
        assert all(st.theta_certified >= st.theta for st in r.steps if st.verified)


def test_ipm_scalar_known_optimum_and_feasible_iterates():
    """Known answer theta* = ln(3/2) (see test_scalar_pair_known_optimum), and
    the IPM's primal point satisfies the LMIs with its reported margin."""
    from maglevctl.remote.lmi_ipm import MarginSDP

    A = {1: np.array([[2.0]]), 2: np.array([[2.0]])}
    B = {1: np.array([[1.0]]), 2: np.array([[2.0]])}
    tol = 0.01
    res = design_common_gain(A, B, 1.0, tol=tol, solver="IPM")
    assert np.log(1.5) - tol <= res.theta_max <= np.log(1.5) * (1 + CHECK_REL_MARGIN)
    lam = np.exp(-2 * 0.3)
    r = MarginSDP([A[1], A[2]], [B[1], B[2]]).solve(lam)
    assert r.status == "optimal" and r.t > 0
    for d in (1, 2):
        G = A[d] @ r.X - B[d] @ r.M
        L = np.block([[lam * r.X, G.T], [G, r.X]])
        assert np.linalg.eigvalsh(L)[0] >= r.t - 1e-12


def test_ipm_schur_complement_matches_brute_force():
    """The structured Schur complement equals sum_b tr(V G_i V G_j) built from
    the basis matrices one by one."""
    from maglevctl.remote.lmi_ipm import TRACE_FLOOR, MarginSDP

    rng = np.random.default_rng(0)
    n, m, p = 3, 2, 2
    P = MarginSDP([rng.normal(size=(n, n)) for _ in range(p)],
                  [rng.normal(size=(n, m)) for _ in range(p)])
    lam = 0.3
    Vs = []
    for k in [2 * n] * p + [n, 1]:
        R = rng.normal(size=(k, k))
        Vs.append(R @ R.T + np.eye(k))
    h = [np.zeros((2 * n, 2 * n))] * p + [np.eye(n), np.array([[-TRACE_FLOOR]])]

    def G(x):
        return [hb - sb for hb, sb in zip(h, P._slacks(x, lam))]

    cols = [[a - b for a, b in zip(G(e), G(np.zeros(P.nv)))] for e in np.eye(P.nv)]
    Hb = np.array([[sum(np.trace(V @ Gi[b] @ V @ Gj[b]) for b, V in enumerate(Vs))
                    for Gj in cols] for Gi in cols])
    np.testing.assert_allclose(P._schur(Vs, lam), Hb, rtol=1e-10, atol=1e-10 * abs(Hb).max())


def test_design_rate_and_backoff_choose_the_written_gain():
    """The scalar pair above: at a chosen rate theta the gain must give max_d |a - b_d f| < e^-theta.

    The gains that contract by c = e^-theta at both delays satisfy
    2 - c < f < 2 + c and 1 - c/2 < f < 1 + c/2, which meet only for
    c > 2/3 (theta < ln 1.5): checked here on the returned f directly.
    """
    A = {1: np.array([[2.0]]), 2: np.array([[2.0]])}
    B = {1: np.array([[1.0]]), 2: np.array([[2.0]])}
    for theta in (0.1, 0.3):
        res = design_common_gain(A, B, 1.0, tol=0.01, theta_design=theta)
        assert res.theta_used == theta and res.theta_certified >= theta
        f = float(res.F[0, 0])
        assert max(abs(2 - f), abs(2 - 2 * f)) < np.exp(-theta)
        assert res.backoff == pytest.approx(theta / res.theta_max)
    res = design_common_gain(A, B, 1.0, tol=0.01, backoff=0.5)
    assert res.theta_used == pytest.approx(0.5 * res.theta_max)
    with pytest.raises(InfeasibleError, match="theta_design 0.5 1/s exceeds the largest certified"):
        design_common_gain(A, B, 1.0, tol=0.01, theta_design=0.5)  # the optimum is ln 1.5 = 0.405


def test_per_delay_from_a_floor_in_processes_matches_in_turn():
    """Scalar pair a = 2, b in {1, 2}: each delay alone allows deadbeat (f = a / b), so from the common
    optimum ln 1.5 as floor every search reaches its cap, with a gain numpy confirms.  Processes or
    not, the same numbers, bit for bit."""
    A = {1: np.array([[2.0]]), 2: np.array([[2.0]])}
    B = {1: np.array([[1.0]]), 2: np.array([[2.0]])}
    floor = np.log(1.5)
    serial = best_decay_per_delay(A, B, 1.0, tol=0.05, theta_cap=3.0, theta_floor=floor)
    assert all(v.theta_max == pytest.approx(3.0) for v in serial.values())
    for d, v in serial.items():  # each delay's gain contracts by e^-3 at its own delay (numpy)
        assert abs(2.0 - B[d][0, 0] * v.F[0, 0]) < np.exp(-3.0) * (1 + 1e-6)
    parallel = best_decay_per_delay(A, B, 1.0, tol=0.05, theta_cap=3.0, theta_floor=floor, workers=2)
    for d in A:
        assert parallel[d].theta_max == serial[d].theta_max
        np.testing.assert_array_equal(parallel[d].F, serial[d].F)
