"""Verification checks (maglevctl.certify.checks).

Reference values and where they come from:

* Golden switched pair.  A1 = a [[1,1],[0,1]], A2 = a [[1,0],[1,1]].  Each
  has the double eigenvalue a, so rho(Ai) = a.  A1 A2 = a^2 [[2,1],[1,1]] has
  eigenvalues a^2 (3 +- sqrt 5)/2 = a^2 phi^(+-2), so rho(A1 A2)^(1/2) = a phi
  is a lower bound of the JSR.  Ai' Ai = a^2 [[1,1],[1,2]] (or its mirror) has
  the same eigenvalues, so ||Ai||_2 = a phi is an upper bound.  Hence
  JSR = a phi exactly (cf. Jungers, "The Joint Spectral Radius", 2009, where
  this pair is the standard example).  With 1/phi < a < 1 every mode is
  stable but some switching diverges, so no common quadratic Lyapunov
  function with lam <= 1 exists.
* Mean square, same pair with p = (1/2, 1/2).  On symmetric X = [[x,y],[y,z]]
  the map X -> (A1 X A1' + A2 X A2')/2 is (a^2/2) [[2,2,1],[1,2,1],[1,2,2]] on
  (x, y, z); its x = z invariant part [[3,2],[2,2]] has the largest
  eigenvalue (5 + sqrt 17)/2, the rest 1.  On skew X each Ai X Ai' = det(Ai/a)
  a^2 X = a^2 X.  So rho = a^2 (5 + sqrt 17)/4.
* Scalar mean square: rho = sum_d p_d a_d^2 by hand.
* Observer loop: compared with a brute-force simulation of the estimator
  recursion of docs/method.md §4.3.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from maglevctl.certify import checks as certify
from maglevctl.certify import exact

PHI = (1.0 + math.sqrt(5.0)) / 2.0

#: Agreement of two floating-point computations of the same well-conditioned
#: quantity (eigenvalues of 2x2..60x60 matrices of norm ~1): a few hundred ulps.
FLOAT_AGREEMENT = 1e-12

#: ARPACK is asked for 1e-10 relative accuracy; allow a decade more.
ARPACK_AGREEMENT = 1e-9


def golden_pair(a: float) -> dict[int, np.ndarray]:
    return {1: a * np.array([[1.0, 1.0], [0.0, 1.0]]), 2: a * np.array([[1.0, 0.0], [1.0, 1.0]])}


def rotation_family(scale: float) -> dict[int, np.ndarray]:
    """``scale`` times three rotations: P = I is a common Lyapunov function, ||Ai||_2 = scale."""
    out = {}
    for d, ang in zip((1, 2, 3), (0.3, 1.1, 2.5)):
        c, s = math.cos(ang), math.sin(ang)
        out[d] = scale * np.array([[c, -s], [s, c]])
    return out


def badly_scaled(family: dict[int, np.ndarray], d: np.ndarray) -> dict[int, np.ndarray]:
    """Change of state units x = D x~: A -> D A D^-1 (entries spread over many decades)."""
    return {k: (A * d[:, None]) / d[None, :] for k, A in family.items()}


# ---------------------------------------------------------------- switching


def test_golden_pair_each_mode_stable() -> None:
    a = 0.8
    radii = certify.spectral_radii(golden_pair(a))
    assert radii == pytest.approx({1: a, 2: a}, rel=1e-7)  # Jordan block: eig error ~ sqrt(eps)
    assert certify.spectral_radius_check(golden_pair(a)).passed


def test_golden_pair_jsr_bounds_match_closed_form() -> None:
    a = 0.8
    assert 1 / PHI < a < 1
    b = certify.jsr_bounds(golden_pair(a), max_length=8)
    assert b.lower == pytest.approx(a * PHI, rel=FLOAT_AGREEMENT)
    assert b.lower > 1.0
    assert sorted(b.lower_word) == [1, 2]
    assert b.upper_2norm == pytest.approx(a * PHI, rel=FLOAT_AGREEMENT)
    assert b.lower <= b.upper * (1 + FLOAT_AGREEMENT)
    assert not b.passed
    # Lyndon words over 2 letters of length <= 8: 2+1+2+3+6+9+18+30 = 71.
    assert b.words_evaluated == 71


def test_golden_pair_has_no_common_lyapunov_function() -> None:
    fam = golden_pair(0.8)
    assert certify.find_common_lyapunov(fam, lam=1.0) is None
    assert not certify.lyapunov_check_float(fam, np.eye(2), 1.0).passed
    assert not certify.lyapunov_check_exact(fam, np.eye(2), 1.0).passed


def test_common_lyapunov_found_and_verified_on_badly_scaled_family() -> None:
    # P = I certifies lam > 0.25 for 0.5*rotations; in units spread over
    # nine decades the LMI must still find one, and it must pass the exact check.
    d = np.array([1e-6, 1e3])
    fam = badly_scaled(rotation_family(0.5), d)
    lam = 0.3
    P = certify.find_common_lyapunov(fam, lam)
    assert P is not None
    assert certify.lyapunov_check_float(fam, P, lam).passed
    assert certify.lyapunov_check_exact(fam, P, lam).passed
    # The transformed identity is a known valid P: D^-1 I D^-1.
    P_known = np.diag(1.0 / d**2)
    chk = certify.lyapunov_check_float(fam, P_known, lam)
    assert chk.passed
    assert chk.contraction == pytest.approx({1: 0.5, 2: 0.5, 3: 0.5}, rel=FLOAT_AGREEMENT)


def test_common_lyapunov_infeasible_below_spectral_radius_squared() -> None:
    # lam < rho^2 = 0.25: impossible for every P.
    assert certify.find_common_lyapunov(rotation_family(0.5), lam=0.2) is None


def test_jsr_upper_bound_from_P() -> None:
    b = certify.jsr_bounds(rotation_family(0.5), max_length=4, P=np.eye(2))
    assert b.upper_P == pytest.approx(0.5, rel=FLOAT_AGREEMENT)
    assert b.lower == pytest.approx(0.5, rel=FLOAT_AGREEMENT)
    assert b.passed


def test_jsr_refuses_huge_enumeration() -> None:
    with pytest.raises(ValueError, match="products"):
        certify.jsr_bounds(rotation_family(0.5), max_length=40)


# --------------------------------------------------------------- mean square


@pytest.mark.parametrize(
    ("a", "p", "expected"),
    [
        # mode 1 unstable (|1.2| > 1) yet mean-square stable: 0.5*1.44 + 0.5*0.25
        ((1.2, 0.5), (0.5, 0.5), 0.845),
        # mode 1 stable, mode 2 unstable, and mean-square unstable: 0.5*0.25 + 0.5*2.25
        ((0.5, 1.5), (0.5, 0.5), 1.25),
        # rarely visited unstable mode: 0.9*0.81 + 0.1*4 = 1.129 -> unstable
        ((0.9, 2.0), (0.9, 0.1), 1.129),
    ],
)
def test_mean_square_scalar(a: tuple[float, float], p: tuple[float, float], expected: float) -> None:
    Acls = {1: np.array([[a[0]]]), 2: np.array([[a[1]]])}
    res = certify.mean_square_stability(Acls, {1: p[0], 2: p[1]})
    assert res.spectral_radius == pytest.approx(expected, rel=FLOAT_AGREEMENT)
    assert res.passed == (expected < 1)


@pytest.mark.parametrize("a", [0.6, 0.8])
def test_mean_square_golden_pair_closed_form(a: float) -> None:
    # Both modes stable; mean-square stable at a = 0.6 (rho 0.821), not at 0.8 (1.460).
    expected = a**2 * (5 + math.sqrt(17)) / 4
    res = certify.mean_square_stability(golden_pair(a), {1: 0.5, 2: 0.5})
    assert res.spectral_radius == pytest.approx(expected, rel=FLOAT_AGREEMENT)
    assert res.passed == (expected < 1)
    assert "dense" in res.method  # n = 2 <= MSS_DENSE_MAX_DIM


def test_mean_square_large_dimension_uses_operator_and_agrees() -> None:
    # 15 copies of the golden pair (30 states > MSS_DENSE_MAX_DIM), hidden by a random similarity:
    # the MSS operator conjugates by T (x) T, so rho is unchanged.
    a = 0.6
    n_blocks = 15
    rng = np.random.default_rng(5)
    T = np.eye(2 * n_blocks) + 0.1 * rng.standard_normal((2 * n_blocks, 2 * n_blocks))
    Tinv = np.linalg.inv(T)
    fam = {d: Tinv @ np.kron(np.eye(n_blocks), A) @ T for d, A in golden_pair(a).items()}
    res = certify.mean_square_stability(fam, {1: 0.5, 2: 0.5})
    assert "ARPACK" in res.method
    assert res.spectral_radius == pytest.approx(a**2 * (5 + math.sqrt(17)) / 4, rel=ARPACK_AGREEMENT)


def test_mean_square_rejects_bad_probabilities() -> None:
    with pytest.raises(ValueError, match="sum"):
        certify.mean_square_stability(golden_pair(0.5), {1: 0.5, 2: 0.6})
    with pytest.raises(ValueError, match="delays"):
        certify.mean_square_stability(golden_pair(0.5), {1: 1.0})


# ------------------------------------------------------- float vs exact Lyapunov


def _rig_sized_problem(n: int, seed: int, lam: float) -> tuple[dict[int, np.ndarray], np.ndarray]:
    """Three closed loops sharing a valid P, with badly scaled states (see test_exact)."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    fam0 = {}
    for d in (1, 2, 3):
        # Contractions in the 2-norm by 0.9*sqrt(lam): P0 = I works for all.
        Ud, _ = np.linalg.qr(rng.standard_normal((n, n)))
        fam0[d] = 0.9 * math.sqrt(lam) * Ud @ np.diag(rng.uniform(0.2, 1.0, n)) @ Q.T
    s = 10.0 ** rng.uniform(-3.0, 1.5, n)
    fam = badly_scaled(fam0, s)
    return fam, np.diag(1.0 / s**2)


