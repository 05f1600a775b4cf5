"""``maglevctl bus``, ``simulate --delays bus`` and the pipeline from a spec whose delays come from the bus model.

Expected values: the closed form of maglevctl.network.delays (tested against
published figures and the event simulation in test_bus.py), the paper's
Table I, and round trips (what design-remote writes against what the model
says; what the engine applies against what the sampler draws from the run's
generator).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from maglevctl.cli.main import app
from maglevctl.io.specs import load_spec
from maglevctl.network.delays import delay_model
from maglevctl.network.events import bus_simulator
from maglevctl.plant.uncertainty import UNCERTAIN_ACTUATOR_PARAMETERS
from tests.conftest import PLANTS

PROFIBUS_SPEC = PLANTS / "triple_maglev_profibus.yaml"
TABLE_I = {1: 0.0821, 2: 0.723, 3: 0.1949}
#: Total variation between Table I and the rig's model: each share within
#: ~0.6 percentage point (test_bus.py), so the distance stays below 1 point.
TABLE_I_TOTAL_VARIATION = 0.01


def _invoke(*args: str):
    return CliRunner().invoke(app, list(args))


def test_bus_text_reports_bus_delays_N_and_grid():
    result = _invoke("bus", str(PROFIBUS_SPEC))
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert "Profibus-DP at 1.5 Mbit/s" in out and "3 slave(s), 36 bytes of I/O" in out
    assert "bus cycle T_BC = 1911 t_bit = 1.274 ms" in out
    assert "dominant: master" in out
    assert "would give d = 1 every period" in out
    assert "N = 4; the spec's N = 4 fits" in out
    model = delay_model(load_spec(PROFIBUS_SPEC).network.profibus, 0.005)
    probs = ", ".join(f"{p:.4g}" for p in model.probabilities)
    assert f"design grid: delays [1, 2, 3] with probabilities [{probs}] from the bus model" in out


def test_bus_json_matches_the_model_and_compares_with_measured(tmp_path):
    data = yaml.safe_load(PROFIBUS_SPEC.read_text())
    data["network"]["delays"] = list(TABLE_I)
    data["network"]["probabilities"] = list(TABLE_I.values())
    path = tmp_path / "both.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    result = _invoke("bus", str(path), "--json")
    assert result.exit_code == 0, result.output
    s = json.loads(result.stdout)
    model = delay_model(load_spec(path).network.profibus, 0.005)
    assert [r["d"] for r in s["delay_distribution"]] == list(model.delays)
    assert [r["probability"] for r in s["delay_distribution"]] == list(model.probabilities)
    assert s["bus_cycle_bits"] == 1911 and s["N_min"] == 4 and s["dominant"] == "master"
    assert s["design_grid"] == {"source": "measured", "delays": [1, 2, 3], "probabilities": list(TABLE_I.values())}
    c = s["comparison"]
    assert c["same_set"] and c["total_variation"] < TABLE_I_TOTAL_VARIATION
    assert {r["d"]: r["measured"] for r in c["rows"]} == TABLE_I
    assert sum(t["mean_s"] for t in s["terms"]) == pytest.approx(s["mean_delay_s"], rel=1e-12)


def test_bus_without_a_profibus_section_is_one_line_exit_2():
    result = _invoke("bus", str(PLANTS / "triple_maglev.yaml"))
    assert result.exit_code == 2
    assert result.stderr.strip() == "Error: network.profibus: not given: `maglevctl bus` needs a Profibus-DP configuration"


def test_bus_bad_baud_is_one_line_exit_2(tmp_path):
    data = yaml.safe_load(PROFIBUS_SPEC.read_text())
    data["network"]["profibus"]["baud"] = 2_000_000
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    result = _invoke("bus", str(path))
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: network.profibus.baud: 2000000 bit/s is not a Profibus-DP rate")


@pytest.mark.parametrize("extra,message", [
    (["--delays", "bus"], "Error: --delays bus: the plant spec has no network.profibus section"),
    (["--delays", "histogram"], "Error: --delays must be 'design' or 'bus', got 'histogram'"),
])
def test_simulate_delays_option_errors(paper_design, tmp_path, extra, message):
    result = _invoke("simulate", str(PLANTS / "triple_maglev.yaml"), str(paper_design), "--scenario", "hierarchical",
                     "-o", str(tmp_path / "t.h5"), "--duration", "0.1", *extra)
    assert result.exit_code == 2, result.output
    assert result.stderr.strip() == message
    assert not (tmp_path / "t.h5").exists()


def test_engine_applies_the_delays_the_bus_simulation_draws(paper_design, triple_spec):
    from maglevctl.io.design_h5 import read_design
    from maglevctl.simulate.engine import Experiment, run_batch, run_generator

    d = read_design(paper_design)
    pb_spec = load_spec(PROFIBUS_SPEC)
    sampler = bus_simulator(pb_spec.network.profibus, triple_spec.sampling.T0, triple_spec.sampling.N)
    exp = Experiment(spec=triple_spec, local=d.local, remote=d.remote, kalman=d.kalman, duration=0.4,
                     plant_model="linear", noise=False, delay_sampler=sampler)
    seed, runs = 3, [0, 5]
    res = run_batch(exp, runs, seed, keep_traces=True)
    for col, run in enumerate(runs):
        rng = run_generator(seed, run)
        rng.standard_normal(len(UNCERTAIN_ACTUATOR_PARAMETERS) * triple_spec.n_actuators + 1)  # the factors first
        expected = sampler.draw(rng, exp.n_periods)
        assert np.array_equal(res.traces["delays"][col].astype(int), expected)
    # without the sampler the same runs draw other delays (i.i.d. from the design's probabilities)
    iid = run_batch(replace(exp, delay_sampler=None), runs, seed, keep_traces=True)
    assert not np.array_equal(iid.traces["delays"], res.traces["delays"])


@pytest.mark.slow
def test_pipeline_from_the_bus_model(tmp_path):
    """design-local, design-remote, verify and simulate --delays bus on a spec with no measured delays."""
    from maglevctl.io.design_h5 import read_design

    design = tmp_path / "design.h5"
    r = _invoke("design-local", str(PROFIBUS_SPEC), "-o", str(design))
    assert r.exit_code == 0, r.output
    r = _invoke("design-remote", str(PROFIBUS_SPEC), str(design), "--no-per-delay")
    assert r.exit_code == 0, r.output
    model = delay_model(load_spec(PROFIBUS_SPEC).network.profibus, 0.005)
    remote = read_design(design).remote
    assert tuple(remote.delays) == model.delays
    assert tuple(remote.probabilities) == pytest.approx(model.probabilities, rel=1e-12)
    # The deployable design (the spec's default): verify's default gate.
    r = _invoke("verify", str(design), "--plant", str(PROFIBUS_SPEC), "-o", str(tmp_path / "certificate.json"))
    assert r.exit_code == 0, r.output
    r = _invoke("simulate", str(PROFIBUS_SPEC), str(design), "--scenario", "hierarchical", "--delays", "bus",
                "--duration", "1.5", "-o", str(tmp_path / "traces.h5"), "--json")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["delays"] == "bus" and s["stays_up"]
    import h5py

    with h5py.File(tmp_path / "traces.h5") as f:
        delays = f["variants/hierarchical/delays"][()]
    assert set(np.unique(delays)) <= set(model.delays)


@pytest.mark.parametrize("delays,has_trace,message", [
    ((1, 2), False, "--delays bus: the bus model gives delay 3 (units of T0), not in the design's delay set [1, 2]"),
    ((1, 2, 3), True, "--delays bus and --delay-trace both choose the delays: give one"),
])
def test_delays_bus_refuses_before_simulating(delays, has_trace, message):
    from types import SimpleNamespace

    from maglevctl.api.simulation import delay_sampler as _delay_sampler
    from maglevctl.domain.errors import InputFileError

    spec = load_spec(PROFIBUS_SPEC)
    with pytest.raises(InputFileError) as err:
        _delay_sampler("bus", spec, SimpleNamespace(delays=delays), has_trace)
    assert str(err.value) == message


def test_bus_sampler_survives_pickling_for_dask_workers():
    import pickle

    spec = load_spec(PROFIBUS_SPEC)
    sim = bus_simulator(spec.network.profibus, spec.sampling.T0, spec.sampling.N)
    copy = pickle.loads(pickle.dumps(sim))
    assert np.array_equal(copy.draw(np.random.default_rng(4), 100), sim.draw(np.random.default_rng(4), 100))
