"""verify's ``robust`` bracket [k_proven, k_unstable] of the deployed loop (certify/robust_proof.py).

The expected values come from elsewhere: the joint loop is compared with the runtime controller run on
the fast-rate rebuild of a perturbed plant, and every counterexample is confirmed by a brute-force
simulation of the lifted loop (the rebuilt plant, the runtime controller, a periodic delay sequence).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from maglevctl.io.design_h5 import read_design

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def rig(paper_design, triple_spec):
    return triple_spec, read_design(paper_design)


def _scenario(spec, factors: dict[str, float], stretch: float = 1.0):
    """The scenario of labelled factors, its deviations from 1 scaled by ``stretch``."""
    from maglevctl.plant.uncertainty import UNCERTAIN_ACTUATOR_PARAMETERS, Scenario

    f = {p: np.array([1.0 + stretch * (factors[f"{p}[{a.name}]"] - 1.0) for a in spec.actuators])
         for p in UNCERTAIN_ACTUATOR_PARAMETERS}
    return Scenario("probe", f, 1.0 + stretch * (factors["mass"] - 1.0))


def _growth(spec, design, scenario, sequence, periods: int = 400) -> float:
    """Growth per period of the lifted loop under a periodic delay sequence, by simulation: the plant is
    the fast-rate rebuild of the perturbed spec, the controller the runtime's own step."""
    from maglevctl.certify.rebuild import simulate_lifted
    from maglevctl.domain.controllers import RemoteControllerState
    from maglevctl.plant.uncertainty import perturbed_spec

    fam = simulate_lifted(perturbed_spec(spec, scenario), design.local, design.remote.delays)
    st = RemoteControllerState(design.remote, design.kalman)
    psi = np.random.default_rng(7).standard_normal(fam.n_psi) * 1e-3
    norms = []
    for k in range(periods):
        d = sequence[k % len(sequence)]
        psi = fam.A_star[d] @ psi + fam.B_star[d] @ st.r_prev
        st.step(fam.C_star @ psi, d)
        norms.append(np.linalg.norm(np.concatenate([psi, st.psi_hat])))
    half = periods // 2
    return float((norms[-1] / norms[half - 1]) ** (1.0 / (periods - half)))


def _assert_deployed_loop_is_the_runtime(spec, design, scenario) -> None:
    """M(d; p) of the proof at the scenario equals the runtime controller closed around the fast-rate
    rebuild of the perturbed plant, for every delay."""
    from maglevctl.certify import robust_loop
    from maglevctl.certify.deployed import _drop_inert, runtime_joint_loops
    from maglevctl.certify.rebuild import simulate_lifted
    from maglevctl.plant.uncertainty import perturbed_spec

    loop = robust_loop.build_loop(spec, design, design.remote.delays)
    fam = simulate_lifted(perturbed_spec(spec, scenario), design.local, design.remote.delays)
    ref, fields, sizes = runtime_joint_loops(design.remote, design.kalman, fam.A_star, fam.B_star, fam.C_star)
    ref, _, _, _ = _drop_inert(ref, fields, sizes, fam.n_psi)
    got = robust_loop.deployed_loops(loop, scenario.as_vector())
    for d in design.remote.delays:
        np.testing.assert_allclose(got[d], ref[d], rtol=0, atol=1e-9 * np.max(np.abs(ref[d])))


def test_deployed_loop_is_the_runtime_on_the_rebuilt_perturbed_plant(rig):
    """M(d; p) of the proof equals the runtime controller closed around the fast-rate rebuild of the plant."""
    from maglevctl.plant.uncertainty import sample_scenarios

    spec, design = rig
    _assert_deployed_loop_is_the_runtime(spec, design, sample_scenarios(spec, 1, 11)[0])


