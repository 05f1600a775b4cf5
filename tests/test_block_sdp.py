"""BlockSDP's batched operators against their definitions, and its optimum against cvxpy + Clarabel.

Expected values: the LMIBlock definition ``S = C + sum (P X Q' + Q X P') +
sum (P M Q' + Q M' P') - t I`` evaluated block by block with plain numpy;
the adjoint and the Schur complement ``H[a, b] = sum_blocks <V A(e_a) V,
A(e_b)>`` built basis vector by basis vector; the optimum of the same
problem written in cvxpy and solved by Clarabel (an independent solver).
"""

from __future__ import annotations

import numpy as np
import pytest

from maglevctl.remote.lmi_ipm import BlockSDP, LMIBlock

#: Agreement of the batched operators with the per-block definition: the same sums in another
#: order, so rounding of values of order one.
OPERATOR_TOL = 1e-10

#: The two solvers' optima agree to their tolerances (ours: gap 1e-7 relative; Clarabel's defaults).
OPTIMUM_REL_TOL = 1e-5


def _random_blocks(rng, n: int, m: int) -> list[LMIBlock]:
    """Blocks of three sizes with 1-3 X terms (two of them sharing a Q, which BlockSDP merges), with and
    without M terms, one without margin."""
    blocks = []
    for k, tx, tm in [(4, 1, 0), (4, 3, 1), (4, 2, 1), (6, 2, 2), (6, 3, 0), (3, 1, 1)]:
        Q = rng.standard_normal((k, n))
        xt = [(rng.standard_normal((k, n)), Q if j < 2 else rng.standard_normal((k, n))) for j in range(tx)]
        mt = [(rng.standard_normal((k, m)), rng.standard_normal((k, n))) for _ in range(tm)]
        C = rng.standard_normal((k, k))
        blocks.append(LMIBlock(C + C.T + 2 * k * np.eye(k), tuple(xt), tuple(mt)))
    blocks.append(LMIBlock(5.0 * np.eye(n), ((-0.5 * np.eye(n), np.eye(n)),), (), margin=False))
    return blocks


def _definition(b: LMIBlock, X, M, t, constant=True):
    K = sum((P @ X @ Q.T for P, Q in b.x_terms), np.zeros_like(b.C))
    K = K + sum((P @ M @ Q.T for P, Q in b.m_terms), np.zeros_like(b.C))
    S = K + K.T - (t * np.eye(b.size) if b.margin else 0.0)
    return (b.C + S) if constant else S


@pytest.fixture(scope="module")
def problem():
    rng = np.random.default_rng(12)
    n, m = 4, 2
    return n, m, _random_blocks(rng, n, m), rng


def _basis(sdp: BlockSDP, a: int) -> np.ndarray:
    e = np.zeros(sdp.nv)
    e[a] = 1.0
    return e


def test_slacks_are_the_definition(problem):
    n, m, blocks, rng = problem
    sdp = BlockSDP(n, m, blocks)
    x = rng.standard_normal(sdp.nv)
    X, M, t = sdp._unpack(x)
    for S, b in zip(sdp.slacks(x), blocks):
        np.testing.assert_allclose(S, _definition(b, X, M, t), rtol=0, atol=OPERATOR_TOL * 10)


def test_adjoint_and_schur_are_the_definitions(problem):
    n, m, blocks, rng = problem
    sdp = BlockSDP(n, m, blocks)
    Zs, Vs = [], []
    for g in sdp.groups:
        R = rng.standard_normal((g.G, g.k, g.k))
        Zs.append(R + np.swapaxes(R, 1, 2))
        W = rng.standard_normal((g.G, g.k, g.k))
        Vs.append(W @ np.swapaxes(W, 1, 2))
    Z_of, V_of = {}, {}
    for g, Z, V in zip(sdp.groups, Zs, Vs):
        for j, i in enumerate(g.index):
            Z_of[i], V_of[i] = Z[j], V[j]
    A = []  # A(e_a) per block, without the constant
    for a in range(sdp.nv):
        X, M, t = sdp._unpack(_basis(sdp, a))
        A.append([_definition(b, X, M, t, constant=False) for b in blocks])
    adj = np.array([sum(np.vdot(A[a][i], Z_of[i]) for i in range(len(blocks))) for a in range(sdp.nv)])
    np.testing.assert_allclose(sdp._adjoint(Zs), adj, rtol=0, atol=OPERATOR_TOL * np.max(np.abs(adj)))
    H = np.array([[sum(np.vdot(V_of[i] @ A[a][i] @ V_of[i], A[c][i]) for i in range(len(blocks)))
                   for c in range(sdp.nv)] for a in range(sdp.nv)])
    np.testing.assert_allclose(sdp._schur(Vs), H, rtol=0, atol=OPERATOR_TOL * np.max(np.abs(H)))


