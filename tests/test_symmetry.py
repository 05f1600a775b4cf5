"""The cyclic-symmetry split of the lifted LMI (core/symmetry.py) against the full problem.

Expected values come from the unsplit LMI on the same lifted pairs (the
reference), from numpy on the assembled gain, and from the group's character
theory: for C_n the real frequency blocks k = 0..n//2 carry the references
with multiplicities 1, 2, ..., 2, (1 if n is even).
"""

from __future__ import annotations

import numpy as np
import pytest

from maglevctl.remote.lmi import certified_decay, design_common_gain
from maglevctl.remote.symmetry import cyclic_blocks, lifted_rotation
from maglevctl.io.specs import validate_spec
from maglevctl.remote.family import lift_design, symmetry_blocks
from maglevctl.local.design import local_loop_of
from maglevctl.local.stage import run_design_local

T = 4 * 0.005


def _generated(n: int, jitter: float = 0.0, deployable: bool = True):
    from maglevctl.plant.generator import PolygonOptions, polygon_plant
    from maglevctl.domain.spec.load import LoadedSpec

    import yaml

    from maglevctl.domain.spec.load import sha256_text

    mapping = polygon_plant(PolygonOptions(n=n, N=4, jitter=jitter, seed=1))
    if not deployable:
        mapping.setdefault("remote_design", {})["deployable"] = False
    text = yaml.safe_dump(mapping, sort_keys=False)
    spec = validate_spec(mapping)
    loaded = LoadedSpec(spec=spec, path=None, text=text, sha256=sha256_text(text))
    design = run_design_local(loaded).design
    loop = local_loop_of(spec, design)
    return spec, design, loop, lift_design(spec, loop)


@pytest.fixture(scope="module")
def four():
    # The split is a property of the decay-rate LMI; the stages below write its gain (the deployable
    # design's requirements are tested on the rig, tests/test_deployable_rig.py).
    return _generated(4, deployable=False)


