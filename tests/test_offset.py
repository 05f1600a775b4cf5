"""verify's ``offset_sampled``: the deployed (output-feedback) loop's static offset (certify/offset.py).

The expected values come from elsewhere: a brute-force run of the runtime remote controller closed around
verify's fast-rate rebuild of the perturbed plant under the constant load, until it settles.
"""

from __future__ import annotations

import numpy as np
import pytest

from maglevctl.io.design_h5 import read_design

#: Periods the brute-force run lasts: the joint loop's spectral radius is about 0.6 on the rig, so
#: 400 periods leave 0.6^400 of the initial transient.
SETTLE_PERIODS = 400


@pytest.fixture(scope="module")
def rig(paper_design, triple_spec):
    return triple_spec, read_design(paper_design)


def _settled_offset(spec, design, scenario, d: int) -> float:
    """Gap offset [m] of the runtime loop on the fast-rate rebuild of the perturbed plant, delay d held."""
    from maglevctl.certify.rebuild import simulate_lifted
    from maglevctl.domain.controllers import RemoteControllerState
    from maglevctl.plant.uncertainty import perturbed_spec

    pspec = perturbed_spec(spec, scenario)
    fam = simulate_lifted(pspec, design.local, design.remote.delays)
    st = RemoteControllerState(design.remote, design.kalman)
    psi = np.zeros(fam.n_psi)
    K3 = np.array([a.K3 for a in spec.actuators])
    for _ in range(SETTLE_PERIODS):
        psi = fam.A_star[d] @ psi + fam.B_star[d] @ st.r_prev + fam.E_load
        st.step(fam.C_star @ psi, d)
    return float(np.linalg.norm((fam.C_star @ psi) / K3))


def test_static_offset_is_the_settled_runtime_loop_under_the_load(rig):
    from maglevctl.certify.offset import static_offsets
    from maglevctl.plant.uncertainty import nominal_scenario, sample_scenarios

    spec, design = rig
    for sc in [nominal_scenario(spec), *sample_scenarios(spec, 2, 3)]:
        got = static_offsets(spec, design, sc.as_vector())
        for d in (1, 3):
            assert got[d] == pytest.approx(_settled_offset(spec, design, sc, d), rel=1e-6)


def test_offset_sampled_reports_the_worst_plant_against_gamma(rig):
    """The rig's plain design: the nominal deployed loop keeps its offset below gamma; the check's
    worst plant is the one the brute-force run also finds above it (the check is informational)."""
    from maglevctl.certify.offset import OFFSET_SAMPLES, OFFSET_SEED, offset_sampled_check
    from maglevctl.plant.uncertainty import sample_scenarios

    spec, design = rig
    res = offset_sampled_check(spec, design)
    n = res.numbers
    gamma = float(design.remote.gamma)
    assert n["plants"] == OFFSET_SAMPLES + 1 and n["gamma"] == gamma
    assert n["nominal_offset_m"] < gamma
    worst = next(s for s in sample_scenarios(spec, OFFSET_SAMPLES, OFFSET_SEED) if s.name == n["worst_scenario"])
    assert _settled_offset(spec, design, worst, n["worst_delay"]) == pytest.approx(n["worst_offset_m"], rel=1e-6)
    assert res.passed == (n["plants_above_gamma"] == 0)
    assert "SAMPLED, output feedback" in res.method


def test_docs_quote_the_rigs_offset_numbers(rig):
    """docs/verify.md's offset_sampled paragraph quotes the numbers this check gives on the rig's plain design."""
    import re
    from pathlib import Path

    from maglevctl.certify.offset import offset_sampled_check

    spec, design = rig
    n = offset_sampled_check(spec, design).numbers
    text = " ".join((Path(__file__).resolve().parent.parent / "docs" / "verify.md").read_text().split())
    m = re.search(r"nominal ([0-9.]+) mm against gamma ([0-9.]+) mm, but the worst sampled plant reaches ([0-9.]+) mm "
                  r"and (\d+) of the (\d+) plants exceed gamma", text)
    assert m, "the paragraph's sentence changed"
    assert m.group(1) == f"{n['nominal_offset_m'] * 1e3:.3f}"
    assert m.group(2) == f"{n['gamma'] * 1e3:.4f}"
    assert m.group(3) == f"{n['worst_offset_m'] * 1e3:.2f}"
    assert int(m.group(4)) == n["plants_above_gamma"] and int(m.group(5)) == n["plants"]
