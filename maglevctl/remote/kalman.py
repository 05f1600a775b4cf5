"""Nonstationary (delay-dependent) Kalman filter of the lifted state (docs/method.md §4.3).

The delay d of period k becomes known one period later, so the filter
predicts with the previous period's delay and with the reference actually
applied during that period, r_{k-1} (the paper's printed update has r(kT)
there, a typo):

    P_k       = A(d_{k-1}) Lam_{k-1} A(d_{k-1})' + V
    L_k       = P_k C' (C P_k C' + W)^-1
    Lam_k     = (I - L_k C) P_k
    Psi_hat_k = (I - L_k C)(A(d_{k-1}) Psi_hat_{k-1} + B(d_{k-1}) r_{k-1}) + L_k y_k

with ``C = [C0 0]`` reading y from ``Psi = (chi, r_{k-1})``.  V is the process
noise covariance on Psi (sized to the lifted state), W the measurement noise
covariance.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from maglevctl.domain.errors import DesignError

__all__ = [
    "KalmanStep",
    "KalmanDesign",
    "kalman_recursion_step",
    "kalman_estimate_step",
    "steady_state_kalman",
    "steady_state_kalman_iterative",
    "design_kalman",
    "physical_process_noise",
    "error_decay",
]

#: Convergence test of the fixed-d Riccati iteration: relative change of the
#: prior covariance below this (a few hundred eps on matrices of order 1).
RICCATI_REL_TOL = 1e-12

#: Iteration cap: the error covariance contracts like rho(A - L C)^2 per step,
#: so even rho = 0.95 converges to RICCATI_REL_TOL in ~300 steps.
RICCATI_MAX_ITER = 20000


#: Eigenvalues of V down to this fraction of its largest below zero count as rounding of a PSD matrix.
V_PSD_RTOL = 1e-12


@dataclass(frozen=True)
class KalmanStep:
    """One covariance update.

    Attributes
    ----------
    P : ndarray
        Prior (predicted) covariance P_k.
    L : ndarray
        Gain L_k.
    Lam : ndarray
        Posterior covariance Lam_k = (I - L_k C) P_k.
    """

    P: np.ndarray
    L: np.ndarray
    Lam: np.ndarray


@dataclass(frozen=True)
class KalmanDesign:
    """Steady-state gains and covariances per delay.

    Attributes
    ----------
    L : dict[int, ndarray]
        Steady gain of the recursion run at a fixed delay d, shape (n_psi, n_y).
    P : dict[int, ndarray]
        Matching steady prior covariance, shape (n_psi, n_psi).
    V, W : ndarray
        Process (on Psi) and measurement noise covariances.
    C : ndarray
        Output map from Psi, shape (n_y, n_psi).
    """

    L: dict[int, np.ndarray]
    P: dict[int, np.ndarray]
    V: np.ndarray
    W: np.ndarray
    C: np.ndarray


def _check(A: np.ndarray, C: np.ndarray, V: np.ndarray, W: np.ndarray):
    A = np.atleast_2d(np.asarray(A, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    V = np.atleast_2d(np.asarray(V, dtype=float))
    W = np.atleast_2d(np.asarray(W, dtype=float))
    n, p = A.shape[0], C.shape[0]
    if A.shape != (n, n):
        raise DesignError(f"A_star must be square, got {A.shape}")
    if C.shape != (p, n):
        raise DesignError(f"C must be (n_y, {n}), got {C.shape}")
    if V.shape != (n, n):
        raise DesignError(f"V must be ({n}, {n}) (process noise on the lifted state), got {V.shape}")
    if W.shape != (p, p):
        raise DesignError(f"W must be ({p}, {p}), got {W.shape}")
    if np.min(np.linalg.eigvalsh(0.5 * (W + W.T))) <= 0:
        raise DesignError("W must be positive definite")
    ev = np.linalg.eigvalsh(0.5 * (V + V.T))
    # A covariance built as a sum of P Q P' (remote.kalman.physical_process_noise) is PSD in exact
    # arithmetic; its float eigenvalues may sit a few eps of the largest below zero (measured: a
    # generated N = 2 rig).
    if ev[0] < -V_PSD_RTOL * max(float(ev[-1]), 0.0):
        raise DesignError(f"V must be positive semidefinite (smallest eigenvalue {ev[0]:.3g}, largest {ev[-1]:.3g})")
    return A, C, V, W


def kalman_recursion_step(
    A_prev: np.ndarray, C: np.ndarray, V: np.ndarray, W: np.ndarray, Lam_prev: np.ndarray
) -> KalmanStep:
    """Covariance and gain update with the previous period's lifted matrix.

    Parameters
    ----------
    A_prev : ndarray
        A*(d_{k-1}).
    C, V, W : ndarray
        Output map, process and measurement noise covariances.
    Lam_prev : ndarray
        Posterior covariance Lam_{k-1}.
    """
    A, C, V, W = _check(A_prev, C, V, W)
    P = A @ Lam_prev @ A.T + V
    P = 0.5 * (P + P.T)
    S = C @ P @ C.T + W
    L = np.linalg.solve(S, C @ P).T  # P C' S^-1 (S, P symmetric)
    IKC = np.eye(A.shape[0]) - L @ C
    # Joseph form: same value as (I - LC)P in exact arithmetic, stays symmetric PSD.
    Lam = IKC @ P @ IKC.T + L @ W @ L.T
    return KalmanStep(P=P, L=L, Lam=0.5 * (Lam + Lam.T))


def kalman_estimate_step(
    psi_prev: np.ndarray,
    r_prev: np.ndarray,
    y: np.ndarray,
    A_prev: np.ndarray,
    B_prev: np.ndarray,
    C: np.ndarray,
    L: np.ndarray,
) -> np.ndarray:
    """State update ``(I - L C)(A psi_prev + B r_prev) + L y``.

    ``A_prev, B_prev`` are the lifted pair of the previous period's delay and
    ``r_prev`` the reference applied during that period.
    """
    pred = np.asarray(A_prev) @ np.asarray(psi_prev) + np.asarray(B_prev) @ np.asarray(r_prev)
    return pred + np.asarray(L) @ (np.asarray(y) - np.asarray(C) @ pred)


def steady_state_kalman(
    A_star: np.ndarray, C: np.ndarray, V: np.ndarray, W: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Steady gain and prior covariance of the recursion at a fixed delay (DARE).

    The prior covariance solves the filtering DARE
    ``P = A P A' - A P C'(C P C' + W)^-1 C P A' + V``; ``L = P C'(C P C' + W)^-1``.

    Returns
    -------
    L : ndarray, shape (n_psi, n_y)
    P : ndarray, shape (n_psi, n_psi)

    Raises
    ------
    DesignError
        If the DARE has no stabilising solution (e.g. (A, C) not detectable).
    """
    A, C, V, W = _check(A_star, C, V, W)
    try:
        P = solve_discrete_are(A.T, C.T, V, W)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"Kalman DARE has no stabilising solution: {exc}; check that the "
                          "outputs detect every unstable mode of the lifted model") from exc
    P = 0.5 * (P + P.T)
    L = np.linalg.solve(C @ P @ C.T + W, C @ P).T
    return L, P