def test_optimum_matches_cvxpy_clarabel(problem):
    cp = pytest.importorskip("cvxpy")
    n, m, blocks, _ = problem
    ours = BlockSDP(n, m, blocks).solve()
    assert ours.status == "optimal"
    X = cp.Variable((n, n), symmetric=True)
    M = cp.Variable((m, n))
    t = cp.Variable()
    cons = []
    for b in blocks:
        K = sum((P @ X @ Q.T for P, Q in b.x_terms), np.zeros((b.size, b.size)))
        K = K + sum((P @ M @ Q.T for P, Q in b.m_terms), np.zeros((b.size, b.size)))
        S = b.C + K + K.T - (t * np.eye(b.size) if b.margin else 0)
        cons.append(0.5 * (S + S.T) >> 0)
    prob = cp.Problem(cp.Maximize(t), cons)
    prob.solve(solver="CLARABEL")
    assert prob.status == "optimal"
    assert ours.t == pytest.approx(float(t.value), rel=OPTIMUM_REL_TOL)
    # and our point is feasible by the definition itself
    for b in blocks:
        S = _definition(b, ours.X, ours.M, ours.t if b.margin else 0.0)
        assert np.linalg.eigvalsh(S)[0] > -1e-9 * max(1.0, np.abs(S).max())


#: A block counted twice against two copies of it: the same steps in exact arithmetic, sums formed in
#: another order, so the iterates agree to rounding amplified over ~20 Newton steps.
MULTIPLICITY_REL_TOL = 1e-7


@pytest.mark.parametrize("decide", [False, True])
def test_a_block_of_multiplicity_two_is_two_copies_of_it(problem, decide):
    """LMIBlock.multiplicity: the copies' solve (operators, steps, stop) is the weighted one's."""
    from dataclasses import replace

    n, m, blocks, _ = problem
    copies = blocks[:2] + [blocks[2], blocks[2]] + blocks[3:5] + [blocks[5]] * 3 + blocks[6:]
    weighted = blocks[:2] + [replace(blocks[2], multiplicity=2)] + blocks[3:5] + [replace(blocks[5], multiplicity=3)] \
        + blocks[6:]
    a = BlockSDP(n, m, copies).solve(decide=decide)
    b = BlockSDP(n, m, weighted).solve(decide=decide)
    assert (a.status, a.iterations) == (b.status, b.iterations)
    assert b.t == pytest.approx(a.t, rel=MULTIPLICITY_REL_TOL)
    np.testing.assert_allclose(b.X, a.X, rtol=0, atol=MULTIPLICITY_REL_TOL * np.abs(a.X).max())
    np.testing.assert_allclose(b.M, a.M, rtol=0, atol=MULTIPLICITY_REL_TOL * np.abs(a.M).max())


def test_stop_infeasible_stops_only_an_infeasible_solve(problem):
    """``stop_infeasible`` (the Pareto table's failing rates): a feasible problem is solved along the same
    iterates to the same point, bit for bit; one with t* < 0 stops on the dual bound with t < 0."""
    n, m, blocks, _ = problem
    a = BlockSDP(n, m, blocks).solve()
    b = BlockSDP(n, m, blocks).solve(stop_infeasible=True)
    assert a.t > 0 and (a.status, a.iterations, a.t) == (b.status, b.iterations, b.t)
    assert np.array_equal(a.X, b.X) and np.array_equal(a.M, b.M)
    worse = blocks + [LMIBlock(-np.eye(2), (), ())]  # -I - t I >= 0: t* = -1
    full = BlockSDP(n, m, worse).solve()
    early = BlockSDP(n, m, worse).solve(stop_infeasible=True)
    assert full.t == pytest.approx(-1.0, rel=1e-6)
    assert early.status == "infeasible" and early.t < 0 and early.iterations <= full.iterations


def test_products_with_selector_qs_are_copies_bit_for_bit():
    """Blocks whose Qs place X or M in a block row (every deployable block's): the linear map, its
    adjoint and the Schur complement with the copies are those of the plain products, bit for bit."""
    rng = np.random.default_rng(3)
    n, m, k = 5, 2, 11
    E1 = np.zeros((k, n)); E1[:n] = np.eye(n)
    E2 = np.zeros((k, n)); E2[n:2 * n] = np.eye(n)
    blocks = []
    for _ in range(4):
        C = rng.standard_normal((k, k))
        blocks.append(LMIBlock(C + C.T + 4 * k * np.eye(k), ((rng.standard_normal((k, n)), E1),
                                                             (rng.standard_normal((k, n)), E2)),
                               ((rng.standard_normal((k, m)), E1),)))
    sel = BlockSDP(n, m, blocks)
    plain = BlockSDP(n, m, blocks)
    for g in plain.groups:  # the same group without the selector rows: every product a matmul
        g.x_rows = g.m_rows = None
        g.x_stacked, g.m_stacked = g.x_stacked[:3] + (None,), g.m_stacked[:3] + (None,)
    assert all(g.x_rows is not None and g.m_rows is not None for g in sel.groups)
    x = rng.standard_normal(sel.nv)
    W = rng.standard_normal((4, k, k))
    Vs = [W @ np.swapaxes(W, 1, 2)]
    Zs = [Vs[0] + np.eye(k)]
    for a, b in zip(sel._linear(x), plain._linear(x)):
        assert np.array_equal(a, b)
    assert np.array_equal(sel._adjoint(Zs), plain._adjoint(Zs))
    assert np.array_equal(sel._schur(Vs), plain._schur(Vs))