def test_counterexample_just_above_k_unstable_grows_in_simulation(rig):
    """The reported destabilising vector: 3 % beyond it the simulated loop grows under the reported delay
    sequence, 3 % short of it it decays; the bracket and its width are reported."""
    from maglevctl.certify.robust_proof import robust_proof_check

    spec, design = rig
    res = robust_proof_check(spec, design)
    n = res.numbers
    names = [a.name for a in spec.actuators]
    # the rig gives K3, the positions and T0 no spread: they stay at nominal, and are listed
    assert n["vacuous"] is None and len(n["moving_parameters"]) == 16
    assert n["fixed_at_nominal"] == ([f"K3[{a}]" for a in names] + [f"x[{a}]" for a in names]
                                     + [f"y[{a}]" for a in names] + ["T0"])
    assert 0.0 < n["k_proven"] < n["k_unstable"]
    assert n["bracket_ratio"] == pytest.approx(n["k_unstable"] / n["k_proven"])
    assert n["sub_boxes"] >= 1
    seq = n["unstable_delay_sequence"]
    assert _growth(spec, design, _scenario(spec, n["unstable_factors"], 1.03), seq) > 1.0
    assert _growth(spec, design, _scenario(spec, n["unstable_factors"], 0.97), seq) < 1.0
    # the check is honest about what the rig reaches: below the gate's k, so it fails (informational)
    assert not res.passed and "k_proven" in res.numbers["problems"][0]
    assert res.method.startswith("PROVEN, output feedback, over the set")


def test_proven_box_holds_at_its_vertices(rig):
    """Spot check of soundness: at random vertices of the proven box the loop is stable under every
    delay sequence of length <= 3 (spectral radii of the products, numpy)."""
    from maglevctl.certify import robust_loop, robust_proof

    spec, design = rig
    m = robust_proof.robust_margin(spec, design)
    loop = robust_loop.build_loop(spec, design, design.remote.delays)
    rng = np.random.default_rng(3)
    seqs = robust_loop._sequences(loop.delays, 3)
    for _ in range(4):
        u = m.k_proven * np.sign(rng.standard_normal(16))
        g, _ = robust_loop._worst_growth(robust_loop.deployed_loops(loop, 1.0 + loop.box.sigma * u), seqs)
        assert g < 1.0


def test_fragile_gain_fails_the_gate(rig):
    """A gain scaled to just inside the nominal stability limit: k_unstable < 1 (confirmed by simulation),
    so k_proven < 1 and a gate requiring ``robust`` refuses it."""
    from maglevctl.certify import robust_loop, robust_proof
    from maglevctl.io.certificate import build_certificate

    spec, design = rig

    def scaled(a):
        return dataclasses.replace(design, remote=dataclasses.replace(design.remote, F=a * design.remote.F))

    def nominal_growth(a):
        d = scaled(a)
        loop = robust_loop.build_loop(spec, d, d.remote.delays)
        return robust_loop._worst_growth(robust_loop.deployed_loops(loop, np.ones(16)),
                                          robust_loop._sequences(loop.delays, 2))[0]

    lo, hi = 1.0, 4.0
    assert nominal_growth(lo) < 1.0 < nominal_growth(hi)
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if nominal_growth(mid) < 1.0 else (lo, mid)
    fragile = scaled(lo * 0.999)
    res = robust_proof.robust_proof_check(spec, fragile)
    n = res.numbers
    assert n["k_proven"] < 1.0 and n["k_unstable"] is not None and n["k_unstable"] < 1.0
    assert _growth(spec, fragile, _scenario(spec, n["unstable_factors"], 1.03), n["unstable_delay_sequence"]) > 1.0
    cert = build_certificate(maglevctl_version="0", design_sha256="0" * 64, plant_spec_sha256="0" * 64,
                             theta=1.0, T=0.02, lam=0.9, checks={"robust": res}, required=("robust",))
    assert cert["verdict"]["failed_required"] == ["robust"]


