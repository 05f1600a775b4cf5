"""The rig's headline numbers, pinned: a regression net under every refactoring.

Provenance of each expected value (none is computed by the code under test in
this run):

* gamma_opt per actuator, the local-only spectral radius and decay rate:
  printed by ``maglevctl design-local plants/triple_maglev.yaml`` at commit
  0a12033 (before the package was reorganised); gamma_opt agrees between two
  SLICOT routes (tests/test_hinf.py) and with the frequency sweep to 1e-4.
* theta_max of the common gain without and with remote integral action, and
  each delay's own limit: ``maglevctl design-remote`` at the same commit
  (default IPM solver), the table of issue 16; the open-loop rate equals
  -ln(rho)/T0 of the local loop above.

Tolerances are those of the searches that produce the numbers (named below).
"""

from __future__ import annotations

import math

import pytest

from tests.conftest import PLANTS

#: gamma_opt is found by bisection to 1e-6 relative; the pinned values carry 5 significant digits.
GAMMA_OPT = {"maglev1": 2.9764, "maglev2": 2.9548, "maglev3": 2.3525}
GAMMA_PIN_RTOL = 5e-5
#: printed to 4 decimals.
LOCAL_RHO, RHO_ATOL = 0.8978, 5e-5
OPEN_LOOP_RATE = 21.6  # [1/s], printed to 0.1
#: remote_design.tolerance of the rig's spec is 0.1 1/s; the pinned values carry 0.1.
THETA_MAX = {False: 46.8, True: 32.4}
THETA_ATOL = 0.15
#: per-delay searches stop at 5 % of the common rate (remote.family.PER_DELAY_REL_TOLERANCE).
PER_DELAY = {False: {1: 70.4, 2: 68.9, 3: 70.4}, True: {1: 64.9, 2: 61.9, 3: 62.3}}
PER_DELAY_RTOL = 0.05


@pytest.fixture(scope="module")
def rig():
    from maglevctl.io.specs import load_spec_file
    from maglevctl.local.design import local_loop_of
    from maglevctl.local.stage import run_design_local
    from maglevctl.remote.family import lift_design

    loaded = load_spec_file(PLANTS / "triple_maglev.yaml")
    local = run_design_local(loaded)
    fam = lift_design(loaded.spec, local_loop_of(loaded.spec, local.design))
    return loaded.spec, local, fam


def test_gamma_opt_per_actuator(rig):
    _spec, local, _fam = rig
    got = {c.name: c.gamma_opt for c in local.design.local}
    for name, value in GAMMA_OPT.items():
        assert got[name] == pytest.approx(value, rel=GAMMA_PIN_RTOL), name


def test_local_only_spectral_radius_and_rate(rig):
    spec, local, _fam = rig
    assert local.analysis.spectral_radius == pytest.approx(LOCAL_RHO, abs=RHO_ATOL)
    assert -math.log(LOCAL_RHO) / spec.sampling.T0 == pytest.approx(OPEN_LOOP_RATE, abs=0.05)
    assert local.analysis.decay_rate == pytest.approx(OPEN_LOOP_RATE, abs=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("integral", [False, True], ids=["plain", "integral"])
def test_theta_max_and_per_delay_limits(rig, integral):
    from maglevctl.remote.family import PER_DELAY_REL_TOLERANCE, per_delay_cap
    from maglevctl.remote.lmi import best_decay_per_delay, design_common_gain

    spec, _local, fam = rig
    A, B = fam.pairs(integral)
    T = spec.remote_period
    common = design_common_gain(A, B, T, theta_bounds=(0.0, 200.0), tol=0.1)
    assert common.theta_max == pytest.approx(THETA_MAX[integral], abs=THETA_ATOL)
    limits = best_decay_per_delay(A, B, T, tol=PER_DELAY_REL_TOLERANCE * common.theta_max,
                                  theta_cap=per_delay_cap(common.theta_max, T), theta_floor=common.theta_max,
                                  floor_gain=common.F)
    for d, expected in PER_DELAY[integral].items():
        assert limits[d].theta_max == pytest.approx(expected, rel=PER_DELAY_RTOL), d
