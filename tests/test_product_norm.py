"""certify.checks.product_norm_bound against the definition: every product of ``length`` members,
formed one by one, its P-norm ||W||_P = ||L' W L^-T||_2 (P = L L') from numpy's 2-norm."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from maglevctl.certify.checks import product_norm_bound


def _brute(A, P, length):
    Lt = np.linalg.cholesky(P).T
    best = 0.0
    for seq in itertools.product(sorted(A), repeat=length):
        W = np.eye(P.shape[0])
        for d in seq:
            W = A[d] @ W
        best = max(best, np.linalg.norm(Lt @ W @ np.linalg.inv(Lt), 2))
    return best ** (1.0 / length)


@pytest.mark.parametrize("length", [1, 2, 3, 4])
def test_bound_is_the_largest_p_norm_of_every_product(length):
    rng = np.random.default_rng(40 + length)
    n = 9
    A = {d: 0.3 * rng.standard_normal((n, n)) for d in (1, 2, 3)}
    M = rng.standard_normal((n, n))
    P = M @ M.T + n * np.eye(n)
    assert product_norm_bound(A, P, length) == pytest.approx(_brute(A, P, length), rel=1e-12)


def test_a_switching_unstable_pair_is_not_certified_at_any_length():
    """Two Schur-stable matrices whose product has spectral radius above 1: no length certifies
    them (the bound is at least the joint spectral radius, >= rho(A1 A2)^(1/2))."""
    A1 = np.array([[0.0, 2.0], [0.0, 0.0]]) + 0.1 * np.eye(2)
    A2 = np.array([[0.0, 0.0], [2.0, 0.0]]) + 0.1 * np.eye(2)
    rho_pair = max(abs(np.linalg.eigvals(A1 @ A2)))
    assert max(abs(np.linalg.eigvals(A1))) < 1 and max(abs(np.linalg.eigvals(A2))) < 1 and rho_pair > 1
    for length in (1, 2, 3, 4):
        bound = product_norm_bound({1: A1, 2: A2}, np.eye(2), length)
        assert bound > 1.0 and bound >= rho_pair ** 0.5 * (1 - 1e-12)  # here the alternating product attains it


@pytest.mark.parametrize("rate", [1.0, 0.9])
def test_switching_stability_keeps_the_product_norms_it_computed(rate):
    """SwitchingStability.product_norms (read by design-remote's scenario check for its severity) holds
    product_norm_bound's own value at every length the check computed, bit for bit."""
    from maglevctl.lifted.stability import PRODUCT_LENGTHS, switching_stability

    rng = np.random.default_rng(7)
    n = 6
    # spectral radius 0.3, but P = I contracts no product of up to PRODUCT_LENGTHS of them (large upper parts)
    A = {d: 0.3 * np.eye(n) + 3.0 * np.triu(rng.standard_normal((n, n)), 1) for d in (1, 2, 3)}
    st = switching_stability(A, np.eye(n), rate=rate)
    assert st.product_length is None and PRODUCT_LENGTHS in st.product_norms
    assert (st.lyapunov is None) == (rate < 1.0)
    for k, value in st.product_norms.items():
        assert value == product_norm_bound(A, np.eye(n), k)