def test_vacuous_box_is_reported_and_refused(rig):
    """No spread, or an explicit linear model: nothing moves; the checks say so and fail, and the default
    gate does not claim robustness for such a spec (an explicit --require refuses it)."""
    from maglevctl.certify.robust_proof import robust_proof_check, vacuous_reason
    from maglevctl.certify.stage import DEFAULT_REQUIRED, ROBUSTNESS_CHECKS, robustness_gate
    from maglevctl.plant.model import platform_matrices

    triple_spec, design = rig
    still = triple_spec.model_copy(update={"uncertainty": type(triple_spec.uncertainty)()})
    assert "every spread" in vacuous_reason(still)
    assert set(ROBUSTNESS_CHECKS).isdisjoint(robustness_gate(still, DEFAULT_REQUIRED))
    res = robust_proof_check(still, design)
    assert not res.passed and res.numbers["vacuous"] and res.numbers["problems"][0].startswith("vacuous")
    m = platform_matrices(triple_spec)
    explicit = triple_spec.model_copy(update={"platform": triple_spec.platform.model_copy(update={
        "linear_model": {"A": m.A.tolist(), "B": m.B.tolist(), "C": m.C.tolist()}})})
    assert "linear_model" in vacuous_reason(explicit)
    assert vacuous_reason(triple_spec) is None
    assert robustness_gate(triple_spec, DEFAULT_REQUIRED) == DEFAULT_REQUIRED


def test_attenuation_rebuilds_the_performance_output(rig):
    """Nothing trusted: a design whose stored C_z was halved (the offset bound would halve with it) fails,
    and the rebuilt C_z is the gap y_i / K3_i (measured against the plant's own output map)."""
    from maglevctl.certify import deployed
    from maglevctl.certify.rebuild import simulate_lifted
    from maglevctl.plant.model import platform_matrices

    spec, design = rig
    fam = simulate_lifted(spec, design.local, design.remote.delays)
    Cz, D = deployed.performance_output(spec, fam, design.remote.E_w.shape[0], design.remote.E_w.shape[1])
    C = platform_matrices(spec).C
    K3 = np.array([a.K3 for a in spec.actuators])
    np.testing.assert_allclose(Cz[:, :C.shape[1]] * K3[:, None], C, rtol=1e-15)
    assert not np.any(D)
    halved = dataclasses.replace(design, remote=dataclasses.replace(design.remote, C_z=0.5 * design.remote.C_z))
    res = deployed.attenuation_check(spec, halved, fam)
    assert not res.passed and res.numbers["problems"][0].startswith("stored C_z differs")


def test_ball_enclosure_contains_the_plants_of_its_box(rig):
    """The enclosure the proof rests on: the lifted matrices of plants drawn inside a sub-box (by scipy's
    expm, in floating point) lie inside the arb balls computed for that sub-box."""
    from flint import arb_mat

    from maglevctl.certify import robust_balls, robust_loop

    spec, design = rig
    loop = robust_loop.build_loop(spec, design, design.remote.delays)
    rng = np.random.default_rng(5)
    lo, hi = -0.5 * np.ones(16), 0.3 * np.ones(16)
    AN, S_prev, S_new = robust_balls._enclosed_lifting(loop, lo, hi)
    n_chi = loop.n_chi
    for _ in range(3):
        u = rng.uniform(lo, hi)
        As, Bs = robust_loop._lifted_float(loop, 1.0 + loop.box.sigma * u)
        for d in loop.delays:
            assert AN.contains(arb_mat(As[d][:n_chi, :n_chi].tolist()))
            assert S_prev[d].contains(arb_mat(As[d][:n_chi, n_chi:].tolist()))
            assert S_new[d].contains(arb_mat(Bs[d][:n_chi, :].tolist()))


def _box(loop, lo_value: float, hi_value: float):
    moving = loop.box.sigma > 0
    return np.where(moving, lo_value, 0.0), np.where(moving, hi_value, 0.0)


