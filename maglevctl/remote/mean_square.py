"""Mean-square design: the gain that maximises the mean-square decay rate under i.i.d. delays.

Problem
-------
With the delay d_k i.i.d., P(d_k = d) = p_d, a gain F and P = X^-1 with

    sum_d p_d Acl(d)' P Acl(d) < lam P,      Acl(d) = A(d) - B(d) F,  lam = exp(-2 theta T),

make E[Psi_k' P Psi_k] decay by lam per period: the state decays at theta in
the mean-square sense.  With M = F X and a Schur complement this is one LMI
in (X, M):

    [[lam X,                  S'          ],
     [S,      blockdiag(X, ..., X)]] > 0,    S = [sqrt(p_d) (A(d) X - B(d) M)]_d (stacked).

It is weaker than the worst-case (gridded) LMI -- any common X of that LMI
satisfies it -- so its optimum is at least the worst-case rate, and the gain
it gives may have no worst-case rate at all (a rare delay may be left
unstable).  As in the gridded design the solve maximises a margin t with
``X <= I``, ``tr X >= 1/2`` (t < 0 strictly when infeasible), in the
balanced coordinates of :mod:`maglevctl.remote.lmi`, and nothing the solver
returns counts until :func:`mean_square_certified_decay` has re-checked it
with numpy.

The solve goes through cvxpy (Clarabel): the tailored interior-point method of
:mod:`maglevctl.remote.lmi_ipm` is written for the per-delay block structure
of the gridded LMI, not for this one block.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import warnings

import numpy as np
from scipy.linalg import solve_triangular

from maglevctl.domain.errors import DesignError
from maglevctl.lifted.modes import probabilities_of
from maglevctl.remote.lmi import CHECK_REL_MARGIN, THETA_CAP_CONTRACTION, X_COND_FLOOR, balance_scale, design_rate
from maglevctl.remote.rate_search import search_rate

Array = np.ndarray

#: Clarabel's default gaps (1e-8) stop where the margin t* near the optimal rate is itself ~1e-9:
#: tighter gaps put the answer inside the thin feasible set, so it certifies closer to the optimum.
CLARABEL_OPTIONS: dict[str, float | int] = {
    "tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11, "tol_ktratio": 1e-9, "max_iter": 200,
}

__all__ = ["MeanSquareResult", "mean_square_certified_decay", "design_mean_square_gain"]

#: Conic solver for the mean-square LMI.
MS_SOLVER = "CLARABEL"


@dataclass(frozen=True)
class MeanSquareResult:
    """Outcome of :func:`design_mean_square_gain`.

    Attributes
    ----------
    F, X : ndarray
        Written gain and its mean-square certificate (P = X^-1).
    theta_max : float
        Largest mean-square decay rate certified by the search [1/s].
    theta_used : float
        Rate the written gain was solved at [1/s].
    theta_certified : float
        Mean-square rate (F, X) certify by :func:`mean_square_certified_decay` [1/s].
    probabilities : dict[int, float]
    n_solves : int
    """

    F: Array
    X: Array
    theta_max: float
    theta_used: float
    theta_certified: float
    probabilities: dict[int, float]
    n_solves: int


def mean_square_certified_decay(A: Mapping[int, Array], B: Mapping[int, Array], F: Array, X: Array,
                                probs: Mapping[int, float], T: float) -> float:
    """Mean-square decay rate [1/s] that P = X^-1 certifies for ``r = -F Psi``, by numpy alone.

    With X = R'R the condition ``sum_d p_d Acl' P Acl <= lam P`` is, after
    the congruence by R', ``||[sqrt(p_d) R^-T Acl(d) R']_d||_2^2 <= lam``;
    returns ``-ln(that norm) / T`` (-inf if X is not well-conditioned
    positive definite).  Triangular solves only: P is never formed.
    """
    X = np.asarray(X, dtype=float)
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(F))):
        return float("-inf")
    Xs = 0.5 * (X + X.T)
    ev = np.linalg.eigvalsh(Xs)
    if ev[-1] <= 0 or ev[0] <= X_COND_FLOOR * ev[-1]:
        return float("-inf")
    try:
        R = np.linalg.cholesky(Xs).T
    except np.linalg.LinAlgError:
        return float("-inf")
    blocks = []
    for d in sorted(A):
        if probs.get(d, 0.0) <= 0:
            continue
        Acl = A[d] - B[d] @ F
        blocks.append(np.sqrt(probs[d]) * solve_triangular(R, Acl @ R.T, trans="T", lower=False))
    norm = float(np.linalg.norm(np.vstack(blocks), 2))
    return float("inf") if norm == 0.0 else float(-np.log(norm) / T)


class _MeanSquareLMI:
    """max t s.t. the mean-square block >= t I, X <= I, tr X >= 1/2 (balanced coordinates), lam a Parameter."""

    def __init__(self, A_list: list[Array], B_list: list[Array], p: list[float]):
        import cvxpy as cp

        n, m = A_list[0].shape[0], B_list[0].shape[1]
        self.X = cp.Variable((n, n), symmetric=True)
        self.M = cp.Variable((m, n))
        self.t = cp.Variable()
        self.lam = cp.Parameter(nonneg=True, value=1.0)
        rows = [np.sqrt(pd) * (A @ self.X - B @ self.M) for A, B, pd in zip(A_list, B_list, p)]
        k = len(rows)
        Z = np.zeros((n, n))
        top = [self.lam * self.X] + [S.T for S in rows]
        body = [[rows[i]] + [self.X if j == i else Z for j in range(k)] for i in range(k)]
        blk = cp.bmat([top] + body)
        size = n * (k + 1)
        self.prob = cp.Problem(cp.Maximize(self.t), [
            0.5 * (blk + blk.T) - self.t * np.eye(size) >> 0,
            self.X << np.eye(n),
            cp.trace(self.X) >= 0.5,
        ])

    def solve(self, lam: float) -> tuple[Array, Array] | None:
        import cvxpy as cp

        self.lam.value = lam
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": every returned (X, M) is checked independently by the
                # search (a gain is accepted only on numpy's mean-square rate), so the warning says nothing
                # the check does not, and it would reach the user's terminal mid-output.
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                self.prob.solve(solver=MS_SOLVER, **CLARABEL_OPTIONS)
        except cp.error.SolverError:
            return None  # a failed solve certifies nothing; the search treats it as infeasible
        if self.X.value is None or self.M.value is None:
            return None
        return np.array(self.X.value), np.array(self.M.value)


def design_mean_square_gain(
    A_stars: Mapping[int, Array],
    B_stars: Mapping[int, Array],
    probs: Mapping[int, float],
    T: float,
    *,
    tol: float = 0.1,
    start: float = 0.0,
    theta_cap: float | None = None,
    backoff: float = 0.9,
    theta_design: float | None = None,
    floor_gains: Sequence[tuple[Array, Array]] = (),
) -> MeanSquareResult:
    """Largest certified mean-square decay rate and the gain written at the design rate.

    Parameters
    ----------
    A_stars, B_stars : mapping d -> ndarray
        Lifted pairs (optionally with the remote integrator).
    probs : mapping d -> float
        i.i.d. delay probabilities (a distribution over the keys).
    T : float
        Slow period [s].
    tol : float
        Bisection tolerance [1/s].
    start : float
        A rate known (or expected) to be feasible [1/s], e.g. the worst-case
        common rate, which any common certificate also proves here.
    theta_cap : float, optional
        Upper end of the search [1/s] (default as the gridded design's).
    backoff, theta_design
        As for :func:`maglevctl.remote.lmi.design_common_gain`.
    floor_gains : sequence of (F, X)
        Gains and certificates of the same pairs (e.g. the common design's): the largest mean-square
        rate :func:`mean_square_certified_decay` proves for one of them, with the check's margin, is
        the search's floor (no solve), so the result never certifies less than they do.

    Raises
    ------
    InfeasibleError
        If no gain is certified at ``start``.
    """
    ds = sorted(A_stars)
    if set(B_stars) != set(ds):
        raise DesignError(f"A_stars and B_stars have different delays: {ds} vs {sorted(B_stars)}")
    p = probabilities_of(probs, ds)
    A_list = [np.asarray(A_stars[d], dtype=float) for d in ds]
    B_list = [np.asarray(B_stars[d], dtype=float) for d in ds]
    D = balance_scale(A_list, B_list)
    As = [A / D[:, None] * D[None, :] for A in A_list]
    Bs = [B / D[:, None] for B in B_list]
    lmi = _MeanSquareLMI(As, Bs, [p[d] for d in ds])
    sA, sB, sp = dict(zip(ds, As)), dict(zip(ds, Bs)), p

    def checked(Fs: Array, Xs: Array) -> float:
        """The mean-square rate a gain proves, with the check's margin, in the balanced coordinates (an
        exact similarity of the original ones, powers of two), where X is well conditioned."""
        return mean_square_certified_decay(sA, sB, Fs, Xs, sp, T) + np.log(1.0 - CHECK_REL_MARGIN) / T

    def attempt(theta: float) -> tuple[float, tuple[Array, Array]] | None:
        got = lmi.solve(float(np.exp(-2.0 * theta * T)))
        if got is None:
            return None
        Xs, Ms = got
        Xs = 0.5 * (Xs + Xs.T)
        try:
            Fs = np.linalg.solve(Xs, Ms.T).T
        except np.linalg.LinAlgError:
            return None
        th = checked(Fs, Xs)
        if not np.isfinite(th):
            return None
        return float(th), (Fs / D[None, :], D[:, None] * Xs * D[None, :])

    cap = float(np.log(1.0 / THETA_CAP_CONTRACTION) / T) if theta_cap is None else float(theta_cap)
    known = None
    for gain in floor_gains:
        F0, X0 = (np.asarray(a, dtype=float) for a in gain)
        if F0.shape != (B_list[0].shape[1], A_list[0].shape[0]) or X0.shape != A_list[0].shape:
            continue  # a gain of other pairs proves nothing here
        Xs0 = X0 / D[:, None] / D[None, :]
        th0 = checked(F0 * D[None, :], 0.5 * (Xs0 + Xs0.T))  # as attempt() checks its own answers
        if np.isfinite(th0) and (known is None or th0 > known[0]):
            known = (float(th0), (F0, X0))
    found = search_rate(attempt, start, cap, tol, known=known)
    theta_used = design_rate(found.theta_max, backoff, theta_design)
    final = attempt(theta_used)
    n = found.n_solves + 1
    if final is not None and final[0] >= theta_used:
        theta_cert, (F, X) = final
    else:  # keep the best verified gain rather than an unverified one
        theta_cert, (F, X) = found.theta_max, found.best
        theta_used = min(theta_used, theta_cert)
    return MeanSquareResult(F=F, X=X, theta_max=float(found.theta_max), theta_used=float(theta_used),
                            theta_certified=float(theta_cert), probabilities=p, n_solves=n)
