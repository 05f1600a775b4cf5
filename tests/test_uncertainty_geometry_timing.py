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
    from maglevctl.domain.spec import parse_spec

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
    from maglevctl.domain.spec import parse_spec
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

    _spec(position=5e-3)  # 3 sigma = 15 mm on a 117 mm triangle: fine
    for sigma, what in ((0.01, "support polygon"), (0.02, "collinear"), (0.05, "smallest distance")):
        with pytest.raises(SpecError) as exc:
            _spec(position=sigma)
        assert "uncertainty.position" in str(exc.value) and what in str(exc.value)
    with pytest.raises(SpecError, match="uncertainty.T0"):
        _spec(T0=0.34)
    from maglevctl.domain.spec import parse_spec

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