def test_float_and_exact_lyapunov_agree_on_rig_sized_problem() -> None:
    lam = math.exp(-2 * 14.4 * 0.02)
    fam, P = _rig_sized_problem(21, seed=11, lam=lam)
    lam_q = exact.decay_factor_lower_bound(14.4, 0.02)
    f = certify.lyapunov_check_float(fam, P, lam)
    e = certify.lyapunov_check_exact(fam, P, lam_q)
    assert f.passed and e.passed
    assert all(c < math.sqrt(lam) for c in f.contraction.values())
    # Claiming a factor below the largest rho^2 must fail both (no P can work).
    rho = max(certify.spectral_radii(fam).values())
    assert not certify.lyapunov_check_float(fam, P, 0.99 * rho**2).passed
    bad = certify.lyapunov_check_exact(fam, P, 0.99 * rho**2)
    assert not bad.passed
    assert bad.p_positive_definite


# ------------------------------------------------------------------ observer


def _simulate_observer_loop(A, B, C, F, L, delays, psi0, psihat0):
    """Brute force: run docs/method.md §4.3 literally and record (Psi_k, Psi_k - Psihat_k)."""
    psi, psihat = psi0.copy(), psihat0.copy()
    r_prev = -F @ psihat
    traj = [np.concatenate([psi, psi - psihat])]
    for d in delays:
        psi = A[d] @ psi + B[d] @ r_prev
        y = C @ psi
        n = psi.size
        psihat = (np.eye(n) - L[d] @ C) @ (A[d] @ psihat + B[d] @ r_prev) + L[d] @ y
        r_prev = -F @ psihat
        traj.append(np.concatenate([psi, psi - psihat]))
    return traj


