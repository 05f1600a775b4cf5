"""The actuators' positions and the fast period T0 as uncertain parameters (uncertainty.position, uncertainty.T0;
#28 "Scope").

Expected values come from elsewhere: every spec without the new spreads against the draw written out here in
its original order (5 n + 1 normals, then K3's n when it has a spread), a moved geometry against
platform_matrices of a hand-edited spec, a moved period against scipy's expm of the augmented matrix at the
moved period, the proof's deployed loop against the runtime controller on verify's fast-rate rebuild, and a
destabilising vector the search reports against a brute-force simulation of that rebuild.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.linalg import expm

from tests.conftest import PLANTS

POSITION_SPREAD = 1e-3  # m
T0_SPREAD = 0.01


def _data(**spreads: float) -> dict:
    data = yaml.safe_load((PLANTS / "triple_maglev.yaml").read_text())
    data.setdefault("uncertainty", {}).update(spreads)
    return data


def _spec(**spreads: float):
    from maglevctl.io.specs import parse_spec

    return parse_spec(yaml.safe_dump(_data(**spreads), sort_keys=False))


def _original_draw(spec, seed: int, count: int) -> list[np.ndarray]:
    """sample_scenarios as it was before the position and T0 spreads existed: 5 n + 1 normals (K3's n after
    the mass when it has a spread), clipped at 3, times the spreads, plus 1."""
    n = spec.n_actuators
    unc = spec.uncertainty
    sigma = [getattr(unc, q) for q in ("R", "L", "K1", "K2", "Q") for _ in range(n)] + [unc.mass]
    if unc.K3 > 0:
        sigma += [unc.K3] * n
    sigma = np.array(sigma)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5CE7]))
    return [1.0 + sigma * np.clip(rng.standard_normal(sigma.size), -3, 3) for _ in range(count)]


@pytest.mark.parametrize("k3", [0.0, 0.05])
def test_a_spec_without_the_new_spreads_draws_what_it_drew_before(k3):
    from maglevctl.plant.uncertainty import sample_scenarios, vector_labels, vector_size

    spec = _spec(K3=k3)
    n = spec.n_actuators
    assert vector_size(spec) == (6 if k3 else 5) * n + 1
    assert not any(lab.startswith(("x[", "y[")) or lab == "T0" for lab in vector_labels(spec))
    for got, want in zip(sample_scenarios(spec, 4, 9), _original_draw(spec, 9, 4)):
        assert got.position is None and got.T0 is None
        np.testing.assert_array_equal(got.as_vector(), want)


def test_the_new_spreads_are_drawn_after_everything_else_and_labelled_at_the_end():
    from maglevctl.plant.uncertainty import (
        one_at_a_time_points,
        sample_scenarios,
        scenario_from_vector,
        vector_labels,
        vector_size,
    )

    base = _spec(K3=0.05)
    spec = _spec(K3=0.05, position=POSITION_SPREAD, T0=T0_SPREAD)
    n = spec.n_actuators
    names = [a.name for a in spec.actuators]
    assert vector_size(spec) == 8 * n + 2
    assert vector_labels(spec)[-(2 * n + 1):] == [f"x[{a}]" for a in names] + [f"y[{a}]" for a in names] + ["T0"]
    rng = np.random.default_rng(np.random.SeedSequence([5, 0x5CE7]))
    for sc in sample_scenarios(spec, 3, 5):
        xi = np.clip(rng.standard_normal(8 * n + 2), -3, 3)
        v = sc.as_vector()
        # the earlier entries are the draws they were (the stream is the same, the new ones come after)
        np.testing.assert_array_equal(v[:6 * n + 1], 1.0 + _scaled(base, xi[:6 * n + 1]))
        # position offsets are additive [m]: sigma xi; the period a factor 1 + sigma xi
        np.testing.assert_array_equal(sc.position[:, 0], POSITION_SPREAD * xi[6 * n + 1:7 * n + 1])
        np.testing.assert_array_equal(sc.position[:, 1], POSITION_SPREAD * xi[7 * n + 1:8 * n + 1])
        assert sc.T0 == 1.0 + T0_SPREAD * xi[-1]
        np.testing.assert_array_equal(scenario_from_vector(spec, v, "x").as_vector(), v)
    points = [s.name for s in one_at_a_time_points(spec)]
    assert sum(p.startswith(("x[", "y[")) for p in points) == 4 * n
    assert sum(p.startswith("T0") for p in points) == 2


def _scaled(spec, xi):
    n = spec.n_actuators
    unc = spec.uncertainty
    sigma = np.array([getattr(unc, q) for q in ("R", "L", "K1", "K2", "Q") for _ in range(n)] + [unc.mass]
                     + [unc.K3] * n)
    return sigma * xi


def test_a_position_scenario_moves_the_geometry_matrices_by_its_offsets():
    """perturbed_spec adds the drawn offsets: its platform_matrices are those of the spec edited by hand."""
    from maglevctl.io.specs import parse_spec
    from maglevctl.plant.model import platform_matrices
    from maglevctl.plant.uncertainty import perturbed_spec, sample_scenarios

    spec = _spec(position=POSITION_SPREAD)
    sc = sample_scenarios(spec, 1, 3)[0]
    assert np.all(np.abs(sc.position) > 0)
    data = _data(position=POSITION_SPREAD)
    for i, act in enumerate(data["actuators"]):
        act["position"] = [act["position"][0] + float(sc.position[i, 0]), act["position"][1] + float(sc.position[i, 1])]
    for p in ("R", "L", "K1", "K2", "Q"):
        for i, act in enumerate(data["actuators"]):
            act[p] = act[p] * float(sc.factors[p][i])
    data["platform"]["mass"] *= sc.mass
    for k in ("Jxx", "Jyy", "Jzz"):
        if data["platform"].get("inertia", {}).get(k) is not None:
            data["platform"]["inertia"][k] *= sc.mass
    by_hand = platform_matrices(parse_spec(yaml.safe_dump(data, sort_keys=False)))
    moved = platform_matrices(perturbed_spec(spec, sc))
    nominal = platform_matrices(spec)
    for name in ("A", "C"):
        np.testing.assert_allclose(getattr(moved, name), getattr(by_hand, name), rtol=1e-13, atol=1e-13)
    assert not np.allclose(moved.C, nominal.C, rtol=1e-6, atol=0)


def test_a_period_factor_samples_the_plant_at_the_moved_period():
    """The rebuild of a T0 scenario is the ZOH at T0 * factor (scipy's expm of the augmented matrix), with the
    local controllers' coefficients unchanged."""
    from maglevctl.certify.rebuild import _plant
    from maglevctl.plant.model import platform_matrices
    from maglevctl.plant.uncertainty import perturbed_spec, scenario_from_vector, vector_base

    spec = _spec(T0=T0_SPREAD)
    v = vector_base(spec)
    v[-1] = 1.0 + 2.5 * T0_SPREAD
    pspec = perturbed_spec(spec, scenario_from_vector(spec, v, "slow clock"))
    assert pspec.sampling.T0 == spec.sampling.T0 * v[-1] and pspec.sampling.N == spec.sampling.N
    m = platform_matrices(spec)
    n_x, n = m.B.shape
    big = np.zeros((n_x + n, n_x + n))
    big[:n_x, :n_x], big[:n_x, n_x:] = m.A, m.B
    E = expm(big * spec.sampling.T0 * v[-1])
    Ad, Bd, _, _ = _plant(pspec)
    np.testing.assert_allclose(Ad, E[:n_x, :n_x], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Bd, E[:n_x, n_x:], rtol=1e-10, atol=1e-14)


def test_the_schema_refuses_position_spreads_that_can_degenerate_the_geometry():
    from maglevctl.domain.errors import SpecError
    from maglevctl.domain.spec.model import PlantSpec

    props = PlantSpec.model_json_schema()["$defs"]["Uncertainty"]["properties"]
    assert "[m]" in props["position"]["description"] and props["T0"]["default"] == 0.0

    _spec(position=5e-3)  # 3 sigma = 15 mm on a 117 mm triangle: fine
    for sigma, what in ((0.01, "support polygon"), (0.02, "collinear"), (0.05, "smallest distance")):
        with pytest.raises(SpecError) as exc:
            _spec(position=sigma)
        assert "uncertainty.position" in str(exc.value) and what in str(exc.value)
    with pytest.raises(SpecError, match="uncertainty.T0"):
        _spec(T0=0.34)
    from maglevctl.io.specs import parse_spec

    single = yaml.safe_load((PLANTS / "single_maglev.yaml").read_text())
    single.setdefault("uncertainty", {})["position"] = 1e-3
    with pytest.raises(SpecError, match="uncertainty.position"):
        parse_spec(yaml.safe_dump(single, sort_keys=False))


def test_the_monte_carlo_refuses_spreads_it_cannot_draw(paper_design):
    """The simulator shares one geometry and one time step across a batch: it says so instead of leaving the
    positions and T0 at nominal silently."""
    from maglevctl.domain.errors import InputFileError
    from maglevctl.io.design_h5 import read_design
    from maglevctl.simulate.engine import Experiment, _draws, unsimulated_spreads

    design = read_design(paper_design)
    spec = _spec(position=POSITION_SPREAD, T0=T0_SPREAD)
    assert unsimulated_spreads(spec) == ["uncertainty.position", "uncertainty.T0"]
    exp = Experiment(spec, tuple(design.local), design.remote, design.kalman, duration=0.1, uncertainty=True,
                     noise=False)
    with pytest.raises(InputFileError, match="uncertainty.position and uncertainty.T0"):
        _draws(exp, [0], 1)


# --------------------------------------------------------------------------
# the proof and the sampled check


def _only(**spreads: float):
    """The rig with only the given spreads (the proof's box then moves those parameters alone: fast)."""
    from maglevctl.io.specs import parse_spec

    data = yaml.safe_load((PLANTS / "triple_maglev.yaml").read_text())
    data["uncertainty"] = dict(spreads)
    return parse_spec(yaml.safe_dump(data, sort_keys=False))


@pytest.fixture(scope="module")
def design(paper_design):
    from maglevctl.io.design_h5 import read_design

    return read_design(paper_design)


@pytest.mark.parametrize("spreads", [{"position": POSITION_SPREAD}, {"T0": T0_SPREAD},
                                     {"R": 0.05, "K3": 0.05, "position": POSITION_SPREAD, "T0": T0_SPREAD}])
def test_deployed_loop_of_a_moved_geometry_and_period_is_the_runtime_on_the_rebuilt_plant(design, spreads):
    from maglevctl.plant.uncertainty import sample_scenarios
    from tests.test_robust_proof import _assert_deployed_loop_is_the_runtime

    spec = _only(**spreads)
    sc = sample_scenarios(spec, 1, 11)[0]
    _assert_deployed_loop_is_the_runtime(spec, design, sc)


@pytest.mark.parametrize("spreads", [{"position": POSITION_SPREAD}, {"T0": T0_SPREAD},
                                     {"L": 0.05, "position": POSITION_SPREAD, "T0": T0_SPREAD}])
def test_the_enclosures_contain_the_decrease_at_points_of_their_box(design, spreads):
    """Soundness with the new parameters: the float decrease at plants of a sub-box (vertices and interior
    points, positions and period moved) lies inside the mean-value form's balls, and the fast loop of those
    plants (scipy's expm at the moved period) inside the direct enclosure."""
    from flint import ctx

    from maglevctl.certify import robust_balls, robust_loop, robust_proof
    from tests.test_robust_proof import _assert_mean_value_encloses, _box, _within

    spec = _only(**spreads)
    _assert_mean_value_encloses(spec, design)
    loop = robust_loop.build_loop(spec, design, design.remote.delays)
    lo, hi = _box(loop, -0.5, 0.3)
    old = ctx.prec
    ctx.prec = robust_proof.ARB_PREC
    try:
        fast = robust_balls._enclosed_fast(loop, robust_balls._box_factors(loop, lo, hi))
    finally:
        ctx.prec = old
    rng = np.random.default_rng(3)
    for _ in range(3):
        _, A0, B0 = robust_loop.fast_loop(loop, loop.box.base + loop.box.sigma * rng.uniform(lo, hi))
        # to the float side's own rounding (entries that do not move are balls of radius ~0)
        assert _within(fast.A0, A0, 1e-12 * float(np.max(np.abs(A0))))
        assert _within(fast.B0, B0, 1e-12 * float(np.max(np.abs(B0))))


@pytest.mark.parametrize("spreads, moved", [({"position": POSITION_SPREAD}, ["x[", "y["]), ({"T0": T0_SPREAD}, ["T0"])])
def test_the_proof_moves_the_geometry_and_the_period_and_lists_what_stays(design, spreads, moved):
    """k_proven > 0 on a box that moves the new parameters (their labels in the box, not in fixed_at_nominal);
    the other parameters, without spreads, are listed as fixed."""
    from maglevctl.certify.robust_proof import robust_proof_check

    spec = _only(**spreads)
    check = robust_proof_check(spec, design, required_k=0.01)
    nums = check.numbers
    assert nums["vacuous"] is None and nums["k_proven"] > 0.01 and check.passed
    assert nums["moving_parameters"] and all(lab.startswith(tuple(moved)) for lab in nums["moving_parameters"])
    assert not any(lab.startswith(tuple(moved)) for lab in nums["fixed_at_nominal"])
    names = [a.name for a in spec.actuators]
    assert {f"R[{a}]" for a in names} | {f"K3[{a}]" for a in names} | {"mass"} <= set(nums["fixed_at_nominal"])
    assert ("T0" in nums["fixed_at_nominal"]) == ("T0" not in spreads)
    assert (f"x[{names[0]}]" in nums["fixed_at_nominal"]) == ("position" not in spreads)


def test_a_nominal_spec_lists_the_geometry_and_the_period_as_fixed():
    from maglevctl.certify.robust_proof import fixed_at_nominal

    spec = _spec()
    fixed = fixed_at_nominal(spec)
    names = [a.name for a in spec.actuators]
    assert fixed[-(3 * len(names) + 1):] == ([f"K3[{a}]" for a in names] + [f"x[{a}]" for a in names]
                                             + [f"y[{a}]" for a in names] + ["T0"])


def test_a_destabilising_period_the_search_reports_is_unstable_by_brute_force(design):
    """The search's counterexample along T0 (a slow clock), 3 % beyond it: the simulated loop on the rebuild
    at that period grows under the reported delay sequence."""
    from maglevctl.certify.robust_proof import robust_margin
    from maglevctl.plant.uncertainty import scenario_from_vector, vector_base, vector_labels
    from tests.test_robust_proof import _growth

    spec = _only(T0=T0_SPREAD)
    m = robust_margin(spec, design)
    assert m.k_unstable is not None and m.unstable_factors is not None
    v = np.array([m.unstable_factors[lab] for lab in vector_labels(spec)])
    base = vector_base(spec)
    beyond = scenario_from_vector(spec, base + 1.03 * (v - base), "beyond")
    assert _growth(spec, design, beyond, m.unstable_sequence) > 1.0
    short = scenario_from_vector(spec, base + 0.9 * (v - base), "short")
    assert _growth(spec, design, short, m.unstable_sequence) < 1.0


def test_robust_sampled_moves_the_new_parameters_and_lists_the_rest(design):
    from maglevctl.certify.deployed import robust_check

    spec = _only(T0=T0_SPREAD, position=POSITION_SPREAD)
    check = robust_check(spec, design, samples=2, seed=1)
    nums = check.numbers
    names = [a.name for a in spec.actuators]
    assert nums["one_at_a_time_points"] == 2 * (2 * len(names) + 1)
    assert "T0" not in nums["fixed_at_nominal"] and f"x[{names[0]}]" not in nums["fixed_at_nominal"]
    assert "mass" in nums["fixed_at_nominal"]


def test_robust_sampled_reports_a_slow_clock_that_destabilises_the_loop(design):
    """T0 at +3 sigma of a 20 % spread (the clock 1.6 times slow; the proof's search on 1 % finds the
    output-feedback loop unstable from 1.585): the state-feedback loop rebuilt at that period has a spectral
    radius above 1 (numpy's eigenvalues of A* - B* F on the rebuild), the check fails there and says so."""
    from maglevctl.api.headlines import _robust_headline
    from maglevctl.certify.deployed import robust_check
    from maglevctl.certify.rebuild import simulate_lifted
    from maglevctl.plant.uncertainty import one_at_a_time_points, perturbed_spec

    spec = _only(T0=0.2)
    slow = next(p for p in one_at_a_time_points(spec) if p.name.startswith("T0+"))
    assert slow.T0 == pytest.approx(1.6, rel=0, abs=1e-15)
    r = design.remote
    fam = simulate_lifted(perturbed_spec(spec, slow), design.local, r.delays)
    F = np.asarray(r.F)
    n_xi = F.shape[1]
    A, B = fam.pairs(None)
    assert max(float(np.max(np.abs(np.linalg.eigvals(A[d][:n_xi, :n_xi] - B[d][:n_xi] @ F)))) for d in r.delays) > 1.0
    check = robust_check(spec, design, samples=0, seed=1)
    fails = {f["scenario"]: f for f in check.numbers["failures"]}
    assert not check.passed and fails[slow.name]["T0_factor"] == slow.T0
    assert "T0=1.6000" in _robust_headline(check.numbers)
