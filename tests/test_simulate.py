"""The closed-loop simulator: reference semantics, lifted model, scenarios, reproducibility, CLI.

Expected values come from elsewhere than the simulator: the reference
controller classes of core/controllers.py, the lifted model of
core/lifting.py iterated at the slow rate, the linear static-gain fixed point
(solved as a linear system), and SeedSequence.spawn.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from maglevctl.core.controllers import LocalControllerState, RemoteControllerState, most_probable_delay
from maglevctl.core.simulate import (
    Experiment,
    monte_carlo,
    rk4_substeps,
    run_batch,
    run_generator,
    static_prediction,
)
from tests.conftest import PLANTS

#: Reference controller classes (BLAS dot products) against the batched
#: fixed-order sums: rounding only, on signals of order 1 V.
SEMANTICS_ATOL = 1e-9

#: Fast-rate linear simulation against the slow-rate lifted recursion:
#: the same products in another order, over 25 periods of a stable loop.
LIFTED_REL_TOL = 1e-9

#: The remote integrator's residual offset after 3 s, as a fraction of the
#: local-only static offset: the integral loop decays at ~25 1/s (stand-in
#: gain), so after 3 s only rounding-level error would remain without the
#: nonlinear plant's slow modes; 2 % leaves room for them.
INTEGRAL_RESIDUAL_FRACTION = 0.02

#: Nonlinear plant under an 8.5 g load (2 % of the weight) against the linear
#: static prediction: second-order force-law terms are ~2 % of the offset.
STATIC_PREDICTION_REL_TOL = 0.05


@pytest.fixture(scope="module")
def triple():
    from maglevctl.core.sim_remote import remote_for_simulation
    from maglevctl.spec import load_spec_file
    from maglevctl.workflow import run_design_local

    loaded = load_spec_file(PLANTS / "triple_maglev.yaml")
    design = run_design_local(loaded).design
    cl = design.local_closed_loop
    remotes = {i: remote_for_simulation(loaded.spec, cl["A0"], cl["B0"], cl["C0"], integral=i) for i in (False, True)}
    return loaded, design, remotes


def _exp(triple, integral=None, **kw):
    loaded, design, remotes = triple
    remote, kalman = remotes[integral] if integral is not None else (None, None)
    kw.setdefault("substeps", rk4_substeps(loaded.spec))
    return Experiment(spec=kw.pop("spec", loaded.spec), local=design.local, remote=remote, kalman=kalman, **kw)


def test_batched_controllers_follow_the_reference_classes(triple):
    exp = _exp(triple, integral=True, duration=1.5)
    res = run_batch(exp, [0], seed=7, keep_traces=True)
    tr = {k: v[0] for k, v in res.traces.items()}
    N = exp.spec.sampling.N
    locs = [LocalControllerState(c) for c in exp.local]
    rem = RemoteControllerState(exp.remote, exp.kalman)
    delays = tr["delays"].astype(int)
    lim = np.array([a.voltage_limit for a in exp.spec.actuators])
    r_before = r_k = np.zeros(3)
    for j in range(exp.n_steps):
        k, m = divmod(j, N)
        y = tr["outputs"][j]
        if m == 0:
            r_before = r_k
            r_k = rem.step(y, most_probable_delay(exp.remote) if k == 0 else int(delays[k - 1]))
        r = r_k if m >= delays[k] else r_before
        np.testing.assert_allclose(tr["references"][j], r, rtol=0, atol=SEMANTICS_ATOL)
        v = np.array([s.step(e) for s, e in zip(locs, r - y)])
        np.testing.assert_allclose(tr["controls"][j], np.clip(v, -lim, lim), rtol=0, atol=SEMANTICS_ATOL)


def test_linear_closed_loop_agrees_with_lifted_model_at_slow_instants(triple):
    loaded, design, remotes = triple
    spec = loaded.spec.model_copy(update={"disturbances": loaded.spec.disturbances.model_copy(update={"load": None})})
    remote, kalman = remotes[False]
    x0 = np.zeros(9)
    x0[3] = 2e-4  # a 0.2 mm gap offset of the centre of mass
    x0[5] = 1e-3  # and a roll of 1 mrad
    trace = (1, 3, 2, 2, 3, 1, 2)
    exp = _exp(triple, integral=False, spec=spec, duration=0.5, plant_model="linear", noise=False,
               delay_trace=trace, x0=tuple(x0))
    res = run_batch(exp, [0], seed=0, keep_traces=True)
    states = res.traces["states"][0]
    # Slow-rate recursion Psi+ = A*(d) Psi + B*(d) r with the reference remote controller.
    n_chi = design.local_closed_loop["A0"].shape[0]
    psi = np.concatenate([x0, np.zeros(n_chi - 9), np.zeros(3)])
    rem = RemoteControllerState(remote, kalman)
    N = spec.sampling.N
    for k in range(exp.n_steps // N):
        np.testing.assert_allclose(states[k * N], psi[:9], rtol=0, atol=LIFTED_REL_TOL * np.max(np.abs(x0)))
        d_prev = most_probable_delay(remote) if k == 0 else trace[(k - 1) % len(trace)]
        r = rem.step(remote.C_star @ psi, d_prev)
        d = trace[k % len(trace)]
        psi = remote.A_star[d] @ psi + remote.B_star[d] @ r


def test_hierarchical_with_remote_integrator_stays_up_and_removes_the_offset(triple):
    exp = _exp(triple, integral=True, duration=4.0, noise=False)
    res = run_batch(exp, [0], seed=1)
    assert res.stays_up[0]
    local_z = static_prediction(exp.spec, exp.local, None, None).local_only_z
    assert abs(res.final_error[0]) < INTEGRAL_RESIDUAL_FRACTION * abs(local_z)


def test_hierarchical_without_integrator_keeps_the_static_gain_offset(triple):
    exp = _exp(triple, integral=False, duration=4.0, noise=False, delay_trace=(2,))
    res = run_batch(exp, [0], seed=1)
    assert res.stays_up[0]
    predicted = static_prediction(exp.spec, exp.local, exp.remote, exp.kalman).hierarchical_z[2]
    assert predicted > 0  # the load pushes the gap open (z positive downward)
    assert abs(res.final_error[0] - predicted) < STATIC_PREDICTION_REL_TOL * predicted


def test_run_streams_are_spawned_children_and_batches_do_not_matter(triple):
    seed = 11
    for i, child in enumerate(np.random.SeedSequence(seed).spawn(3)):
        expect = np.random.Generator(np.random.PCG64(child)).standard_normal(4)
        np.testing.assert_array_equal(run_generator(seed, i).standard_normal(4), expect)
    exp = _exp(triple, integral=False, duration=0.4, uncertainty=True)
    whole = monte_carlo(exp, 5, seed, chunk=5, keep_traces=True)
    split = monte_carlo(exp, 5, seed, chunk=2, keep_traces=True)
    for key in whole.traces:
        np.testing.assert_array_equal(whole.traces[key], split.traces[key])
    np.testing.assert_array_equal(whole.peak_error, split.peak_error)


def _app():
    from maglevctl.cli.simulate import simulate

    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command("simulate")(simulate)
    app.callback()(lambda: None)
    return app


@pytest.fixture(scope="module")
def design_files(triple, tmp_path_factory):
    from maglevctl.artefacts.design_h5 import write_design

    _, design, remotes = triple
    out = tmp_path_factory.mktemp("designs")
    paths = {}
    for integral in (False, True):
        r, k = remotes[integral]
        paths[integral] = out / f"design_{int(integral)}.h5"
        write_design(paths[integral], dataclasses.replace(design, remote=r, kalman=k))
    return paths


def test_cli_json_summary_and_byte_reproducible_traces(design_files, tmp_path):
    import h5py

    plant = str(PLANTS / "triple_maglev.yaml")
    outs = []
    for i in range(2):
        out = tmp_path / f"traces{i}.h5"
        res = CliRunner().invoke(_app(), ["simulate", plant, str(design_files[True]), "--scenario",
                                          "hierarchical-integral", "-o", str(out), "--duration", "2", "--json",
                                          "--runs", "3", "--plots", str(tmp_path / "plots")])
        assert res.exit_code == 0, res.output
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    s = json.loads(res.stdout)
    assert s["scenario"] == "hierarchical-integral" and s["stays_up"] is True and s["fall_time_s"] is None
    assert [v["label"] for v in s["variants"]] == ["hierarchical-integral", "local-only"]
    assert s["monte_carlo"]["runs"] == 3 and 0 <= s["monte_carlo"]["stays_up_share"] <= 1
    assert (tmp_path / "plots" / "hierarchical-integral.png").stat().st_size > 0
    with h5py.File(tmp_path / "traces0.h5", "r") as f:
        g = f["variants/hierarchical-integral"]
        assert g["states"].shape == (401, 9) and g["controls"].shape == (400, 3) and g["delays"].shape == (100,)
        assert set(g["delays"][()]) <= {1, 2, 3}
        assert [bytes(e["name"]) for e in g["events"][()]] == [b"load placed"]
        assert f["monte_carlo/peak_position_error_m"].shape == (3,)


@pytest.mark.parametrize(("args", "message"), [
    (["--scenario", "bogus"], "Error: unknown scenario 'bogus'; choose one of single, local-only, "
                              "local-only-integral, hierarchical, hierarchical-integral\n"),
    (["--scenario", "single"], "Error: scenario 'single' needs a single-maglev spec (platform.kind: single); "
                               "triple_maglev is kind 'rigid'\n"),
    (["--scenario", "hierarchical", "--plant", "exact"], "Error: --plant must be 'nonlinear' or 'linear', got 'exact'\n"),
])
def test_cli_bad_input_is_one_line_exit_2(design_files, tmp_path, args, message):
    res = CliRunner().invoke(_app(), ["simulate", str(PLANTS / "triple_maglev.yaml"), str(design_files[False]),
                                      "-o", str(tmp_path / "t.h5"), *args])
    assert res.exit_code == 2
    assert res.stderr == message
    assert not (tmp_path / "t.h5").exists()


def test_cli_rejects_a_delay_outside_the_design(design_files, tmp_path):
    trace = tmp_path / "delays.txt"
    trace.write_text("2\n2\n4\n")
    res = CliRunner().invoke(_app(), ["simulate", str(PLANTS / "triple_maglev.yaml"), str(design_files[False]),
                                      "--scenario", "hierarchical", "--delay-trace", str(trace),
                                      "-o", str(tmp_path / "t.h5")])
    assert res.exit_code == 2
    assert res.stderr == ("Error: delay trace holds delay 4 (units of T0), not in the design's delay set [1, 2, 3]\n")


def test_cli_help():
    res = CliRunner().invoke(_app(), ["simulate", "--help"])
    assert res.exit_code == 0 and "--scenario" in res.output and "--scheduler" in res.output
