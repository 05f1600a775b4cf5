"""The interior-point solver's svec Schur assembly against the vec-coordinate one and brute force.

Expected values: ``MarginSDP._schur_vec`` (the former all-GEMM assembly in
vec coordinates, reduced to svec afterwards) and, independently of both, the
definition ``H[a, b] = <W^-1 G_a W^-1, G_b>`` evaluated basis vector by basis
vector from the linear map G itself (via ``_slacks``), on random data.
"""

from __future__ import annotations

import numpy as np
import pytest

from maglevctl.remote.lmi_ipm import MarginSDP

#: Both assemblies sum the same products in other orders (BLAS blocking,
#: vectorised inner products): rounding of a sum of ~10 terms of size |H|.
SCHUR_REL_TOL = 1e-12


def _problem(n: int, m: int, p: int, seed: int):
    rng = np.random.default_rng(seed)
    prob = MarginSDP([0.3 * rng.standard_normal((n, n)) for _ in range(p)],
                     [rng.standard_normal((n, m)) for _ in range(p)])

    def spd(k):
        G = rng.standard_normal((k, k))
        return G @ G.T + k * np.eye(k)

    Vs = [spd(2 * n) for _ in range(p)] + [spd(n), np.array([[1.7]])]
    return prob, Vs


@pytest.mark.parametrize("n,m,p", [(1, 1, 1), (4, 2, 3), (7, 3, 2)])
def test_svec_schur_equals_the_definition(n, m, p):
    prob, Vs = _problem(n, m, p, seed=n)
    lam = 0.7
    H = prob._schur(Vs, lam)
    # Brute force: G(e_a) for every coordinate a, then <V G_a V, G_b> over the blocks.
    zero = prob._slacks(np.zeros(prob.nv), lam)
    G = []
    for a in range(prob.nv):
        e = np.zeros(prob.nv)
        e[a] = 1.0
        G.append([z - s for z, s in zip(zero, prob._slacks(e, lam))])  # G(e) = h - S(e) - (h - S(0))
    ref = np.array([[sum(float(np.sum((V @ Ga @ V) * Gb)) for V, Ga, Gb in zip(Vs, G[a], G[b]))
                     for b in range(prob.nv)] for a in range(prob.nv)])
    np.testing.assert_allclose(H, ref, rtol=0, atol=SCHUR_REL_TOL * np.max(np.abs(ref)))


def test_svec_schur_equals_the_vec_assembly():
    prob, Vs = _problem(12, 4, 3, seed=3)
    H, ref = prob._schur(Vs, 0.55), prob._schur_vec(Vs, 0.55)
    np.testing.assert_allclose(H, ref, rtol=0, atol=SCHUR_REL_TOL * np.max(np.abs(ref)))


def test_a_process_forked_after_the_parallel_kernel_can_run_it():
    # The per-delay searches fork workers after the common search ran the
    # kernel; with GNU OpenMP as numba's threading layer the child would die.
    import os

    prob, Vs = _problem(5, 2, 2, seed=1)
    H = prob._schur(Vs, 0.6)
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        ok = np.allclose(prob._schur(Vs, 0.6), H, rtol=0, atol=SCHUR_REL_TOL * np.max(np.abs(H)))
        os._exit(0 if ok else 3)
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, f"forked child ended with status {status}"
