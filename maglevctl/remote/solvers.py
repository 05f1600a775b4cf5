"""Backends of the remote design's margin problem, behind one protocol.

The problem (method §4.2, in the balanced coordinates the search uses): for
a fixed ``lam = exp(-2 theta T)``,

    maximise t  s.t.  [[lam X, (A_d X - B_d M)'], [A_d X - B_d M, X]] >= t I  for every d,   X <= I.

t* > 0 means a common gain exists at that rate.  Each backend takes the
pairs once (building whatever it reuses across the bisection) and answers
``solve(lam)`` with a :class:`MarginSolution`; which backends exist, and
their names, is :data:`maglevctl.domain.solvers.REGISTRY`.  Nothing here
is trusted: the search checks every returned (X, M) itself.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from cvxopt import matrix, solvers

from maglevctl.domain.solvers import SolveStatus, resolve_solver
from maglevctl.remote.lmi_ipm import MarginSDP

__all__ = ["MarginSolution", "MarginBackend", "margin_backend", "IPMMargin", "CvxoptMargin", "CvxpyMargin",
           "CVXOPT_OPTIONS"]


@dataclass(frozen=True)
class MarginSolution:
    """One solve of the margin problem.

    Attributes
    ----------
    status : SolveStatus
    raw_status : str
        The solver's own words, for the record.
    t : float
        Optimal margin t* (nan when nothing was returned).
    X, M : ndarray or None
        The solution, in the coordinates the pairs were given in.
    """

    status: SolveStatus
    raw_status: str
    t: float
    X: np.ndarray | None
    M: np.ndarray | None


class MarginBackend(Protocol):
    """What the search needs from a backend: built once on the pairs, solved at many lambdas."""

    def solve(self, lam: float) -> MarginSolution: ...


def margin_backend(name: str, A_list: list[np.ndarray], B_list: list[np.ndarray]) -> MarginBackend:
    """The registered backend ``name`` ("auto" for the default), built on the pairs.

    Raises
    ------
    maglevctl.ArgumentError
        Unknown name (the message lists the registered ones).
    """
    info = resolve_solver(name, "margin")
    module, cls = info.margin_class.split(":")
    backend = getattr(importlib.import_module(module), cls)
    return backend(A_list, B_list, info.cvxpy_name) if info.cvxpy_name else backend(A_list, B_list)


def _none(status: SolveStatus, raw: str) -> MarginSolution:
    return MarginSolution(status, raw, float("nan"), None, None)


# -- our own interior point ------------------------------------------------------

#: lmi_ipm's words for how a solve ended.
_IPM_STATUS = {"optimal": SolveStatus.OPTIMAL, "stalled": SolveStatus.INACCURATE,
               "maxiters": SolveStatus.INACCURATE}


class IPMMargin:
    """:class:`maglevctl.remote.lmi_ipm.MarginSDP` (structured Schur complement, feasible iterates)."""

    def __init__(self, A_list: list[np.ndarray], B_list: list[np.ndarray]) -> None:
        self._ipm = MarginSDP(A_list, B_list)

    def solve(self, lam: float) -> MarginSolution:
        r = self._ipm.solve(lam)
        return MarginSolution(_IPM_STATUS.get(r.status, SolveStatus.INACCURATE), r.status, r.t, r.X, r.M)


# -- CVXOPT, called directly -------------------------------------------------------

#: Interior-point tolerances for CVXOPT; its defaults (1e-7 absolute) stop
#: early on the normalised margin problem where t* is ~1e-4 near the boundary.
CVXOPT_OPTIONS: dict[str, float | int | bool] = {
    "show_progress": False,
    "abstol": 1e-7,
    "reltol": 1e-6,
    "feastol": 1e-7,
    "maxiters": 100,
}


#: CVXOPT's words for how a solve ended.
_CVXOPT_STATUS = {"optimal": SolveStatus.OPTIMAL, "unknown": SolveStatus.INACCURATE,
                  "primal infeasible": SolveStatus.INFEASIBLE, "dual infeasible": SolveStatus.INFEASIBLE}


class CvxoptMargin:
    """``cvxopt.solvers.sdp`` on the margin problem, its data built once (vectorised basis matrices)."""

    def __init__(self, A_list: list[np.ndarray], B_list: list[np.ndarray], cvxpy_name: str = "CVXOPT") -> None:
        self.A_list, self.B_list = A_list, B_list
        self.n, self.m = A_list[0].shape[0], B_list[0].shape[1]
        self._build_cvxopt()

    def _build_cvxopt(self) -> None:
        n, m = self.n, self.m
        iu = np.triu_indices(n)
        nX = len(iu[0])
        nv = nX + m * n + 1
        # Basis of symmetric X: E_ij + E_ji (i < j) or E_ii.
        EX = np.zeros((nX, n, n))
        EX[np.arange(nX), iu[0], iu[1]] = 1.0
        EX[np.arange(nX), iu[1], iu[0]] = 1.0
        EM = np.zeros((m * n, m, n))
        EM[np.arange(m * n), np.repeat(np.arange(m), n), np.tile(np.arange(n), m)] = 1.0
        k = 2 * n
        self._G0, self._G1 = [], []
        for A, B in zip(self.A_list, self.B_list):
            # F(x) = sum x_i F_i ;  cvxopt wants  hs - Gs x >= 0 -> Gs = -vec(F_i)
            G0 = np.zeros((k, k, nv))
            G1 = np.zeros((k, k, nv))
            AX = A @ EX  # (nX, n, n)
            G0[n:, :n, :nX] = AX.transpose(1, 2, 0)
            G0[:n, n:, :nX] = AX.transpose(2, 1, 0)
            G0[n:, n:, :nX] = EX.transpose(1, 2, 0)
            G1[:n, :n, :nX] = EX.transpose(1, 2, 0)
            BM = B @ EM  # (mn, n, n)
            G0[n:, :n, nX:nX + m * n] = -BM.transpose(1, 2, 0)
            G0[:n, n:, nX:nX + m * n] = -BM.transpose(2, 1, 0)
            G0[np.arange(k), np.arange(k), nv - 1] = -1.0  # - t I
            # column-major vec of each k x k matrix
            self._G0.append(-G0.transpose(1, 0, 2).reshape(k * k, nv))
            self._G1.append(-G1.transpose(1, 0, 2).reshape(k * k, nv))
        # I - X >= 0
        GX = np.zeros((n, n, nv))
        GX[:, :, :nX] = EX.transpose(1, 2, 0)
        self._GX = GX.transpose(1, 0, 2).reshape(n * n, nv)
        self._hX = np.eye(n).reshape(n * n, order="F")
        c = np.zeros(nv)
        c[-1] = -1.0
        self._c = c
        self._nX, self._nv, self._iu = nX, nv, iu

    def solve(self, lam: float) -> MarginSolution:
        n, m, k = self.n, self.m, 2 * self.n
        Gs = [matrix(G0 + lam * G1) for G0, G1 in zip(self._G0, self._G1)]
        hs = [matrix(np.zeros((k, k)))] * len(Gs)
        Gs.append(matrix(self._GX))
        hs.append(matrix(np.eye(n)))
        try:
            sol = solvers.sdp(matrix(self._c), Gs=Gs, hs=hs, options=CVXOPT_OPTIONS)
        except (ValueError, ArithmeticError) as exc:
            return _none(SolveStatus.FAILED, f"error: {exc}")
        raw = str(sol["status"])
        status = _CVXOPT_STATUS.get(raw, SolveStatus.INACCURATE)
        if sol["x"] is None:
            return _none(status, raw)
        x = np.array(sol["x"]).ravel()
        X = np.zeros((n, n))
        X[self._iu] = x[: self._nX]
        X = X + np.triu(X, 1).T
        M = x[self._nX : self._nX + m * n].reshape(m, n)
        return MarginSolution(status, raw, float(x[-1]), X, M)


def _cvxpy_status(raw: str) -> SolveStatus:
    """cvxpy's status strings (cvxpy.settings) as a SolveStatus."""
    if raw == "optimal":
        return SolveStatus.OPTIMAL
    if raw == "optimal_inaccurate":
        return SolveStatus.INACCURATE
    if raw.startswith("infeasible"):
        return SolveStatus.INFEASIBLE
    return SolveStatus.FAILED


