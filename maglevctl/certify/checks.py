"""Independent numerical checks of a remote design, for ``maglevctl verify``.

Nothing here trusts the design stage: every check recomputes its numbers from
the closed-loop matrices ``Acl(d) = A*(d) - B*(d) F`` (docs/method.md §4.1-4.2), and the
Lyapunov matrix ``P`` (typically ``X^-1``) is only a *candidate* whose
properties are checked.  Each check returns a
:class:`maglevctl.domain.checks.CheckResult`: ``passed``, a ``method`` string
saying how the numbers were obtained, the ``tolerances`` used, and the
``numbers`` (documented per function under "Returns").

Conventions
-----------
* ``Acls`` maps a delay ``d`` (in fast periods ``T0``) to the square
  closed-loop matrix at that delay.
* ``lam`` is the claimed per-period Lyapunov decrease factor,
  ``lam = exp(-2 theta T)``: ``V(Acl x) < lam V(x)`` with ``V(x) = x' P x``.
* Badly scaled states (amps, metres, volts) are handled by *power-of-two*
  diagonal congruences, which are exact in floating point, so scaling never
  adds rounding error of its own.

The floating-point Lyapunov check, the product-norm bound and mean-square
stability are the shared stability mathematics of :mod:`maglevctl.lifted.stability`
(design-remote uses them too), re-exported here.

Which checks are proofs: :func:`lyapunov_check_exact` is (exact rational
arithmetic on the stored doubles).  The others are floating-point estimates
with explicit margins; their ``method`` says so.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from fractions import Fraction

import numpy as np
import scipy.linalg as sla

from maglevctl.certify import exact
from maglevctl.domain.checks import CheckResult
from maglevctl.domain.errors import ArgumentError, MaglevError
from maglevctl.domain.linalg import balancing_scale, spectral_radius
from maglevctl.domain.linalg import spectral_radii as linalg_spectral_radii
from maglevctl.domain.solvers import DEFAULT_GENERAL_SOLVERS
from maglevctl.lifted.stability import (
    FLOAT_LYAPUNOV_MARGIN,
    PRODUCT_NORM_MARGIN,
    lyapunov_check_float,
    mean_square_stability,
    product_norm_bound,
)
from maglevctl.lifted.stability import check_P as _check_P
from maglevctl.lifted.stability import check_result as _result
from maglevctl.lifted.stability import p_norm as _p_norm
from maglevctl.lifted.stability import square_family as _square_family
from maglevctl.lifted.stability import sym as _sym

__all__ = [
    "FLOAT_LYAPUNOV_MARGIN",
    "PRODUCT_NORM_MARGIN",
    "LMI_SOLVERS",
    "product_norm_bound",
    "spectral_radii",
    "spectral_radius_check",
    "lyapunov_check_float",
    "lyapunov_check_exact",
    "find_common_lyapunov",
    "mean_square_stability",
    "jsr_bounds",
    "out_of_grid_radii",
]

#: Interior-point solvers accepted by :func:`find_common_lyapunov`.
LMI_SOLVERS = DEFAULT_GENERAL_SOLVERS

#: Upper limit on the number of products whose spectral radius
#: :func:`jsr_bounds` evaluates; protects ``verify`` from a ``max_length`` that
#: would take hours on a large rig.
JSR_MAX_WORDS = 20000


# --------------------------------------------------------------------------
# helpers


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
    return linalg_spectral_radii(_square_family(Acls))


def spectral_radius_check(Acls: Mapping[int, np.ndarray], lam: float | None = None) -> CheckResult:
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
    CheckResult
        ``radii`` (d -> rho(Acl(d))), ``bound`` (``sqrt(lam)``, or 1 without a
        claim); passed iff every radius is strictly below ``bound``.  No tolerance.
    """
    radii = spectral_radii(Acls)
    bound = 1.0 if lam is None else float(np.sqrt(lam))
    return _result(
        radii=radii,
        bound=bound,
        passed=all(r < bound for r in radii.values()),
        method="numpy.linalg.eigvals (LAPACK geev, balanced); strict comparison with bound",
    )


