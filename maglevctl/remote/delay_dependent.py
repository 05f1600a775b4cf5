"""Delay-dependent Lyapunov certificate for the gridded policy (Daafouz, Riedinger, Iung 2002).

Problem
-------
For the switched closed loop Psi+ = Acl(d_k) Psi, Acl(d) = A(d) - B(d) F,
under arbitrary switching of d in D, a Lyapunov function that depends on the
mode, V_k = Psi_k' P_{d_k} Psi_k, decays by lam = exp(-2 theta T) per period
if

    Acl(i)' P_j Acl(i) < lam P_i      for every pair (i, j) of D x D

(the state moves with mode i and the next period's mode j is arbitrary).
With X_i = P_i^-1, a common slack G (not symmetric) and F = R G^-1 this is
implied by the LMIs

    [[lam (G + G' - X_i),  (A(i) G - B(i) R)'],
     [A(i) G - B(i) R,      X_j            ]] > 0      for every (i, j),

because G' X_i^-1 G >= G + G' - X_i; with G = X_i = X they are the common-X
LMI, so this certificate is never more conservative.  Each solve maximises a
margin t with X_i <= I, tr X_i >= 1/2, in the balanced coordinates of
:mod:`maglevctl.remote.lmi`, through cvxpy (Clarabel); every answer is
re-checked by :func:`delay_dependent_certified_decay`, which tests the pair
conditions on P_i = X_i^-1 with triangular solves (X_i = R_i'R_i:
``||R_j^-T Acl(i) R_i'||_2^2 <= lam``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import warnings

import numpy as np
from scipy.linalg import solve_triangular

from maglevctl.domain.errors import DesignError
from maglevctl.remote.lmi import CHECK_REL_MARGIN, THETA_CAP_CONTRACTION, X_COND_FLOOR, balance_scale, design_rate
from maglevctl.remote.mean_square import CLARABEL_OPTIONS
from maglevctl.remote.rate_search import search_rate

Array = np.ndarray


__all__ = ["DelayDependentResult", "delay_dependent_certified_decay", "design_delay_dependent_gain"]

#: Conic solver of the delay-dependent LMIs.
DD_SOLVER = "CLARABEL"


@dataclass(frozen=True)
class DelayDependentResult:
    """Outcome of :func:`design_delay_dependent_gain`.

    Attributes
    ----------
    F : ndarray
        Gain (common to every delay), r = -F Psi.
    X : dict[int, ndarray]
        X_d = P_d^-1 per delay.
    theta_max, theta_used, theta_certified : float
        As for the common design [1/s]; certified by the pair check.
    n_solves : int
    """

    F: Array
    X: dict[int, Array]
    theta_max: float
    theta_used: float
    theta_certified: float
    n_solves: int


def _factor(X: Array) -> Array | None:
    X = np.asarray(X, dtype=float)
    if not np.all(np.isfinite(X)):
        return None
    Xs = 0.5 * (X + X.T)
    ev = np.linalg.eigvalsh(Xs)
    if ev[-1] <= 0 or ev[0] <= X_COND_FLOOR * ev[-1]:
        return None
    try:
        return np.linalg.cholesky(Xs).T
    except np.linalg.LinAlgError:
        return None


def delay_dependent_certified_decay(A: Mapping[int, Array], B: Mapping[int, Array], F: Array,
                                    X: Mapping[int, Array], T: float) -> float:
    """Decay rate [1/s] under arbitrary switching that V = Psi' X_d^-1 Psi certifies, by numpy alone.

    ``-ln(max_{i,j} ||R_j^-T Acl(i) R_i'||_2) / T`` with X_d = R_d'R_d: the
    largest theta with Acl(i)' P_j Acl(i) <= exp(-2 theta T) P_i for every
    pair.  -inf if some X_d is not well-conditioned positive definite.
    """
    if set(X) != set(A) or not np.all(np.isfinite(F)):
        return float("-inf")
    Rs = {}
    for d in A:
        R = _factor(X[d])
        if R is None:
            return float("-inf")
        Rs[d] = R
    worst = 0.0
    for i in A:
        Acl = A[i] - B[i] @ F
        AR = Acl @ Rs[i].T
        for j in A:
            Z = solve_triangular(Rs[j], AR, trans="T", lower=False)
            worst = max(worst, float(np.linalg.norm(Z, 2)))
    return float("inf") if worst == 0.0 else float(-np.log(worst) / T)


class _PairLMIs:
    """max t s.t. every pair block >= t I, X_i <= I, tr X_i >= 1/2 (balanced coordinates)."""

    def __init__(self, A_list: list[Array], B_list: list[Array]):
        import cvxpy as cp

        n, m = A_list[0].shape[0], B_list[0].shape[1]
        k = len(A_list)
        self.Xs = [cp.Variable((n, n), symmetric=True) for _ in range(k)]
        self.G = cp.Variable((n, n))
        self.R = cp.Variable((m, n))
        self.t = cp.Variable()
        self.lam = cp.Parameter(nonneg=True, value=1.0)
        cons = []
        for i in range(k):
            AG = A_list[i] @ self.G - B_list[i] @ self.R
            for j in range(k):
                blk = cp.bmat([[self.lam * (self.G + self.G.T - self.Xs[i]), AG.T], [AG, self.Xs[j]]])
                cons.append(0.5 * (blk + blk.T) - self.t * np.eye(2 * n) >> 0)
        for Xi in self.Xs:
            cons += [Xi << np.eye(n), cp.trace(Xi) >= 0.5]
        self.prob = cp.Problem(cp.Maximize(self.t), cons)

    def solve(self, lam: float) -> tuple[list[Array], Array, Array] | None:
        import cvxpy as cp

        self.lam.value = lam
        try:
            with warnings.catch_warnings():
                # every answer is checked independently by the search: the warning adds nothing
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                self.prob.solve(solver=DD_SOLVER, **CLARABEL_OPTIONS)
        except cp.error.SolverError:
            return None  # a failed solve certifies nothing
        if self.G.value is None or self.R.value is None or any(X.value is None for X in self.Xs):
            return None
        return [np.array(X.value) for X in self.Xs], np.array(self.G.value), np.array(self.R.value)


def design_delay_dependent_gain(
    A_stars: Mapping[int, Array],
    B_stars: Mapping[int, Array],
    T: float,
    *,
    tol: float = 0.1,
    start: float = 0.0,
    theta_cap: float | None = None,
    backoff: float = 0.9,
    theta_design: float | None = None,
) -> DelayDependentResult:
    """Largest decay rate certified with a delay-dependent Lyapunov function, and the gain written.

    Parameters as :func:`maglevctl.remote.mean_square.design_mean_square_gain`
    (``start``: e.g. the common design's theta_max, which this LMI contains).

    Raises
    ------
    InfeasibleError
        If nothing is certified at ``start`` (nor at 0).
    """
    ds = sorted(A_stars)
    if set(B_stars) != set(ds):
        raise DesignError(f"A_stars and B_stars have different delays: {ds} vs {sorted(B_stars)}")
    A_list = [np.asarray(A_stars[d], dtype=float) for d in ds]
    B_list = [np.asarray(B_stars[d], dtype=float) for d in ds]
    D = balance_scale(A_list, B_list)
    As = [A / D[:, None] * D[None, :] for A in A_list]
    Bs = [B / D[:, None] for B in B_list]
    lmis = _PairLMIs(As, Bs)
    sA, sB = dict(zip(ds, As)), dict(zip(ds, Bs))

    def attempt(theta: float) -> tuple[float, tuple[Array, dict[int, Array]]] | None:
        got = lmis.solve(float(np.exp(-2.0 * theta * T)))
        if got is None:
            return None
        Xl, G, R = got
        try:
            Fs = np.linalg.solve(G.T, R.T).T  # F = R G^-1
        except np.linalg.LinAlgError:
            return None
        Xd = {d: 0.5 * (X + X.T) for d, X in zip(ds, Xl)}
        th = delay_dependent_certified_decay(sA, sB, Fs, Xd, T) + np.log(1.0 - CHECK_REL_MARGIN) / T
        if not np.isfinite(th):
            return None
        return float(th), (Fs / D[None, :], {d: D[:, None] * X * D[None, :] for d, X in Xd.items()})

    cap = float(np.log(1.0 / THETA_CAP_CONTRACTION) / T) if theta_cap is None else float(theta_cap)
    found = search_rate(attempt, start, cap, tol)
    theta_used = design_rate(found.theta_max, backoff, theta_design)
    final = attempt(theta_used)
    if final is not None and final[0] >= theta_used:
        theta_cert, (F, X) = final
    else:
        theta_cert, (F, X) = found.theta_max, found.best
        theta_used = min(theta_used, theta_cert)
    return DelayDependentResult(F=F, X=X, theta_max=float(found.theta_max), theta_used=float(theta_used),
                                theta_certified=float(theta_cert), n_solves=found.n_solves + 1)