def test_blocks_are_an_exact_orthogonal_split(four):
    spec, design, loop, fam = four
    A, B = fam.pairs(False)
    blocks = symmetry_blocks(spec, design, loop, fam, False)
    assert blocks is not None
    assert blocks.frequencies and sorted(blocks.frequencies) == [0, 1, 2]
    # inputs: the regular representation of C4 over the reals = 1 + 2 + 1
    assert sorted((k, u.shape[1]) for k, u in zip(blocks.frequencies, blocks.U)) == [(0, 1), (1, 2), (2, 1)]
    Tm = np.hstack(blocks.T)
    np.testing.assert_allclose(Tm.T @ Tm, np.eye(Tm.shape[1]), atol=1e-12)
    assert Tm.shape == (A[1].shape[0],) * 2
    # a random block-diagonal gain assembles into one whose closed loop the split reproduces
    rng = np.random.default_rng(0)
    Fs = [rng.standard_normal((u.shape[1], t.shape[1])) for t, u in zip(blocks.T, blocks.U)]
    F = blocks.join_gain(Fs)
    for d in A:
        full = np.sort_complex(np.linalg.eigvals(A[d] - B[d] @ F))
        parts = np.sort_complex(np.concatenate([np.linalg.eigvals(a[d] - b[d] @ f)
                                                for (a, b), f in zip(blocks.split(A, B), Fs)]))
        np.testing.assert_allclose(full, parts, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("integral", [False, True])
def test_split_design_matches_the_full_lmi(four, integral):
    spec, design, loop, fam = four
    A, B = fam.pairs(integral)
    blocks = symmetry_blocks(spec, design, loop, fam, integral)
    tol = 0.1
    full = design_common_gain(A, B, T, tol=tol)
    split = design_common_gain(A, B, T, tol=tol, split=blocks)
    # Same optimum (the symmetric problem loses nothing), to the searches' tolerance.
    assert split.theta_max == pytest.approx(full.theta_max, abs=2 * tol)
    assert certified_decay(A, B, split.F, split.X, T) >= split.theta_used * (1 - 1e-6)
    for d in A:
        assert np.max(np.abs(np.linalg.eigvals(A[d] - B[d] @ split.F))) < np.exp(-split.theta_used * T)


@pytest.mark.slow
@pytest.mark.parametrize("n", [5, 6, 8])
def test_split_never_certifies_less_than_the_whole_lmi(n):
    """Issue 25: on 4 maglevs the split gave 21.7 (default kernels), 17.8 (Sandybridge) against the whole
    LMI's 26.59; .ci/run repeats this file under an emulated AVX2 kernel."""
    spec, design, loop, fam = _generated(n, deployable=False)
    A, B = fam.pairs(False)
    blocks = symmetry_blocks(spec, design, loop, fam, False)
    assert blocks is not None
    tol = 0.1
    full = design_common_gain(A, B, T, tol=tol, resolve=False)
    split = design_common_gain(A, B, T, tol=tol, split=blocks)
    assert split.theta_max >= full.theta_max - tol
    assert certified_decay(A, B, split.F, split.X, T) >= split.theta_used * (1 - 1e-6)


def test_block_bases_are_canonical_and_mix_no_physical_groups(four):
    """Each basis vector of a block lives in one component of the turn G (one physical group), and the
    basis is the same whichever orthonormal eigenbasis the eigensolver returns (a rotated input)."""
    from maglevctl.remote.symmetry import _canonical_basis, _components, lifted_rotation

    spec, design, loop, fam = four
    blocks = symmetry_blocks(spec, design, loop, fam, False)
    n = spec.n_actuators
    nc = design.local[0].A.shape[0]
    G, _ = lifted_rotation(n, loop.C0[:, [n, n + 2, n + 4]], nc)
    comps = _components(G)
    for t in blocks.T:
        for v in t.T:
            support = set(np.flatnonzero(np.abs(v) > 1e-12))
            assert any(support <= set(c) for c in comps)
    rng = np.random.default_rng(3)
    V = blocks.T[1][:, :4]
    Q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    np.testing.assert_allclose(_canonical_basis(V @ Q), _canonical_basis(V), atol=1e-12)


def test_jittered_platform_has_no_symmetry():
    spec, design, loop, fam = _generated(4, jitter=0.02)
    assert symmetry_blocks(spec, design, loop, fam, False) is None


def test_paper_rig_has_no_symmetry(triple_spec):
    from maglevctl.domain.spec.load import LoadedSpec

    design = run_design_local(LoadedSpec(spec=triple_spec, path=None, text="", sha256="")).design
    loop = local_loop_of(triple_spec, design)
    assert symmetry_blocks(triple_spec, design, loop, lift_design(triple_spec, loop), False) is None


def test_rotation_is_refused_when_the_gaps_do_not_turn_into_each_other():
    Cq = np.array([[1.0, 0.1, 0.0], [1.0, -0.05, 0.08], [1.0, -0.05, -0.09]])  # not a regular triangle
    assert lifted_rotation(3, Cq, 3) is None
    A = {1: np.diag([0.5, 0.6])}
    B = {1: np.array([[1.0], [0.0]])}
    G = np.array([[0.0, 1.0], [1.0, 0.0]])
    assert cyclic_blocks(A, B, G, np.eye(1)) is None  # G does not commute with A


def test_integral_action_on_an_over_actuated_platform_integrates_what_moves(four):
    """n = 4: the gaps y = K3 J q span 3 dimensions, so with one integrator per gap (s+ = s - y)
    one integrator never moves: the augmented pair has an eigenvalue 1 no gain can shift (PBH
    rank test).  The integrators accumulate the 3 orthonormal combinations that move instead."""
    from maglevctl.lifted.lifting import augment_integral

    spec, design, loop, fam = four
    n_psi = fam.A_star[1].shape[0]
    A_naive, B_naive = augment_integral(fam.A_star[1], fam.B_star[1], fam.C_star)
    m = A_naive.shape[0]
    pbh = np.linalg.svd(np.hstack([A_naive - np.eye(m), B_naive]), compute_uv=False)
    assert pbh[-1] < 1e-9 * pbh[0]  # uncontrollable at z = 1
    W = fam.C_int
    assert W is not None and W.shape == (3, 4)
    np.testing.assert_allclose(W @ W.T, np.eye(3), atol=1e-12)
    # W spans the outputs' range: projecting C* onto it loses nothing
    np.testing.assert_allclose(W.T @ W @ fam.C_star, fam.C_star, atol=1e-9 * np.abs(fam.C_star).max())
    A, B = fam.pairs(True)
    assert A[1].shape == (n_psi + 3, n_psi + 3)
    pbh = np.linalg.svd(np.hstack([A[1] - np.eye(n_psi + 3), B[1]]), compute_uv=False)
    assert pbh[-1] > 1e-8 * pbh[0]  # now controllable at z = 1 (~2e-7 of the largest; the naive pair below 1e-9)


def test_integral_design_on_four_maglevs_verifies_and_a_changed_C_int_does_not(four):
    """The n = 4 integral design passes verify; the same design with C_int's rows mixed (another
    orthonormal basis, so the controller would integrate other combinations) fails model_match."""
    import dataclasses

    from maglevctl.certify.stage import STATE_FEEDBACK_REQUIRED, verify_design
    from maglevctl.remote.stage import run_design_remote

    spec, design, loop, fam = four
    d = run_design_remote(spec, design, integral=True, per_delay=False).design
    assert d.remote.C_int is not None and d.remote.F.shape == (4, fam.A_star[1].shape[0] + 3)
    assert verify_design(d, "0" * 64, None, STATE_FEEDBACK_REQUIRED).passed
    c, s = np.cos(0.3), np.sin(0.3)
    Q = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    bad = dataclasses.replace(d, remote=dataclasses.replace(d.remote, C_int=Q @ d.remote.C_int))
    res = verify_design(bad, "0" * 64, None, STATE_FEEDBACK_REQUIRED)
    assert not res.passed and "model_match" in res.failed


def test_design_file_round_trips_C_int(four, tmp_path):
    import dataclasses

    from maglevctl.io.design_h5 import read_design, write_design
    from maglevctl.remote.stage import run_design_remote

    spec, design, loop, fam = four
    d = run_design_remote(spec, design, integral=True, per_delay=False).design
    write_design(tmp_path / "d.h5", d)
    back = read_design(tmp_path / "d.h5").remote
    np.testing.assert_array_equal(back.C_int, d.remote.C_int)
    plain = run_design_remote(spec, design, integral=False, per_delay=False).design
    write_design(tmp_path / "p.h5", dataclasses.replace(plain))
    assert read_design(tmp_path / "p.h5").remote.C_int is None


def _two_scalar_blocks():
    """Two decoupled scalar loops, each its own block: x1+ = 2 x1 + b1(d) u1, b1 in {1, 2}, and
    x2+ = 1.5 x2 + b2(d) u2, b2 in {1, 3}, T = 1.  For a scalar loop any p > 0 is a Lyapunov function, so
    a block's best common rate is -ln of min_f max_d |a - b_d f| (where the two lines cross zero with
    opposite signs): 2/3 for the first (f = 4/3), 3/4 for the second (f = 3/4).  The split's optimum is
    the smaller rate, ln(4/3) = 0.2877 1/s."""
    from maglevctl.remote.symmetry import SymmetryBlocks

    A = {1: np.diag([2.0, 1.5]), 2: np.diag([2.0, 1.5])}
    B = {1: np.diag([1.0, 1.0]), 2: np.diag([2.0, 3.0])}
    e = np.eye(2)
    blocks = SymmetryBlocks(n=2, frequencies=(0, 1), T=(e[:, :1], e[:, 1:]), U=(e[:, :1], e[:, 1:]))
    return A, B, blocks


def test_the_split_is_the_solve_at_a_rate_of_the_one_search():
    from maglevctl.remote.lmi import CHECK_REL_MARGIN

    A, B, blocks = _two_scalar_blocks()
    tol = 0.01
    res = design_common_gain(A, B, 1.0, tol=tol, split=blocks)
    assert res.split_fallback is None
    assert np.log(4 / 3) - tol <= res.theta_max <= np.log(4 / 3) * (1 + CHECK_REL_MARGIN)
    assert res.theta_max == design_common_gain(A, B, 1.0, tol=tol).theta_max  # the whole LMI's
    # every rate is solved block by block (both blocks at each probe), on the lattice of step tol
    asked = [s.theta for s in res.steps]
    assert asked[0::2] == asked[1::2]
    assert all(abs(th / tol - round(th / tol)) < 1e-9 for th in asked[:-2])  # the last: the backed-off re-solve
    assert certified_decay(A, B, res.F, res.X, 1.0) >= res.theta_used * (1 - 1e-6)
    np.testing.assert_allclose(res.F, np.diag(np.diag(res.F)), atol=0)  # the assembled gain is block diagonal


def test_a_split_that_doubts_its_answer_hands_the_design_to_the_whole_lmi():
    A, B, blocks = _two_scalar_blocks()

    class Doubting:
        def solves(self, A_stars, B_stars, T, solver, on_step):
            inner = blocks.solves(A_stars, B_stars, T, solver, on_step)
            inner.doubt = lambda tol: "block 1 looked wrong"
            return inner

    whole = design_common_gain(A, B, 1.0, tol=0.01)
    res = design_common_gain(A, B, 1.0, tol=0.01, split=Doubting())
    assert res.split_fallback == "block 1 looked wrong"
    assert res.theta_max == whole.theta_max and res.n_solves == whole.n_solves
    np.testing.assert_array_equal(res.F, whole.F)