def lyapunov_check_exact(
    Acls: Mapping[int, np.ndarray | exact.fmpq_mat],
    P: np.ndarray,
    lam: float | Fraction,
    *,
    p_significant_bits: int | None = None,
) -> CheckResult:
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
    CheckResult
        ``lam_exact`` (``"p/q"``) and its nearest double ``lam``; ``p_significant_bits``;
        ``p_sha256`` (:func:`maglevctl.certify.exact.exact_matrix_sha256` of the exact ``P``);
        ``p_positive_definite``, ``p_first_nonpositive_index``; per delay
        ``decrease_positive_definite``, ``decrease_first_nonpositive_index`` and
        ``decrease_first_nonpositive_sign`` (of the first non-positive ``LDL'`` pivot);
        ``max_integer_bits`` (cost indicator).  No tolerance: nothing is rounded.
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
    return _result(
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
            + "; definiteness proved by a congruence Z S Z' in outward-rounded ball arithmetic "
            "(Gershgorin), else decided by symmetric fraction-free (Bareiss) elimination: all leading "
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
    s = balancing_scale(mats) if balance else np.ones(n)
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
) -> CheckResult:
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
    CheckResult
        ``lower`` and its product ``lower_word`` (delays left to right in time),
        ``max_length``, ``words_evaluated``; ``upper_2norm``, ``upper_balanced``
        (common power-of-two balancing), ``upper_P`` (None without a positive
        definite ``P``) and ``upper`` (the smallest); passed iff ``upper < 1``.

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
        r = spectral_radius(W) ** (1.0 / len(word))
        count += 1
        if r > best:
            best, best_word = r, tuple(delays[i] for i in word)
    upper_2 = max(float(np.linalg.norm(A, 2)) for A in mats)
    s = balancing_scale(mats)
    upper_bal = max(float(np.linalg.norm(A / s[:, None] * s[None, :], 2)) for A in mats)
    upper_P: float | None = None
    if P is not None:
        Ps = _sym(_check_P(P, n))
        try:
            upper_P = max(_p_norm(A, Ps) for A in mats)
        except np.linalg.LinAlgError:
            upper_P = None  # P not positive definite: its "norm" is no norm
    upper = min(u for u in (upper_2, upper_bal, upper_P) if u is not None)
    return _result(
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
    sc = balancing_scale(mats)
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


#: How :func:`common_lyapunov_cheap_first` found its P (the second item of its answer).
HOW_EQUATION = "P from a discrete Lyapunov equation"
HOW_LMI = "P from an independent LMI"


def lmi_would_run(n_states: int, lmi: bool = True) -> bool:
    """Whether :func:`common_lyapunov_cheap_first` goes on to the LMI when the equations give no P."""
    return lmi and n_states <= LYAPUNOV_LMI_MAX_STATES


def common_lyapunov_cheap_first(
    Acls: Mapping[int, np.ndarray], lam: float, solver: str = "CLARABEL", lmi: bool = True
) -> tuple[np.ndarray | None, str]:
    """:func:`lyapunov_from_equations`, else (up to :data:`LYAPUNOV_LMI_MAX_STATES` states, and
    if ``lmi``) the LMI of :func:`find_common_lyapunov`: ``(P, how it was found)``, or
    ``(None, "")`` if nothing passes the float check."""
    P = lyapunov_from_equations(Acls, lam)
    if P is not None:
        return P, HOW_EQUATION
    if not lmi_would_run(next(iter(Acls.values())).shape[0], lmi):
        return None, ""
    P = find_common_lyapunov(Acls, lam, solver)
    return P, (HOW_LMI if P is not None else "")


def out_of_grid_radii(
    Acls_out: Mapping[int, np.ndarray],
    P: np.ndarray | None = None,
) -> CheckResult:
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
    CheckResult
        ``radii`` (d -> rho) and ``contraction`` (d -> ``||Acl(d)||_P``, or None
        without ``P``); passed iff every radius is below 1.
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
    return _result(
        radii=radii,
        contraction=contraction,
        passed=all(r < 1.0 for r in radii.values()),
        method="eigvals per out-of-grid delay; P-norm by generalised symmetric eigenproblem",
    )
