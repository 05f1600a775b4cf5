"""The sensor gain K3 as an uncertain parameter (uncertainty.K3; #28 item 4).

Expected values come from elsewhere: the deployed loop of the proof against the runtime controller on
verify's fast-rate rebuild of the perturbed plant, the counterexample of the bracket against a brute-force
run of that rebuild, the Monte Carlo's factors against each run's own generator (run_generator), and every
spec without a K3 spread against the vectors and draws it had before the field existed.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from maglevctl.io.design_h5 import read_design
from tests.conftest import PLANTS
from tests.test_robust_proof import _assert_deployed_loop_is_the_runtime, _assert_mean_value_encloses, _growth

K3_SPREAD = 0.05


def _spec(k3: float):
    from maglevctl.io.specs import parse_spec

    data = yaml.safe_load((PLANTS / "triple_maglev.yaml").read_text())
    data.setdefault("uncertainty", {})["K3"] = k3
    return parse_spec(yaml.safe_dump(data, sort_keys=False))


@pytest.fixture(scope="module")
def rig_k3(paper_design):
    return _spec(K3_SPREAD), read_design(paper_design)


def test_a_k3_spread_moves_the_sensor_gains_and_leaves_the_other_draws_as_they_were():
    from maglevctl.plant.uncertainty import (
        one_at_a_time_points,
        perturbed_spec,
        sample_scenarios,
        scenario_from_vector,
        vector_labels,
        vector_size,
    )

    base, spec = _spec(0.0), _spec(K3_SPREAD)
    n = spec.n_actuators
    assert vector_size(base) == 5 * n + 1 and vector_size(spec) == 6 * n + 1
    assert vector_labels(spec)[-n:] == [f"K3[{a.name}]" for a in spec.actuators]
    sb, sk = sample_scenarios(base, 3, 5), sample_scenarios(spec, 3, 5)
    # a spec without a K3 spread draws what every spec drew before the field existed: 5 n + 1 normals a
    # sample from the sample stream, scaled by the spreads
    rng = np.random.default_rng(np.random.SeedSequence([5, 0x5CE7]))
    sigma = np.array([getattr(base.uncertainty, q) for q in ("R", "L", "K1", "K2", "Q") for _ in range(n)]
                     + [base.uncertainty.mass])
    for a in sb:
        assert "K3" not in a.factors
        np.testing.assert_array_equal(a.as_vector(), 1.0 + sigma * np.clip(rng.standard_normal(5 * n + 1), -3, 3))
    np.testing.assert_array_equal(sb[0].as_vector(), sk[0].as_vector()[:5 * n + 1])  # K3 drawn after the mass
    for b in sk:
        p = perturbed_spec(spec, b)
        for i, act in enumerate(spec.actuators):
            assert p.actuators[i].K3 == act.K3 * b.factors["K3"][i]
        assert scenario_from_vector(spec, b.as_vector(), "x").as_vector() == pytest.approx(b.as_vector(), rel=0)
    moved = [s.name for s in one_at_a_time_points(spec) if s.name.startswith("K3[")]
    assert len(moved) == 2 * n


def test_deployed_loop_with_a_k3_spread_is_the_runtime_on_the_rebuilt_plant(rig_k3):
    from maglevctl.plant.uncertainty import sample_scenarios

    spec, design = rig_k3
    sc = sample_scenarios(spec, 1, 11)[0]
    assert np.any(np.abs(sc.factors["K3"] - 1.0) > 0.01)
    _assert_deployed_loop_is_the_runtime(spec, design, sc)


def test_the_bracket_moves_k3_and_its_counterexample_grows_in_simulation(rig_k3):
    from maglevctl.certify.robust_proof import robust_margin
    from maglevctl.plant.uncertainty import scenario_from_vector, vector_labels

    spec, design = rig_k3
    m = robust_margin(spec, design)
    assert {f"K3[{a.name}]" for a in spec.actuators} <= set(m.moving)
    assert m.k_unstable is not None and m.unstable_factors is not None
    v = np.array([m.unstable_factors[lab] for lab in vector_labels(spec)])
    # just beyond the counterexample (its deviations stretched by 3 %), by brute force
    sc = scenario_from_vector(spec, 1.0 + 1.03 * (v - 1.0), "beyond")
    assert _growth(spec, design, sc, m.unstable_sequence) > 1.0


def test_the_monte_carlo_draws_k3_after_the_mass_from_each_runs_stream(rig_k3):
    from maglevctl.plant.uncertainty import FACTOR_CLIP_SIGMAS, vector_size
    from maglevctl.simulate.engine import Experiment, _draws
    from maglevctl.simulate.streams import run_generator

    spec, design = rig_k3
    n = spec.n_actuators
    exp = Experiment(spec, tuple(design.local), design.remote, design.kalman, duration=0.1, uncertainty=True,
                     noise=False)
    runs = [0, 1, 2]
    factors, _, _, _ = _draws(exp, runs, 1234)
    for col, run in enumerate(runs):
        xi = run_generator(1234, run).standard_normal(vector_size(spec))
        xi = np.clip(xi, -FACTOR_CLIP_SIGMAS, FACTOR_CLIP_SIGMAS)
        np.testing.assert_allclose(factors["K3"][:, col], 1.0 + K3_SPREAD * xi[5 * n + 1:], rtol=0, atol=1e-15)
        assert factors["mass"][col] == pytest.approx(1.0 + spec.uncertainty.mass * xi[5 * n], abs=1e-15)


def test_the_performance_output_reads_the_physical_gaps_whatever_the_sensor_gain(rig_k3):
    """The gaps in metres do not depend on the sensor's calibration: a scenario's C_z (design-remote's
    scenario model) and verify's rebuilt one equal the nominal plant's, though its C* carries other K3s."""
    from maglevctl.certify.deployed import performance_output
    from maglevctl.certify.rebuild import simulate_lifted
    from maglevctl.plant.uncertainty import perturbed_spec, sample_scenarios
    from maglevctl.remote.scenario_models import scenario_model

    spec, design = rig_k3
    sc = sample_scenarios(spec, 1, 11)[0]
    nominal = scenario_model(spec, design.local, False)
    moved = scenario_model(spec, design.local, False, sc)
    np.testing.assert_allclose(moved.C_z, nominal.C_z, rtol=1e-12, atol=0)
    fam = simulate_lifted(perturbed_spec(spec, sc), design.local, design.remote.delays)
    assert not np.allclose(fam.C_star, simulate_lifted(spec, design.local, design.remote.delays).C_star)
    Cz, _ = performance_output(perturbed_spec(spec, sc), fam, nominal.C_z.shape[1], 1)
    np.testing.assert_allclose(Cz, nominal.C_z, rtol=1e-12, atol=0)


def test_the_mean_value_form_with_a_k3_spread_contains_the_decrease_at_points_of_its_box(rig_k3):
    """The sensor gains' slopes (the measured parts Lw, C0 move with K3) in the mean-value enclosure: the
    float decrease at plants of the sub-box lies inside it."""
    _assert_mean_value_encloses(*rig_k3)
