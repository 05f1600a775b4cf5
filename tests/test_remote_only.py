"""The paper's remote-only option as a scenario: H-infinity controllers designed and run at T = N T0."""

from __future__ import annotations

import control
import numpy as np
import pytest

from maglevctl.simulate.scenarios import PAPER_NAMES, build_scenario, run_scenario, scenario_of


@pytest.fixture(scope="module")
def single_design(single_spec):
    from maglevctl.local.stage import run_design_local
    from maglevctl.io.specs import load_spec_file
    from tests.conftest import PLANTS

    return run_design_local(load_spec_file(PLANTS / "single_maglev.yaml")).design


def test_remote_only_runs_at_the_slow_period(single_spec, single_design):
    from maglevctl.local.design import actuator_discrete_model

    sc = build_scenario("remote-only", single_spec, single_design)
    slow, fast = sc.variants
    T = single_spec.remote_period
    assert slow.spec.sampling.T0 == pytest.approx(T) and slow.local[0].T0 == pytest.approx(T)
    assert fast.spec is None and fast.local == single_design.local
    # The slow design stabilises the maglev's ZOH model at T (python-control's own feedback loop).
    c = slow.local[0]
    G = actuator_discrete_model(single_spec, 0, T)
    poles = control.poles(control.feedback(control.ss(c.A, c.B, c.C, c.D, T) * G, 1))
    assert max(abs(poles)) < 1
    res = run_scenario(sc, single_spec, duration=1.5, seed=0)
    assert res.agrees_with_paper is None  # the rig's outcome is not one a nominal model can show
    assert res.variants[0].experiment.spec.sampling.T0 == pytest.approx(T)
    assert any("remote-only" in n for n in res.notes)


def test_paper_names_map_to_the_old_scenarios(single_spec, single_design):
    assert scenario_of("experiment-1") == "local-only" and scenario_of("local-only") == "local-only"
    assert set(PAPER_NAMES) == {"preliminary", "experiment-1", "experiment-2", "experiment-3", "experiment-4"}
    assert build_scenario("preliminary", single_spec, single_design).name == "single"