def _within(ball, value: np.ndarray, tol: float) -> bool:
    """Every entry of ``value`` within the ball's radius of its midpoint, plus ``tol`` (for the float side's
    own rounding and truncation)."""
    mid = np.array([[float(x.mid()) for x in row] for row in ball.tolist()])
    rad = np.array([[float(x.rad()) for x in row] for row in ball.tolist()])
    return bool(np.all(np.abs(value - mid) <= rad + tol))


def test_lifting_slopes_enclose_finite_differences_of_the_float_lifting(rig):
    """The mean-value form's slopes: central differences of the float lifting (scipy's expm) at points drawn
    inside a sub-box lie inside the ball derivatives computed for that sub-box (to the differences' own
    truncation error)."""
    from flint import ctx

    from maglevctl.certify import robust_balls, robust_loop, robust_proof
    from maglevctl.certify.dual_balls import dual_inputs

    spec, design = rig
    loop = robust_loop.build_loop(spec, design, design.remote.delays)
    lo, hi = _box(loop, -0.2, 0.1)
    moving = [int(i) for i in np.flatnonzero(hi > lo)]
    old = ctx.prec
    ctx.prec = robust_proof.ARB_PREC
    try:
        f = robust_balls._box_factors(loop, lo, hi)
        fast = robust_balls._enclosed_fast(loop, f)
        _, _, _, pw, terms = robust_balls._lift(loop, fast.A0, fast.B0)
        slopes = robust_balls._lifting_slopes(loop, dual_inputs(f, loop.box.sigma, moving), moving, fast, pw, terms)
    finally:
        ctx.prec = old
    n_chi, h = loop.n_chi, 1e-5
    rng = np.random.default_rng(17)
    for i in rng.choice(moving, size=4, replace=False):
        u = rng.uniform(lo + h, hi - h)
        e = np.zeros_like(u)
        e[i] = h
        (Ap, Bp), (Am, Bm) = (robust_loop._lifted_float(loop, 1.0 + loop.box.sigma * (u + s * e)) for s in (1, -1))
        for d in loop.delays:
            dA, dB = (Ap[d] - Am[d]) / (2 * h), (Bp[d] - Bm[d]) / (2 * h)
            tol = 1e-6 * max(1.0, float(np.max(np.abs(dA))))
            assert _within(slopes[i].AN, dA[:n_chi, :n_chi], tol)
            assert _within(slopes[i].S_prev[d], dA[:n_chi, n_chi:], tol)
            assert _within(slopes[i].S_new[d], dB[:n_chi, :], tol)


def _assert_mean_value_encloses(spec, design) -> None:
    """``W'W - M(d; p)'W'W M(d; p)`` in the congruence ``Z(d)``, computed in floating point at plants drawn
    inside a sub-box (vertices and interior points), lies inside the ball matrix of the mean-value form
    for the sub-box (to 1e-9 of the matrix's size, the float side's rounding)."""
    from flint import ctx

    from maglevctl.certify import robust_balls, robust_loop, robust_proof

    loop = robust_loop.build_loop(spec, design, design.remote.delays)
    M = robust_loop.deployed_loops(loop, loop.box.base)
    W, how, _ = robust_balls._lyapunov_candidate(loop, design, M, robust_balls._slopes_float(loop))
    cert = robust_balls._certificate(loop, W, how)
    lo, hi = _box(loop, -0.01, 0.03)
    old = ctx.prec
    ctx.prec = robust_proof.ARB_PREC
    try:
        S = robust_balls._mean_value_S(loop, cert, lo, hi)
    finally:
        ctx.prec = old
    rng = np.random.default_rng(23)
    points = [np.where(rng.random(lo.size) < 0.5, lo, hi) for _ in range(3)] + [rng.uniform(lo, hi) for _ in range(3)]
    for u in points:
        Mp = robust_loop.deployed_loops(loop, loop.box.base + loop.box.sigma * u)
        for d in loop.delays:
            WZ = W @ cert.Z[d]
            K = W @ Mp[d] @ cert.Z[d]
            Sf = WZ.T @ WZ - K.T @ K
            assert _within(S[d], Sf, 1e-9 * float(np.max(np.abs(Sf))))


