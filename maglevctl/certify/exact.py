"""Exact rational verification of Lyapunov certificates.

Floating-point eigenvalues can call a matrix positive definite when its exact
value is singular or indefinite.  The functions here decide definiteness with
no rounding at all, using python-flint's exact integers and rationals.

The chain of reasoning, which is what makes the result a proof:

1. Every IEEE double is a rational number ``m * 2**e``.  :func:`rationalise`
   converts each entry with :meth:`float.as_integer_ratio`, i.e. its *exact*
   value, never a decimal approximation.  The certificate is therefore about
   the matrices exactly as stored in the design artefact.
2. ``P`` is symmetrised exactly, ``(P + P')/2`` in rationals, and may then be
   rounded entrywise to a few significant bits (``p_significant_bits``) to keep
   the integers small.  The rounded ``P`` is a different matrix, but it is
   checked exactly, and *any* ``P`` that passes is a valid certificate: the
   Lyapunov inequality is a property of the pair (``Acl``, ``P``), not of how
   ``P`` was found.
3. ``lam`` is taken as an exact rational.  The claimed decay factor
   ``exp(-2 theta T)`` is irrational; :func:`decay_factor_lower_bound` gives a
   rigorous rational lower bound ``lam_q <= exp(-2 theta T)`` by ball
   arithmetic.  Passing with ``lam_q`` proves
   ``V(Acl x) < lam_q V(x) <= exp(-2 theta T) V(x)``, so rounding *down* is the
   conservative direction: it can only make the check harder.
4. ``S = lam P - Acl' P Acl`` is formed exactly, multiplied by the positive
   common denominator of its entries (which does not change definiteness),
   and decided by symmetric fraction-free (Bareiss) elimination.  The
   ``k``-th Bareiss pivot is the ``k``-th leading principal minor, so by
   Sylvester's criterion ``S`` is positive definite iff every pivot is
   positive; the ``LDL'`` pivots are the ratios of consecutive minors.

Why Bareiss rather than plain ``fmpq`` Gaussian elimination: in plain rational
elimination every entry of the active block carries its own numerator and
denominator, each reduced by a gcd after every operation; Bareiss works on
integers whose size is bounded by the Hadamard bound of the leading minors,
divides exactly, and never computes a gcd.  Measured on a 2-core machine
with random stable badly scaled problems and a valid ``P``: 21 states
0.006 s, 24 states 0.009 s, 36 states 0.04 s, 66 states 0.5 s (plain ``fmpq``
elimination: 0.04, 0.08 and 0.38 s at 21, 24 and 36 states).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from flint import arb, arb_mat, ctx, fmpq, fmpq_mat, fmpz
from scipy.linalg import solve_triangular

from maglevctl.domain.errors import ArgumentError

__all__ = [
    "ExactPDResult",
    "ExactLyapunovResult",
    "rationalise",
    "to_fmpq",
    "symmetrise_exact",
    "round_significant_bits",
    "closed_loop_exact",
    "is_positive_definite_exact",
    "is_positive_definite_verdict",
    "decay_factor_lower_bound",
    "lyapunov_decrease_exact",
    "exact_matrix_sha256",
    "prepare_lyapunov_matrix",
]


@dataclass(frozen=True)
class ExactPDResult:
    """Outcome of an exact positive-definiteness test.

    Attributes
    ----------
    positive_definite : bool
        True iff every ``LDL'`` pivot (equivalently every leading principal
        minor) is strictly positive.
    dimension : int
        Order of the matrix.
    first_nonpositive_index : int or None
        Zero-based index ``k`` of the first pivot that is ``<= 0``; None when
        the matrix is positive definite.
    first_nonpositive_sign : int or None
        Sign (0 or -1) of that pivot; None when positive definite.
    first_nonpositive_pivot : fmpq or None
        Exact value of that ``LDL'`` pivot (``minor_k / minor_{k-1}``) of the
        *rational* matrix that was tested.
    max_integer_bits : int
        Largest bit length of the integer-scaled input entries: what an exact
        elimination's cost grows with, reported so that slow cases can be
        understood (the same whichever step of
        :func:`is_positive_definite_exact` decided).
    """

    positive_definite: bool
    dimension: int
    first_nonpositive_index: int | None
    first_nonpositive_sign: int | None
    first_nonpositive_pivot: fmpq | None
    max_integer_bits: int


@dataclass(frozen=True)
class ExactLyapunovResult:
    """Outcome of the exact test of ``lam P - Acl' P Acl > 0`` and ``P > 0``.

    Attributes
    ----------
    passed : bool
        Both ``P`` and ``lam P - Acl' P Acl`` are exactly positive definite.
    lam : fmpq
        The exact rational ``lam`` used.
    p_significant_bits : int or None
        Significant bits ``P`` was rounded to after exact symmetrisation
        (None: not rounded).
    p_result : ExactPDResult
        Exact test of the checked ``P``.
    decrease_result : ExactPDResult
        Exact test of ``lam P - Acl' P Acl``.
    p_sha256 : str
        :func:`exact_matrix_sha256` of the exact ``P`` that was checked, so a
        certificate names the very matrix it is about.
    """

    passed: bool
    lam: fmpq
    p_significant_bits: int | None
    p_result: ExactPDResult
    decrease_result: ExactPDResult
    p_sha256: str


def to_fmpq(x: float | int | Fraction | fmpq) -> fmpq:
    """Exact rational value of a scalar.

    Parameters
    ----------
    x : float, int, Fraction or fmpq
        A finite number.  A float is converted to its exact binary value.

    Returns
    -------
    fmpq

    Raises
    ------
    ValueError
        If ``x`` is a non-finite float.
    """
    if isinstance(x, fmpq):
        return x
    if isinstance(x, Fraction):
        return fmpq(x.numerator, x.denominator)
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return fmpq(int(x))
    value = float(x)
    if not np.isfinite(value):
        raise ArgumentError(f"cannot rationalise non-finite value {value!r}")
    num, den = value.as_integer_ratio()
    return fmpq(num, den)


def rationalise(A: np.ndarray) -> fmpq_mat:
    """Convert a real 2-D array to an exact rational matrix, entry by entry.

    Parameters
    ----------
    A : ndarray, shape (m, n)
        Finite real entries.  Each double is converted to its exact value
        (``float.as_integer_ratio``), so ``float(result[i, j]) == A[i, j]``.

    Returns
    -------
    fmpq_mat

    Raises
    ------
    ValueError
        If ``A`` is not 2-D, not real, or has a non-finite entry.
    """
    A = np.asarray(A)
    if A.ndim != 2:
        raise ArgumentError(f"expected a 2-D array, got shape {A.shape}")
    if np.iscomplexobj(A):
        raise ArgumentError("expected a real array, got a complex one")
    A = A.astype(np.float64, copy=False)
    if not np.all(np.isfinite(A)):
        raise ArgumentError("cannot rationalise an array with non-finite entries")
    entries = []
    for value in A.ravel().tolist():
        num, den = value.as_integer_ratio()
        entries.append(fmpq(num, den))
    return fmpq_mat(A.shape[0], A.shape[1], entries)


def _as_exact(M: np.ndarray | fmpq_mat) -> fmpq_mat:
    return M if isinstance(M, fmpq_mat) else rationalise(M)


def symmetrise_exact(P: np.ndarray | fmpq_mat) -> fmpq_mat:
    """Exact symmetric part ``(P + P') / 2``.

    Parameters
    ----------
    P : ndarray or fmpq_mat, shape (n, n)

    Returns
    -------
    fmpq_mat
        Exactly symmetric.
    """
    Pq = _as_exact(P)
    if Pq.nrows() != Pq.ncols():
        raise ArgumentError(f"P must be square, got {Pq.nrows()}x{Pq.ncols()}")
    return (Pq + Pq.transpose()) * fmpq(1, 2)


def _round_rational_bits(q: fmpq, bits: int) -> fmpq:
    """Round ``q`` to ``bits`` significant binary digits (ties away from zero)."""
    if q == 0:
        return fmpq(0)
    num, den = int(q.p), int(q.q)
    sign = -1 if num < 0 else 1
    num = abs(num)
    # e = floor(log2(num/den)), found from bit lengths and corrected once.
    e = num.bit_length() - den.bit_length()
    if (num << max(0, -e)) < (den << max(0, e)):
        e -= 1
    shift = bits - 1 - e  # scaled value num/den * 2**shift lies in [2**(bits-1), 2**bits)
    if shift >= 0:
        scaled_num, scaled_den = num << shift, den
    else:
        scaled_num, scaled_den = num, den << (-shift)
    mantissa = (2 * scaled_num + scaled_den) // (2 * scaled_den)
    if shift >= 0:
        return fmpq(sign * mantissa, 1 << shift)
    return fmpq(sign * (mantissa << (-shift)), 1)


def round_significant_bits(M: fmpq_mat, bits: int) -> fmpq_mat:
    """Round every entry of an exact matrix to ``bits`` significant bits.

    The result is dyadic, so its integer scaling stays small.  Rounding is
    entrywise and deterministic, hence a symmetric matrix stays symmetric.

    Parameters
    ----------
    M : fmpq_mat
    bits : int
        At least 1.

    Returns
    -------
    fmpq_mat
    """
    if bits < 1:
        raise ArgumentError(f"bits must be >= 1, got {bits}")
    entries = [_round_rational_bits(q, bits) for q in M.entries()]
    return fmpq_mat(M.nrows(), M.ncols(), entries)


def closed_loop_exact(A_star: np.ndarray, B_star: np.ndarray, F: np.ndarray) -> fmpq_mat:
    """Exact ``A* - B* F`` from the stored doubles.

    Forming the closed loop in floating point would certify the *rounded*
    closed loop; forming it here certifies the one the stored ``A*``, ``B*``
    and ``F`` actually define.

    Parameters
    ----------
    A_star : ndarray, shape (n, n)
    B_star : ndarray, shape (n, m)
    F : ndarray, shape (m, n)

    Returns
    -------
    fmpq_mat, shape (n, n)
    """
    A_star, B_star, F = np.asarray(A_star), np.asarray(B_star), np.asarray(F)
    n = A_star.shape[0]
    if A_star.shape != (n, n) or B_star.shape[0] != n or F.shape != (B_star.shape[1], n):
        raise ArgumentError(
            f"closed loop shapes do not fit: A* {A_star.shape}, B* {B_star.shape}, F {F.shape}"
        )
    return rationalise(A_star) - rationalise(B_star) * rationalise(F)


#: Working precision [bits] of the ball-arithmetic congruence (the stored doubles carry 53).
CONGRUENCE_PRECISION = 128


def _nearest_doubles(S: fmpq_mat) -> np.ndarray:
    """The doubles nearest ``S``'s entries (the floating-point steps' view of it)."""
    return np.array([float(q) for q in S.entries()], dtype=np.float64).reshape(S.nrows(), S.ncols())


def _congruence_proves_pd(S: fmpq_mat) -> bool:
    """True if ``Z S Z'`` (``Z`` a float inverse Cholesky factor of ``S``) is proved positive definite.

    ``S`` enters as balls enclosing its exact rational entries and ``Z`` exactly (doubles); the
    product is enclosed in outward-rounded ``arb`` arithmetic, and every Gershgorin disc
    ``K_ii - sum_{j != i} |K_ij|`` of the enclosure must be certainly positive.  False decides
    nothing (the caller falls back to exact elimination): a failed floating-point factor, a
    non-finite entry, or discs that the rounding lets reach zero.
    """
    n = S.nrows()
    Sf = _nearest_doubles(S)
    if not np.all(np.isfinite(Sf)):
        return False
    try:
        Lc = np.linalg.cholesky(Sf)
    except np.linalg.LinAlgError:
        return False
    with np.errstate(all="ignore"):
        Z = solve_triangular(Lc, np.eye(n), lower=True)
    if not np.all(np.isfinite(Z)) or np.any(np.diag(Z) == 0):
        return False
    old = ctx.prec
    ctx.prec = CONGRUENCE_PRECISION
    try:
        Zb = arb_mat(Z.tolist())
        K = Zb * arb_mat(S) * Zb.transpose()
        for i in range(n):
            disc = K[i, i]
            for j in range(n):
                if j != i:
                    disc -= abs(K[i, j])
            if not disc > 0:
                return False
        return True
    finally:
        ctx.prec = old


def _witness_not_pd(S: fmpq_mat) -> bool:
    """True if a vector ``v`` with ``v' S v <= 0`` is found (``S`` then is not positive definite).

    ``v`` is the floating-point eigenvector of ``S``'s smallest eigenvalue, taken as the exact rational
    its doubles are; ``v' S v`` is formed exactly, so a non-positive value is a proof.  False decides
    nothing.
    """
    Sf = _nearest_doubles(S)
    if not np.all(np.isfinite(Sf)):
        return False
    w, V = np.linalg.eigh(0.5 * (Sf + Sf.T))
    if not w[0] < 0.0:
        return False
    v = V[:, 0] / np.max(np.abs(V[:, 0]))
    vq = rationalise(v[None, :])
    return bool((vq * S * vq.transpose())[0, 0] <= 0)


def is_positive_definite_verdict(S: fmpq_mat) -> bool:
    """Whether a symmetric rational matrix is positive definite, rigorously, without the diagnostics.

    The congruence of :func:`is_positive_definite_exact` proves "yes"; an exact witness ``v' S v <= 0``
    (:func:`_witness_not_pd`) proves "no" without an elimination; only when neither decides does the
    elimination of :func:`is_positive_definite_exact` run.  For callers that need the verdict alone
    (no first non-positive pivot), such as a search over candidate bounds most of which fail.
    """
    _require_symmetric(S)
    if S.nrows() == 0 or _congruence_proves_pd(S):
        return True
    if _witness_not_pd(S):
        return False
    M, den = _integer_scaled(S)
    return _eliminate(M, den, 0).positive_definite


def _integer_scaled(S: fmpq_mat) -> tuple[list[list[fmpz]], fmpz]:
    """``S = N / den`` with ``N`` integer and ``den > 0``; returns rows of ``N``."""
    N, den = S.numer_denom()
    return N.tolist(), den


def is_positive_definite_exact(S: fmpq_mat) -> ExactPDResult:
    """Decide rigorously whether a symmetric rational matrix is positive definite.

    Method, in two steps, each a proof; the verdict is the same whichever
    decides:

    1. A congruence in outward-rounded ball arithmetic
       (:func:`_congruence_proves_pd`): ``Z S Z'`` with ``Z`` the inverse of a
       floating-point Cholesky factor of ``S``, enclosed in python-flint's
       ``arb`` balls at :data:`CONGRUENCE_PRECISION` bits, is shown positive
       definite by Gershgorin's theorem.  ``Z`` is lower triangular with a
       nonzero diagonal, hence invertible, so ``S`` is positive definite.
       This decides only "positive definite"; it costs two ball matrix
       products instead of an elimination on integers of thousands of bits.
    2. Otherwise (the floating-point factor fails, or the discs reach 0):
       multiply by the positive common denominator, then symmetric
       fraction-free (Bareiss) elimination without pivoting.  Pivot ``k``
       equals the leading principal minor of order ``k + 1``; by Sylvester's
       criterion the matrix is positive definite iff all are positive.
       Elimination stops at the first non-positive pivot, which is reported.
       Only the upper triangle of the active block is updated (it stays
       symmetric), halving the work.

    ``max_integer_bits`` is that of the integer-scaled input, whichever step
    decides, so that the result does not depend on the floating-point step.

    Parameters
    ----------
    S : fmpq_mat, shape (n, n)
        Must be exactly symmetric (checked).

    Returns
    -------
    ExactPDResult

    Raises
    ------
    ValueError
        If ``S`` is not square or not exactly symmetric.
    """
    _require_symmetric(S)
    n = S.nrows()
    if n == 0:
        return ExactPDResult(True, 0, None, None, None, 0)
    M, den = _integer_scaled(S)
    max_bits = max(int(abs(x)).bit_length() for row in M for x in row)
    if _congruence_proves_pd(S):
        return ExactPDResult(True, n, None, None, None, max_bits)
    return _eliminate(M, den, max_bits)


def _require_symmetric(S: fmpq_mat) -> None:
    n = S.nrows()
    if S.ncols() != n:
        raise ArgumentError(f"matrix must be square, got {n}x{S.ncols()}")
    if S != S.transpose():
        raise ArgumentError("matrix is not exactly symmetric; symmetrise it first")


def _eliminate(M: list[list[fmpz]], den: fmpz, max_bits: int) -> ExactPDResult:
    """Symmetric fraction-free elimination of ``S = M / den`` (step 2 of :func:`is_positive_definite_exact`)."""
    n = len(M)
    prev = fmpz(1)
    for k in range(n):
        pivot = M[k][k]
        if pivot <= 0:
            sign = 0 if pivot == 0 else -1
            # LDL' pivot of S: (minor_{k+1}(N) / minor_k(N)) / den.
            value = fmpq(pivot) / fmpq(prev) / fmpq(den)
            return ExactPDResult(False, n, k, sign, value, max_bits)
        row_k = M[k]
        # Only the upper triangle is ever read or written: the active block
        # stays symmetric, so M[i][k] is row_k[i].
        for i in range(k + 1, n):
            row_i = M[i]
            m_ik = row_k[i]
            for j in range(i, n):
                # Sylvester's determinant identity makes this division exact.
                row_i[j] = (row_i[j] * pivot - m_ik * row_k[j]) // prev
        prev = pivot
    return ExactPDResult(True, n, None, None, None, max_bits)


def decay_factor_lower_bound(theta: float, T: float) -> Fraction:
    """Rigorous rational lower bound of ``exp(-2 theta T)``.

    ``theta`` [1/s] and ``T`` [s] are taken as their exact binary values; the
    exponential is evaluated in ball arithmetic (Arb) and the lower end of
    the ball, an exact dyadic number, is returned.  A Lyapunov decrease
    proved with this ``lam`` implies the decrease with ``exp(-2 theta T)``.

    Parameters
    ----------
    theta : float
        Claimed decay rate [1/s], finite.
    T : float
        Slow period [s], finite.

    Returns
    -------
    Fraction
        ``lam_q <= exp(-2 theta T)``, within a few ulps of it.
    """
    x = -2 * to_fmpq(theta) * to_fmpq(T)
    ball = arb(x).exp()
    mantissa, exponent = ball.lower().man_exp()
    mantissa, exponent = int(mantissa), int(exponent)
    if exponent >= 0:
        return Fraction(mantissa << exponent, 1)
    return Fraction(mantissa, 1 << (-exponent))


def exact_matrix_sha256(M: fmpq_mat) -> str:
    """sha256 of a canonical text form of an exact matrix.

    The form is ``"<rows>x<cols>;"`` followed by the entries in row-major
    order as reduced ``p/q`` separated by ``,``.  Independent of platform and
    of how the matrix was built.
    """
    text = f"{M.nrows()}x{M.ncols()};" + ",".join(f"{q.p}/{q.q}" for q in M.entries())
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def prepare_lyapunov_matrix(P: np.ndarray | fmpq_mat, p_significant_bits: int | None = None) -> fmpq_mat:
    """The exact ``P`` a Lyapunov check is about: exact symmetric part, optionally rounded.

    Parameters
    ----------
    P : ndarray or fmpq_mat, shape (n, n)
    p_significant_bits : int or None
        Round each entry of the symmetric part to this many significant bits.

    Returns
    -------
    fmpq_mat
        Exactly symmetric.
    """
    Pq = symmetrise_exact(P)
    if p_significant_bits is not None:
        Pq = round_significant_bits(Pq, p_significant_bits)
    return Pq


def lyapunov_decrease_exact(
    Acl: np.ndarray | fmpq_mat,
    P: np.ndarray | fmpq_mat,
    lam: float | Fraction | fmpq,
    *,
    p_significant_bits: int | None = None,
    p_result: ExactPDResult | None = None,
) -> ExactLyapunovResult:
    """Exactly decide ``P > 0`` and ``lam P - Acl' P Acl > 0``.

    Parameters
    ----------
    Acl : ndarray or fmpq_mat, shape (n, n)
        Closed-loop matrix; a float array is rationalised exactly.  Pass
        :func:`closed_loop_exact` to certify ``A* - B* F`` itself.
    P : ndarray or fmpq_mat, shape (n, n)
        Candidate Lyapunov matrix.  Symmetrised exactly, then rounded to
        ``p_significant_bits`` if given (see module docstring: the check is
        exact for the rounded ``P``, which is then the certificate).
    lam : float, Fraction or fmpq
        Decay factor, used as the exact rational it is.  For a claimed decay
        rate pass :func:`decay_factor_lower_bound` ``(theta, T)``.
    p_significant_bits : int or None
        See above.
    p_result : ExactPDResult or None
        Result of a previous exact test of the *same prepared* ``P`` (used by
        callers checking many ``Acl`` against one ``P``); computed if None.

    Returns
    -------
    ExactLyapunovResult
    """
    Aq = _as_exact(Acl)
    Pq = prepare_lyapunov_matrix(P, p_significant_bits)
    n = Pq.nrows()
    if Aq.nrows() != n or Aq.ncols() != n:
        raise ArgumentError(f"Acl is {Aq.nrows()}x{Aq.ncols()} but P is {n}x{n}")
    lam_q = to_fmpq(lam)
    if p_result is None:
        p_result = is_positive_definite_exact(Pq)
    S = Pq * lam_q - Aq.transpose() * Pq * Aq
    decrease = is_positive_definite_exact(S)
    return ExactLyapunovResult(
        passed=p_result.positive_definite and decrease.positive_definite,
        lam=lam_q,
        p_significant_bits=p_significant_bits,
        p_result=p_result,
        decrease_result=decrease,
        p_sha256=exact_matrix_sha256(Pq),
    )