def _small_observer_problem():
    rng = np.random.default_rng(2)
    n, m, p = 4, 1, 2
    A = {d: rng.standard_normal((n, n)) * 0.6 for d in (1, 2, 3)}
    B = {d: rng.standard_normal((n, m)) for d in (1, 2, 3)}
    C = rng.standard_normal((p, n))
    F = 0.1 * rng.standard_normal((m, n))
    L = {d: 0.2 * rng.standard_normal((n, p)) for d in (1, 2, 3)}
    return A, B, C, F, L


def test_observer_closed_loop_matches_simulation_under_switching() -> None:
    A, B, C, F, L = _small_observer_problem()
    loops = certify.observer_closed_loops(A, B, C, F, L)
    rng = np.random.default_rng(9)
    delays = [int(x) for x in rng.choice([1, 2, 3], 12)]
    psi0, psihat0 = rng.standard_normal(4), rng.standard_normal(4)
    traj = _simulate_observer_loop(A, B, C, F, L, delays, psi0, psihat0)
    z = traj[0]
    for k, d in enumerate(delays):
        z = loops[d] @ z  # transition k -> k+1 uses d_k (known to the estimator at k+1)
        np.testing.assert_allclose(z, traj[k + 1], rtol=1e-10, atol=1e-12)


def test_observer_scalar_radii_by_hand() -> None:
    # Scalars: controller block a - b f, estimator block (1 - l c) a.
    A, B, C = {1: np.array([[1.5]])}, {1: np.array([[1.0]])}, np.array([[2.0]])
    F, L = np.array([[1.0]]), {1: np.array([[0.4]])}
    chk = certify.observer_in_loop(A, B, C, F, L)
    assert chk.controller_radii[1] == pytest.approx(0.5)
    assert chk.estimator_radii[1] == pytest.approx(abs((1 - 0.8) * 1.5))
    assert chk.radii[1] == pytest.approx(0.5)
    assert chk.passed and chk.switching_certified