def test_the_step_rules_minimum_eigenvalue_is_eigvalsh_s_bit_for_bit():
    """lmi_ipm._min_eigenvalue (most matrices proven above a candidate by Cholesky) against eigvalsh of everything."""
    from maglevctl.remote.lmi_ipm import _min_eigenvalue

    rng = np.random.default_rng(5)
    for trial in range(40):
        stacks = []
        for k, g in ((7, 5), (12, 3), (3, 9)):
            A = rng.standard_normal((2, g, k, k))
            Y = 0.5 * (A + np.swapaxes(A, -1, -2)) * rng.uniform(0.01, 3.0) + rng.uniform(-1.0, 6.0) * np.eye(k)
            stacks.append(Y)
        expect = min(0.0, min(float(np.min(np.linalg.eigvalsh(Y)[..., 0])) for Y in stacks))
        assert _min_eigenvalue(stacks) == expect  # exactly
    pd = [np.broadcast_to(np.eye(4), (2, 3, 4, 4)).copy()]
    assert _min_eigenvalue(pd) == 0.0


def _margin_lmi_as_blocks(A_list, B_list, lam: float) -> list[LMIBlock]:
    """MarginSDP's problem written as LMIBlocks (lmi_ipm's module docstring): per pair
    ``[[lam X, (A X - B M)'], [A X - B M, X]] - t I >= 0``, then ``I - X >= 0`` and ``tr X - 1/2 >= 0``
    (TRACE_FLOOR), the last two without margin."""
    from maglevctl.remote.lmi_ipm import TRACE_FLOOR

    n, m = B_list[0].shape
    E1 = np.vstack([np.eye(n), np.zeros((n, n))])
    E2 = np.vstack([np.zeros((n, n)), np.eye(n)])
    blocks = [LMIBlock(np.zeros((2 * n, 2 * n)), ((0.5 * lam * E1, E1), (E2 @ A, E1), (0.5 * E2, E2)),
                       ((-E2 @ B, E1),)) for A, B in zip(A_list, B_list)]
    blocks.append(LMIBlock(np.eye(n), ((-0.5 * np.eye(n), np.eye(n)),), (), margin=False))
    trace = tuple((0.5 * e[None, :], e[None, :]) for e in np.eye(n))  # e_i' X e_i summed: tr X
    blocks.append(LMIBlock(np.array([[-TRACE_FLOOR]]), trace, (), margin=False))
    return blocks


@pytest.mark.parametrize("lam", [0.8, 0.05])
def test_margin_sdp_and_block_sdp_reach_the_same_optimum(lam):
    """The two problems plugged into the one predictor-corrector (MarginSDP's structured slacks, adjoint
    and Schur complement; BlockSDP's general blocks) on the same LMI: the same optimal margin t*, to both
    solvers' tolerances (positive at lam = 0.8, negative, an infeasible rate, at lam = 0.05), and each
    point satisfies the LMIs with its own margin by the definition."""
    from maglevctl.remote.lmi_ipm import MarginSDP

    rng = np.random.default_rng(7)
    n, m, p = 3, 1, 2
    A_list = [0.5 * rng.standard_normal((n, n)) for _ in range(p)]
    B_list = [rng.standard_normal((n, m)) for _ in range(p)]
    margin = MarginSDP(A_list, B_list).solve(lam)
    blocks = _margin_lmi_as_blocks(A_list, B_list, lam)
    block = BlockSDP(n, m, blocks, x_start=0.75).solve()
    assert margin.status == block.status == "optimal"
    assert (margin.t > 0) == (lam == 0.8)
    assert block.t == pytest.approx(margin.t, rel=OPTIMUM_REL_TOL)
    for res in (margin, block):
        for b in blocks:
            S = _definition(b, res.X, res.M, res.t if b.margin else 0.0)
            assert np.linalg.eigvalsh(S)[0] > -1e-9 * max(1.0, np.abs(S).max())
