"""verify's ``attenuation_output``: the deployed (output-feedback) loop's H-infinity load-to-gap gain
(certify/output_attenuation.py), proven at the nominal plant per held delay, sampled over the box.

The expected values come from elsewhere: the joint loop formed by running the runtime remote controller
on verify's fast-rate rebuild of the plant (not robust_proof's closed-form lifting), its H-infinity norm
by python-control (slycot's AB13DD, not the sweep); and the exact bounded-real test must refuse a bound
below that norm.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from maglevctl.io.design_h5 import read_design


@pytest.fixture(scope="module", params=["plain", "integral"])
def rig(request, triple_spec, paper_design, paper_design_integral):
    path = paper_design if request.param == "plain" else paper_design_integral
    return triple_spec, read_design(path)


def _rebuilt_joint_systems(spec, design) -> dict[int, control.StateSpace]:
    """Per held delay, the runtime controller closed around the fast-rate rebuild, load in, gaps [m] out."""
    from maglevctl.certify.deployed import _drop_inert, runtime_joint_loops
    from maglevctl.certify.rebuild import simulate_lifted
    from maglevctl.domain.controllers import RemoteControllerState

    r, k = design.remote, design.kalman
    fam = simulate_lifted(spec, design.local, r.delays)
    loops, fields, sizes = runtime_joint_loops(r, k, fam.A_star, fam.B_star, fam.C_star)
    K3 = np.array([a.K3 for a in spec.actuators])
    out = {}
    for d in r.delays:
        st = RemoteControllerState(r, k)
        psi = fam.E_load.copy()  # one period of the unit load from rest
        st.step(fam.C_star @ psi, d)
        e = np.concatenate([psi] + [np.asarray(getattr(st, f), dtype=float).ravel() for f in fields])
        # runtime fields nothing depends on (the integrator without integral action) are outputs: dropped
        M, kept, _, _ = _drop_inert({d: loops[d]}, fields, sizes, fam.n_psi)
        idx, off = list(range(fam.n_psi)), fam.n_psi
        for f, size in zip(fields, sizes):
            if f in kept:
                idx += list(range(off, off + size))
            off += size
        Cz = np.zeros((len(K3), len(idx)))
        Cz[:, :fam.n_psi] = fam.C_star / K3[:, None]
        out[d] = control.ss(M[d], e[idx][:, None], Cz, np.zeros((len(K3), 1)), spec.remote_period)
    return out


def test_nominal_peak_and_proof_agree_with_an_independent_norm(rig):
    from maglevctl.certify.output_attenuation import OUTPUT_ATTENUATION_MARGINS, attenuation_output_check

    spec, design = rig
    res = attenuation_output_check(spec, design)
    n = res.numbers
    assert n["proof"] == "exact"
    for d, sys in _rebuilt_joint_systems(spec, design).items():
        hinf = float(control.norm(sys, p="inf", tol=1e-10))
        # the sweep is a lower bound of the norm and the proven bound an upper one, within the margin
        assert n["nominal_peak_m"][d] == pytest.approx(hinf, rel=1e-6)
        assert n["nominal_proven_bound_m"][d] is not None
        assert hinf < n["nominal_proven_bound_m"][d] <= hinf * (1 + max(OUTPUT_ATTENUATION_MARGINS)) * (1 + 1e-6)
    assert "PROVEN (exact) at the nominal plant for each delay held, not under switching" in res.method
    assert "SAMPLED over the box" in res.method and "not proven over the box" in res.method


def test_the_exact_bounded_real_test_refuses_a_bound_below_the_norm(rig):
    from maglevctl.certify.offset import load_loop
    from maglevctl.certify.output_attenuation import RICCATI_REGULARISATIONS, _bounded_real_exact, _peak
    from maglevctl.plant.uncertainty import nominal_scenario

    spec, design = rig
    delays = sorted(design.remote.A_star)
    M, e, Cz, _ = load_loop(spec, design, nominal_scenario(spec).as_vector(), delays)
    d = delays[-1]
    peak = _peak(M[d], e[d], Cz, spec.remote_period)
    for reg in RICCATI_REGULARISATIONS:
        assert not _bounded_real_exact(M[d], e[d], Cz, 0.98 * peak, reg)[0]
    assert any(_bounded_real_exact(M[d], e[d], Cz, 1.05 * peak, reg)[0] for reg in RICCATI_REGULARISATIONS)


def test_the_rig_certificates_report_it_as_information(rig_build):
    """In the rig's pipeline build: informational, in both certificates; the plain design's deployed loop
    meets gamma at nominal and not on every sampled plant, the integral one on all of them."""
    import json

    got = {}
    for stem in ("design", "design_integral"):
        cert = json.loads((rig_build / f"{stem}.certificate.json").read_text())
        (entry,) = [c for c in cert["checks"] if c["name"] == "attenuation_output"]
        assert entry["required"] is False
        got[stem] = entry
    plain, integral = got["design"]["numbers"], got["design_integral"]["numbers"]
    assert all(v < plain["gamma"] for v in plain["nominal_proven_bound_m"].values())
    assert plain["plants_reaching_gamma"] > 0 and not got["design"]["passed"]
    assert got["design_integral"]["passed"] and integral["plants_reaching_gamma"] == 0