def test_observer_switching_certificate_composed_from_blocks() -> None:
    # Controller and estimator families are rotation families (common P = I);
    # coupling B F is non-zero, so kappa must be found.
    rot = rotation_family(0.5)
    A = dict(rot)
    B = {d: np.array([[1.0], [0.5]]) for d in rot}
    F = np.array([[0.05, -0.02]])
    C = np.eye(2)
    # Choose L so that (I - L C) A = 0.5 A: L = 0.5 I.
    L = {d: 0.5 * np.eye(2) for d in rot}
    chk = certify.observer_in_loop(A, B, C, F, L, lam=1.0)
    assert chk.passed
    assert chk.switching_certified
    assert chk.block_weight is not None
    Pc = sla.block_diag(
        certify.find_common_lyapunov({d: A[d] - B[d] @ F for d in rot}, 1.0),
        chk.block_weight * certify.find_common_lyapunov({d: 0.5 * A[d] for d in rot}, 1.0),
    )
    loops = certify.observer_closed_loops(A, B, C, F, L)
    assert certify.lyapunov_check_float(loops, Pc, 1.0).passed


def test_observer_switching_not_certified_when_estimator_family_switches_unstably() -> None:
    # Estimator error family (I - L C) A = golden pair: stable per delay, not under switching.
    g = golden_pair(0.8)
    A = g
    B = {d: np.zeros((2, 1)) for d in g}
    F = np.zeros((1, 2))
    C = np.zeros((1, 2))
    L = {d: np.zeros((2, 1)) for d in g}
    chk = certify.observer_in_loop(A, B, C, F, L)
    assert chk.passed  # per delay: rho = 0.8
    assert not chk.switching_certified


# --------------------------------------------------------------- out of grid


def test_out_of_grid_radii_and_contraction() -> None:
    Acls = {0: np.diag([0.5, -0.7]), 4: np.diag([1.1, 0.2])}
    chk = certify.out_of_grid_radii(Acls, P=np.eye(2))
    assert chk.radii == pytest.approx({0: 0.7, 4: 1.1})
    assert chk.contraction == pytest.approx({0: 0.7, 4: 1.1})
    assert not chk.passed


def test_spectral_radius_check_against_claimed_rate() -> None:
    fam = {1: np.diag([0.5, 0.1])}
    assert certify.spectral_radius_check(fam, lam=0.3).passed  # 0.5 < sqrt(0.3) = 0.548
    assert not certify.spectral_radius_check(fam, lam=0.2).passed  # 0.5 > 0.447


def test_jsr_length_shrinks_to_the_enumeration_budget() -> None:
    """7 delays (N = 8): sum_{l<=6} 7^l / l = 23715 > 20000, sum_{l<=5} = 4107, so length 5."""
    assert sum(7**l / l for l in range(1, 7)) > certify.JSR_MAX_WORDS >= sum(7**l / l for l in range(1, 6))
    assert certify.jsr_affordable_length(7, 6) == 5
    assert certify.jsr_affordable_length(3, 6) == 6
    rng = np.random.default_rng(0)
    fam = {d: 0.3 * rng.standard_normal((2, 2)) for d in range(1, 8)}
    b = certify.jsr_bounds(fam, max_length=certify.jsr_affordable_length(7, 6))
    rho_each = max(np.max(np.abs(np.linalg.eigvals(A))) for A in fam.values())
    assert b.lower >= rho_each * (1 - FLOAT_AGREEMENT)  # products of length 1 include each matrix
    assert b.lower <= b.upper * (1 + FLOAT_AGREEMENT)
