"""Tests of the local closed loop (maglevctl.local.closed_loop).

Expected values come from step-by-step simulation of the plant and the
controllers as separate systems (the definition of the loop), not from the
block formula under test.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests._rig import DELAYS, N, T0, paper_rig
from maglevctl.local.closed_loop import decay_rate, local_closed_loop, spectral_radius, static_offset
from maglevctl.domain.errors import DesignError

#: Simulation and block formula do the same float operations in another order.
SIM_REL_TOL = 1e-10


def _simulate(Ad, Bd, C, ctrls, x0, xc0, r_seq):
    """Plant and controllers simulated separately, e = r - y, v = Cc Xc + Dc e."""
    x, xc = x0.copy(), [z.copy() for z in xc0]
    ys = []
    for r in r_seq:
        y = C @ x
        ys.append(y)
        e = r - y
        v = np.array([(Cc @ z + Dc @ e[[i]]).item() for i, ((_, _, Cc, Dc), z) in
                      enumerate(zip(ctrls, xc))])
        xc = [Ac @ z + Bc @ e[[i]] for i, ((Ac, Bc, _, _), z) in enumerate(zip(ctrls, xc))]
        x = Ad @ x + Bd @ v
    return np.array(ys), x, xc


def test_block_formula_matches_separate_simulation():
    rig = paper_rig()
    loop = local_closed_loop(rig.Ad, rig.Bd, rig.C, rig.controllers)
    rng = np.random.default_rng(1)
    x0 = rng.standard_normal(9) * 1e-3
    xc0 = [rng.standard_normal(c[0].shape[0]) for c in rig.controllers]
    r_seq = rng.standard_normal((25, 3))
    ys, xN, xcN = _simulate(rig.Ad, rig.Bd, rig.C, rig.controllers, x0, xc0, r_seq)
    chi = np.concatenate([x0, *xc0])
    for k, r in enumerate(r_seq):
        np.testing.assert_allclose(loop.C0 @ chi, ys[k], rtol=SIM_REL_TOL, atol=1e-12)
        chi = loop.A0 @ chi + loop.B0 @ r
    ref = np.concatenate([xN, *xcN])
    assert np.linalg.norm(chi - ref) <= SIM_REL_TOL * np.linalg.norm(ref)
    assert loop.A0.shape == (18, 18) and loop.controller_orders == (3, 3, 3)


def test_rig_local_loop_is_stable():
    """docs/method.md §7 exp. 2: the geometric model's local-only loop is stable.

    The paper's printed controllers (31) give rho ~ 0.93 (docs/method.md §7); the H-infinity controllers
    at 1.01 gamma_opt give 0.898 (its slowest mode is a real plant-side mode,
    not the controller pole near z = -1, which moves with the gamma backoff).
    """
    rig = paper_rig()
    loop = local_closed_loop(rig.Ad, rig.Bd, rig.C, rig.controllers)
    rho = spectral_radius(loop.A0)
    assert 0.85 < rho < 0.95
    assert decay_rate(rho, T0) == pytest.approx(-np.log(rho) / T0)
    assert N * T0 == pytest.approx(0.02) and DELAYS == (1, 2, 3)


def test_static_offset_matches_long_simulation():
    """Offset for the 8.5 g coin at the centre (a heave force), vs. simulation."""
    rig = paper_rig()
    loop = local_closed_loop(rig.Ad, rig.Bd, rig.C, rig.controllers)
    w = np.array([-0.0085 * 9.81, 0.0, 0.0])  # weight of the coin, downward [N]
    y_ss = static_offset(loop, rig.Ed, w)
    chi = np.zeros(18)
    E0 = np.vstack([rig.Ed, np.zeros((9, 3))])
    for _ in range(3000):  # rho^3000 ~ 1e-140
        chi = loop.A0 @ chi + E0 @ w
    np.testing.assert_allclose(y_ss, loop.C0 @ chi, rtol=1e-9)
    assert np.all(np.abs(y_ss) > 0)  # no integrator: an offset remains


def test_hand_examples():
    # x+ = 0.5 x + u, y = x, static controller v = 2 e: x+ = 0.5x - 2x + 2r = -1.5 x + 2 r
    loop = local_closed_loop(np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]]),
                             [(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[2.0]]))])
    np.testing.assert_allclose(loop.A0, [[-1.5]])
    np.testing.assert_allclose(loop.B0, [[2.0]])
    assert spectral_radius(loop.A0) == pytest.approx(1.5)
    with pytest.raises(DesignError, match="unstable"):
        static_offset(loop, np.array([[1.0]]), np.array([1.0]))
    # v = 0.5 e: x+ = 0.5x - 0.5x + ... = 0 * x + w  -> y_ss = w
    loop2 = local_closed_loop(np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]]),
                              [(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[0.5]]))])
    np.testing.assert_allclose(static_offset(loop2, np.array([[1.0]]), np.array([3.0])), [3.0])
    assert decay_rate(np.exp(-1.0), 0.5) == pytest.approx(2.0)
    assert decay_rate(0.0, 1.0) == float("inf")


def test_shape_errors():
    with pytest.raises(DesignError, match="Bd must be"):
        local_closed_loop(np.eye(2), np.ones((2, 2)), np.ones((1, 2)),
                          [(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1)))])