def test_mean_value_enclosure_contains_the_decrease_at_points_of_its_box(rig):
    """Soundness of the mean-value form on the rig (see _assert_mean_value_encloses)."""
    _assert_mean_value_encloses(*rig)


def test_mean_value_form_proves_a_box_the_direct_enclosure_cannot(rig):
    """On the rig at its reported k_proven the direct ball evaluation of the lifting fails and the mean-value
    form proves the box (the reason k_proven is no longer at the 1e-5 floor); the vertices of that box
    contract in floating point with the certificate's W (an independent evaluation by numpy)."""
    from flint import ctx

    from maglevctl.certify import robust_balls, robust_loop, robust_proof

    spec, design = rig
    m = robust_proof.robust_margin(spec, design)
    loop = robust_loop.build_loop(spec, design, design.remote.delays)
    M = robust_loop.deployed_loops(loop, np.ones(len(loop.box.sigma)))
    W, how, _ = robust_balls._lyapunov_candidate(loop, design, M, robust_balls._slopes_float(loop))
    assert how == m.common_candidate
    cert = robust_balls._certificate(loop, W, how)
    k = max(a["k"] for a in m.attempts if a["proved"] and a["sub_boxes"] == 1 and a["certificate"] == "common")
    lo, hi = _box(loop, -k, k)
    old = ctx.prec
    ctx.prec = robust_proof.ARB_PREC
    try:
        direct = robust_balls._box_margin(loop, cert, lo, hi, mean_value=False)[0]
        both = robust_balls._box_margin(loop, cert, lo, hi)[0]
    finally:
        ctx.prec = old
    assert both and not direct
    rng = np.random.default_rng(29)
    for _ in range(8):
        u = np.where(rng.random(lo.size) < 0.5, lo, hi)
        assert robust_balls._max_norm(W, list(robust_loop.deployed_loops(loop, 1.0 + loop.box.sigma * u).values())) < 1.0


def _affine_parts(spec, design, candidate: str | None = None):
    """The loop, a certificate and the affine one on it, made as robust_margin makes them: on the W that
    ``candidate`` (a RobustMargin's affine candidate text) names, or on the common function's W."""
    from maglevctl.certify import robust_affine, robust_balls, robust_loop

    loop = robust_loop.build_loop(spec, design, design.remote.delays)
    M = robust_loop.deployed_loops(loop, loop.box.base)
    slopes = robust_balls._slopes_float(loop)
    W, how, _ = robust_balls._lyapunov_candidate(loop, design, M, slopes)
    if candidate is not None:
        named = candidate.split("W: ", 1)[1]
        W, how = next((W, how) for W, how in [(W, how)] + robust_balls._candidate_list(loop, design, M) if how == named)
    cert = robust_balls._certificate(loop, W, how)
    aff = robust_affine._affine_certificate(loop, cert, M, slopes)
    if candidate is not None and candidate.startswith("parameter-dependent quadratic"):
        aff = robust_affine._quadratic_certificate(loop, aff)
    return loop, cert, aff


def _float_decrease(loop, aff, u) -> tuple[float, float]:
    """numpy, at one parameter vector: (smallest eigenvalue of P(u), smallest over the delays of the smallest
    eigenvalue of P(u) - M(d; u)' P(u) M(d; u)), P(u) = W'Q(u)W, both in W-coordinates (Q(u) and
    Q(u) - Mt'Q(u)Mt, Mt = W M W^-1: congruent, so the signs are those of P and S)."""
    from maglevctl.certify import robust_loop

    W = aff.base.W
    Wi = np.linalg.inv(W)
    Q = aff.Q_at(u)
    worst = np.inf
    for A in robust_loop.deployed_loops(loop, loop.box.base + loop.box.sigma * u).values():
        Mt = W @ A @ Wi
        S = Q - Mt.T @ Q @ Mt
        worst = min(worst, float(np.linalg.eigvalsh(0.5 * (S + S.T))[0]))
    return float(np.linalg.eigvalsh(Q)[0]), worst


