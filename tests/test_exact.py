"""Exact rational verification (maglevctl.certify.exact).

Expected values come from outside the code under test: Python's own
``fractions.Fraction`` (exact conversion and determinants), FLINT's
determinant (a different algorithm from our Bareiss loop), ``decimal``'s
correctly rounded ``exp``, LAPACK eigenvalues on well-conditioned matrices,
and hand-derived values stated in each test.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext
from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg as sla
from flint import fmpq, fmpq_mat

from maglevctl.certify import exact

#: A random test matrix is "well conditioned" if every eigenvalue is at least
#: this far from zero relative to its norm, so LAPACK's sign is trustworthy
#: (its eigenvalue error is ~ n eps ||M|| ~ 1e-14 for n <= 12).
WELL_CONDITIONED_GAP = 1e-3



def _fr(q: fmpq) -> Fraction:
    return Fraction(int(q.p), int(q.q))


def _scaled_stable_problem(n: int, seed: int, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Random stable ``A`` with a valid ``P`` (``lam P - A'PA = I`` up to rounding), badly scaled.

    ``P0`` solves the Stein equation in well-scaled coordinates; the state is
    then rescaled by ``d`` spanning 4.5 decades (amps, metres, volts), which
    maps a valid (A0, P0) to a valid (A, P) exactly in real arithmetic.
    """
    rng = np.random.default_rng(seed)
    A0 = rng.standard_normal((n, n))
    A0 *= 0.9 / np.max(np.abs(np.linalg.eigvals(A0)))
    P0 = sla.solve_discrete_lyapunov((A0 / np.sqrt(lam)).T, np.eye(n) / lam)
    d = 10.0 ** rng.uniform(-3.0, 1.5, n)
    return (A0 / d[:, None]) * d[None, :], (P0 * d[:, None]) * d[None, :]


def test_rationalise_is_the_exact_binary_value() -> None:
    values = [0.1, -1e-300, 5e-324, 1.7976931348623157e308, -0.0, 1.0 / 3.0, 2.0**-60]
    A = np.array(values).reshape(1, -1)
    Q = exact.rationalise(A)
    for j, x in enumerate(values):
        # Fraction(float) is Python's exact conversion, independent of flint.
        assert _fr(Q[0, j]) == Fraction(x)
        assert float(_fr(Q[0, j])) == x
    # 0.1 is not 1/10: the exact binary value is what a certificate is about.
    assert _fr(Q[0, 0]) != Fraction(1, 10)


def test_rationalise_rejects_nonfinite() -> None:
    with pytest.raises(ValueError, match="non-finite"):
        exact.rationalise(np.array([[1.0, np.inf]]))


def test_closed_loop_is_formed_exactly() -> None:
    # 1 - 0.1*3 in floating point is not the exact value of the stored doubles.
    A, B, F = np.array([[1.0]]), np.array([[0.1]]), np.array([[3.0]])
    got = _fr(exact.closed_loop_exact(A, B, F)[0, 0])
    assert got == Fraction(1.0) - Fraction(0.1) * 3
    assert got != Fraction(1.0 - 0.1 * 3.0)


def _float_pd_only_by_rounding() -> np.ndarray:
    """A 2x2 matrix of doubles, exactly indefinite, that LAPACK calls positive definite.

    Construction: a = 7, b a double in [1, 2), c the largest double with
    c < b^2 / a, so det = a c - b^2 < 0 exactly.  Cholesky computes
    c - (b / sqrt(a))^2 with three roundings and often gets a tiny positive
    number.  The first candidate (seeded) for which both numpy Cholesky and
    eigvalsh report positive definiteness is returned; whether LAPACK is
    fooled depends on the LAPACK build, so the search asserts it finds one.
    """
    rng = np.random.default_rng(20240611)
    a = 7.0
    for b in rng.uniform(1.0, 2.0, 5000):
        b = float(b)
        target = Fraction(b) ** 2 / Fraction(a)
        c = float(target)
        while Fraction(c) >= target:
            c = math.nextafter(c, -math.inf)
        M = np.array([[a, b], [b, c]])
        try:
            np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            continue
        if np.linalg.eigvalsh(M)[0] > 0:
            return M
    raise AssertionError("no float-PD-by-rounding 2x2 matrix found among 5000 seeded candidates")


def test_exact_check_rejects_matrix_pd_only_by_rounding() -> None:
    M = _float_pd_only_by_rounding()
    a, b, c = (Fraction(float(x)) for x in (M[0, 0], M[0, 1], M[1, 1]))
    det = a * c - b * b
    assert det < 0  # exactly indefinite (Python Fractions, independent of flint)
    np.linalg.cholesky(M)  # ...while floating point says positive definite
    assert np.linalg.eigvalsh(M)[0] > 0

    res = exact.is_positive_definite_exact(exact.rationalise(M))
    assert not res.positive_definite
    assert res.first_nonpositive_index == 1
    assert res.first_nonpositive_sign == -1
    # LDL' pivot 2 is det / a.
    assert _fr(res.first_nonpositive_pivot) == det / a

    # As a Lyapunov candidate it is rejected even though the decrease with
    # Acl = 0 is the same (float-PD) matrix.
    lyap = exact.lyapunov_decrease_exact(np.zeros((2, 2)), M, 1.0)
    assert not lyap.passed
    assert not lyap.p_result.positive_definite


