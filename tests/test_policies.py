"""Delay policies (buffered), the mean-square objective and the delay-dependent certificate (issue 16).

Expected values come from elsewhere than the code under test: a fast-rate
simulation of a held reference (the dropout mode), a direct per-period rule
(the slaves' buffer), the issue's measured single-delay limits on the rig
(the buffered rate), the spectral radius of the second-moment map (mean-square
rates), and gcc-compiled C against the Python reference.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import PLANTS

#: The brute-force and lifted dropout modes are the same sums in another order: rounding only.
LIFT_RTOL = 1e-12

#: Done-when of issue 16: buffered theta within this fraction of the gridded single-delay limit at d_max.
BUFFERED_THETA_RTOL = 0.05

#: The gridded design's single-delay limits at d_max = 3 on the rig, measured on main and quoted in
#: issue 16 (per-delay report, 5 % search tolerance): without / with the remote integrator [1/s].
RIG_SINGLE_DELAY_LIMIT_D3 = {False: 70.4, True: 62.3}

#: Relative change of the gain in the "slightly wrong gain" tests.
GAIN_PERTURBATION = 0.02

#: Relative change of one diagonal entry of P in the "slightly wrong P" test.
P_PERTURBATION = 0.02

#: Late-packet probability of the simulation test: five times the floor verify checks.
SIM_LATE_PROBABILITY = 0.05

C_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
BUFFER_HARNESS = Path(__file__).resolve().parent / "c" / "buffer_harness.c"


def _gcc() -> str:
    gcc = shutil.which("gcc")
    if gcc is None:
        if os.environ.get("CI"):
            pytest.fail("gcc is required for the buffered-policy C test")
        pytest.skip("gcc not installed (required in CI)")
    return gcc


# ---------------------------------------------------------------------------- the dropout mode


def test_dropout_mode_is_the_reference_held_for_a_whole_period():
    """late_pair against N fast steps of x+ = A0 x + B0 r with r held, for every delay's lifted pair."""
    from maglevctl.lifted.lifting import lift_dual_rate
    from maglevctl.lifted.modes import late_pair

    rng = np.random.default_rng(16)
    n_chi, n, N = 7, 2, 4
    A0 = rng.standard_normal((n_chi, n_chi))
    A0 *= 0.9 / np.max(np.abs(np.linalg.eigvals(A0)))
    B0 = rng.standard_normal((n_chi, n))
    chi, r_held, r_new = rng.standard_normal(n_chi), rng.standard_normal(n), rng.standard_normal(n)
    x = chi.copy()
    for _ in range(N):
        x = A0 @ x + B0 @ r_held
    expected = np.concatenate([x, r_held])
    for d in range(1, N):
        A_late, B_late = late_pair(*lift_dual_rate(A0, B0, N, d))
        got = A_late @ np.concatenate([chi, r_held]) + B_late @ r_new  # r_new is never applied
        assert np.max(np.abs(got - expected)) <= LIFT_RTOL * np.max(np.abs(expected))


def test_verify_and_design_remote_build_the_same_dropout_mode_as_a_held_reference(triple_spec, buffered_design):
    """verify builds the dropout mode with the lifted layer's late_pair, but from its own lifted pairs
    (the fast-rate simulation of certify.rebuild), design-remote from its closed-form lifting: both
    against N steps of the stored fast loop chi+ = A0 chi + B0 r with r held, from every unit state."""
    from maglevctl.certify.gates import MODEL_MATCH_RTOL
    from maglevctl.certify.rebuild import simulate_lifted
    from maglevctl.io.design_h5 import read_design
    from maglevctl.lifted.modes import late_pair

    design = read_design(buffered_design)
    r = design.remote
    A0, B0 = design.local_closed_loop["A0"], design.local_closed_loop["B0"]
    n_chi, n = B0.shape
    chi, held = np.eye(n_chi + n)[:, :n_chi].T, np.eye(n_chi + n)[:, n_chi:].T  # unit states, column blocks
    X = np.zeros((n_chi, n_chi + n))
    for j in range(n_chi + n):  # one period of the fast loop from each unit (chi, r_held)
        x, u = chi[:, j].copy(), held[:, j]
        for _ in range(r.N):
            x = A0 @ x + B0 @ u
        X[:, j] = x
    expected = np.vstack([X, np.hstack([np.zeros((n, n_chi)), np.eye(n)])])
    (d,) = r.delays
    fam = simulate_lifted(triple_spec, design.local, [d])
    A_verify, B_verify = late_pair(fam.A_star[d], fam.B_star[d])
    scale = np.max(np.abs(expected))
    assert np.max(np.abs(A_verify - expected)) <= MODEL_MATCH_RTOL * scale and not np.any(B_verify)
    assert np.max(np.abs(r.A_late - expected)) <= MODEL_MATCH_RTOL * scale and not np.any(r.B_late)