def _search_direction(loop, m) -> np.ndarray:
    """The sign pattern of the reported destabilising vector (its u = (factor - base) / sigma)."""
    f = np.array([m.unstable_factors[lab] for lab in loop.box.labels])
    u = np.where(loop.box.sigma > 0, (f - loop.box.base) / np.where(loop.box.sigma > 0, loop.box.sigma, 1.0), 0.0)
    return np.sign(u)


def test_the_parameter_dependent_certificate_raises_k_proven_and_holds_at_the_vertices_of_its_box(rig):
    """On the rig the common function falls short and the parameter-dependent P(u) (quadratic in u: the rig's
    spreads move only A and B) proves more; at random vertices of the proven box and along the search's
    destabilising direction (both signs) P(u) > 0 and P(u) - M(d; u)'P(u)M(d; u) > 0 for every delay
    (numpy's eigenvalues), and the loop is stable under every delay sequence of length <= 3 (spectral radii
    of the products)."""
    from maglevctl.certify import robust_loop, robust_proof

    spec, design = rig
    m = robust_proof.robust_margin(spec, design)
    assert m.certificate == "quadratic" and m.candidate.startswith("parameter-dependent quadratic")
    assert m.k_proven == m.k_proven_affine and m.k_proven > m.k_proven_common > 0.0
    loop, _, aff = _affine_parts(spec, design, m.candidate)
    moving = loop.box.sigma > 0
    rng = np.random.default_rng(41)
    s = _search_direction(loop, m)
    points = [m.k_proven * s, -m.k_proven * s] + [m.k_proven * np.where(moving, np.sign(rng.standard_normal(16)), 0.0)
                                                 for _ in range(6)]
    seqs = robust_loop._sequences(loop.delays, 3)
    for u in points:
        p_min, s_min = _float_decrease(loop, aff, u)
        assert p_min > 0.0 and s_min > 0.0
        assert robust_loop._worst_growth(robust_loop.deployed_loops(loop, loop.box.base + loop.box.sigma * u), seqs)[0] < 1.0


def test_the_affine_enclosure_contains_the_decrease_at_points_of_its_box(rig):
    """Soundness of the affine form: Z'(P(u) - M(d; u)'P(u)M(d; u))Z computed by numpy at plants drawn inside an
    off-centre sub-box (vertices and interior points) lies inside the ball matrix the proof uses for that
    sub-box, and so do central differences of K = W M Z inside the second-order slopes."""
    from flint import ctx

    from maglevctl.certify import robust_affine, robust_balls, robust_loop, robust_proof

    spec, design = rig
    loop, cert, aff = _affine_parts(spec, design)
    lo, hi = _box(loop, -0.01, 0.04)
    old = ctx.prec
    ctx.prec = robust_proof.ARB_PREC
    try:
        S = robust_affine._affine_S(loop, aff, lo, hi)
        _, G = robust_balls._second_order_K_slopes(loop, cert, lo, hi)
    finally:
        ctx.prec = old
    rng = np.random.default_rng(43)
    points = [np.where(rng.random(lo.size) < 0.5, lo, hi) for _ in range(3)] + [rng.uniform(lo, hi) for _ in range(3)]
    W, h = cert.W, 1e-6
    for u in points:
        Mp = robust_loop.deployed_loops(loop, loop.box.base + loop.box.sigma * u)
        Q = aff.Q_at(u)
        for d in loop.delays:
            Y, K = W @ cert.Z[d], W @ Mp[d] @ cert.Z[d]
            Sf = Y.T @ Q @ Y - K.T @ Q @ K
            assert _within(S[d], Sf, 1e-9 * float(np.max(np.abs(Sf))))
        for i in rng.choice(16, size=3, replace=False):
            if not (lo[i] + h < u[i] < hi[i] - h):
                continue
            e = np.zeros(16)
            e[i] = h
            Mu, Ml = (robust_loop.deployed_loops(loop, loop.box.base + loop.box.sigma * (u + sg * e)) for sg in (1, -1))
            for d in loop.delays:
                g = W @ ((Mu[d] - Ml[d]) / (2 * h)) @ cert.Z[d]
                assert _within(G[d][i], g, 1e-6 * max(1.0, float(np.max(np.abs(g)))))


