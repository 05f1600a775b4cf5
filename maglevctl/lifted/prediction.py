"""Linear predictions of the loop: the plant sampled at T0 and the static offsets under a constant load.

The static gain of the local loop, and of the hierarchical loop at each fixed
delay (the fixed point of the lifted loop, :mod:`maglevctl.lifted.lifting`,
with the runtime observer); design-remote prints them and the simulation
scenarios compare the simulated offsets with them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from maglevctl.domain.design import KalmanGains, LocalController, RemoteController
from maglevctl.domain.spec.model import PlantSpec
from maglevctl.lifted.lifting import lift_dual_rate
from maglevctl.local.closed_loop import local_closed_loop, spectral_radius
from maglevctl.plant.model import load_generalised_force, platform_matrices, zoh_disturbance

Array = np.ndarray

__all__ = ["LinearPlant", "linear_plant", "StaticPrediction", "static_prediction"]


@dataclass(frozen=True)
class LinearPlant:
    """The spec's linear platform, ZOH at T0: x+ = Ad x + Bd v + Ed w, y = C x."""

    Ad: Array
    Bd: Array
    Ed: Array
    C: Array


def linear_plant(spec: PlantSpec) -> LinearPlant:
    """The spec's linear platform sampled at T0 with a zero-order hold (one matrix exponential)."""
    m = platform_matrices(spec)
    nx, n = m.B.shape
    T0 = spec.sampling.T0
    big = np.zeros((nx + n, nx + n))
    big[:nx, :nx] = m.A * T0
    big[:nx, nx:] = m.B * T0
    E = expm(big)
    return LinearPlant(E[:nx, :nx], E[:nx, nx:], zoh_disturbance(m.A, m.E, T0), m.C)



@dataclass(frozen=True)
class StaticPrediction:
    """Steady state of the linear closed loop under the spec's load.

    ``z`` is the centre-of-mass gap offset [m] (per delay for the remote
    level; ``None`` where the loop has no steady state).
    """

    local_only_z: float | None
    hierarchical_z: dict[int, float]


def static_prediction(spec: PlantSpec, local: Sequence[LocalController], remote: RemoteController | None,
                      kalman: KalmanGains | None) -> StaticPrediction:
    """Static offsets predicted by the linear model for a constant load.

    Local only: ``chi = (I - A0)^-1 E0 w``.  Hierarchical at a fixed delay d:
    the fixed point of the lifted loop -- plant over one period
    ``chi+ = A0^N chi + B1(d) r_{k-1} + B2(d) r_k + sum_i A0^i E0 w``, the
    Kalman update with ``L(d)`` (which does not model the load), and
    ``r_k = -F Psihat_k`` -- solved as one linear system.  With remote
    integral action the fixed point has y = 0, so the offset is ~0.
    """
    lp = linear_plant(spec)
    loop = local_closed_loop(lp.Ad, lp.Bd, lp.C, [(c.A, c.B, c.C, c.D) for c in local])
    A0, B0, C0 = loop.A0, loop.B0, loop.C0
    n_chi, n = B0.shape
    nx = lp.Ad.shape[0]
    zc = n  # z follows the n currents
    w = load_generalised_force(spec)
    E0 = np.zeros((n_chi, w.shape[0]))
    E0[:nx] = lp.Ed
    Ew = E0 @ w
    local_z = None
    if spectral_radius(A0) < 1:
        local_z = float(np.linalg.solve(np.eye(n_chi) - A0, Ew)[zc])
    hier: dict[int, float] = {}
    if remote is not None and kalman is not None:
        N = remote.N
        G = sum(np.linalg.matrix_power(A0, i) for i in range(N)) @ Ew
        for d in remote.delays:
            A_st, B_st = lift_dual_rate(A0, B0, N, d)
            B1 = A_st[:n_chi, n_chi:]
            B2 = B_st[:n_chi]
            L = kalman.L[d]
            Cs = kalman.C
            n_psi = A_st.shape[0]
            W = remote.integrator_map
            n_s = W.shape[0] if remote.integral else 0
            # Unknowns: chi, r (= r_k = r_{k-1} at the fixed point), psihat, s.
            dim = n_chi + n + n_psi + n_s
            M = np.zeros((dim, dim))
            rhs = np.zeros(dim)
            ic, ir, ip, is_ = slice(0, n_chi), slice(n_chi, n_chi + n), slice(n_chi + n, n_chi + n + n_psi), \
                slice(n_chi + n + n_psi, dim)
            # chi = A0^N chi + (B1 + B2) r + G
            M[ic, ic] = np.eye(n_chi) - np.linalg.matrix_power(A0, N)
            M[ic, ir] = -(B1 + B2)
            rhs[ic] = G
            # psihat = (I - L C)(A* psihat + B* r) + L C0 chi
            IKC = np.eye(n_psi) - L @ Cs
            M[ip, ip] = np.eye(n_psi) - IKC @ A_st
            M[ip, ir] = -IKC @ B_st
            M[ip, ic] = -L @ C0
            # r = -F (psihat, s)
            M[ir, ir] = np.eye(n)
            M[ir, ip] = remote.F[:, :n_psi]
            if n_s:
                M[ir, is_] = remote.F[:, n_psi:]
                # s+ = s - C_int y: a fixed point needs C_int y = C_int C0 chi = 0.
                M[is_, ic] = W @ C0
            try:
                sol = np.linalg.solve(M, rhs)
            except np.linalg.LinAlgError:
                continue
            hier[int(d)] = float(sol[zc])
    return StaticPrediction(local_only_z=local_z, hierarchical_z=hier)
