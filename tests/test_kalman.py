"""Tests of the nonstationary Kalman filter (docs/method.md §4.3).

Expected values: the Riccati equation's residual evaluated independently, the
DARE solution vs. the iterated recursion, and convergence of the estimate on
a simulated noise-free system with switching delays.
"""

from __future__ import annotations

import numpy as np
import pytest

from maglevctl.local.closed_loop import local_closed_loop
from maglevctl.remote.kalman import (
    design_kalman,
    kalman_estimate_step,
    kalman_recursion_step,
    steady_state_kalman,
    steady_state_kalman_iterative,
)
from maglevctl.lifted.lifting import lift_all, output_map
from maglevctl.domain.errors import DesignError
from tests._rig import DELAYS, N, paper_rig

V_RIG = 0.0062  # docs/method.md §2.3, process noise on Psi
W_RIG = 0.01  # docs/method.md §2.3, measurement noise
#: DARE and iteration solve the same equation by different algorithms;
#: covariances are O(1e-2), so agreement to 1e-9 relative is rounding level.
AGREE_REL_TOL = 1e-9


@pytest.fixture(scope="module")
def lifted():
    rig = paper_rig()
    loop = local_closed_loop(rig.Ad, rig.Bd, rig.C, rig.controllers)
    models = lift_all(loop.A0, loop.B0, N, DELAYS)
    return models, output_map(loop.C0, 3)


def _riccati_residual(A, C, V, W, P):
    S = C @ P @ C.T + W
    rhs = A @ P @ A.T - A @ P @ C.T @ np.linalg.solve(S, C @ P @ A.T) + V
    return np.linalg.norm(P - rhs) / np.linalg.norm(P)


def test_steady_gain_solves_riccati_and_matches_iteration(lifted):
    models, C = lifted
    V, W = V_RIG * np.eye(21), W_RIG * np.eye(3)
    for d, m in models.items():
        L, P = steady_state_kalman(m.A_star, C, V, W)
        assert _riccati_residual(m.A_star, C, V, W, P) < 1e-10
        np.testing.assert_allclose(L, P @ C.T @ np.linalg.inv(C @ P @ C.T + W), rtol=1e-9)
        L2, P2 = steady_state_kalman_iterative(m.A_star, C, V, W)
        assert np.linalg.norm(P2 - P) <= AGREE_REL_TOL * np.linalg.norm(P)
        assert np.linalg.norm(L2 - L) <= AGREE_REL_TOL * np.linalg.norm(L) * 1e2
        # estimator error dynamics (I - L C) A is stable
        assert np.max(np.abs(np.linalg.eigvals((np.eye(21) - L @ C) @ m.A_star))) < 1


def test_scalar_hand_example():
    """x+ = a x + w, y = x + v: P = a^2 P W/(P+W) + V, a quadratic in P.

    With a = 1, V = W = 1: P^2 - P - 1 = 0, P = (1 + sqrt 5)/2, L = P/(P+1).
    """
    L, P = steady_state_kalman(np.array([[1.0]]), np.array([[1.0]]), np.eye(1), np.eye(1))
    phi = (1 + np.sqrt(5)) / 2
    assert P[0, 0] == pytest.approx(phi, rel=1e-12)
    assert L[0, 0] == pytest.approx(phi / (phi + 1), rel=1e-12)


def test_estimator_converges_on_noise_free_switching_system(lifted):
    """Filter with d_{k-1} and r_{k-1}; the true system switches d randomly."""
    models, C = lifted
    V, W = V_RIG * np.eye(21), W_RIG * np.eye(3)
    rng = np.random.default_rng(7)
    psi = np.concatenate([rng.standard_normal(18) * 0.1, np.zeros(3)])
    psi_hat = np.zeros(21)
    Lam = V.copy()
    err0 = np.linalg.norm(psi - psi_hat)
    for _ in range(400):
        d = int(rng.choice(DELAYS, p=[0.0821, 0.723, 0.1949]))
        r = 0.05 * rng.standard_normal(3)
        psi = models[d].A_star @ psi + models[d].B_star @ r  # true system
        y = C @ psi
        # At the next sample the filter knows the delay d and the reference r
        # of the period just ended: it predicts with A*(d_{k-1}), r_{k-1}.
        A_prev, B_prev = models[d].A_star, models[d].B_star
        st = kalman_recursion_step(A_prev, C, V, W, Lam)
        psi_hat = kalman_estimate_step(psi_hat, r, y, A_prev, B_prev, C, st.L)
        Lam = st.Lam
    # Slowest error modes are near-unobservable local-loop modes (|z| ~ 0.9 per
    # T0): 400 slow periods bring the initial error down by far more than 1e-6.
    assert np.linalg.norm(psi - psi_hat) < 1e-6 * err0
    kd = design_kalman({d: m.A_star for d, m in models.items()}, C, V, W)
    assert set(kd.L) == set(DELAYS) and kd.L[2].shape == (21, 3) and kd.P[1].shape == (21, 21)


def test_bad_shapes_are_rejected():
    with pytest.raises(DesignError, match="V must be"):
        steady_state_kalman(np.eye(3), np.ones((1, 3)), np.eye(2), np.eye(1))
    with pytest.raises(DesignError, match="W must be positive"):
        steady_state_kalman(np.eye(3), np.ones((1, 3)), np.eye(3), np.zeros((1, 1)))


def test_process_noise_psd_up_to_rounding_is_accepted_and_an_indefinite_one_is_not():
    """A covariance that is PSD in exact arithmetic (a rank-1 G G' here, with its float rounding
    pushing zero eigenvalues a few eps below zero) is accepted; one with a real negative direction
    (-1e-6 of its scale) is refused, naming V."""
    rng = np.random.default_rng(2)
    A = 0.5 * np.eye(4)
    C = np.ones((1, 4))
    g = rng.standard_normal((4, 1))
    V = g @ g.T
    V_rounded = V - 1e-16 * np.max(np.abs(V)) * np.eye(4)  # what rounding can do, at most
    assert np.min(np.linalg.eigvalsh(V_rounded)) < 0
    steady_state_kalman(A, C, V_rounded, np.eye(1))
    with pytest.raises(DesignError, match="V must be positive semidefinite"):
        steady_state_kalman(A, C, V - 1e-6 * np.max(np.abs(V)) * np.eye(4), np.eye(1))
