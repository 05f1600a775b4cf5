"""verify's ``amplitude_output``: the deployed (output-feedback) loop's reference and coil-voltage bounds
(certify/output_amplitude.py), proven at the nominal plant per held delay, sampled over the box.

The expected values come from elsewhere: the worst case over every load sequence with ``|w| <= 1`` is the
l1 norm of the impulse response (summed here, and reached by the bang-bang load a brute-force
simulation drives the loop with), which a proven bound must not undercut; the coil voltages at the loaded
equilibrium are ``R_i I_i`` (the coil equation at rest); and a limit below the proven bound fails.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from maglevctl.io.design_h5 import read_design


@pytest.fixture(scope="module", params=["plain", "integral"])
def rig(request, triple_spec, paper_design, paper_design_integral):
    from maglevctl.certify.output_amplitude import amplitude_output_check

    path = paper_design if request.param == "plain" else paper_design_integral
    design = read_design(path)
    return triple_spec, design, amplitude_output_check(triple_spec, design, samples=4)


def _nominal(spec, design):
    from maglevctl.certify.offset import load_loop
    from maglevctl.plant.uncertainty import nominal_scenario

    nom = nominal_scenario(spec).as_vector()
    delays = sorted(design.remote.A_star)
    M, e, _, loop = load_loop(spec, design, nom, delays)
    return nom, delays, M, e, loop


def test_proven_bounds_enclose_the_worst_load_sequence(rig):
    from maglevctl.certify.output_amplitude import amplitude_rows

    spec, design, res = rig
    n = res.numbers
    assert res.passed and n["proof"] == "exact"
    nom, delays, M, e, loop = _nominal(spec, design)
    for d in delays:
        R, G, J = amplitude_rows(spec, loop, nom, d)
        h = [e[d][:, 0]]
        for _ in range(3000):
            h.append(M[d] @ h[-1])
        H = np.array(h)  # impulse response of the state, (k, dim)
        l1_r = np.abs(H @ R.T).sum(axis=0)
        l1_v = (np.abs(H @ G.T).sum(axis=0) + np.abs(J)).reshape(-1, R.shape[0]).max(axis=0)
        pr, pv = np.array(n["r_bound_proven"][d]), np.array(n["v_bound_proven"][d])
        assert np.all(pr >= l1_r) and np.all(pv >= l1_v)
        # not vacuous: within a small factor of the true worst case
        assert np.all(pr <= 3.0 * l1_r) and np.all(pv <= 3.0 * l1_v)
        # brute force: the bang-bang load that maximises the first reference at period K reaches its l1 norm
        K = 400
        w = np.sign(H[:K, :] @ R[0])[::-1]
        z = np.zeros(M[d].shape[0])
        for k in range(K):
            z = M[d] @ z + e[d][:, 0] * w[k]
        assert abs(R[0] @ z) == pytest.approx(l1_r[0], rel=1e-6)
        assert abs(R[0] @ z) <= pr[0]


def test_coil_voltages_at_the_loaded_equilibrium_carry_the_currents(rig):
    """At rest under the constant load every fast step's voltage is R_i I_i (the coil equation)."""
    from maglevctl.certify.output_amplitude import amplitude_rows

    spec, design, _ = rig
    nom, delays, M, e, loop = _nominal(spec, design)
    Rc = np.array([a.R for a in spec.actuators])
    for d in delays:
        _, G, J = amplitude_rows(spec, loop, nom, d)
        z = np.linalg.solve(np.eye(M[d].shape[0]) - M[d], e[d][:, 0])
        currents = (loop.Jp @ z)[:loop.n]
        v = (G @ z + J).reshape(loop.N, loop.n)
        for j in range(loop.N):
            assert v[j] == pytest.approx(Rc * currents, rel=1e-6, abs=1e-12)


def test_a_limit_below_the_proven_bound_fails(rig):
    from maglevctl.certify.output_amplitude import amplitude_output_check

    spec, design, res = rig
    worst_v = max(max(v) for v in res.numbers["v_bound_proven"].values())
    tight = replace(design, remote=replace(design.remote, v_max=np.full(spec.n_actuators, 0.9 * worst_v)))
    got = amplitude_output_check(spec, tight, samples=0)
    assert not got.passed
    assert any("exceed" in p for p in got.numbers["problems"])


def test_it_says_what_it_proves(rig):
    _, _, res = rig
    assert "PROVEN at the nominal plant for each delay held (not under switching)" in res.method
    assert "SAMPLED over the box" in res.method and "not proven over the box" in res.method
    assert "output feedback" in res.method