def _leading_minors(M: np.ndarray) -> list[Fraction]:
    Q = exact.rationalise(M)
    out = []
    for k in range(1, M.shape[0] + 1):
        sub = fmpq_mat(k, k, [Q[i, j] for i in range(k) for j in range(k)])
        out.append(_fr(sub.det()))  # FLINT's determinant, not our elimination
    return out


@pytest.mark.parametrize("seed", range(12))
def test_exact_pd_agrees_with_lapack_on_well_conditioned_matrices(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 12))
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    magnitudes = rng.uniform(0.5, 2.0, n)
    signs = np.ones(n) if seed % 2 == 0 else rng.choice([-1.0, 1.0], n)
    if seed % 2 == 1 and np.all(signs > 0):
        signs[0] = -1.0
    S = (Q * (signs * magnitudes)) @ Q.T
    S = 0.5 * (S + S.T)
    w = np.linalg.eigvalsh(S)
    assert np.min(np.abs(w)) > WELL_CONDITIONED_GAP * np.max(np.abs(w))
    res = exact.is_positive_definite_exact(exact.rationalise(S))
    assert res.positive_definite == bool(w[0] > 0)
    minors = _leading_minors(S)
    if res.positive_definite:
        assert all(m > 0 for m in minors)
        assert res.first_nonpositive_index is None
    else:
        k = res.first_nonpositive_index
        assert k == next(i for i, m in enumerate(minors) if m <= 0)
        prev = minors[k - 1] if k > 0 else Fraction(1)
        assert _fr(res.first_nonpositive_pivot) == minors[k] / prev


