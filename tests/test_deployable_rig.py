"""The default (deployable) designs of the rig: what they promise, checked outside the design itself.

* the stored certificates hold when re-evaluated from the stored numbers;
* robustness on scenario plants *outside* the design set (another seed than
  the design's): every lifted closed loop stays stable at every delay;
* Monte Carlo over the spec's spreads (slow): the issue's acceptance numbers.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import PLANTS

#: Scenario plants drawn for the robustness test, with a seed the design never used
#: (remote_design.robust_seed is 0 on the rig).
FRESH_SAMPLES = 24
FRESH_SEED = 2027

#: The issue's acceptance threshold: share of Monte Carlo runs that stay up.
STAYS_UP_SHARE = 0.995


@pytest.fixture(scope="module")
def rig(paper_design, paper_design_integral):
    from maglevctl.io.specs import load_spec_file
    from maglevctl.io.design_h5 import read_design

    loaded = load_spec_file(PLANTS / "triple_maglev.yaml")
    return loaded.spec, {False: read_design(paper_design), True: read_design(paper_design_integral)}


@pytest.mark.parametrize("integral", [False, True])
def test_default_design_carries_the_deployable_certificates(rig, integral):
    from maglevctl.remote import deployable as dp
    from maglevctl.remote.scenario_models import scenario_model

    spec, designs = rig
    d = designs[integral]
    r = d.remote
    assert r.gamma is not None and r.alpha is not None and r.scenario_names[0] == "nominal"
    assert r.scenarios.shape[0] == len(r.scenario_names) and r.w_names == ("load",)
    nom = scenario_model(spec, d.local, integral)
    np.testing.assert_allclose(r.E_w, nom.E_w, rtol=1e-12, atol=0)
    # gamma from the stored X and F, by the Schur-complement formula, on the nominal plant
    gamma = max(dp.brl_gamma(nom, k, r.X, r.F) for k in r.delays)
    assert gamma <= r.gamma * (1 + 1e-9)
    req = dp.Requirements(gamma=r.gamma * (1 + 1e-9), r_max=r.r_max, v_max=r.v_max, alpha=r.alpha)
    worst = dp.check_design([nom], r.F, r.X, 0.0, spec.remote_period, req, dp.state_scaling(nom, r.F))
    assert dp.passes(worst), worst


@pytest.mark.parametrize("integral", [False, True])
def test_robust_on_scenarios_outside_the_design_set(rig, integral):
    from maglevctl.plant.uncertainty import sample_scenarios
    from maglevctl.remote.scenario_models import scenario_model

    spec, designs = rig
    d = designs[integral]
    F = d.remote.F
    for sc in sample_scenarios(spec, FRESH_SAMPLES, FRESH_SEED):
        m = scenario_model(spec, d.local, integral, sc)
        for k in m.A:
            rho = float(np.max(np.abs(np.linalg.eigvals(m.A[k] - m.B[k] @ F))))
            assert rho < 1.0, (sc.name, k, rho)


@pytest.mark.slow
@pytest.mark.parametrize("integral", [False, True])
def test_monte_carlo_on_the_default_designs(rig, integral):
    """256 runs, seed 5: at least 99.5 % stay up; without integrator the median offset is at most local-only's."""
    from maglevctl.simulate.engine import Experiment, monte_carlo, rk4_substeps

    spec, designs = rig
    d = designs[integral]
    # as `simulate --runs`: the load at its time, 4 s after it, parameter spreads on
    kw = dict(spec=spec, local=d.local, duration=spec.disturbances.load.time + 4.0, substeps=rk4_substeps(spec),
              uncertainty=True)
    hier = monte_carlo(Experiment(remote=d.remote, kalman=d.kalman, **kw), 256, 5)
    assert hier.stays_up_share >= STAYS_UP_SHARE
    if not integral:
        local = monte_carlo(Experiment(remote=None, kalman=None, **kw), 256, 5)
        assert hier.final.p50 <= local.final.p50
