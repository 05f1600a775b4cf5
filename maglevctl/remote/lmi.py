"""Common state-feedback gain for every delay by gridded LMIs (docs/method.md §4.2).

Problem
-------
For the lifted pairs ``(A(d), B(d))``, d in D, find ``X = X' > 0`` and ``M``
with, for every d,

    L_d(X, M; lam) = [[lam X, (A X - B M)'], [A X - B M, X]] > 0,
    lam = exp(-2 theta T).

Then ``F = M X^-1`` (``r = -F Psi``) makes ``V = Psi' X^-1 Psi`` a common
Lyapunov function decaying by ``exp(-theta T)`` per slow period under arbitrary
switching of d.  theta is maximised by a bracketing search on lam (the problem
is quasi-convex in lam).

How each solve is posed
-----------------------
Every solve maximises the margin ``t`` of

    L_d(X, M; lam) >= t I  (all d),     X <= I,

instead of a pure feasibility problem.  The LMIs are homogeneous in (X, M), so
``X <= I`` only normalises and loses nothing: the problem is feasible iff
``t* > 0``.  Maximising ``t`` puts the answer in the middle of the feasible
set, where the independent check below has room.

Trust nothing from the solver
-----------------------------
A theta counts as feasible only if the returned (X, M) passes a numpy check
(:func:`certified_decay`): X is Cholesky-factorised (``X = R'R``, with a
relative eigenvalue floor), and for every d the closed loop
``Acl = A - B F`` must satisfy ``||R^-T Acl R'||_2 < exp(-theta T)`` with a
relative margin.  That norm condition is exactly ``Acl' P Acl < lam P`` with
``P = X^-1``, after the congruence by ``R'``; it is computed with triangular
solves and an SVD, so it never forms ``P`` (whose condition number is the
square of R's) and its rounding error is about ``eps * cond(R)``.  The same
check gives the decay rate a gain actually certifies, ``theta_X`` (often above
the theta the solve was asked for), which theta_max reads; it never moves the
search's bracket.

Conditioning
------------
The lifted model mixes amps, metres, volts and controller states, with
entries from 1e-3 to 1e4, and the local controllers' near pole-zero
cancellations leave modes the reference barely moves.  Before solving:

1. *Diagonal balancing.*  ``Psi = D Psi_s`` with D from
   ``scipy.linalg.matrix_balance`` applied to ``sum_d |A(d)| + |B(d)||B(d)|'``
   (one D common to all d, so a common Lyapunov function maps to one).  D holds
   powers of two, so ``D^-1 A D`` is exact in floating point: the scaled
   problem is the original one, not an approximation of it.  Designs run on
   ``(D^-1 A D, D^-1 B)``; ``F = F_s D^-1``, ``X = D X_s D``.
2. *Normalised X* (``X_s <= I``) and a maximised margin, as above.
3. *Backed-off gain.*  The gain at theta_max sits on the boundary of the
   feasible set (ill-conditioned X, no robustness).  The gain returned is
   re-solved at ``theta_used = BACKOFF_FRACTION * theta_max``; both are
   recorded, with the rate the written gain certifies.

Speed
-----
The straightforward script (a new cvxpy Problem per step, Clarabel) spends
most of its time in cvxpy canonicalisation and in Clarabel's dense PSD-cone
KKT factorisation.  The default solver (``"IPM"``,
:mod:`maglevctl.remote.lmi_ipm`) is a Nesterov-Todd primal-dual method written
for this LMI family: its Schur complement is assembled from the structure of
the blocks (one GEMM per variable pair instead of one congruence per basis
matrix), and its primal iterates are feasible by construction, so it can be
run to a gap of 1e-10 (the margin near the optimum is ~1e-10) where CVXOPT
stops at ~1e-8 and its answers certify less than the optimum.  The search
(the one lattice search of every rate search,
:class:`maglevctl.domain.lattice.LatticeSearch`, here on the verdicts of
:class:`MarginSolves`: the whole LMI's, or the symmetric split's block by block)
doubles, then bisects, on the rate lattice: which rate is solved next depends
only on which earlier solves were verified, never on a solver's continuous
output, so two machines whose rounding differs solve the same rates unless a
verdict itself sits at the boundary (an earlier search aimed each solve at the
root of the interpolated relative margin ``t* / lambda_min(X)``: a value that
differs in its last digits between BLAS kernels, and with it the rates
probed, and it raised its lower bound to the rates rejected answers
certified).  theta_max is the lattice floor of the largest rate any answer
certifies (feasible or not); those rates never move the bracket.
``solver="CVXOPT"`` calls ``cvxopt.solvers.sdp`` with
dense ``G(lam) = G0 + lam G1``; ``"CLARABEL"`` / ``"SCS"`` go through one
cvxpy Problem with a Parameter for lam, compiled once (DPP).  The IPM adds
``tr X >= 1/2`` to the normalisation (so that t* < 0 strictly when
infeasible); the margin-optimal X of a feasible problem does not touch it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
from scipy.linalg import matrix_balance, solve_triangular

from maglevctl.domain.errors import DesignError, InfeasibleError
from maglevctl.domain.lattice import LatticeSearch, RateLattice, Verdict
from maglevctl.domain.linalg import spectral_radius
from maglevctl.domain.solvers import DEFAULT_MARGIN_SOLVER, resolve_solver, solver_names
from maglevctl.remote.solvers import margin_backend
from maglevctl.domain.parallel import fork_map

__all__ = [
    "SearchStep",
    "CommonGainResult",
    "DelayDecay",
    "OpenLoopDecay",
    "design_common_gain",
    "best_decay_per_delay",
    "solve_at",
    "open_loop_decay",
    "certified_decay",
    "SOLVERS",
]

#: A registered solver name (maglevctl.domain.solvers.REGISTRY) or "auto".
Solver = str
SOLVERS: tuple[str, ...] = solver_names("margin")

#: Default backend (measured choice, see maglevctl.domain.solvers.DEFAULT_MARGIN_SOLVER).
DEFAULT_SOLVER = DEFAULT_MARGIN_SOLVER

#: Fraction of theta_max at which the returned gain is re-solved: far enough
#: inside the feasible set that X is well conditioned and the gain has margin,
#: close enough that the certified decay stays within 10 % of the optimum.
BACKOFF_FRACTION = 0.9

#: Relative margin of the independent check: the P-norm of every closed loop
#: must be below exp(-theta T) * (1 - CHECK_REL_MARGIN).  Much larger than the
#: check's own rounding error (~eps * cond(R) <= 1e-16 * 1e5 for accepted X).
CHECK_REL_MARGIN = 1e-6

#: X is accepted only if lambda_min(X) > X_COND_FLOOR * lambda_max(X): beyond
#: that the Cholesky factor's condition number (~1e6) would make the
#: norm check's rounding error approach CHECK_REL_MARGIN.
X_COND_FLOOR = 1e-12


#: Default cap of the upward search, as a contraction per slow period:
#: theta <= ln(1 / THETA_CAP_CONTRACTION) / T.  Systems that allow deadbeat
#: (any theta) stop here; lam = exp(-2 theta T) = 1e-6 is still well scaled.
THETA_CAP_CONTRACTION = 1e-3


@dataclass(frozen=True)
class SearchStep:
    """One solve of the theta search.

    Attributes
    ----------
    theta : float
        Decay rate asked for [1/s].
    lam : float
        exp(-2 theta T).
    status : str
        Solver's own status string (not trusted).
    verified : bool
        Whether the answer passed :func:`certified_decay` at this theta.
    margin : float
        Solver's optimal margin t* of ``L_d >= t I`` (normalised; > 0 means
        the solver claims feasibility).  nan if the solver returned nothing.
    theta_certified : float
        Decay rate [1/s] the returned (F, X) certifies by the numpy check
        (-inf if X is not positive definite or nothing was returned).
    """

    theta: float
    lam: float
    status: str
    verified: bool
    margin: float
    theta_certified: float


@dataclass(frozen=True)
class CommonGainResult:
    """A gain common to every delay, with its Lyapunov certificate.

    Attributes
    ----------
    F : ndarray, shape (n, n_psi)
        Remote gain, ``r_k = -F Psi_k``.
    X : ndarray, shape (n_psi, n_psi)
        Certificate: ``Psi' X^-1 Psi`` is a common Lyapunov function.
    theta_max : float
        Largest verified decay rate found by the search [1/s].
    theta_used : float
        Decay rate asked for by the solve that produced F [1/s].
    theta_certified : float
        Decay rate (F, X) certifies by the independent check [1/s]
        (>= theta_used).
    backoff : float
        theta_used / theta_max.
    lam : float
        exp(-2 theta_used T).
    spectral_radii : dict[int, float]
        rho(A(d) - B(d) F) per delay (numpy eigenvalues).
    solver : str
    n_solves : int
    solve_time_s : float
        Wall time of the whole design [s].
    steps : tuple of SearchStep
        Every solve, in order (the final re-solve last).
    scaling : ndarray, shape (n_psi,)
        Diagonal state scaling D used for the solves (powers of two).
    split_fallback : str or None
        Set when a symmetric split was asked but the whole LMI was solved
        instead: why the split's answer could not be trusted
        (:class:`maglevctl.remote.symmetry.BlockSolves`).
    best : (F, X) or None
        The answer whose independent check certified theta_max (the search's best; F and X are
        the gain re-solved at theta_used): a certificate a caller may check for its own floor.
    """

    F: np.ndarray
    X: np.ndarray
    theta_max: float
    theta_used: float
    theta_certified: float
    backoff: float
    lam: float
    spectral_radii: dict[int, float]
    solver: str
    n_solves: int
    solve_time_s: float
    steps: tuple[SearchStep, ...]
    scaling: np.ndarray
    split_fallback: str | None = None
    best: tuple[np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True)
class DelayDecay:
    """Best decay rate a gain designed for one delay alone certifies.

    Attributes
    ----------
    d : int
    theta_max : float
        [1/s], verified by the same check as the common design.
    F : ndarray
        The gain at theta_max for that delay alone.
    spectral_radii : dict[int, float]
        rho(A(d') - B(d') F) for every delay d' of the set: shows whether the
        single-delay gain survives the other delays.
    """

    d: int
    theta_max: float
    F: np.ndarray
    spectral_radii: dict[int, float]


@dataclass(frozen=True)
class OpenLoopDecay:
    """Decay with F = 0 (local loops alone, reference held).

    Attributes
    ----------
    per_delay : dict[int, float]
        -ln rho(A(d)) / T [1/s].
    bound : float
        min over d: no common Lyapunov function with F = 0 does better.  For
        lifted pairs (A(d) block triangular with a common A0^N block and a
        zero block) it is also achieved in the limit, so it is the open-loop
        common rate.
    """

    per_delay: dict[int, float]
    bound: float


# --------------------------------------------------------------------------
# Independent check
# --------------------------------------------------------------------------


def certified_decay(
    A_stars: Mapping[int, np.ndarray],
    B_stars: Mapping[int, np.ndarray],
    F: np.ndarray,
    X: np.ndarray,
    T: float,
) -> float:
    """Decay rate certified by ``V = Psi' X^-1 Psi`` for ``r = -F Psi``, by numpy alone.

    Returns ``-ln(max_d ||R^-T (A(d) - B(d) F) R'||_2) / T`` with ``X = R'R``,
    i.e. the largest theta with ``Acl' P Acl <= exp(-2 theta T) P`` for every
    d, ``P = X^-1``.  Returns -inf if X is not symmetric positive definite
    with ``lambda_min > X_COND_FLOOR * lambda_max``.  The caller applies
    ``CHECK_REL_MARGIN`` when comparing against a target.
    """
    X = np.asarray(X, dtype=float)
    if not np.all(np.isfinite(X)) or not np.all(np.isfinite(F)):
        return float("-inf")
    Xs = 0.5 * (X + X.T)
    ev = np.linalg.eigvalsh(Xs)
    if ev[0] <= X_COND_FLOOR * ev[-1] or ev[-1] <= 0:
        return float("-inf")
    try:
        R = np.linalg.cholesky(Xs).T  # X = R' R, R upper triangular
    except np.linalg.LinAlgError:
        return float("-inf")
    worst = 0.0
    for d in A_stars:
        Acl = A_stars[d] - B_stars[d] @ F
        # R^-T Acl R' : solve R' Z = Acl R'
        Z = solve_triangular(R, Acl @ R.T, trans="T", lower=False)
        worst = max(worst, float(np.linalg.norm(Z, 2)))
    if worst == 0.0:
        return float("inf")
    return float(-np.log(worst) / T)


# --------------------------------------------------------------------------
# The margin problem, built once
# --------------------------------------------------------------------------


def balance_scale(A_list: list[np.ndarray], B_list: list[np.ndarray]) -> np.ndarray:
    S = sum(np.abs(A) for A in A_list) + sum(np.abs(B) @ np.abs(B).T for B in B_list)
    _, (scale, _perm) = matrix_balance(S, permute=False, separate=True)
    return np.asarray(scale, dtype=float)


# --------------------------------------------------------------------------
# Search
# --------------------------------------------------------------------------


def _validate(
    A_stars: Mapping[int, np.ndarray], B_stars: Mapping[int, np.ndarray], T: float
) -> tuple[list[int], list[np.ndarray], list[np.ndarray]]:
    if not A_stars:
        raise DesignError("no lifted models given: the delay set is empty")
    if set(A_stars) != set(B_stars):
        raise DesignError(f"A_stars and B_stars have different delays: {sorted(A_stars)} vs "
                          f"{sorted(B_stars)}")
    if not T > 0:
        raise DesignError(f"slow period T must be > 0, got {T}")
    ds = sorted(A_stars)
    A_list = [np.asarray(A_stars[d], dtype=float) for d in ds]
    B_list = [np.asarray(B_stars[d], dtype=float) for d in ds]
    n, m = A_list[0].shape[0], B_list[0].shape[1]
    for d, A, B in zip(ds, A_list, B_list):
        if A.shape != (n, n) or B.shape != (n, m):
            raise DesignError(f"lifted model for d={d}: A must be ({n}, {n}) and B ({n}, {m}), "
                              f"got {A.shape} and {B.shape}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise DesignError(f"lifted model for d={d} has non-finite entries")
    return ds, A_list, B_list


def _pick_solver(solver: str) -> str:
    return resolve_solver(solver, "margin").name


class _Search:
    """The whole LMI's solve at a rate (:class:`MarginSolves`): runs solves and checks them."""

    def __init__(self, A_list, B_list, T, solver, on_step):
        self.T = T
        self.D = balance_scale(A_list, B_list)
        Dinv = 1.0 / self.D
        # Exact in floating point: D holds powers of two.
        self.As = [Dinv[:, None] * A * self.D[None, :] for A in A_list]
        self.Bs = [Dinv[:, None] * B for B in B_list]
        self.A_list, self.B_list = A_list, B_list
        self.prob = margin_backend(solver, self.As, self.Bs)
        self.on_step = on_step
        self.steps: list[SearchStep] = []
        self.scaling = self.D

    def run(self, theta: float) -> SearchStep:
        lam = float(np.exp(-2.0 * theta * self.T))
        sol = self.prob.solve(lam)
        status, t, Xs, Ms = sol.status.value, sol.t, sol.X, sol.M
        theta_cert = float("-inf")
        F = X = None
        if Xs is not None and Ms is not None:
            try:
                Fs = np.linalg.solve(0.5 * (Xs + Xs.T), Ms.T).T
            except np.linalg.LinAlgError:
                Fs = None
            if Fs is not None:
                F = Fs * (1.0 / self.D)[None, :]
                X = self.D[:, None] * Xs * self.D[None, :]
                # Checked in the balanced coordinates, an exact similarity of the
                # original ones (powers of two), where X is well conditioned.
                theta_cert = certified_decay(dict(enumerate(self.As)), dict(enumerate(self.Bs)),
                                             Fs, 0.5 * (Xs + Xs.T), self.T)
        target = np.exp(-theta * self.T) * (1.0 - CHECK_REL_MARGIN)
        verified = bool(np.isfinite(theta_cert) and np.exp(-theta_cert * self.T) < target)
        step = SearchStep(theta=float(theta), lam=lam, status=status, verified=verified,
                          margin=float(t), theta_certified=theta_cert)
        self.steps.append(step)
        self.last = (F, X)
        if self.on_step is not None:
            self.on_step(step)
        return step

    def verdict(self, theta: float) -> Verdict:
        step = self.run(theta)
        F, X = self.last
        # Any answer certifies the rate the numpy check gives it, whatever theta
        # was asked: an "infeasible" solve near the boundary often still
        # certifies a rate above the current lower bound.  Margin applied.
        safe = step.theta_certified + np.log(1.0 - CHECK_REL_MARGIN) / self.T
        if F is None or X is None or not (np.isfinite(safe) and safe >= 0):
            return Verdict(step.verified)
        return Verdict(step.verified, float(safe), (F, X))

    def recheck(self, F: np.ndarray, X: np.ndarray, theta: float) -> tuple[float, str | None]:
        # The balanced coordinates of run(): F * D and X / (D D) are exact (powers of two), so this is
        # the check run() made of the same pair.
        Xs = X / self.D[:, None] / self.D[None, :]
        return certified_decay(dict(enumerate(self.As)), dict(enumerate(self.Bs)), F * self.D[None, :],
                               0.5 * (Xs + Xs.T), self.T), None

    def doubt(self, tol: float) -> str | None:
        return None


class MarginSolves(Protocol):
    """The "solve at theta" of the searches: the margin LMI solved at a rate, its answer checked by numpy.

    :func:`design_common_gain` and :func:`best_decay_per_delay` run the one lattice search
    (:class:`maglevctl.domain.lattice.LatticeSearch`) on :meth:`verdict`; the whole LMI is one
    implementation, the symmetric split (:class:`maglevctl.remote.symmetry.BlockSolves`) another.
    """

    #: Every solve, in order.
    steps: list[SearchStep]
    #: Diagonal state scaling of the solves (ones where there is none).
    scaling: np.ndarray

    def verdict(self, theta: float) -> Verdict:
        """Solve at ``theta``: passed if the answer is verified there; certified its safe rate, answer (F, X)."""
        ...

    def recheck(self, F: np.ndarray, X: np.ndarray, theta: float) -> tuple[float, str | None]:
        """The rate [1/s] the pair to be written at ``theta`` certifies by the independent check, and
        why it cannot be written (None: it can)."""
        ...

    def doubt(self, tol: float) -> str | None:
        """After a search: why its answer may be below what the whole LMI certifies, or None."""
        ...


class Split(Protocol):
    """A structured way to solve the same LMI (the symmetric split): it supplies the solve at theta."""

    def solves(self, A_stars: Mapping[int, np.ndarray], B_stars: Mapping[int, np.ndarray], T: float,
               solver: str, on_step: Callable[[SearchStep], None] | None) -> MarginSolves:
        ...


def margin_solves(A_stars: Mapping[int, np.ndarray], B_stars: Mapping[int, np.ndarray], T: float,
                  solver: str = "auto", on_step: Callable[[SearchStep], None] | None = None,
                  split: Split | None = None) -> MarginSolves:
    """The solve at theta of the pairs: the whole LMI's, or ``split``'s."""
    ds, A_list, B_list = _validate(A_stars, B_stars, T)
    s = _pick_solver(solver)
    if split is not None:
        return split.solves(dict(zip(ds, A_list)), dict(zip(ds, B_list)), T, s, on_step)
    return _Search(A_list, B_list, T, s, on_step)


def _search_theta(S: MarginSolves, T: float, lo0: float, hi0: float | None, tol: float,
                  cap: float, start: float | None = None) -> tuple[LatticeSearch, float | None]:
    """The lattice search on ``S``'s verdicts (:class:`LatticeSearch`), lattice step tol.

    The upward expansion first jumps by ln(2)/T (halving per period) or lo,
    whichever is larger, then doubles; then bisection on the lattice.  ``start``
    (e.g. the open-loop rate) is tried first; if it fails, ``lo0`` is solved
    and the search climbs from there.  What an answer certifies beyond the rate
    asked (feasible or not) is the search's ``best``, which the caller reads
    for theta_max; it never moves the bracket.  Returns the search and the
    bracket's lower end (None if neither the start nor lo0 is verified).
    """
    search = LatticeSearch(S.verdict, RateLattice(tol))
    lo = search.bracket(start=start, floor=lo0, hi=hi0, cap=cap, first_step=float(np.log(2.0)) / T,
                        start_bounds=False).lo
    return search, lo


def design_rate(theta_max: float, backoff: float, theta_design: float | None) -> float:
    """The rate the written gain is re-solved at: ``theta_design``, else ``backoff * theta_max``.

    Raises
    ------
    InfeasibleError
        If ``theta_design`` exceeds the certified ``theta_max``.
    """
    if theta_design is None:
        return backoff * theta_max
    if theta_design > theta_max:
        raise InfeasibleError(
            f"remote_design.theta_design {theta_design:g} 1/s exceeds the largest certified common decay "
            f"rate {theta_max:.4g} 1/s; choose a rate at or below it")
    return float(theta_design)


def design_common_gain(
    A_stars: Mapping[int, np.ndarray],
    B_stars: Mapping[int, np.ndarray],
    T: float,
    *,
    theta_bounds: tuple[float, float] | None = None,
    tol: float = 0.1,
    solver: Solver | str = "auto",
    on_step: Callable[[SearchStep], None] | None = None,
    theta_cap: float | None = None,
    backoff: float = BACKOFF_FRACTION,
    theta_design: float | None = None,
    resolve: bool = True,
    split: Split | None = None,
) -> CommonGainResult:
    """Largest common decay rate theta and a gain F common to every delay.

    Parameters
    ----------
    A_stars, B_stars : mapping d -> ndarray
        Lifted pairs (docs/method.md §4.1, optionally with the remote integrator),
        shapes (n_psi, n_psi) and (n_psi, n).
    T : float
        Slow period [s].
    theta_bounds : (lo, hi), optional
        Search bracket [1/s].  ``lo`` must be feasible (it is solved first);
        ``hi`` is taken as infeasible without a solve (None: expand upward).  Default: start at
        theta = 0 (plain stabilisation) and expand upward until a solve fails.
    tol : float
        Width of the final bracket on theta [1/s].
    solver : {"auto", "CVXOPT", "CLARABEL", "SCS"}
    on_step : callable, optional
        Called with each :class:`SearchStep` as it completes (progress).
    theta_cap : float, optional
        Stop the upward search here [1/s] (systems that allow deadbeat have
        no finite optimum).  Default ``ln(1/THETA_CAP_CONTRACTION) / T``.
    backoff : float
        The written gain is re-solved at ``backoff * theta_max`` (0 < backoff <= 1).
    theta_design : float, optional
        Re-solve the written gain at this rate instead [1/s]; it must not exceed
        the theta_max the search verifies.  The margin-optimal gain grows fast
        with theta (on the paper's rig ||F|| is ~5e2 at 25 1/s and ~7e3 at
        42 1/s), so a rate just above the open loop's is often the better
        engineering choice: see docs/method.md §7 and docs/simulate.md.
    resolve : bool
        Re-solve at the backed-off rate (default).  ``False`` returns the best
        verified gain of the search itself (theta_used = its certified rate):
        one solve fewer, for reports that only need theta_max.
    split : Split, optional
        Solve each rate this way instead of as one LMI (the symmetric split,
        :class:`maglevctl.remote.symmetry.SymmetryBlocks`): the same search on its
        verdicts.  If the split doubts its answer (:meth:`MarginSolves.doubt`) or the
        written pair fails its check on the whole lifted model, the whole LMI is
        solved instead and ``split_fallback`` says why.

    Returns
    -------
    CommonGainResult

    Raises
    ------
    InfeasibleError
        If no gain passes the check at the lower bound (theta = 0: no common
        quadratic Lyapunov function stabilises every delay).
    DesignError
        On inconsistent input.
    """
    t_start = time.perf_counter()
    ds, A_list, B_list = _validate(A_stars, B_stars, T)
    if not tol > 0:
        raise DesignError(f"tol must be > 0 [1/s], got {tol}")
    if not 0 < backoff <= 1:
        raise DesignError(f"backoff must be in (0, 1], got {backoff}")
    if theta_design is not None and not theta_design > 0:
        raise DesignError(f"theta_design must be > 0 [1/s], got {theta_design}")
    lo0, hi0 = (0.0, None) if theta_bounds is None else (
        float(theta_bounds[0]), None if theta_bounds[1] is None else float(theta_bounds[1]))
    if hi0 is not None and not hi0 > lo0:
        raise DesignError(f"theta_bounds must satisfy lo < hi, got {theta_bounds}")
    s = _pick_solver(solver)
    cap = float(np.log(1.0 / THETA_CAP_CONTRACTION) / T) if theta_cap is None else theta_cap
    S = margin_solves(A_stars, B_stars, T, s, on_step, split)

    def whole(reason: str) -> CommonGainResult:
        # The split is exact in exact arithmetic (the whole problem's optimum is a symmetric pair), so it
        # can only lose to the whole LMI numerically; where it may have, the whole LMI decides.
        full = design_common_gain(A_stars, B_stars, T, theta_bounds=theta_bounds, tol=tol, solver=solver,
                                  on_step=on_step, theta_cap=theta_cap, backoff=backoff,
                                  theta_design=theta_design, resolve=resolve)
        return replace(full, split_fallback=reason)

    # Start at the open-loop rate (F = 0 is a common gain there for lifted
    # pairs), which on the rig saves the climb from theta = 0.
    start = None
    if theta_bounds is None:
        ol = open_loop_decay(dict(zip(ds, A_list)), T).bound
        start = float(min(ol, cap)) if np.isfinite(ol) and ol > lo0 + tol else None
    search, lo = _search_theta(S, T, lo0, hi0, tol, cap, start)
    if search.best is None or lo is None:
        st = S.steps[0]
        where = "plain stabilisation (theta = 0)" if lo0 == 0 else f"theta = {lo0:g} 1/s"
        raise InfeasibleError(
            f"no common gain found for delays {ds} at {where}: {s} returned status "
            f"'{st.status}' with margin {st.margin:.3g} and the independent Lyapunov check "
            f"{'failed' if not st.verified else 'passed'}. Try fewer delays (e.g. apply every "
            "update at the largest delay), a smaller N, faster local controllers, or "
            "another solver; a lower theta_bounds lo if you gave one"
        )
    if split is not None and (reason := S.doubt(tol)) is not None:
        return whole(reason)
    # Largest verified rate: the best certificate seen (>= the bracket's lo), on the lattice.
    theta_max = RateLattice(tol).floor(search.best[0])
    # The written gain is solved inside the search interval even when a solve certified more.
    theta_used = design_rate(theta_max, backoff, theta_design)
    if hi0 is not None and theta_design is None:
        theta_used = min(theta_used, backoff * hi0)
    final = search.probe(theta_used) if resolve else None
    if final is None:
        theta_cert, (F, X) = search.best
        theta_used = theta_cert
    elif final.passed and final.answer is not None:
        F, X = final.answer
        theta_cert, _ = S.recheck(F, X, theta_used)
    elif theta_design is not None:  # never swap in the (larger) best gain silently
        st = S.steps[-1]
        raise DesignError(
            f"the gain re-solved at remote_design.theta_design {theta_design:g} 1/s failed the independent "
            f"Lyapunov check ({s} status '{st.status}'); choose another rate or solver")
    else:  # keep the best verified gain rather than an unverified one
        theta_cert, (F, X) = search.best
        theta_used = min(theta_used, theta_cert)
    if split is not None:  # the split's answer holds on the whole lifted model, or the whole LMI decides
        theta_cert, refused = S.recheck(F, X, theta_used)
        if refused is not None:
            return whole(refused)
    radii = {d: spectral_radius(A - B @ F) for d, A, B in zip(ds, A_list, B_list)}
    return CommonGainResult(
        F=F, X=X, theta_max=float(theta_max), theta_used=float(theta_used),
        theta_certified=float(theta_cert),
        backoff=float(theta_used / theta_max) if theta_max > 0 else 1.0,
        lam=float(np.exp(-2 * theta_used * T)), spectral_radii=radii, solver=s,
        n_solves=len(S.steps), solve_time_s=time.perf_counter() - t_start,
        steps=tuple(S.steps), scaling=np.array(S.scaling, dtype=float), best=search.best[1],
    )


def solve_at(
    A_stars: Mapping[int, np.ndarray],
    B_stars: Mapping[int, np.ndarray],
    T: float,
    theta: float,
    solver: Solver | str = "auto",
) -> tuple[np.ndarray, np.ndarray, float, SearchStep] | None:
    """One margin solve at ``theta``: (F, X, certified theta, step) if the numpy check passes, else None."""
    ds, A_list, B_list = _validate(A_stars, B_stars, T)
    S = _Search(A_list, B_list, T, _pick_solver(solver), None)
    step = S.run(float(theta))
    if not step.verified or S.last[0] is None:
        return None
    F, X = S.last
    return F, X, step.theta_certified, step


#: The per-delay searches' lattice step is their tolerance over this (a power of two, so that the
#: bisection's mids of lattice rates stay on it).
PER_DELAY_LATTICE_DIVISIONS = 8


def _delay_alone(args: tuple) -> tuple[float, np.ndarray | None]:
    """One delay's search (module level, so a process pool can run it): (theta_max, F) or (-inf, None)."""
    A, B, T, tol, solver, theta_cap, theta_floor, split = args
    cap = float(np.log(1.0 / THETA_CAP_CONTRACTION) / T) if theta_cap is None else theta_cap
    if theta_floor is not None and 0 < theta_floor < cap:
        # The floor is known to be reached (by the common gain), so it needs no
        # solve: probe the cap, then bisect [floor, cap] to a bracket of tol, on
        # a rate lattice (docs/method.md §4.2) finer than tol, so that the
        # certified rate floored to it loses little.
        L = RateLattice(tol / PER_DELAY_LATTICE_DIVISIONS)
        S = margin_solves({0: A}, {0: B}, T, solver, None, split)
        search = LatticeSearch(S.verdict, L)
        found = search.bracket(start=cap, floor=theta_floor, floor_known=True, cap=cap, width=tol)
        if found.at_lo is None or search.best is None:
            return float("-inf"), None  # the caller reports the floor with the common gain
        # What the answers certify (>= the bracket's lo), on the lattice and at most the cap.
        cert, (F, _X) = search.best
        return max(found.lo, min(L.floor(cert), L.floor(cap))), F
    try:  # no floor: the full search from the open-loop rate
        res = design_common_gain({0: A}, {0: B}, T, tol=tol, solver=solver, theta_cap=theta_cap, resolve=False,
                                 split=split)
    except InfeasibleError:
        return float("-inf"), None
    return float(res.theta_max), res.F


def best_decay_per_delay(
    A_stars: Mapping[int, np.ndarray],
    B_stars: Mapping[int, np.ndarray],
    T: float,
    *,
    tol: float = 0.1,
    solver: Solver | str = "auto",
    theta_cap: float | None = None,
    theta_floor: float | None = None,
    floor_gain: np.ndarray | None = None,
    workers: int = 1,
    split: Split | None = None,
) -> dict[int, DelayDecay]:
    """The same search with one delay at a time (what each delay alone allows).

    ``theta_floor``: a rate every delay is known to reach (the common gain's
    certified theta_max certifies each delay alone), where each search starts
    instead of climbing from the open-loop rate: it probes the cap, then
    bisects down to the floor to a bracket of ``tol``, and reports the lattice
    floor of the largest rate an answer certified.  Each search returns its best
    verified gain without the backed-off re-solve.  ``floor_gain`` is the gain
    that certifies the floor (the common gain): a delay whose own search ends
    below the floor (a coarse tolerance) reports the floor and that gain.
    ``workers`` > 1 runs the delays' searches in that many processes (each
    search is deterministic, so the result does not depend on it).  ``split``
    solves each rate as :func:`design_common_gain`'s does (the symmetric split).

    Returns
    -------
    dict d -> DelayDecay
        Includes the spectral radius of each single-delay gain at every other
        delay of the set.  A delay that cannot be stabilised gets
        theta_max = -inf and F of zeros.
    """
    ds, A_list, B_list = _validate(A_stars, B_stars, T)
    jobs = [(A_stars[d], B_stars[d], T, tol, solver, theta_cap, theta_floor, split) for d in ds]

    found = fork_map(_delay_alone, jobs, workers)
    out: dict[int, DelayDecay] = {}
    for d, (theta, F) in zip(ds, found):
        if F is None:
            F = np.zeros((B_list[0].shape[1], A_list[0].shape[0]))
        if floor_gain is not None and theta_floor is not None and theta < theta_floor:
            theta, F = float(theta_floor), np.asarray(floor_gain)
        radii = {dd: spectral_radius(A - B @ F) for dd, A, B in zip(ds, A_list, B_list)}
        out[d] = DelayDecay(d=d, theta_max=float(theta), F=F, spectral_radii=radii)
    return out


def open_loop_decay(A_stars: Mapping[int, np.ndarray], T: float) -> OpenLoopDecay:
    """Decay rate with F = 0, from the spectral radius of each A(d).

    Parameters
    ----------
    A_stars : mapping d -> ndarray
    T : float
        Slow period [s].
    """
    if not T > 0:
        raise DesignError(f"slow period T must be > 0, got {T}")
    per = {}
    for d in sorted(A_stars):
        rho = spectral_radius(np.asarray(A_stars[d], dtype=float))
        per[d] = float("inf") if rho == 0 else float(-np.log(rho) / T)
    if not per:
        raise DesignError("no lifted models given: the delay set is empty")
    return OpenLoopDecay(per_delay=per, bound=min(per.values()))
