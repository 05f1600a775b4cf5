"""Lifted dual-rate model against brute-force fast-rate simulation (docs/method.md §4.1)."""

from __future__ import annotations

import numpy as np
import pytest

from tests._rig import DELAYS, N, paper_rig
from maglevctl.local.closed_loop import local_closed_loop
from maglevctl.lifted.lifting import augment_integral, lift_all, lift_dual_rate, output_map
from maglevctl.domain.errors import DesignError

#: Lifting and simulation sum the same terms in another order; A0^N B0 entries
#: reach 1e4 on the rig, so compare relative to the state norm.
LIFT_REL_TOL = 1e-10


def _fast_sim(A0, B0, N, d, chi, r_prev, r_new):
    """N fast steps: r_prev for the first d steps, then r_new (the delayed switch)."""
    for j in range(N):
        chi = A0 @ chi + B0 @ (r_prev if j < d else r_new)
    return chi


def _rig_loop():
    rig = paper_rig()
    return local_closed_loop(rig.Ad, rig.Bd, rig.C, rig.controllers)


@pytest.mark.parametrize("d", DELAYS)
def test_lifted_model_equals_fast_simulation(d):
    loop = _rig_loop()
    A_star, B_star = lift_dual_rate(loop.A0, loop.B0, N, d)
    assert A_star.shape == (21, 21) and B_star.shape == (21, 3)
    rng = np.random.default_rng(10 + d)
    for _ in range(5):
        chi = rng.standard_normal(18)
        r_prev, r_new = rng.standard_normal(3), rng.standard_normal(3)
        psi_next = A_star @ np.concatenate([chi, r_prev]) + B_star @ r_new
        ref = np.concatenate([_fast_sim(loop.A0, loop.B0, N, d, chi, r_prev, r_new), r_new])
        assert np.linalg.norm(psi_next - ref) <= LIFT_REL_TOL * np.linalg.norm(ref)


@pytest.mark.parametrize("N_, d", [(2, 1), (5, 1), (5, 2), (5, 4), (8, 7)])
def test_lifting_random_system_every_N(N_, d):
    rng = np.random.default_rng(100 * N_ + d)
    A0 = rng.standard_normal((5, 5)) / 2.5
    B0 = rng.standard_normal((5, 2))
    A_star, B_star = lift_dual_rate(A0, B0, N_, d)
    chi, rp, rn = rng.standard_normal(5), rng.standard_normal(2), rng.standard_normal(2)
    ref = np.concatenate([_fast_sim(A0, B0, N_, d, chi, rp, rn), rn])
    got = A_star @ np.concatenate([chi, rp]) + B_star @ rn
    assert np.linalg.norm(got - ref) <= LIFT_REL_TOL * np.linalg.norm(ref)


@pytest.mark.parametrize("d", [0, 4, -1])
def test_delay_outside_range_is_rejected(d):
    with pytest.raises(DesignError, match="1..N-1"):
        lift_dual_rate(np.eye(2), np.ones((2, 1)), 4, d)


def test_lift_all_and_integral_augmentation():
    loop = _rig_loop()
    models = lift_all(loop.A0, loop.B0, N, [3, 1, 2, 2])
    assert sorted(models) == [1, 2, 3] and models[2].d == 2 and models[2].N == N
    C_star = output_map(loop.C0, 3)
    A_aug, B_aug = augment_integral(models[2].A_star, models[2].B_star, C_star)
    assert A_aug.shape == (24, 24) and B_aug.shape == (24, 3)
    rng = np.random.default_rng(5)
    psi, s, r = rng.standard_normal(21), rng.standard_normal(3), rng.standard_normal(3)
    nxt = A_aug @ np.concatenate([psi, s]) + B_aug @ r
    # s_{k+1} = s_k - y_k, with y read from chi by C0 (hand-derived from docs/method.md §4.2)
    np.testing.assert_allclose(nxt[21:], s - loop.C0 @ psi[:18], rtol=1e-12)
    np.testing.assert_allclose(nxt[:21], models[2].A_star @ psi + models[2].B_star @ r)
    with pytest.raises(DesignError, match="empty"):
        lift_all(loop.A0, loop.B0, N, [])
