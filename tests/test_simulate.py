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

from maglevctl.domain.controllers import LocalControllerState, RemoteControllerState, most_probable_delay
from maglevctl.simulate.engine import (
    Experiment,
    monte_carlo,
    rk4_substeps,
    run_batch,
    run_generator,
)
from maglevctl.lifted.prediction import static_prediction
from tests.conftest import PLANTS

#: Reference controller classes (BLAS dot products) against the batched
#: fixed-order sums: rounding only, on signals of order 1 V.
SEMANTICS_ATOL = 1e-9

#: Fast-rate linear simulation against the slow-rate lifted recursion:
#: the same products in another order, over 25 periods of a stable loop.
LIFTED_REL_TOL = 1e-9

#: Hierarchical with the remote integrator, noise off, after 4 s: the final
#: position error [m] must be below this.  The integral loop decays at
#: >= 25 1/s (the certified rate), so 3 s after the coin only the nonlinear
#: plant's slow residue is left; 1 um is 0.2 % of the local-only offset.
INTEGRAL_FINAL_ERROR_M = 1e-6

#: The same with sensor noise on and random delays: the noise-driven
#: position error (kalman.W on every output) averaged over the last 0.5 s.
INTEGRAL_FINAL_ERROR_NOISY_M = 1e-4

#: Linear plant against the static fixed point, 7 s after the coin: the
#: slowest closed-loop modes (the local weights' poles near z = 1) leave a
#: residue of ~4e-6 at 3 s and ~3e-13 at 7 s (measured); rounding remains.
LINEAR_STATIC_REL_TOL = 1e-9
LINEAR_SETTLE_S = 8.0


def _nonlinear_rel_tol(z: float, gap: float) -> float:
    """Bound on the relative deviation of the nonlinear plant's offset from the linear one.

    ``P = k (I0 + dI)^2 / (g0 + dz)^2``: relative to the first-order terms the
    second-order ones are (3/2) dz/g0 (the gap), (1/2) dI/I0 (the current)
    and 2 (dI/I0)(dz/g0)/(dz/g0) (the cross term); at the static balance
    K1 dI = -K2 dz gives dI/I0 = dz/g0, so together at most 4 dz/g0.
    """
    return 4.0 * abs(z) / gap


@pytest.fixture(scope="module")
def triple(paper_design, paper_design_integral):
    """The paper's rig with its certified designs (session fixtures of conftest), without and with
    remote integral action."""
    from maglevctl.io.design_h5 import read_design
    from maglevctl.io.specs import load_spec_file

    loaded = load_spec_file(PLANTS / "triple_maglev.yaml")
    designs = {False: read_design(paper_design), True: read_design(paper_design_integral)}
    remotes = {i: (d.remote, d.kalman) for i, d in designs.items()}
    return loaded, designs[False], remotes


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
    assert local_z > 100 * INTEGRAL_FINAL_ERROR_M  # there is an offset to remove
    assert abs(res.final_error[0]) < INTEGRAL_FINAL_ERROR_M
    noisy = run_batch(_exp(triple, integral=True, duration=4.0), [0, 1, 2], seed=3)
    assert noisy.stays_up.all()
    assert np.all(np.abs(noisy.final_error) < INTEGRAL_FINAL_ERROR_NOISY_M)


def test_hierarchical_without_integrator_keeps_the_static_gain_offset(triple):
    loaded, design, _ = triple
    predicted = static_prediction(loaded.spec, design.local, design.remote, design.kalman).hierarchical_z[2]
    local_z = static_prediction(loaded.spec, design.local, None, None).local_only_z
    # the load pushes the gap open (z positive downward); the deployable remote gain keeps the offset of the
    # observer-based loop no worse than the local level's (docs/remote-design.md)
    assert local_z >= predicted > 0
    exp = _exp(triple, integral=False, duration=LINEAR_SETTLE_S, noise=False, delay_trace=(2,), plant_model="linear")
    linear = run_batch(exp, [0], seed=1, keep_traces=True)
    # The fixed point is the periodic steady state at the slow instants kT (z ripples within a period).
    N = loaded.spec.sampling.N
    z_slow = linear.traces["states"][0][::N, 3]
    assert z_slow[-1] == pytest.approx(predicted, rel=LINEAR_STATIC_REL_TOL)
    res = run_batch(_exp(triple, integral=False, duration=4.0, noise=False, delay_trace=(2,)), [0], seed=1)
    assert res.stays_up[0]
    from maglevctl.plant.nonlinear import nonlinear_platform

    g0 = float(np.min(nonlinear_platform(loaded.spec).op.g0))
    assert res.final_error[0] == pytest.approx(predicted, rel=_nonlinear_rel_tol(predicted, g0))
    # With the sensor noise and random delays it stays up too, around the same offset.
    noisy = run_batch(_exp(triple, integral=False, duration=4.0), [0, 1, 2], seed=3)
    assert noisy.stays_up.all()
    np.testing.assert_allclose(noisy.final_error, predicted, rtol=_nonlinear_rel_tol(predicted, g0))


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
    from maglevctl.io.design_h5 import write_design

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
    (["--scenario", "bogus"], "Error: unknown scenario 'bogus'; choose one of preliminary, experiment-1, "
                              "experiment-2, experiment-3, experiment-4, remote-only (older names, aliases for one "
                              "release: single, local-only, local-only-integral, hierarchical, "
                              "hierarchical-integral)\n"),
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


@pytest.mark.slow
def test_examples_run_experiments_end_to_end(tmp_path, paper_design, paper_design_integral):
    """examples/run_experiments.py: the five experiments through the CLI code, on the rig's designs.

    The script's own design step is the session's (``--designs``): conftest builds the paper's
    designs with the same calls the script makes (run_design_local, run_design_remote with
    per_delay=False), so the run is the script's bit for bit and the rig is designed once per run.

    Expected outcomes are the paper's for the hierarchical experiments (stays up; the integrator
    removes the offset) and the consistent model's for the local-only ones (stays up: docs/method.md §7).
    """
    from tests.conftest import load_example

    # 5 s: the load at 1 s and the 4 s after it that the published experiments span (shorter runs
    # are not compared with the paper: scenarios.covers_paper_experiment).
    report = load_example("run_experiments").main([str(tmp_path), "--duration", "5", "--designs",
                                                   str(paper_design), str(paper_design_integral)])
    assert set(report) == {"single", "local-only", "local-only-integral", "hierarchical", "hierarchical-integral"}
    assert all(r["stays_up"] for r in report.values())
    assert report["hierarchical"]["agrees_with_paper"] and report["hierarchical-integral"]["agrees_with_paper"]
    assert not report["local-only"]["agrees_with_paper"]  # the rig fell; the consistent model does not
    local_z = report["local-only"]["final_position_error_m"]
    # The default remote design is the deployable one: its offset under the load is required to be no
    # worse than the local level's alone (docs/remote-design.md), which the nonlinear run confirms.
    assert 0.0 < report["hierarchical"]["final_position_error_m"] <= local_z
    assert abs(report["hierarchical-integral"]["final_position_error_m"]) < 0.1 * local_z
    assert json.loads((tmp_path / "experiments.json").read_text()) == json.loads(json.dumps(report))
    for name in report:
        assert (tmp_path / f"{name}.h5").stat().st_size > 0
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 0