# ---------------------------------------------------------------------------- the slaves' buffer


def _buffer_events(N: int, periods: int, seed: int) -> tuple[list[tuple[int, int, float]], list[float]]:
    """Random arrivals (one packet per period at a random tick, or lost) and, by the per-period rule, the
    reference each tick must use: r_k from tick d_max on if it arrived by then, else the previous one."""
    rng = np.random.default_rng(seed)
    d_max = N - 1
    events, expected = [], []
    held = 0.0
    for _ in range(periods):
        r = float(rng.standard_normal())
        arrival = int(rng.integers(0, N + 1))  # N: lost / later than the period
        new = held if arrival > d_max else r
        for m in range(N):
            events.append((int(m == 0), int(m == arrival), r))
            expected.append(new if m >= d_max else held)
        held = new
    return events, expected


def test_reference_buffer_applies_at_d_max_and_drops_late_packets():
    from maglevctl.domain.controllers import ReferenceBuffer

    N = 4
    events, expected = _buffer_events(N, 60, seed=3)
    buf = ReferenceBuffer(d_max=N - 1)
    got = []
    for freeze, arrived, r in events:
        if freeze:
            buf.freeze()
        if arrived:
            buf.receive(r)
        got.append(buf.step())
    assert got == expected


def test_c_buffer_matches_python(buffered_design, tmp_path):
    """The generated local header's buffer, compiled and run, against ReferenceBuffer (bit for bit)."""
    from maglevctl.export.render import GateResult, render, write_output_files
    from maglevctl.domain.controllers import ReferenceBuffer
    from maglevctl.io.design_h5 import read_design

    gcc = _gcc()
    design = read_design(buffered_design)
    res = render(design, "c", "ab" * 32, GateResult(True, None, "0" * 64, "certified: test build"))
    write_output_files(tmp_path, res.files)
    p = res.prefix
    header = res.files[f"{p}_local.h"].decode()
    assert f"#define {p.upper()}_LOCAL_BUFFER_TICK {design.remote.d_max}" in header
    exe = tmp_path / "buffer"
    subprocess.run([gcc, *C_FLAGS, f"-I{tmp_path}", f"-DHARNESS_PREFIX={p}", f"-DHARNESS_UPREFIX={p.upper()}",
                    f'-DHARNESS_LOCAL_H="{p}_local.h"', str(BUFFER_HARNESS), "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    events, _ = _buffer_events(design.remote.N, 80, seed=5)
    text = f"{len(events)}\n" + "".join(f"{f} {a} {float(r).hex()}\n" for f, a, r in events)
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout.split("\n")
    buf = ReferenceBuffer(d_max=design.remote.d_max)
    for (freeze, arrived, r), line in zip(events, out):
        if freeze:
            buf.freeze()
        status = (0 if buf.receive(r) else -1) if arrived else 0
        c_status, c_r = line.split()
        assert int(c_status) == status and float.fromhex(c_r) == buf.step()
    ini = render(design, "labview", "ab" * 32, GateResult(True, None, "0" * 64, "certified")).files[f"{p}.ini"]
    assert f"apply_tick = {design.remote.d_max}" in ini.decode()
    assert f"[remote.d{design.remote.N}]" in ini.decode()  # the dropout mode for the observer


# ---------------------------------------------------------------------------- buffered design and verify


@pytest.mark.slow
@pytest.mark.parametrize("integral", [False, True])
def test_buffered_rig_reaches_the_single_delay_limit_and_verifies(integral, buffered_design,
                                                                  buffered_design_integral):
    from maglevctl.certify.stage import STATE_FEEDBACK_REQUIRED, verify_design
    from maglevctl.io.design_h5 import design_arrays_sha256, read_design

    path = buffered_design_integral if integral else buffered_design
    d = read_design(path)
    r = d.remote
    assert r.policy == "buffered" and r.delays == (3,)
    ref = RIG_SINGLE_DELAY_LIMIT_D3[integral]
    assert abs(r.theta_max - ref) <= BUFFERED_THETA_RTOL * ref
    res = verify_design(d, design_arrays_sha256(path), None)
    checks = {c["name"]: c for c in res.certificate["checks"]}
    assert res.passed, res.failed
    assert checks["late_packet"]["required"] and checks["late_packet"]["passed"]
    assert checks["late_packet"]["numbers"]["late_probability_checked"] >= 0.01


@pytest.mark.slow
def test_verify_fails_a_slightly_wrong_dropout_mode(buffered_design):
    from maglevctl.certify.stage import STATE_FEEDBACK_REQUIRED, verify_design
    from maglevctl.io.design_h5 import design_arrays_sha256, read_design

    d = read_design(buffered_design)
    bad = replace(d, remote=replace(d.remote, A_late=d.remote.A_late * (1.0 + 1e-6)))
    res = verify_design(bad, design_arrays_sha256(buffered_design), None)
    assert not res.passed and "late_packet" in res.failed


@pytest.mark.slow
def test_buffered_platform_stays_up_under_the_load_with_late_packets(triple_spec, buffered_design):
    from maglevctl.io.design_h5 import read_design
    from maglevctl.simulate.engine import Experiment, run_batch

    d = read_design(buffered_design)
    r = d.remote
    for p_late in (None, SIM_LATE_PROBABILITY):
        exp = Experiment(spec=triple_spec, local=d.local, remote=r, kalman=d.kalman, duration=3.0,
                         late_probability=p_late)
        res = run_batch(exp, [0], seed=2, keep_traces=True)
        assert res.stays_up[0]
        refs = res.traces["references"][0]
        changes = np.nonzero(np.any(np.diff(refs, axis=0) != 0, axis=1))[0] + 1  # ticks where r changed
        assert np.all(changes % r.N == r.d_max)  # only ever at the d_max-th tick
        if p_late is not None:
            late = res.traces["delays"][0] == r.N
            assert 0 < late.sum() < late.size
            assert not any(k * r.N + r.d_max in set(changes) for k in np.nonzero(late)[0])


# ---------------------------------------------------------------------------- mean-square and delay-dependent


@pytest.fixture(scope="module")
def single_designs(tmp_path_factory):
    """Mean-square and delay-dependent designs of the single maglev (8 lifted states: cheap LMIs)."""
    from maglevctl.io.specs import load_spec_file
    from maglevctl.io.design_h5 import write_design
    from maglevctl.local.stage import run_design_local
    from maglevctl.remote.stage import run_design_remote

    loaded = load_spec_file(PLANTS / "single_maglev.yaml")
    local = run_design_local(loaded).design
    out = {}
    for name, kw in (("ms", {"objective": "mean-square"}), ("dd", {"certificate": "delay-dependent"})):
        stage = run_design_remote(loaded.spec, local, per_delay=False, **kw)
        path = tmp_path_factory.mktemp(name) / "design.h5"
        write_design(path, stage.design)
        out[name] = (path, stage)
    return loaded.spec, out


def _ms_rate(spec, r, F) -> float:
    """True mean-square rate of gain F: -ln rho(sum p_d Acl (x) Acl) / 2T, dense (independent of any P)."""
    A, B = (r.A_aug, r.B_aug) if r.integral else (r.A_star, r.B_star)
    p = dict(zip(spec.network.delays, spec.network.probabilities))
    K = sum(p[d] * np.kron(A[d] - B[d] @ F, A[d] - B[d] @ F) for d in A)
    return float(-np.log(np.max(np.abs(np.linalg.eigvals(K)))) / (2 * r.T))


@pytest.mark.slow
def test_mean_square_design_is_certified_and_a_slightly_wrong_gain_fails(single_designs):
    from maglevctl.certify.stage import STATE_FEEDBACK_REQUIRED, verify_design
    from maglevctl.io.design_h5 import design_arrays_sha256, read_design

    spec, designs = single_designs
    path, stage = designs["ms"]
    d = read_design(path)
    r = d.remote
    assert r.objective == "mean-square"
    assert r.theta_max >= stage.theta_worst_case - spec.remote_design.tolerance  # it contains the common LMI
    assert _ms_rate(spec, r, r.F) >= r.theta  # the certificate's claim holds for the gain itself
    # A mean-square design is a decay-rate design: the deployed gate (verify's default) refuses it for
    # want of attenuation and amplitude certificates; its own gate is the state-feedback one, in which
    # mean_square_exact stands for the per-delay radius and the common P.
    assert not verify_design(d, design_arrays_sha256(path), None).passed
    res = verify_design(d, design_arrays_sha256(path), None, STATE_FEEDBACK_REQUIRED)
    assert res.passed and "mean_square_exact" in [c["name"] for c in res.certificate["checks"] if c["required"]]
    # A claim 1 % above the gain's true mean-square rate: no P can prove it, whatever verify tries.
    true = _ms_rate(spec, r, r.F)
    bad = replace(d, remote=replace(r, theta=true * (1 + 0.01)))
    res = verify_design(bad, design_arrays_sha256(path), None, STATE_FEEDBACK_REQUIRED)
    assert not res.passed and "mean_square_exact" in res.failed
    # verify's exact mean-square check on the design's own P at the rate it certifies, then on a P one
    # entry of which is slightly wrong.
    from maglevctl.certify.exact import closed_loop_exact, decay_factor_lower_bound
    from maglevctl.certify.policies import mean_square_exact

    p = dict(zip(spec.network.delays, spec.network.probabilities))
    modes = {k: closed_loop_exact(r.A_star[k], r.B_star[k], r.F) for k in r.A_star}
    lam = decay_factor_lower_bound(r.theta_certified * (1 - 1e-4), r.T)
    P = np.linalg.inv(r.X)
    P = 0.5 * (P + P.T)
    assert mean_square_exact(modes, p, P, lam)["passed"]
    i = int(np.argmin(np.diag(P)))
    P_bad = P.copy()
    P_bad[i, i] *= 1 - P_PERTURBATION
    assert not mean_square_exact(modes, p, P_bad, lam)["passed"]


@pytest.mark.slow
def test_delay_dependent_certificate_verifies_and_a_slightly_wrong_gain_or_P_fails(single_designs):
    from maglevctl.certify.stage import STATE_FEEDBACK_REQUIRED, verify_design
    from maglevctl.io.design_h5 import design_arrays_sha256, read_design, write_design

    spec, designs = single_designs
    path, stage = designs["dd"]
    d = read_design(path)
    r = d.remote
    assert r.certificate == "delay-dependent" and set(r.X_delay) == set(r.delays)
    res = verify_design(d, design_arrays_sha256(path), None, STATE_FEEDBACK_REQUIRED)  # a decay-rate design
    assert res.passed and "lyapunov_delay_dependent" in [c["name"] for c in res.certificate["checks"]
                                                          if c["required"]]
    claim = replace(r, theta=r.theta_certified)  # the certificate's own limit: no slack left
    for bad_r in (replace(claim, F=r.F * (1 + GAIN_PERTURBATION)),
                  replace(claim, X_delay={k: v * (1 + (0.05 if k == min(r.X_delay) else 0.0))
                                          for k, v in r.X_delay.items()})):
        res = verify_design(replace(d, remote=bad_r), design_arrays_sha256(path), None, STATE_FEEDBACK_REQUIRED)
        assert not res.passed and "lyapunov_delay_dependent" in res.failed


def test_design_remote_rejects_an_unknown_policy(tmp_path):
    from typer.testing import CliRunner

    from maglevctl.cli.main import app

    res = CliRunner().invoke(app, ["design-remote", str(PLANTS / "single_maglev.yaml"), "-o",
                                   str(tmp_path / "d.h5"), "--policy", "sometimes"])
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1] == \
        "Error: --policy: unknown value 'sometimes' (choose gridded or buffered)"
    assert not (tmp_path / "d.h5").exists()


@pytest.mark.slow
def test_compare_json_has_one_row_per_policy_and_objective(tmp_path):
    import json

    from typer.testing import CliRunner

    from maglevctl.cli.main import app

    res = CliRunner().invoke(app, ["design-remote", str(PLANTS / "single_maglev.yaml"), "--compare", "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)["rows"]
    assert [(x["policy"], x["objective"]) for x in rows] == [
        ("gridded", "worst-case"), ("gridded", "mean-square"), ("buffered", "worst-case"), ("buffered", "mean-square")]
    for x in rows:
        assert 0.0 <= x["robust_share"] <= 1.0 and x["gain_norm"] > 0
        assert x["settling_time_s"] is None or x["settling_time_s"] >= 0
    assert rows[2]["theta_max"] >= rows[0]["theta_max"] - 0.1  # one pair is never harder than three


# ---------------------------------------------------------------------------- late packets, gridded


def _with_late_packets(src: Path, dst: Path, p: float) -> Path:
    import yaml

    data = yaml.safe_load(src.read_text())
    data["network"]["late_probability"] = p
    data["network"].pop("policy", None)  # the default: gridded
    dst.write_text(yaml.safe_dump(data, sort_keys=False))
    return dst


def test_design_remote_refuses_late_packets_the_gridded_policy_does_not_model(tmp_path):
    """A packet later than the largest delay is refused at design time under the gridded policy, with
    its probability named; the buffered policy designs for it (its dropout mode)."""
    from typer.testing import CliRunner

    from maglevctl.cli.main import app

    spec = _with_late_packets(PLANTS / "single_maglev.yaml", tmp_path / "late.yaml", 0.03)
    out = tmp_path / "d.h5"
    res = CliRunner().invoke(app, ["design-remote", str(spec), "-o", str(out)])
    assert res.exit_code == 2, res.output
    last = res.output.strip().splitlines()[-1]
    assert last.startswith("Error: network.late_probability: 0.03 of the packets arrive after the largest delay")
    assert "network.policy: buffered" in last
    assert "Traceback" not in res.output
    assert not out.exists()


def test_verify_fails_a_gridded_design_against_a_spec_with_late_packets(paper_design, tmp_path):
    """The rig's gridded design passes its own spec's gate; the same design against the spec with 2 % late
    packets fails the required late_packet check, which names the share (not modelled, not ignored)."""
    from maglevctl.certify.stage import DEFAULT_REQUIRED, verify_design
    from maglevctl.io.specs import load_spec_file
    from maglevctl.io.design_h5 import design_arrays_sha256, read_design

    spec = load_spec_file(_with_late_packets(PLANTS / "triple_maglev.yaml", tmp_path / "late.yaml", 0.02))
    res = verify_design(read_design(paper_design), design_arrays_sha256(paper_design), spec,
                        required=DEFAULT_REQUIRED)
    checks = {c["name"]: c for c in res.certificate["checks"]}
    assert not res.passed
    assert checks["late_packet"]["required"] and not checks["late_packet"]["passed"]
    assert "network.late_probability 0.02" in checks["late_packet"]["numbers"]["reason"]
