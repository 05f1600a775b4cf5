"""The ``fallback`` check: hierarchical operation, loss of the remote level and reconnection, as one switched system.

The runtime policy (spec ``runtime``; docs/method.md, section 10) switches the loop between three kinds of
remote period, all on the lifted state the gain acts on, ``xi = (chi, r_{k-1} [, s])`` at the remote
period T (state feedback, the nominal rebuilt model of :mod:`maglevctl.certify.rebuild`):

* hierarchical, delay d: ``xi+ = (A(d) - B(d) F) xi``;
* missed period m of a loss (m = 1, 2, ...): the slaves apply their reference unchanged through the
  period and then scale it by ``c_m / c_{m-1}`` (``c_m = 1`` for m <= K, ``1 - (m - K)/M`` for
  K < m < K + M, 0 after), ``chi+ = A0^N chi + S B0 r``, ``S = I + A0 + ... + A0^(N-1)``, and the
  remote integrator is frozen (it receives nothing);
* blending packet j = 1..M after reconnection: the slaves apply ``(1 - j/M) r_base + (j/M) r_new`` from
  the delay d on, ``r_base`` the reference applied when the link came back (an extra, constant state).

Multiple Lyapunov functions, all measured in the hierarchical certificate's norm ``|xi|_P``
(``P`` the matrix verify's ``lyapunov_exact`` checked):

* hierarchical periods contract it by ``rho_H = max_d |A(d) - B(d) F|_P < 1``;
* a loss of any length m multiplies it by at most ``gamma_loss = sup_m |Phi_m|_P``, ``Phi_m`` the
  product of the m loss periods (finite because the local-only loop ``A0^N`` is stable: the sup is
  taken until the local transient has died out, and the frozen integrator keeps its value);
* reconnection multiplies it by at most ``gamma_blend``, a bound on every delay sequence of the M
  blending packets: the product of the per-packet worst cases in the weighted norm
  ``|xi|_P^2 + q |r_base|^2`` (q chosen on a grid), times the cost of embedding r_base = r_{k-1}.

So after a loss and its reconnection the certificate's norm grew by at most ``G = gamma_loss gamma_blend``,
and the loop is stable (V decreases over every loss-reconnection cycle) whenever the link stays up at least
``tau = floor(ln G / ln(1/rho_H)) + 1`` periods between losses: the dwell-time bound.  ``gamma_blend`` is
the worst-case transient bound at reconnection.  Everything is computed in floating point from the
rebuilt matrices (no solver); it is a state-feedback statement (the predictor's restart error is not in
it) about the nominal linear model with the references inside their clip.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from maglevctl.domain.checks import CheckResult
from maglevctl.domain.design import Array

#: The sup over loss lengths is taken until the local-only transient ||A0^(N j)|| falls below this.
LOSS_TAIL = 1e-9

#: ... or for at most this many further periods.
LOSS_MAX_PERIODS = 20000

#: The weights q of the reconnection bound's norm, tried on this log-spaced grid (relative to trace(P)).
BLEND_Q_GRID = np.logspace(-8, 4, 49)


def _p_norm(M: Array, R: Array, R_inv: Array) -> float:
    """Induced norm of M in |x|_P = |R x|_2 (P = R'R): the largest singular value of R M R^-1."""
    return float(np.linalg.norm(R @ M @ R_inv, 2))


def loss_factors(hold: int, ramp: int, m: int) -> float:
    """c_m: the held reference's share after m missed periods (1, then the linear ramp, then 0)."""
    if m <= hold:
        return 1.0
    if m < hold + ramp:
        return 1.0 - (m - hold) / ramp
    return 0.0


def fallback_check(A: dict[int, Array], B: dict[int, Array], F: Array, P: Array, A0: Array, B0: Array, N: int,
                   hold: int, ramp: int, T: float, n_s: int) -> CheckResult:
    """The switched system of hierarchical operation, loss and reconnection (module docstring).

    ``A, B``: the pairs the gain acts on (with ``n_s`` integrator rows last); ``P``: the hierarchical
    Lyapunov matrix; ``A0, B0``: the fast-rate local closed loop; ``hold, ramp``: runtime K and M.
    """
    delays = sorted(A)
    n_xi = next(iter(A.values())).shape[0]
    n_chi, n = B0.shape
    P = 0.5 * (P + P.T)
    try:
        R = scipy.linalg.cholesky(P)  # P = R'R
    except (np.linalg.LinAlgError, ValueError):
        return CheckResult(False, _METHOD, {}, {"problems": ["the hierarchical Lyapunov matrix P is not positive "
                                                              "definite: no norm to measure the switched system in"]})
    R_inv = np.linalg.inv(R)
    Acl = {d: A[d] - B[d] @ F for d in delays}
    rho_h = max(_p_norm(Acl[d], R, R_inv) for d in delays)
    AN = np.linalg.matrix_power(A0, N)
    rho_local = float(max(abs(np.linalg.eigvals(AN)))) if n_chi else 0.0
    S = sum(np.linalg.matrix_power(A0, i) for i in range(N))
    problems: list[str] = []
    if not rho_h < 1:
        problems.append(f"hierarchical periods do not contract the certificate's norm (rho_H = {rho_h:.6g})")
    if not rho_local < 1:
        problems.append(f"the local-only loop is not stable (spectral radius of A0^N {rho_local:.6g})")
    numbers: dict[str, object] = {"rho_hierarchical": rho_h, "rho_local_only": rho_local,
                                  "hold_periods": hold, "ramp_periods": ramp}
    if problems:
        return CheckResult(False, _METHOD, {}, {**numbers, "problems": problems})

    def loss_step(alpha: float) -> Array:
        M = np.zeros((n_xi, n_xi))
        M[:n_chi, :n_chi] = AN
        M[:n_chi, n_chi:n_chi + n] = S @ B0
        M[n_chi:n_chi + n, n_chi:n_chi + n] = alpha * np.eye(n)
        if n_s:
            M[n_chi + n:, n_chi + n:] = np.eye(n_s)  # the remote integrator is frozen
        return M

    # gamma_loss: sup over loss lengths of the product's P-norm
    Phi = np.eye(n_xi)
    gamma_loss, m, tail = 1.0, 0, math.inf
    c_prev = 1.0
    while m < hold + ramp + LOSS_MAX_PERIODS:
        m += 1
        c = loss_factors(hold, ramp, m)
        Phi = loss_step(c / c_prev if c_prev > 0 else 0.0) @ Phi
        c_prev = c
        gamma_loss = max(gamma_loss, _p_norm(Phi, R, R_inv))
        if m >= hold + ramp:
            tail = float(np.linalg.norm(np.linalg.matrix_power(AN, m - hold - ramp + 1), 2))
            if tail < LOSS_TAIL:
                break
    numbers["gamma_loss"] = gamma_loss
    numbers["loss_periods_examined"] = m

    # gamma_blend: per-packet worst cases in |xi|_P^2 + q |r_base|^2, best q on the grid
    E = np.zeros((n, n_xi))
    E[:, n_chi:n_chi + n] = np.eye(n)  # r_base = r_{k-1} at reconnection
    q_scale = float(np.trace(P)) / n_xi
    best = math.inf
    for q in BLEND_Q_GRID * q_scale:
        Rz = scipy.linalg.block_diag(R, math.sqrt(q) * np.eye(n))
        Rz_inv = np.linalg.inv(Rz)
        bound = math.sqrt(1.0 + q * float(np.linalg.norm(E @ R_inv, 2)) ** 2)  # embedding xi -> (xi, E xi)
        for j in range(1, ramp + 1):
            w = j / ramp
            worst = 0.0
            for d in delays:
                Z = np.block([[A[d] - w * (B[d] @ F), (1.0 - w) * B[d]], [np.zeros((n, n_xi)), np.eye(n)]])
                worst = max(worst, _p_norm(Z, Rz, Rz_inv))
            bound *= worst
        best = min(best, bound)  # the projection (xi, r_base) -> xi has norm <= 1
    gamma_blend = best
    G = gamma_loss * gamma_blend
    dwell = 0 if G <= 1.0 else math.floor(math.log(G) / math.log(1.0 / rho_h)) + 1
    numbers.update({"gamma_blend": gamma_blend, "reconnection_transient_bound": gamma_blend,
                    "cycle_gain_bound": G, "dwell_periods": dwell, "dwell_s": dwell * T})
    passed = math.isfinite(G)
    if not passed:
        problems.append("the loss or reconnection bound is not finite")
    numbers["problems"] = problems
    return CheckResult(passed, _METHOD, {"loss_tail": LOSS_TAIL}, numbers)


_METHOD = ("multiple Lyapunov functions in the hierarchical certificate's norm |xi|_P, state feedback, nominal "
           "rebuilt model, floating point: rho_H = max_d |A(d) - B(d) F|_P per hierarchical period; gamma_loss = "
           "sup over loss lengths of the hold/ramp/local-only product's P-norm (integrator frozen); gamma_blend = "
           "product over the M blending packets of the worst delay's norm in |xi|_P^2 + q |r_base|^2 (the "
           "reconnection transient bound); stable if the link stays up >= dwell_periods between losses")
