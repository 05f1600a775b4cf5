"""The straightforward remote design: cvxpy + Clarabel, a new Problem per step.

What one writes first from docs/method.md §4.2: no scaling, a pure feasibility LMI
(``L_d >> eps I``) rebuilt and recompiled at every bisection step, the
solver's status taken at its word.  Kept as the baseline of bench_remote.py.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import cvxpy as cp
import numpy as np

#: Strictness of the feasibility LMI, as one would type it.
STRICT_EPS = 1e-8


def feasible(A: Mapping[int, np.ndarray], B: Mapping[int, np.ndarray], lam: float,
             solver: str = "CLARABEL") -> tuple[bool, np.ndarray | None]:
    """One feasibility solve; returns (status says feasible, F)."""
    n, m = next(iter(B.values())).shape
    X = cp.Variable((n, n), symmetric=True)
    M = cp.Variable((m, n))
    cons = []
    for d in A:
        G = A[d] @ X - B[d] @ M
        cons.append(cp.bmat([[lam * X, G.T], [G, X]]) >> STRICT_EPS * np.eye(2 * n))
    prob = cp.Problem(cp.Minimize(0), cons)
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError:
        return False, None
    if prob.status not in ("optimal", "optimal_inaccurate") or X.value is None:
        return False, None
    return True, M.value @ np.linalg.inv(X.value)


def bisect(A, B, T: float, lo: float, hi: float, tol: float = 0.1,
           solver: str = "CLARABEL") -> tuple[float, np.ndarray | None, int, float]:
    """Plain bisection on theta in [lo, hi]; returns (theta, F, n_solves, seconds)."""
    t0 = time.perf_counter()
    n_solves, F_best = 0, None
    ok, F = feasible(A, B, np.exp(-2 * lo * T), solver)
    n_solves += 1
    if ok:
        F_best = F
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        ok, F = feasible(A, B, np.exp(-2 * mid * T), solver)
        n_solves += 1
        if ok:
            lo, F_best = mid, F
        else:
            hi = mid
    return lo, F_best, n_solves, time.perf_counter() - t0