def test_the_quadratic_enclosure_contains_the_decrease_at_points_of_its_box(rig):
    """Soundness of the quadratic form (second-order Taylor form of K, the Q_ij terms, the third-order rest):
    Z'(P(u) - M(d; u)'P(u)M(d; u))Z by numpy at plants drawn inside an off-centre, uneven sub-box (vertices,
    interior points and the centre) lies inside the ball matrix the proof uses, on a second call too (the
    centre's cached parts)."""
    from flint import ctx

    from maglevctl.certify import robust_affine, robust_loop, robust_proof

    spec, design = rig
    loop, cert, aff = _affine_parts(spec, design)
    quad = robust_affine._quadratic_certificate(loop, aff)
    rng = np.random.default_rng(59)
    lo, hi = _box(loop, -0.02, 0.08)
    lo[rng.random(lo.size) < 0.3] = -0.08
    old = ctx.prec
    ctx.prec = robust_proof.ARB_PREC
    try:
        first = robust_affine._quadratic_S(loop, quad, lo, hi)
        again = robust_affine._quadratic_S(loop, quad, lo, hi)
    finally:
        ctx.prec = old
    points = [np.where(rng.random(lo.size) < 0.5, lo, hi) for _ in range(3)] + [rng.uniform(lo, hi) for _ in range(3)]
    W = cert.W
    for u in points + [0.5 * (lo + hi)]:
        Mp = robust_loop.deployed_loops(loop, loop.box.base + loop.box.sigma * u)
        Q = quad.Q_at(u)
        for d in loop.delays:
            Y, K = W @ cert.Z[d], W @ Mp[d] @ cert.Z[d]
            Sf = Y.T @ Q @ Y - K.T @ Q @ K
            for S in (first, again):
                assert _within(S[d], Sf, 1e-9 * float(np.max(np.abs(Sf))))


def test_the_parameter_dependent_certificate_fails_where_its_function_does_not_decrease(rig):
    """The proof must fail on a box holding a plant where the float decrease of the same P(u) (the certificate
    robust_margin chose: quadratic on the rig) fails: at the first of 4, 8, 12 times the proven k where some
    vertex (random, or the search's direction) has an eigenvalue of P(u) - M'P(u)M (or of P(u)) <= 0 by
    numpy (one must exist), the ball proof of that box is refused."""
    from flint import ctx

    from maglevctl.certify import robust_affine, robust_proof

    spec, design = rig
    m = robust_proof.robust_margin(spec, design)
    loop, _, aff = _affine_parts(spec, design, m.candidate)
    moving = loop.box.sigma > 0
    rng = np.random.default_rng(47)
    s = _search_direction(loop, m)
    signs = [s, -s] + [np.where(moving, np.sign(rng.standard_normal(16)), 0.0) for _ in range(16)]
    k = next(k for k in m.k_proven * np.array([4.0, 8.0, 12.0])
             if any(min(_float_decrease(loop, aff, k * v)) <= 0.0 for v in signs))
    lo, hi = _box(loop, -k, k)
    old = ctx.prec
    ctx.prec = robust_proof.ARB_PREC
    try:
        assert not robust_affine._affine_margin(loop, aff, lo, hi)[0]
    finally:
        ctx.prec = old


