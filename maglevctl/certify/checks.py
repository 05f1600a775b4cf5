"""Independent numerical checks of a remote design, for ``maglevctl verify``.

Nothing here trusts the design stage: every check recomputes its numbers from
the closed-loop matrices ``Acl(d) = A*(d) - B*(d) F`` (docs/method.md §4.1-4.2), and the
Lyapunov matrix ``P`` (typically ``X^-1``) is only a *candidate* whose
properties are checked.  Each check returns a frozen dataclass carrying its
numbers, a ``method`` string saying how they were obtained, the
``tolerances`` used, and ``passed``.

Conventions
-----------
* ``Acls`` maps a delay ``d`` (in fast periods ``T0``) to the square
  closed-loop matrix at that delay.
* ``lam`` is the claimed per-period Lyapunov decrease factor,
  ``lam = exp(-2 theta T)``: ``V(Acl x) < lam V(x)`` with ``V(x) = x' P x``.
* Badly scaled states (amps, metres, volts) are handled by *power-of-two*
  diagonal congruences, which are exact in floating point, so scaling never
  adds rounding error of its own.

Which checks are proofs: :func:`lyapunov_check_exact` is (exact rational
arithmetic on the stored doubles).  The others are floating-point estimates
with explicit margins; their ``method`` says so.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from maglevctl.certify import exact
from maglevctl.domain.errors import ArgumentError, MaglevError
from maglevctl.domain.solvers import DEFAULT_GENERAL_SOLVERS

__all__ = [
    "FLOAT_LYAPUNOV_MARGIN",
    "LMI_SOLVERS",
    "SpectralRadiusCheck",
    "LyapunovCheck",
    "ExactLyapunovCheck",
    "MSSResult",
    "JSRBounds",
    "ObserverCheck",
    "OutOfGridCheck",
    "spectral_radii",
    "spectral_radius_check",
    "lyapunov_check_float",
    "lyapunov_check_exact",
    "find_common_lyapunov",
    "mean_square_stability",
    "jsr_bounds",
    "observer_closed_loops",
    "observer_in_loop",
    "out_of_grid_radii",
]

#: Relative margin of the floating-point Lyapunov check: the smallest
#: eigenvalue of ``P`` and of ``lam P - Acl' P Acl`` (after exact power-of-two
#: Jacobi scaling) must exceed this times ``||P||_2``.  Reason: the computed
#: eigenvalues of a symmetric matrix carry an absolute error of order
#: ``n eps ||M||`` and forming ``Acl' P Acl`` adds ``n eps ||Acl||^2 ||P||``;
#: with ``n <= ~100`` and scaled ``||Acl|| <= ~10`` that is below ``1e-11``, so
#: ``1e-9`` leaves two decades of headroom while still accepting designs whose
#: LMI was solved to the usual interior-point accuracy (~1e-8).
FLOAT_LYAPUNOV_MARGIN = 1e-9

#: Safety factor applied to the a-priori rounding bound ``n eps (lam + ||Acl||^2) ||P||``
#: of the float check; the bound is a first-order estimate, the factor covers
#: the constants dropped from it.
ROUNDING_BOUND_FACTOR = 10.0

#: A probability vector must sum to one within this: probabilities read from
#: a spec with a few decimal digits (8.21 %, 72.3 %, 19.49 %) sum to one only
#: to ~1e-12 in binary.
PROBABILITY_SUM_TOLERANCE = 1e-9

#: Largest state dimension for which mean-square stability uses the dense
#: ``n^2 x n^2`` Kronecker matrix.  Dense ``eigvals`` costs ``O(n^6)``: 3 s at
#: n = 21 and 7.5 s at n = 24 on the shared 2-core machine, against 0.03 s for
#: ARPACK at n = 66, so only tiny systems (100 x 100 Kronecker) go dense.
MSS_DENSE_MAX_DIM = 10

#: Krylov subspace size for ARPACK in the mean-square check, and the larger
#: one of the single retry when ARPACK does not converge.
MSS_ARPACK_NCV = (20, 60)

#: Relative tolerance requested from ARPACK for the dominant eigenvalue in the
#: mean-square check; the verdict compares ``rho`` with 1, so 1e-10 is far
#: below any margin that matters.
MSS_ARPACK_TOL = 1e-10

#: Interior-point solvers accepted by :func:`find_common_lyapunov`.
LMI_SOLVERS = DEFAULT_GENERAL_SOLVERS

#: Upper limit on the number of products whose spectral radius
#: :func:`jsr_bounds` evaluates; protects ``verify`` from a ``max_length`` that
#: would take hours on a large rig.
JSR_MAX_WORDS = 20000

#: Largest block weight tried when composing a common Lyapunov function for
#: the block-triangular observer loop.
OBSERVER_MAX_BLOCK_WEIGHT = 1e12


# --------------------------------------------------------------------------
# result types


@dataclass(frozen=True)
class SpectralRadiusCheck:
    """Per-delay spectral radii of the closed loop against a bound.

    Attributes
    ----------
    radii : dict[int, float]
        ``rho(Acl(d))`` per delay.
    bound : float
        ``sqrt(lam)`` (``= exp(-theta T)``) when a claim was given, else 1.
    passed : bool
        Every radius is strictly below ``bound``.
    method, tolerances
        How the radii were computed; no tolerance is applied.
    """

    radii: dict[int, float]
    bound: float
    passed: bool
    method: str
    tolerances: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class LyapunovCheck:
    """Floating-point check of a common Lyapunov function.

    Attributes
    ----------
    lam : float
        Decrease factor checked.
    p_min_eig_rel : float
        ``lambda_min(P~) / ||P~||_2``, ``P~`` the Jacobi-scaled ``P``.
    decrease_min_eig_rel : dict[int, float]
        ``lambda_min(lam P~ - Acl~' P~ Acl~) / ||P~||_2`` per delay.
    rounding_bound_rel : dict[int, float]
        A-priori rounding-error bound of that eigenvalue, relative to ``||P~||``.
    contraction : dict[int, float]
        ``||Acl(d)||_P = sqrt(lambda_max(P^-1 Acl' P Acl))`` per delay; below
        ``sqrt(lam)`` when the decrease holds.
    passed : bool
        ``p_min_eig_rel`` and every ``decrease_min_eig_rel`` exceed
        ``max(margin, rounding bound)``.
    method, tolerances
    """

    lam: float
    p_min_eig_rel: float
    decrease_min_eig_rel: dict[int, float]
    rounding_bound_rel: dict[int, float]
    contraction: dict[int, float]
    passed: bool
    method: str
    tolerances: dict[str, float]


@dataclass(frozen=True)
class ExactLyapunovCheck:
    """Exact rational check of a common Lyapunov function (a proof).

    Attributes
    ----------
    lam_exact : str
        The exact rational ``lam`` as ``"p/q"``.
    lam : float
        Its nearest double, for reading.
    p_significant_bits : int or None
        Bits ``P`` was rounded to after exact symmetrisation (None: not rounded).
    p_sha256 : str
        Hash of the exact ``P`` checked (:func:`maglevctl.certify.exact.exact_matrix_sha256`).
    p_positive_definite : bool
    p_first_nonpositive_index : int or None
    decrease_positive_definite : dict[int, bool]
    decrease_first_nonpositive_index : dict[int, int | None]
        Zero-based index of the first non-positive ``LDL'`` pivot, per delay.
    decrease_first_nonpositive_sign : dict[int, int | None]
        Its sign (0 or -1).
    max_integer_bits : int
        Largest integer met in any elimination (cost indicator).
    passed : bool
    method, tolerances
        ``tolerances`` is empty: nothing is rounded.
    """

    lam_exact: str
    lam: float
    p_significant_bits: int | None
    p_sha256: str
    p_positive_definite: bool
    p_first_nonpositive_index: int | None
    decrease_positive_definite: dict[int, bool]
    decrease_first_nonpositive_index: dict[int, int | None]
    decrease_first_nonpositive_sign: dict[int, int | None]
    max_integer_bits: int
    passed: bool
    method: str
    tolerances: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class MSSResult:
    """Mean-square stability under i.i.d. delays.

    Attributes
    ----------
    probabilities : dict[int, float]
        ``p_d`` used, as given (they sum to 1 within
        :data:`PROBABILITY_SUM_TOLERANCE`; ``rho`` is linear in their scale, so
        they are not renormalised).
    spectral_radius : float
        ``rho(sum_d p_d Acl(d) (x) Acl(d))``.
    passed : bool
        ``spectral_radius < 1``.
    method, tolerances
    """

    probabilities: dict[int, float]
    spectral_radius: float
    passed: bool
    method: str
    tolerances: dict[str, float]


@dataclass(frozen=True)
class JSRBounds:
    """Bounds on the joint spectral radius of ``{Acl(d)}``.

    Attributes
    ----------
    lower : float
        ``max rho(W)^(1/|W|)`` over the products ``W`` enumerated.
    lower_word : tuple[int, ...]
        Delays of the maximising product, applied left to right in time.
    max_length : int
        Longest product length enumerated.
    words_evaluated : int
        Products whose spectral radius was computed.
    upper_2norm : float
        ``max_d ||Acl(d)||_2``.
    upper_balanced : float
        ``max_d ||S^-1 Acl(d) S||_2`` for a common power-of-two diagonal
        balancing ``S``.
    upper_P : float or None
        ``max_d ||Acl(d)||_P`` for the given ``P`` (None if none given or
        ``P`` is not positive definite in floating point).
    upper : float
        Smallest of the upper bounds.
    passed : bool
        ``upper < 1``: stability under arbitrary switching.
    method, tolerances
    """

    lower: float
    lower_word: tuple[int, ...]
    max_length: int
    words_evaluated: int
    upper_2norm: float
    upper_balanced: float
    upper_P: float | None
    upper: float
    passed: bool
    method: str
    tolerances: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class ObserverCheck:
    """Closed loop of the lifted plant, the Kalman estimator and ``r = -F Psihat``.

    State ``(Psi_k, e_k)`` with ``e_k = Psi_k - Psihat_k``; see
    :func:`observer_closed_loops`.

    Attributes
    ----------
    radii : dict[int, float]
        Spectral radius of the combined loop with the delay held constant.
    controller_radii : dict[int, float]
        ``rho(A*(d) - B*(d) F)``.
    estimator_radii : dict[int, float]
        ``rho((I - L(d) C) A*(d))``.
    switching_certified : bool
        A common Lyapunov function of the combined family was found and
        passed :func:`lyapunov_check_float` with ``lam``.
    block_weight : float or None
        Weight ``kappa`` of the composed ``diag(P1, kappa P2)`` that passed.
    lam : float
        Decrease factor used for the switching attempt.
    passed : bool
        Every combined radius is below 1.
    method, tolerances
    """

    radii: dict[int, float]
    controller_radii: dict[int, float]
    estimator_radii: dict[int, float]
    switching_certified: bool
    block_weight: float | None
    lam: float
    passed: bool
    method: str
    tolerances: dict[str, float]


@dataclass(frozen=True)
class OutOfGridCheck:
    """Closed loop at delays outside the design grid.

    Attributes
    ----------
    radii : dict[int, float]
        ``rho(Acl(d))`` per out-of-grid delay.
    contraction : dict[int, float] or None
        ``||Acl(d)||_P`` per delay when a ``P`` was given: below 1 means the
        design's Lyapunov function still decreases there.
    passed : bool
        Every radius is below 1.
    method, tolerances
    """

    radii: dict[int, float]
    contraction: dict[int, float] | None
    passed: bool
    method: str
    tolerances: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------
# helpers


def _square_family(Acls: Mapping[int, np.ndarray]) -> dict[int, np.ndarray]:
    if len(Acls) == 0:
        raise ArgumentError("no closed-loop matrices given")
    out: dict[int, np.ndarray] = {}
    n: int | None = None
    for d in sorted(Acls):
        A = np.asarray(Acls[d], dtype=np.float64)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ArgumentError(f"Acl({d}) must be square, got shape {A.shape}")
        if n is None:
            n = A.shape[0]
        elif A.shape[0] != n:
            raise ArgumentError(f"Acl({d}) is {A.shape[0]}x{A.shape[0]}, expected {n}x{n}")
        if not np.all(np.isfinite(A)):
            raise ArgumentError(f"Acl({d}) has non-finite entries")
        out[int(d)] = A
    return out


def _check_P(P: np.ndarray, n: int) -> np.ndarray:
    P = np.asarray(P, dtype=np.float64)
    if P.shape != (n, n):
        raise ArgumentError(f"P must be {n}x{n}, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ArgumentError("P has non-finite entries")
    return P


def _pow2(x: np.ndarray) -> np.ndarray:
    """Nearest power of two of positive ``x`` (exact scaling factors)."""
    return np.ldexp(1.0, np.round(np.log2(x)).astype(int))


def _rho(A: np.ndarray) -> float:
    # LAPACK geev balances the matrix first, which is what badly scaled
    # state vectors need.
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def _p_norm(A: np.ndarray, P: np.ndarray) -> float:
    """``||A||_P = sqrt(lambda_max(A' P A, P))`` (generalised symmetric eigenproblem)."""
    w = sla.eigh(_sym(A.T @ P @ A), _sym(P), eigvals_only=True)
    return float(np.sqrt(max(w[-1], 0.0)))


def _balancing(family: Sequence[np.ndarray]) -> np.ndarray:
    """Power-of-two diagonal ``s`` with ``diag(s)^-1 A diag(s)`` balanced for the family."""
    total = np.sum([np.abs(A) for A in family], axis=0)
    _, (scale, _) = sla.matrix_balance(total, permute=False, separate=True)
    return np.asarray(scale, dtype=np.float64)


# --------------------------------------------------------------------------
# checks


def spectral_radii(Acls: Mapping[int, np.ndarray]) -> dict[int, float]:
    """Spectral radius of each closed-loop matrix.

    Parameters
    ----------
    Acls : Mapping[int, ndarray]
        Delay ``d`` -> square ``Acl(d)``.

    Returns
    -------
    dict[int, float]
        ``d -> max |eig(Acl(d))|`` (LAPACK ``geev`` with balancing).
    """
    return {d: _rho(A) for d, A in _square_family(Acls).items()}


def spectral_radius_check(Acls: Mapping[int, np.ndarray], lam: float | None = None) -> SpectralRadiusCheck:
    """Check ``rho(Acl(d)) < sqrt(lam)`` (or ``< 1`` without a claim) for every delay.

    docs/method.md §4.2: a common Lyapunov function with factor ``lam`` implies
    ``rho(Acl(d)) < exp(-theta T) = sqrt(lam)``, so a radius above it refutes
    the claim outright.

    Parameters
    ----------
    Acls : Mapping[int, ndarray]
    lam : float or None
        Claimed decrease factor in (0, 1].

    Returns
    -------
    SpectralRadiusCheck
    """
    radii = spectral_radii(Acls)
    bound = 1.0 if lam is None else float(np.sqrt(lam))
    return SpectralRadiusCheck(
        radii=radii,
        bound=bound,
        passed=all(r < bound for r in radii.values()),
        method="numpy.linalg.eigvals (LAPACK geev, balanced); strict comparison with bound",
    )


def lyapunov_check_float(
    Acls: Mapping[int, np.ndarray],
    P: np.ndarray,
    lam: float,
    margin: float = FLOAT_LYAPUNOV_MARGIN,
) -> LyapunovCheck:
    """Floating-point check that ``P > 0`` and ``lam P - Acl' P Acl > 0`` for every delay.

    The state is first scaled by ``D = diag(2^round(-log2(P_ii)/2))``: the
    congruence ``D P D`` and the similarity ``D^-1 Acl D`` are exact in
    binary floating point and do not change definiteness, and they bring the
    diagonal of ``P`` to about 1 so that eigenvalues relative to ``||P||`` mean
    something for amps-metres-volts states.

    Parameters
    ----------
    Acls : Mapping[int, ndarray]
    P : ndarray, shape (n, n)
        Candidate Lyapunov matrix (symmetrised here).
    lam : float
        Decrease factor.
    margin : float
        Relative margin; see :data:`FLOAT_LYAPUNOV_MARGIN`.

    Returns
    -------
    LyapunovCheck
    """
    fam = _square_family(Acls)
    n = next(iter(fam.values())).shape[0]
    P = _sym(_check_P(P, n))
    eps = float(np.finfo(np.float64).eps)
    diag = np.diag(P)
    if np.any(diag <= 0):
        # Not positive definite; no scaling is meaningful.
        D = np.ones(n)
    else:
        D = _pow2(1.0 / np.sqrt(diag))
    Ps = P * D[:, None] * D[None, :]
    norm_P = float(np.linalg.norm(Ps, 2))
    if norm_P == 0.0:
        raise ArgumentError("P is zero")
    p_min = float(np.linalg.eigvalsh(Ps)[0]) / norm_P
    p_bound = ROUNDING_BOUND_FACTOR * n * eps
    ok = p_min > max(margin, p_bound)
    dec: dict[int, float] = {}
    bounds: dict[int, float] = {}
    contraction: dict[int, float] = {}
    for d, A in fam.items():
        As = A / D[:, None] * D[None, :]
        M = _sym(lam * Ps - As.T @ Ps @ As)
        dec[d] = float(np.linalg.eigvalsh(M)[0]) / norm_P
        bounds[d] = ROUNDING_BOUND_FACTOR * n * eps * (lam + float(np.linalg.norm(As, 2)) ** 2)
        ok = ok and dec[d] > max(margin, bounds[d])
        contraction[d] = _p_norm(As, Ps) if p_min > 0 else float("nan")
    return LyapunovCheck(
        lam=float(lam),
        p_min_eig_rel=p_min,
        decrease_min_eig_rel=dec,
        rounding_bound_rel=bounds,
        contraction=contraction,
        passed=bool(ok),
        method=(
            "eigvalsh of P and of lam*P - Acl'*P*Acl after exact power-of-two Jacobi scaling of the "
            "state, relative to ||P||_2; pass iff each exceeds max(margin, rounding bound)"
        ),
        tolerances={"margin_rel": float(margin), "rounding_bound_factor": ROUNDING_BOUND_FACTOR},
    )


def lyapunov_check_exact(
    Acls: Mapping[int, np.ndarray | exact.fmpq_mat],
    P: np.ndarray,
    lam: float | Fraction,
    *,
    p_significant_bits: int | None = None,
) -> ExactLyapunovCheck:
    """Exact rational check that ``P > 0`` and ``lam P - Acl' P Acl > 0`` for every delay.

    A proof about the stored doubles: see :mod:`maglevctl.certify.exact`.  For a
    claimed decay rate pass ``lam = exact.decay_factor_lower_bound(theta, T)``
    (a rational lower bound of ``exp(-2 theta T)``: the conservative side).
    For the closed loop itself rather than its float rounding pass
    ``exact.closed_loop_exact(A*, B*, F)`` values in ``Acls``.

    Parameters
    ----------
    Acls : Mapping[int, ndarray or fmpq_mat]
    P : ndarray, shape (n, n)
        Symmetrised exactly; rounded to ``p_significant_bits`` if given.
    lam : float or Fraction
        Used as the exact rational it is.
    p_significant_bits : int or None

    Returns
    -------
    ExactLyapunovCheck
    """
    if len(Acls) == 0:
        raise ArgumentError("no closed-loop matrices given")
    Pq = exact.prepare_lyapunov_matrix(np.asarray(P, dtype=np.float64), p_significant_bits)
    p_res = exact.is_positive_definite_exact(Pq)
    lam_q = exact.to_fmpq(lam)
    pd: dict[int, bool] = {}
    idx: dict[int, int | None] = {}
    sign: dict[int, int | None] = {}
    max_bits = p_res.max_integer_bits
    for d in sorted(Acls):
        res = exact.lyapunov_decrease_exact(Acls[d], Pq, lam_q, p_result=p_res)
        pd[int(d)] = res.decrease_result.positive_definite
        idx[int(d)] = res.decrease_result.first_nonpositive_index
        sign[int(d)] = res.decrease_result.first_nonpositive_sign
        max_bits = max(max_bits, res.decrease_result.max_integer_bits)
    return ExactLyapunovCheck(
        lam_exact=f"{lam_q.p}/{lam_q.q}",
        lam=float(Fraction(int(lam_q.p), int(lam_q.q))),
        p_significant_bits=p_significant_bits,
        p_sha256=exact.exact_matrix_sha256(Pq),
        p_positive_definite=p_res.positive_definite,
        p_first_nonpositive_index=p_res.first_nonpositive_index,
        decrease_positive_definite=pd,
        decrease_first_nonpositive_index=idx,
        decrease_first_nonpositive_sign=sign,
        max_integer_bits=max_bits,
        passed=p_res.positive_definite and all(pd.values()),
        method=(
            "exact rational arithmetic (python-flint) on the exact values of the stored doubles; "
            "P symmetrised exactly"
            + (f" and rounded to {p_significant_bits} significant bits" if p_significant_bits else "")
            + "; definiteness by symmetric fraction-free (Bareiss) elimination: all leading "
            "principal minors > 0 (Sylvester)"
        ),
    )


def find_common_lyapunov(
    Acls: Mapping[int, np.ndarray],
    lam: float,
    solver: str = "CLARABEL",
    *,
    balance: bool = True,
) -> np.ndarray | None:
    """Search a common Lyapunov matrix ``P`` with ``Acl' P Acl - lam P < 0`` for every delay.

    An independent LMI (used when the design's ``P = X^-1`` fails): in the
    balanced coordinates ``x = S x~`` (``S`` a power-of-two diagonal from
    :func:`scipy.linalg.matrix_balance` of ``sum_d |Acl(d)|``), solve

        minimise t  subject to  I <= P~ <= t I,  lam P~ - A~' P~ A~ >= I  for every d.

    The LMIs are homogeneous in ``P``, so fixing the right-hand sides at ``I``
    loses nothing; minimising ``t`` (the condition number bound) keeps ``P``
    well conditioned for the checks that follow.  The solution is mapped back,
    ``P = S^-1 P~ S^-1``, and re-checked with :func:`lyapunov_check_float`;
    it is returned only if that passes.

    Because the decrease constraints carry the margin ``I`` against
    ``P~ >= I``, a first-order solver's small constraint violations (SCS,
    ~1e-5) still leave a strictly valid ``P``; the float re-check decides.

    Cost (3 delays, shared 2-core machine): CLARABEL 0.9 s at 21 states,
    1.9 s at 24, 14 s at 36 and more than 8 min at 66 (stopped); SCS 1.3 s at
    24, 5 s at 36, 200 s and 4.3 GB at 66 (mostly cvxpy's expansion of
    ``A' P A``).  For big rigs prefer ``solver="SCS"``.

    Parameters
    ----------
    Acls : Mapping[int, ndarray]
    lam : float
        Decrease factor (1 for plain stability under switching).
    solver : {"CLARABEL", "CVXOPT", "SCS"}
    balance : bool
        Balance the state first (recommended for physical units).

    Returns
    -------
    ndarray or None
        ``P`` in the original coordinates, or None if the LMI is infeasible
        or its solution does not pass the float check.

    Raises
    ------
    ValueError
        For an unknown solver.
    MaglevError
        If the solver itself fails (a crash is an error, infeasibility is not).
    """
    import cvxpy as cp

    if solver not in LMI_SOLVERS:
        raise ArgumentError(f"unknown LMI solver {solver!r}; expected one of {LMI_SOLVERS}")
    fam = _square_family(Acls)
    mats = list(fam.values())
    n = mats[0].shape[0]
    s = _balancing(mats) if balance else np.ones(n)
    scaled = [A / s[:, None] * s[None, :] for A in mats]
    Pv = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    eye = np.eye(n)
    cons = [Pv >> eye, t * eye - Pv >> 0]
    for A in scaled:
        M = lam * Pv - A.T @ Pv @ A
        cons.append((M + M.T) / 2 >> eye)
    prob = cp.Problem(cp.Minimize(t), cons)
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError as exc:
        raise MaglevError(f"LMI solver {solver} failed in the common-Lyapunov search: {exc}") from exc
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or Pv.value is None:
        return None
    Pt = _sym(np.asarray(Pv.value))
    P = Pt / s[:, None] / s[None, :]
    if not lyapunov_check_float(fam, P, lam).passed:
        return None
    return P


def mean_square_stability(Acls: Mapping[int, np.ndarray], probs: Mapping[int, float]) -> MSSResult:
    """Mean-square stability of ``x+ = Acl(d_k) x`` with ``d_k`` i.i.d., ``P(d_k = d) = p_d``.

    ``E[x x']`` evolves by the linear map ``L(X) = sum_d p_d Acl(d) X Acl(d)'``,
    whose matrix is ``sum_d p_d Acl(d) (x) Acl(d)``; the system is
    mean-square stable iff its spectral radius is below 1.  For
    ``n <= MSS_DENSE_MAX_DIM`` the Kronecker sum is formed and ``eigvals``
    used; above, ARPACK (``scipy.sparse.linalg.eigs``, largest magnitude) runs
    on the operator ``L`` applied to ``n x n`` matrices, ``O(|D| n^3)`` per
    application and ``O(n^2)`` memory.  ``L`` maps the PSD cone into itself,
    so its spectral radius is itself an eigenvalue (Krein-Rutman) and the
    largest-magnitude eigenvalue is the right one to ask for.

    Parameters
    ----------
    Acls : Mapping[int, ndarray]
    probs : Mapping[int, float]
        Probability of each delay; the keys must equal those of ``Acls``.

    Returns
    -------
    MSSResult
    """
    fam = _square_family(Acls)
    if set(probs) != set(fam):
        raise ArgumentError(f"probabilities given for delays {sorted(probs)}, matrices for {sorted(fam)}")
    p = {int(d): float(probs[d]) for d in sorted(probs)}
    if any(not np.isfinite(v) or v < 0 for v in p.values()):
        raise ArgumentError(f"probabilities must be finite and non-negative, got {p}")
    total = sum(p.values())
    if abs(total - 1.0) > PROBABILITY_SUM_TOLERANCE:
        raise ArgumentError(f"probabilities sum to {total!r}, not 1")
    n = next(iter(fam.values())).shape[0]
    if n <= MSS_DENSE_MAX_DIM:
        K = sum(p[d] * np.kron(A, A) for d, A in fam.items())
        rho = _rho(K)
        method = "dense eigvals of sum_d p_d kron(Acl(d), Acl(d))"
        tol: dict[str, float] = {}
    else:
        mats = [(p[d], A) for d, A in fam.items() if p[d] > 0]

        def apply(v: np.ndarray) -> np.ndarray:
            X = np.asarray(v).reshape(n, n)
            Y = sum(w * (A @ X @ A.T) for w, A in mats)
            return np.asarray(Y).ravel()

        op = spla.LinearOperator((n * n, n * n), matvec=apply, dtype=np.float64)
        v0 = np.eye(n).ravel()  # interior of the PSD cone: no component is missed
        vals = None
        for ncv in MSS_ARPACK_NCV:
            try:
                vals = spla.eigs(
                    op,
                    k=1,
                    which="LM",
                    v0=v0,
                    ncv=min(ncv, n * n - 1),
                    tol=MSS_ARPACK_TOL,
                    maxiter=100 * n * n,
                    return_eigenvectors=False,
                )
                break
            except spla.ArpackNoConvergence:
                continue
        if vals is None:
            raise MaglevError(
                f"mean-square check: ARPACK did not converge on the {n * n}-dimensional second-moment operator"
            )
        rho = float(np.max(np.abs(vals)))
        method = "ARPACK eigs (largest magnitude) on the operator X -> sum_d p_d Acl(d) X Acl(d)'"
        tol = {"arpack_rel_tol": MSS_ARPACK_TOL}
    tol["probability_sum"] = PROBABILITY_SUM_TOLERANCE
    return MSSResult(probabilities=p, spectral_radius=rho, passed=rho < 1.0, method=method, tolerances=tol)


def _lyndon_words(k: int, n: int) -> Iterator[tuple[int, ...]]:
    """Lyndon words of length 1..n over ``range(k)`` (Duval's algorithm)."""
    w = [-1]
    while w:
        w[-1] += 1
        yield tuple(w)
        m = len(w)
        while len(w) < n:
            w.append(w[len(w) - m])
        while w and w[-1] == k - 1:
            w.pop()


def jsr_affordable_length(n_matrices: int, max_length: int) -> int:
    """Longest product length <= ``max_length`` whose enumeration fits :data:`JSR_MAX_WORDS`.

    The count of Lyndon words up to length L over k letters is at most
    sum_{l <= L} k^l / l (the estimate :func:`jsr_bounds` refuses beyond).
    At least 1.
    """
    length = max(1, int(max_length))
    while length > 1 and sum(n_matrices**l / l for l in range(1, length + 1)) > JSR_MAX_WORDS:
        length -= 1
    return length


def jsr_bounds(
    Acls: Mapping[int, np.ndarray],
    max_length: int = 6,
    P: np.ndarray | None = None,
) -> JSRBounds:
    """Lower and upper bounds on the joint spectral radius of ``{Acl(d)}``.

    Lower bound: ``rho(W)^(1/|W|) <= JSR`` for every product ``W``.  Since
    ``rho`` is invariant under cyclic rotation of a product and
    ``rho(W^m)^(1/(m|W|)) = rho(W)^(1/|W|)``, it suffices to enumerate Lyndon
    words (aperiodic necklace representatives) of length ``<= max_length``:
    about ``|D|^k / k`` products instead of ``|D|^k``.

    Upper bounds: any induced norm bounds the JSR, ``JSR <= max_d ||Acl(d)||``.
    Three are reported: the 2-norm, the 2-norm after common diagonal
    balancing, and, if ``P`` is given, ``||Acl||_P = sqrt(lambda_max(P^-1/2
    Acl' P Acl P^-1/2))`` (computed as the generalised eigenproblem
    ``(Acl' P Acl, P)``).  A valid certificate with factor ``lam`` gives
    ``upper_P < sqrt(lam)``.

    Parameters
    ----------
    Acls : Mapping[int, ndarray]
    max_length : int
        Longest product enumerated for the lower bound.
    P : ndarray or None
        Candidate Lyapunov matrix for the ``P``-norm bound.

    Returns
    -------
    JSRBounds

    Raises
    ------
    ValueError
        If ``max_length < 1`` or the enumeration would exceed :data:`JSR_MAX_WORDS`.
    """
    fam = _square_family(Acls)
    delays = sorted(fam)
    mats = [fam[d] for d in delays]
    if max_length < 1:
        raise ArgumentError(f"max_length must be >= 1, got {max_length}")
    k = len(mats)
    # Number of Lyndon words is at most sum_l k^l / l.
    estimate = sum(k**length / length for length in range(1, max_length + 1))
    if estimate > JSR_MAX_WORDS:
        raise ArgumentError(
            f"max_length={max_length} with {k} delays needs ~{int(estimate)} products (> {JSR_MAX_WORDS})"
        )
    best, best_word, count = -1.0, (delays[0],), 0
    n = mats[0].shape[0]
    for word in _lyndon_words(k, max_length):
        W = np.eye(n)
        for letter in word:
            # Word read left to right in time: the first delay acts first.
            W = mats[letter] @ W
        r = _rho(W) ** (1.0 / len(word))
        count += 1
        if r > best:
            best, best_word = r, tuple(delays[i] for i in word)
    upper_2 = max(float(np.linalg.norm(A, 2)) for A in mats)
    s = _balancing(mats)
    upper_bal = max(float(np.linalg.norm(A / s[:, None] * s[None, :], 2)) for A in mats)
    upper_P: float | None = None
    if P is not None:
        Ps = _sym(_check_P(P, n))
        try:
            upper_P = max(_p_norm(A, Ps) for A in mats)
        except np.linalg.LinAlgError:
            upper_P = None  # P not positive definite: its "norm" is no norm
    upper = min(u for u in (upper_2, upper_bal, upper_P) if u is not None)
    return JSRBounds(
        lower=float(best),
        lower_word=best_word,
        max_length=max_length,
        words_evaluated=count,
        upper_2norm=upper_2,
        upper_balanced=upper_bal,
        upper_P=upper_P,
        upper=float(upper),
        passed=upper < 1.0,
        method=(
            "lower: max rho(W)^(1/|W|) over Lyndon words W of length <= max_length; "
            "upper: min over max_d ||Acl(d)|| in the 2-norm, the balanced 2-norm and the P-norm"
        ),
    )


def observer_closed_loops(
    A_stars: Mapping[int, np.ndarray],
    B_stars: Mapping[int, np.ndarray],
    C_star: np.ndarray,
    F: np.ndarray,
    L_per_delay: Mapping[int, np.ndarray],
) -> dict[int, np.ndarray]:
    """Closed loop of lifted plant, delay-dependent Kalman estimator and ``r = -F Psihat``.

    With the estimator of docs/method.md §4.3 and steady gains ``L(d)``,

        Psi_k    = A(d) Psi_{k-1} + B(d) r_{k-1},        y_k = C Psi_k,
        Psihat_k = (I - L C)(A(d) Psihat_{k-1} + B(d) r_{k-1}) + L y_k,
        r_k      = -F Psihat_k,

    where ``d = d_{k-1}`` everywhere (the estimator learns the delay one
    period late, exactly when its prediction needs it) and ``L = L(d_{k-1})``.
    In the state ``(Psi_k, e_k)`` with ``e_k = Psi_k - Psihat_k`` this is

        [Psi_k]   [A - B F      B F     ] [Psi_{k-1}]
        [e_k  ] = [   0     (I - L C) A ] [e_{k-1}  ]

    (substitute ``y_k``: ``Psihat_k = A Psihat + B r + L C A e_{k-1}``).  The
    transition from ``k-1`` to ``k`` depends on ``d_{k-1}`` alone, so the
    family is exact under switching too, given the steady-gain approximation
    of the time-varying Kalman gain.

    Parameters
    ----------
    A_stars, B_stars : Mapping[int, ndarray]
        Lifted ``A*(d)`` (n x n) and ``B*(d)`` (n x m).
    C_star : ndarray, shape (p, n)
        Output map from ``Psi``.
    F : ndarray, shape (m, n)
    L_per_delay : Mapping[int, ndarray]
        Steady Kalman gain ``L(d)`` (n x p).

    Returns
    -------
    dict[int, ndarray]
        ``d -> `` the ``2n x 2n`` matrix above.
    """
    delays = sorted(A_stars)
    if sorted(B_stars) != delays or sorted(L_per_delay) != delays:
        raise ArgumentError(
            f"delays differ: A* {delays}, B* {sorted(B_stars)}, L {sorted(L_per_delay)}"
        )
    C = np.asarray(C_star, dtype=np.float64)
    F = np.asarray(F, dtype=np.float64)
    out: dict[int, np.ndarray] = {}
    for d in delays:
        A = np.asarray(A_stars[d], dtype=np.float64)
        B = np.asarray(B_stars[d], dtype=np.float64)
        L = np.asarray(L_per_delay[d], dtype=np.float64)
        n = A.shape[0]
        if (
            A.shape != (n, n)
            or B.shape[0] != n
            or F.shape != (B.shape[1], n)
            or C.shape[1] != n
            or L.shape != (n, C.shape[0])
        ):
            raise ArgumentError(
                f"shapes do not fit at d={d}: A* {A.shape}, B* {B.shape}, C* {C.shape}, "
                f"F {F.shape}, L {L.shape}"
            )
        BF = B @ F
        E = (np.eye(n) - L @ C) @ A
        out[int(d)] = np.block([[A - BF, BF], [np.zeros((n, n)), E]])
    return out


#: Largest family state dimension for which :func:`common_lyapunov_cheap_first`
#: falls back to the LMI of :func:`find_common_lyapunov` (14 s at 36 states,
#: minutes beyond ~50 with cvxpy's expansion of A' P A).
LYAPUNOV_LMI_MAX_STATES = 40


def lyapunov_from_equations(Acls: Mapping[int, np.ndarray], lam: float) -> np.ndarray | None:
    """A common Lyapunov matrix from discrete Lyapunov equations, or None.

    Candidates: the solution of ``lam^-1 A' P A - P = -I`` in balanced
    coordinates (powers of two; physical units differ by decades) for each
    member and for the family's mean, each float-checked on the whole family
    (:func:`lyapunov_check_float`).  O(n^3) each: for families that switch
    mildly one of them usually holds.
    """
    mats = [np.asarray(A, dtype=np.float64) for _, A in sorted(Acls.items())]
    n = mats[0].shape[0]
    scale = 1.0 / np.sqrt(lam)
    _, (sc, _) = sla.matrix_balance(sum(np.abs(A) for A in mats), permute=False, separate=True)
    sc = np.asarray(sc, dtype=np.float64)
    for A in mats + [sum(mats) / len(mats)]:
        At = (A * sc[None, :]) / sc[:, None]
        try:
            Pt = sla.solve_discrete_lyapunov((scale * At).T, np.eye(n))
        except (np.linalg.LinAlgError, ValueError):
            continue
        P = _sym(Pt / sc[:, None] / sc[None, :])
        if np.all(np.isfinite(P)) and lyapunov_check_float(Acls, P, lam).passed:
            return P
    return None


def common_lyapunov_cheap_first(
    Acls: Mapping[int, np.ndarray], lam: float, solver: str = "CLARABEL"
) -> tuple[np.ndarray | None, str]:
    """:func:`lyapunov_from_equations`, else (up to :data:`LYAPUNOV_LMI_MAX_STATES` states) the LMI
    of :func:`find_common_lyapunov`: ``(P, how it was found)``, or ``(None, "")`` if nothing passes
    the float check."""
    P = lyapunov_from_equations(Acls, lam)
    if P is not None:
        return P, "P from a discrete Lyapunov equation"
    if next(iter(Acls.values())).shape[0] > LYAPUNOV_LMI_MAX_STATES:
        return None, ""
    P = find_common_lyapunov(Acls, lam, solver)
    return P, ("P from an independent LMI" if P is not None else "")


def observer_in_loop(
    A_stars: Mapping[int, np.ndarray],
    B_stars: Mapping[int, np.ndarray],
    C_star: np.ndarray,
    F: np.ndarray,
    L_per_delay: Mapping[int, np.ndarray],
    *,
    P: np.ndarray | None = None,
    lam: float = 1.0,
    solver: str = "CLARABEL",
) -> ObserverCheck:
    """Per-delay stability of controller + estimator, and a switching certificate attempt.

    The combined loop (:func:`observer_closed_loops`) is block upper
    triangular, so at a fixed delay its spectrum is that of ``A - B F`` and
    of ``(I - L C) A``.  For switching delays a common Lyapunov function is
    composed as ``diag(P1, kappa P2)``: ``P1`` for the controller family
    (the given ``P``, or found by :func:`common_lyapunov_cheap_first`), ``P2`` found
    for the estimator family, and ``kappa`` above the value that makes the
    Schur complement of the off-diagonal coupling positive,

        kappa > max_d lambda_max(Q2^-1 (A12' P1 A12 + A12' P1 A11 Q1^-1 A11' P1 A12)),

    ``Q_i = lam P_i - A_ii' P_i A_ii``.  The composed matrix is then checked
    with :func:`lyapunov_check_float` on the full family (doubling ``kappa``
    a few times if rounding needs it).

    Parameters
    ----------
    A_stars, B_stars, C_star, F, L_per_delay
        See :func:`observer_closed_loops`.
    P : ndarray or None
        Lyapunov matrix for the controller family (e.g. ``X^-1``).
    lam : float
        Decrease factor for the switching attempt (1: stability).
    solver : str
        LMI solver for :func:`find_common_lyapunov`.

    Returns
    -------
    ObserverCheck
    """
    loops = observer_closed_loops(A_stars, B_stars, C_star, F, L_per_delay)
    n = next(iter(loops.values())).shape[0] // 2
    ctrl = {d: M[:n, :n] for d, M in loops.items()}
    est = {d: M[n:, n:] for d, M in loops.items()}
    radii = spectral_radii(loops)
    ctrl_r = spectral_radii(ctrl)
    est_r = spectral_radii(est)

    P1: np.ndarray | None = None
    if P is not None and lyapunov_check_float(ctrl, P, lam).passed:
        P1 = _sym(np.asarray(P, dtype=np.float64))
    elif max(ctrl_r.values()) < np.sqrt(lam):
        P1 = common_lyapunov_cheap_first(ctrl, lam, solver)[0]
    P2 = common_lyapunov_cheap_first(est, lam, solver)[0] if max(est_r.values()) < np.sqrt(lam) else None
    weight: float | None = None
    if P1 is not None and P2 is not None:
        kappa = 0.0
        for d, M in loops.items():
            A11, A12, A22 = M[:n, :n], M[:n, n:], M[n:, n:]
            Q1 = _sym(lam * P1 - A11.T @ P1 @ A11)
            Q2 = _sym(lam * P2 - A22.T @ P2 @ A22)
            G = A11.T @ P1 @ A12
            R = _sym(A12.T @ P1 @ A12 + G.T @ np.linalg.solve(Q1, G))
            kappa = max(kappa, float(sla.eigh(R, Q2, eigvals_only=True)[-1]))
        kappa = max(2.0 * kappa, 1.0)
        while kappa <= OBSERVER_MAX_BLOCK_WEIGHT:
            Pc = sla.block_diag(P1, kappa * P2)
            if lyapunov_check_float(loops, Pc, lam).passed:
                weight = kappa
                break
            kappa *= 4.0
    return ObserverCheck(
        radii=radii,
        controller_radii=ctrl_r,
        estimator_radii=est_r,
        switching_certified=weight is not None,
        block_weight=weight,
        lam=float(lam),
        passed=all(r < 1.0 for r in radii.values()),
        method=(
            "state (Psi, e = Psi - Psihat), block upper triangular per delay; radii by eigvals; "
            "switching: diag(P1, kappa*P2) from per-block common Lyapunov functions, float-checked"
        ),
        tolerances={"margin_rel": FLOAT_LYAPUNOV_MARGIN, "max_block_weight": OBSERVER_MAX_BLOCK_WEIGHT},
    )


def out_of_grid_radii(
    Acls_out: Mapping[int, np.ndarray],
    P: np.ndarray | None = None,
) -> OutOfGridCheck:
    """Closed loop at delays the design did not grid (the caller builds the matrices).

    Parameters
    ----------
    Acls_out : Mapping[int, ndarray]
        Delay outside the design set -> ``A*(d) - B*(d) F``.
    P : ndarray or None
        If given, also report ``||Acl(d)||_P``: below 1 means the design's
        Lyapunov function still decreases (stability under switching that
        includes these delays, though not at the claimed rate).

    Returns
    -------
    OutOfGridCheck
    """
    fam = _square_family(Acls_out)
    radii = spectral_radii(fam)
    contraction: dict[int, float] | None = None
    if P is not None:
        n = next(iter(fam.values())).shape[0]
        Ps = _sym(_check_P(P, n))
        try:
            contraction = {d: _p_norm(A, Ps) for d, A in fam.items()}
        except np.linalg.LinAlgError:
            contraction = None
    return OutOfGridCheck(
        radii=radii,
        contraction=contraction,
        passed=all(r < 1.0 for r in radii.values()),
        method="eigvals per out-of-grid delay; P-norm by generalised symmetric eigenproblem",
    )