def _graded(seed: int, decades: float, all_positive: bool) -> tuple[object, bool]:
    """A seeded symmetric matrix with eigenvalues from 1 down to 10^-decades (random signs unless
    ``all_positive``), exactly rationalised, and FLINT's leading minors' verdict on it."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 14))
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    w = np.logspace(0, -decades, n) * (1.0 if all_positive else rng.choice([-1.0, 1.0], n))
    S = (Q * w) @ Q.T
    S = 0.5 * (S + S.T)
    return exact.rationalise(S), all(m > 0 for m in _leading_minors(S))


@pytest.mark.parametrize("seed", range(6))
def test_ball_congruence_decides_only_what_the_minors_say(seed: int) -> None:
    # Graded matrices (eigenvalues from 1 down to 1e-12, some negative): the ball-arithmetic
    # congruence may prove "positive definite" only when every leading minor (FLINT's determinant,
    # not our code) is positive, and the whole test gives the minors' verdict either way.
    Sq, minors_pd = _graded(100 + seed, 12, seed % 2 == 0)
    if exact._congruence_proves_pd(Sq):
        assert minors_pd
    assert exact.is_positive_definite_exact(Sq).positive_definite == minors_pd


@pytest.mark.parametrize("seed", range(6))
def test_the_verdict_alone_agrees_with_the_minors(seed: int) -> None:
    # The same kind of graded and indefinite matrices: is_positive_definite_verdict (congruence, exact
    # witness, elimination) gives FLINT's leading minors' verdict, and a witness is found only where it holds.
    Sq, minors_pd = _graded(200 + seed, 10, seed % 3 == 0)
    if exact._witness_not_pd(Sq):
        assert not minors_pd
    assert exact.is_positive_definite_verdict(Sq) == minors_pd


def test_the_witness_proves_an_indefinite_matrix() -> None:
    S = np.diag([2.0, 1.0, -1e-6])
    assert exact._witness_not_pd(exact.rationalise(S))
    assert not exact._witness_not_pd(exact.rationalise(np.eye(3)))
    assert not exact.is_positive_definite_verdict(exact.rationalise(S))


def test_ball_congruence_proves_a_well_conditioned_matrix() -> None:
    S = np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.25], [0.5, 0.25, 2.0]])
    assert np.linalg.eigvalsh(S)[0] > 1.0  # clearly positive definite
    assert exact._congruence_proves_pd(exact.rationalise(S))
    assert not exact._congruence_proves_pd(exact.rationalise(-S))


def test_positive_definite_beyond_double_precision_falls_back_to_elimination() -> None:
    # [[1, 1], [1, 1 + 2^-80]]: determinant 2^-80 > 0, so positive definite, but its nearest
    # doubles are the singular [[1, 1], [1, 1]]: the float step cannot decide, elimination does.
    eps = fmpq(1, 2**80)
    S = fmpq_mat(2, 2, [fmpq(1), fmpq(1), fmpq(1), 1 + eps])
    assert not exact._congruence_proves_pd(S)
    res = exact.is_positive_definite_exact(S)
    assert res.positive_definite
    T = fmpq_mat(2, 2, [fmpq(1), fmpq(1), fmpq(1), 1 - eps])  # determinant -2^-80
    res = exact.is_positive_definite_exact(T)
    assert (res.positive_definite, res.first_nonpositive_index, res.first_nonpositive_sign) == (False, 1, -1)
    assert _fr(res.first_nonpositive_pivot) == Fraction(-1, 2**80)


def test_exact_pd_zero_pivot_on_singular_matrix() -> None:
    # [[1,1],[1,1]] is singular: second LDL' pivot is exactly 0.
    res = exact.is_positive_definite_exact(exact.rationalise(np.ones((2, 2))))
    assert (res.positive_definite, res.first_nonpositive_index, res.first_nonpositive_sign) == (False, 1, 0)


def test_exact_pd_requires_exact_symmetry() -> None:
    with pytest.raises(ValueError, match="symmetric"):
        exact.is_positive_definite_exact(exact.rationalise(np.array([[2.0, 1.0], [0.0, 2.0]])))


def test_symmetrisation_is_exact() -> None:
    P = np.array([[2.0, 1.0], [0.0, 2.0]])  # x'Px = x' [[2, 1/2], [1/2, 2]] x
    S = exact.symmetrise_exact(P)
    assert _fr(S[0, 1]) == _fr(S[1, 0]) == Fraction(1, 2)
    res = exact.lyapunov_decrease_exact(np.zeros((2, 2)), P, 1.0)
    assert res.passed


def test_lyapunov_boundary_is_decided_exactly() -> None:
    # Scalar: lam p - a p a with a = 1/2, p = 1.  lam = 1/4 gives exactly 0
    # (not a strict decrease); lam = 1/4 + 2^-60 gives 2^-60 > 0.
    A, P = np.array([[0.5]]), np.array([[1.0]])
    at = exact.lyapunov_decrease_exact(A, P, Fraction(1, 4))
    assert not at.passed
    assert at.decrease_result.first_nonpositive_sign == 0
    above = exact.lyapunov_decrease_exact(A, P, Fraction(1, 4) + Fraction(1, 2**60))
    assert above.passed


def test_round_significant_bits_hand_values() -> None:
    # 1/3 = 1.010101..._2 * 2^-2.  4 bits: 1.010|1... rounds up -> 1.011_2 * 2^-2 = 11/32.
    # 5 bits: 1.0101|0... rounds down -> 1.0101_2 * 2^-2 = 21/64.
    M = fmpq_mat(1, 3, [fmpq(1, 3), fmpq(-1, 3), fmpq(3, 4)])
    r4 = exact.round_significant_bits(M, 4)
    assert [_fr(q) for q in r4.entries()] == [Fraction(11, 32), Fraction(-11, 32), Fraction(3, 4)]
    r5 = exact.round_significant_bits(M, 5)
    assert _fr(r5[0, 0]) == Fraction(21, 64)
    # 3/4 = 1.1_2 * 2^-1 needs 2 bits; 1 bit rounds the tie away from zero to 1.
    assert _fr(exact.round_significant_bits(M, 1)[0, 2]) == Fraction(1)


def test_decay_factor_lower_bound_is_below_and_close() -> None:
    theta, T = 14.4, 0.02
    lam_q = exact.decay_factor_lower_bound(theta, T)
    with localcontext() as ctx:
        ctx.prec = 80
        # Decimal(float) is exact; Decimal.exp is correctly rounded at 80 digits.
        true = (-2 * Decimal(theta) * Decimal(T)).exp()
        q = Decimal(lam_q.numerator) / Decimal(lam_q.denominator)
        assert q < true
        assert (true - q) / true < Decimal("1e-14")


def test_valid_badly_scaled_certificate_passes_and_too_fast_claim_fails() -> None:
    n, lam = 24, 0.95
    A, P = _scaled_stable_problem(n, seed=7, lam=lam)
    res = exact.lyapunov_decrease_exact(A, P, lam)
    assert res.passed
    # If lam < rho(A)^2 no P can work (take an eigenvector v: v*(lam P - A'PA)v
    # = (lam - |mu|^2) v*Pv < 0), so the exact check must reject it.
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    assert not exact.lyapunov_decrease_exact(A, P, 0.99 * rho**2).passed


def test_rounded_P_is_checked_exactly_and_hashed() -> None:
    A, P = _scaled_stable_problem(8, seed=3, lam=0.9)
    full = exact.lyapunov_decrease_exact(A, P, 0.9)
    rounded = exact.lyapunov_decrease_exact(A, P, 0.9, p_significant_bits=30)
    assert full.passed and rounded.passed
    assert rounded.p_significant_bits == 30
    assert full.p_sha256 != rounded.p_sha256
    # The hash names the exact checked matrix.
    Pq = exact.round_significant_bits(exact.symmetrise_exact(P), 30)
    assert rounded.p_sha256 == exact.exact_matrix_sha256(Pq)