def test_the_scaled_dominance_test_proves_what_gershgorin_cannot_and_refuses_an_indefinite_matrix():
    """The positive-definiteness test of the proofs, against numpy's eigenvalues: a positive definite matrix
    with one heavy row (not diagonally dominant) is proved by the scaled test though plain Gershgorin fails; a
    ball around it is proved for every member only while the ball stays small; matrices with a negative
    eigenvalue (numpy) are refused by both tests."""
    from flint import arb, arb_mat

    from maglevctl.certify import robust_balls

    n = 6
    A = np.eye(n)
    A[0, 1:] = A[1:, 0] = 0.7
    A[0, 0] = 3.0  # row 0: 3 < 5 * 0.7, not dominant; positive definite (Schur complement 3 - 5 * 0.49 > 0)
    assert np.linalg.eigvalsh(A)[0] > 0.0
    S = arb_mat(A.tolist())
    assert not robust_balls._gershgorin_margin(S)[0]
    assert robust_balls._scaled_dominance(S)[0] and robust_balls._positive_margin(S)[0]
    wide = arb_mat([[arb(float(x), 0.01) for x in row] for row in A])
    assert robust_balls._positive_margin(wide)[0]
    rng = np.random.default_rng(53)
    for _ in range(20):
        X = rng.standard_normal((n, n))
        B = X + X.T + 2.0 * np.eye(n)
        if np.linalg.eigvalsh(B)[0] >= 0.0:
            continue
        Sb = arb_mat(B.tolist())
        assert not robust_balls._scaled_dominance(Sb)[0] and not robust_balls._positive_margin(Sb)[0]
    C = A.copy()
    C[0, 0] = 0.7 ** 2 * (n - 1) - 0.1  # the Schur complement -0.1: indefinite
    assert np.linalg.eigvalsh(C)[0] < 0.0
    assert not robust_balls._positive_margin(arb_mat(C.tolist()))[0]


def test_verify_tries_the_parameter_dependent_certificates_only_when_the_gate_requires_robust(rig, paper_design):
    """As an informational entry (the default gate) ``robust`` is the common function's bracket and says
    that nothing else was tried; a gate that requires ``robust`` gets the parameter-dependent proof, whose
    k is at least the common one's (a larger family of Lyapunov functions, proved on the same boxes)."""
    import json
    import re

    from maglevctl.certify.gates import DEFAULT_REQUIRED
    from maglevctl.certify.robust_proof import NOT_REQUIRED_NOTE
    from maglevctl.certify.stage import verify_design
    from maglevctl.io.design_h5 import design_arrays_sha256

    # the rig build's own certificate, written by `pipeline` with the default gate
    cert = json.loads(paper_design.with_name("design.certificate.json").read_text())
    informational = {c["name"]: c for c in cert["checks"]}["robust"]["numbers"]
    assert informational["affine_certificate"] == NOT_REQUIRED_NOTE
    assert informational["certificate_kind"] == "common"

    spec, design = rig
    got = verify_design(design, design_arrays_sha256(paper_design), None, required=DEFAULT_REQUIRED + ("robust",),
                        informational=False)
    required = got.checks["robust"].numbers
    assert required["affine_certificate"] != NOT_REQUIRED_NOTE
    assert required["k_proven"] >= required["k_proven_common"] == informational["k_proven"] > 0
    assert not got.checks["robust"].passed  # the rig is still far from the gate's 1 sigma
    # docs/verify.md's table quotes both k of the plain design, to their three digits
    text = (ROOT / "docs" / "verify.md").read_text()
    m = re.search(r"\| rig, plain \(theta [0-9.]+ 1/s\) \| ([0-9.]+) (\w+) \(common ([0-9.]+);", text)
    assert m, "the robust table's row changed"
    assert float(m.group(1)) == float(f"{required['k_proven']:.3g}") and m.group(2) == required["certificate_kind"]
    assert float(m.group(3)) == float(f"{informational['k_proven']:.3g}")
