"""domain.linalg.frequency_peak against the definition: the largest singular value of
C (e^{jwT} I - A)^-1 E + D, solved and decomposed at every frequency of a dense grid."""

from __future__ import annotations

import numpy as np
import pytest

from maglevctl.domain import linalg
from maglevctl.domain.linalg import frequency_peak

T = 0.02


def _brute_peak(A, E, C, D, points=20000):
    w = np.linspace(0.0, np.pi / T, points)
    z = np.exp(1j * w * T)
    n = A.shape[0]
    return max(np.linalg.svd(C @ np.linalg.solve(zk * np.eye(n) - A, E) + D, compute_uv=False)[0] for zk in z)


def _stable(rng, n, radius=0.95):
    A = rng.standard_normal((n, n))
    return A * radius / np.max(np.abs(np.linalg.eigvals(A)))


@pytest.mark.parametrize(("n_w", "n_z"), [(1, 3), (2, 3), (1, 1)])
def test_peak_matches_a_dense_sweep_of_the_definition(n_w, n_z):
    rng = np.random.default_rng(7 + n_w + n_z)
    A = _stable(rng, 12)
    E, C, D = rng.standard_normal((12, n_w)), rng.standard_normal((n_z, 12)), rng.standard_normal((n_z, n_w))
    peak, w_peak, dc = frequency_peak(A, E, C, D, T)
    ref = _brute_peak(A, E, C, D)
    assert peak >= ref * (1 - 1e-6)  # the refined peak is at least the dense grid's (a lower bound of the norm)
    assert peak <= ref * (1 + 1e-3)  # and the dense grid is within its spacing of the true peak
    G0 = C @ np.linalg.solve(np.eye(12) - A, E) + D
    assert dc == pytest.approx(np.linalg.svd(G0, compute_uv=False)[0], rel=1e-10)


def test_defective_matrix_takes_the_solve_path_and_agrees():
    """A Jordan block (no eigenvector basis): the eigendecomposition route is refused for its
    conditioning, and the resolvent is solved instead."""
    n = 6
    A = 0.9 * np.eye(n) + np.diag(np.ones(n - 1), 1)  # one eigenvalue 0.9 of multiplicity 6, defective
    D = np.zeros((1, 1))
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    E = np.zeros((n, 1))
    E[-1, 0] = 1.0
    assert np.linalg.cond(np.linalg.eig(A)[1]) > linalg.SWEEP_EIGVEC_COND_MAX
    peak, _, dc = frequency_peak(A, E, C, D, T)
    # C (zI - A)^-1 E = 1 / (z - 0.9)^6: its peak is at z = 1
    assert dc == pytest.approx(1.0 / 0.1 ** 6, rel=1e-9)
    assert peak == pytest.approx(dc, rel=1e-9)
