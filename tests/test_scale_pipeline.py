"""Every stage on generated plants of 4 and 6 maglevs, through the CLI.

new-plant (edited to the decay-rate design) -> check -> design-local -> design-remote -> verify -> codegen
(--uncertified: these are decay-rate designs, which codegen's deployed gate refuses) -> simulate, without and (n = 4) with remote integral action.  The expected
facts come from elsewhere than the code under test: verify's exact rational
Lyapunov check (exit 0 only if it holds) and an independent numpy
re-computation of the closed-loop spectral radius per delay from the stored
A*(d), B*(d) and F.

The generated polygons have the cyclic symmetry that splits the LMI into
small blocks (core/symmetry.py), so each case takes seconds; the split is
compared with the full LMI in tests/test_symmetry.py.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from maglevctl.certify.stage import STATE_FEEDBACK_REQUIRED
from maglevctl.cli.main import app

#: Lifted state dimension with order-3 local controllers: (n + 6) plant
#: states, 3 n controller states, n held references (docs/method.md §4.1).
def lifted_states(n: int) -> int:
    return (n + 6) + 3 * n + n


def _ok(args: list[str]) -> str:
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, f"{args[0]}: exit {result.exit_code}\n{result.output}"
    return result.stdout


@pytest.mark.slow
@pytest.mark.parametrize(("n", "N", "remote_options"), [
    (4, 4, []), (6, 4, []), (4, 4, ["--integral"]), (12, 4, []), (3, 2, []), (3, 8, []), (5, 4, ["--integral"]),
])
def test_full_pipeline_verifies(tmp_path, n, N, remote_options):
    plant, design, cert = tmp_path / "plant.yaml", tmp_path / "design.h5", tmp_path / "certificate.json"
    _ok(["new-plant", "--actuators", str(n), "--N", str(N), "-o", str(plant)])
    # The scale of the decay-rate LMI is what this test measures: the deployable design (new-plant's
    # default) goes through the default pipeline in tests/test_corpus.py.
    plant.write_text(plant.read_text().replace("deployable: true", "deployable: false"))
    check = json.loads(_ok(["check", str(plant), "--json"]))
    assert check["controllable"] and check["n_states"] == n + 6
    # With n > 3 maglevs, the n - 3 current combinations in the null space of
    # J^T exert no net force or torque: they never reach y (unobservable) but
    # decay at -R/L (detectable), so the design still goes through.
    assert check["observable"] is (n == 3) and check["detectable"] is True
    _ok(["design-local", str(plant), "-o", str(design)])
    remote = json.loads(_ok(["design-remote", str(plant), str(design), "--json", *remote_options]))
    assert remote["theta_certified"] > 0
    # The state-feedback gate: these generated designs carry no schema-2 (attenuation, amplitude)
    # certificate; the schema-2 checks still run and must not fail to run.
    _ok(["verify", str(design), "-o", str(cert), "--require", ",".join(STATE_FEEDBACK_REQUIRED)])
    certificate = json.loads(cert.read_text())
    assert certificate["verdict"]["passed"] is True
    # The output-feedback loop's decrease is proved exactly up to 160 joint states (12 maglevs: 144).
    observer = next(c for c in certificate["checks"] if c["name"] == "observer")
    assert observer["numbers"]["proof"] == ("exact" if observer["numbers"]["dimension"] <= 160 else "float")

    with h5py.File(design, "r") as f:
        F = f["remote/F"][()]
        delays = [int(d) for d in f["remote/delays"][()]]
        kind = "aug" if "--integral" in remote_options else "star"
        A = {d: f[f"remote/A_{kind}/{d}"][()] for d in delays}
        B = {d: f[f"remote/B_{kind}/{d}"][()] for d in delays}
    integral = "--integral" in remote_options
    # with integral action: one integrator per rigid-body direction that the gaps see (3)
    assert F.shape == (n, lifted_states(n) + (3 if integral else 0)) and delays == list(range(1, N))
    rho = max(max(abs(np.linalg.eigvals(A[d] - B[d] @ F))) for d in delays)
    T = N * 0.005
    assert rho < np.exp(-remote["theta_used"] * T) * (1 + 1e-9)

    # codegen's gate is verify's default (deployed) gate: a state-feedback certificate does not open it,
    # and --uncertified writes the headers marked as such.
    refused = CliRunner().invoke(app, ["codegen", str(design), "--target", "c", "-o", str(tmp_path / "c"),
                                       "--certificate", str(cert)])
    assert refused.exit_code == 1 and "the deployed gate" in refused.stderr, refused.output
    _ok(["codegen", str(design), "--target", "c", "-o", str(tmp_path / "c"), "--certificate", str(cert),
         "--uncertified"])
    headers = [p for p in (tmp_path / "c").iterdir() if p.suffix == ".h"]
    assert headers and all("UNCERTIFIED: " in p.read_text() for p in headers)
    scenario = "hierarchical-integral" if integral else "hierarchical"
    out = _ok(["simulate", str(plant), str(design), "--scenario", scenario, "--duration", "2",
               "-o", str(tmp_path / "traces.h5")])
    assert (tmp_path / "traces.h5").exists() and out