def steady_state_kalman_iterative(
    A_star: np.ndarray, C: np.ndarray, V: np.ndarray, W: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Same as :func:`steady_state_kalman` by iterating the recursion from Lam = V.

    Raises
    ------
    DesignError
        If the iteration has not converged after ``RICCATI_MAX_ITER`` steps.
    """
    A, C, V, W = _check(A_star, C, V, W)
    Lam = V.copy()
    P_old = None
    for _ in range(RICCATI_MAX_ITER):
        st = kalman_recursion_step(A, C, V, W, Lam)
        if P_old is not None and np.linalg.norm(st.P - P_old) <= RICCATI_REL_TOL * np.linalg.norm(st.P):
            return st.L, st.P
        P_old, Lam = st.P, st.Lam
    raise DesignError(f"Kalman recursion did not converge in {RICCATI_MAX_ITER} steps")


def design_kalman(
    A_stars: Mapping[int, np.ndarray], C: np.ndarray, V: np.ndarray, W: np.ndarray
) -> KalmanDesign:
    """Per-delay steady gains and covariances of the nonstationary filter.

    Parameters
    ----------
    A_stars : mapping d -> ndarray
        Lifted matrices A*(d), shape (n_psi, n_psi).
    C : ndarray, shape (n_y, n_psi)
        Output map from Psi (``[C0 0]``).
    V : ndarray, shape (n_psi, n_psi)
        Process noise covariance on Psi (docs/method.md §2.3: 0.0062 I).
    W : ndarray, shape (n_y, n_y)
        Measurement noise covariance (docs/method.md §2.3: 0.01 I).
    """
    if not A_stars:
        raise DesignError("no lifted models given: the delay set is empty")
    Ls, Ps = {}, {}
    for d in sorted(A_stars):
        Ls[d], Ps[d] = steady_state_kalman(A_stars[d], C, V, W)
    _, C, V, W = _check(A_stars[min(A_stars)], C, V, W)
    return KalmanDesign(L=Ls, P=Ps, V=V, W=W, C=C)


def physical_process_noise(A0: np.ndarray, B0: np.ndarray, Bv: np.ndarray, Ef: np.ndarray, N: int,
                           amplifier_sd: float, force_sd: float, sensor_var: float) -> np.ndarray:
    """Process noise covariance on Psi = (chi, r_{k-1}) from named physical sources, white at T0.

    Over one slow period the local loop chi+ = A0 chi + B0 r is driven at each
    fast step by the amplifier voltage noise (through the plant input Bv), a
    vertical force at each maglev (through Ef) and the sensor noise the local
    controllers see (e = r - y - n_s, so through -B0):

        V_chi = sum_{j<N} A0^j (s_a^2 Bv Bv' + s_f^2 Ef Ef' + W B0 B0') A0^j'

    The sensor noise at the slow sample itself is also the measurement noise;
    that correlation is neglected.  The r_{k-1} block is zero: the remote side
    sent r_{k-1} itself, so the filter does not estimate it (with the lifted
    model's last block row [0 0 | I] its prediction is exact and its gain rows
    are zero).
    """
    n_chi, n = B0.shape
    Q = amplifier_sd ** 2 * Bv @ Bv.T + force_sd ** 2 * Ef @ Ef.T + sensor_var * B0 @ B0.T
    V = np.zeros((n_chi, n_chi))
    P = np.eye(n_chi)
    for _ in range(N):
        V += P @ Q @ P.T
        P = A0 @ P
    out = np.zeros((n_chi + n, n_chi + n))
    out[:n_chi, :n_chi] = 0.5 * (V + V.T)
    return out


def error_decay(A_stars: Mapping[int, np.ndarray], C: np.ndarray, L: Mapping[int, np.ndarray]) -> dict[int, float]:
    """Spectral radius of the estimation error's transition (I - L(d) C) A*(d) per delay (per slow period)."""
    out = {}
    for d in sorted(A_stars):
        A = np.asarray(A_stars[d])
        E = (np.eye(A.shape[0]) - L[d] @ C) @ A
        out[d] = float(np.max(np.abs(np.linalg.eigvals(E))))
    return out