# -- any cvxpy backend -------------------------------------------------------------


class CvxpyMargin:
    """The margin problem as a cvxpy problem with lambda as a parameter (compiled once)."""

    def __init__(self, A_list: list[np.ndarray], B_list: list[np.ndarray], cvxpy_name: str) -> None:
        self.A_list, self.B_list = A_list, B_list
        self.n, self.m = A_list[0].shape[0], B_list[0].shape[1]
        self.solver = cvxpy_name
        self._build_cvxpy()

    def _build_cvxpy(self) -> None:
        import cvxpy as cp

        n, m = self.n, self.m
        self._Xv = cp.Variable((n, n), symmetric=True)
        self._Mv = cp.Variable((m, n))
        self._tv = cp.Variable()
        self._lam = cp.Parameter(nonneg=True, value=1.0)
        cons = [self._Xv << np.eye(n)]
        for A, B in zip(self.A_list, self.B_list):
            G = A @ self._Xv - B @ self._Mv
            blk = cp.bmat([[self._lam * self._Xv, G.T], [G, self._Xv]])
            cons.append(0.5 * (blk + blk.T) - self._tv * np.eye(2 * n) >> 0)
        self._prob = cp.Problem(cp.Maximize(self._tv), cons)

    def solve(self, lam: float) -> MarginSolution:
        import cvxpy as cp

        self._lam.value = lam
        try:
            self._prob.solve(solver=self.solver, warm_start=True)
        except cp.error.SolverError as exc:
            return _none(SolveStatus.FAILED, f"error: {exc}")
        raw = str(self._prob.status)
        status = _cvxpy_status(raw)
        if self._Xv.value is None or self._Mv.value is None:
            return _none(status, raw)
        return MarginSolution(status, raw, float(self._tv.value),
                np.array(self._Xv.value), np.array(self._Mv.value))
