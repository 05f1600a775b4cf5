"""verify on the paper's rig, and tampered designs."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from maglevctl.certify.stage import STATE_FEEDBACK_REQUIRED
from maglevctl.cli.main import app
from tests.conftest import PLANTS

#: The schema-1 gate (state feedback alone): what the designs made before schema 2 can pass.
STATE_FEEDBACK = ("--require", ",".join(STATE_FEEDBACK_REQUIRED))


def _verify(path, *extra):
    return CliRunner().invoke(app, ["verify", str(path), "-o", str(path.with_suffix(".cert.json")), *extra])


@pytest.mark.parametrize("fixture", ["paper_design", "paper_design_integral"])
def test_paper_rig_verifies(request, fixture, tmp_path):
    design = tmp_path / "design.h5"
    shutil.copy(request.getfixturevalue(fixture), design)
    result = _verify(design, "--plant", str(PLANTS / "triple_maglev.yaml"), *STATE_FEEDBACK)
    assert result.exit_code == 0, result.output
    cert = json.loads(design.with_suffix(".cert.json").read_text())
    assert cert["verdict"]["passed"] is True
    names = {c["name"]: c for c in cert["checks"]}
    assert {"model_match", "spectral_radius", "lyapunov_float", "lyapunov_exact", "mean_square", "jsr",
            "observer", "out_of_grid", "robust", "robust_sampled", "attenuation", "amplitude"} <= set(names)
    # Independent of the certificate's own arithmetic: numpy eigenvalues of the
    # stored closed loops against the claimed exp(-theta T).
    with h5py.File(design, "r") as f:
        F = f["remote/F"][()]
        theta, T = float(f["remote/theta"][()]), 4 * 0.005
        key = "A_aug" if f["remote"].attrs["integral"] else "A_star"
        bkey = "B_aug" if key == "A_aug" else "B_star"
        for d in ("1", "2", "3"):
            Acl = f[f"remote/{key}/{d}"][()] - f[f"remote/{bkey}/{d}"][()] @ F
            assert np.max(np.abs(np.linalg.eigvals(Acl))) < np.exp(-theta * T)
        assert F.shape == ((3, 24) if key == "A_aug" else (3, 21))


def test_certificate_is_byte_reproducible(paper_design, tmp_path):
    design = tmp_path / "design.h5"
    shutil.copy(paper_design, design)
    outs = []
    for i in range(2):
        out = tmp_path / f"c{i}.json"
        assert CliRunner().invoke(app, ["verify", str(design), "-o", str(out), *STATE_FEEDBACK]).exit_code == 0
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]


def _tampered(src, tmp_path, dataset, index, factor):
    design = tmp_path / "tampered.h5"
    shutil.copy(src, design)
    with h5py.File(design, "r+") as f:
        data = f[dataset][()]
        data[index] *= factor
        f[dataset][...] = data
    return design


def test_tampered_F_fails(paper_design, tmp_path):
    # Make the largest entry of F five times larger: numpy's eigenvalues say the
    # closed loop then decays slower than the certified rate at some delay, so no
    # certificate can hold (rho 0.82 against exp(-theta T) = 0.63 on the rig's
    # default design; three times larger gave 0.6336 against 0.6344, too close).
    from maglevctl.io.design_h5 import read_design

    r = read_design(paper_design).remote
    idx = np.unravel_index(np.argmax(np.abs(r.F)), r.F.shape)
    F = r.F.copy()
    F[idx] *= 5.0
    rho = max(np.max(np.abs(np.linalg.eigvals(r.A_star[d] - r.B_star[d] @ F))) for d in r.delays)
    assert rho > np.exp(-r.theta * r.T)
    design = _tampered(paper_design, tmp_path, "remote/F", idx, 5.0)
    result = _verify(design)
    assert result.exit_code == 1
    assert result.stderr.strip().startswith("Error: verification failed: ")
    assert "lyapunov_exact" in result.stderr or "spectral_radius" in result.stderr


def _certifies(X: np.ndarray, r) -> bool:
    """max_d || X^-1/2 Acl(d) X^1/2 ||_2 < e^(-theta T), straight from the definition (float)."""
    w, V = np.linalg.eigh(X)
    if w[0] <= 0:
        return False
    Xh, Xmh = (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T
    return all(np.linalg.norm(Xmh @ (r.A_star[d] - r.B_star[d] @ r.F) @ Xh, 2) < np.exp(-r.theta * r.T)
               for d in r.delays)


def test_tampered_X_is_not_trusted(paper_design, tmp_path):
    # Scale one diagonal entry of X by 50: by the definition the stored certificate no
    # longer holds.  The gain F is untouched and still has a common Lyapunov function,
    # so verify passes only on a P it finds itself, and says so.
    from maglevctl.io.design_h5 import read_design

    r = read_design(paper_design).remote
    assert _certifies(r.X, r)
    X = r.X.copy()
    X[0, 0] *= 50.0
    assert not _certifies(X, r)
    design = _tampered(paper_design, tmp_path, "remote/X", (0, 0), 50.0)
    result = _verify(design, *STATE_FEEDBACK)
    assert result.exit_code == 0, result.output
    cert = json.loads(design.with_suffix(".cert.json").read_text())
    exact_check = next(c for c in cert["checks"] if c["name"] == "lyapunov_exact")
    assert "(X^-1 failed the exact check)" in exact_check["method"]
    assert "P from a discrete Lyapunov equation" in exact_check["method"] or "P from an independent LMI" in \
        exact_check["method"]


def test_tampered_lifted_model_fails_model_match(paper_design, tmp_path):
    design = _tampered(paper_design, tmp_path, "remote/A_star/2", (0, 0), 1.0 + 1e-6)
    result = _verify(design)
    assert result.exit_code == 1
    assert "model_match" in result.stderr


def test_plant_spec_changed_after_design_fails(paper_design, tmp_path):
    design = tmp_path / "design.h5"
    shutil.copy(paper_design, design)
    changed = tmp_path / "plant.yaml"
    changed.write_text((PLANTS / "triple_maglev.yaml").read_text().replace("R: 5.0", "R: 5.2"))
    result = _verify(design, "--plant", str(changed))
    assert result.exit_code == 1
    assert "model_match" in result.stderr
    cert = json.loads(design.with_suffix(".cert.json").read_text())
    problems = next(c for c in cert["checks"] if c["name"] == "model_match")["numbers"]["problems"]
    assert any("spec changed after design" in p for p in problems)


def test_embedded_spec_edited_fails(paper_design, tmp_path):
    design = tmp_path / "design.h5"
    shutil.copy(paper_design, design)
    with h5py.File(design, "r+") as f:
        text = f["plant/spec_yaml"][()].decode()
        del f["plant/spec_yaml"]
        f["plant"].create_dataset("spec_yaml", data=text.replace("R: 5.0", "R: 5.2"))
    result = _verify(design)
    assert result.exit_code == 1
    assert "model_match" in result.stderr


def test_require_unknown_check_is_bad_input(paper_design, tmp_path):
    result = _verify(paper_design, "--require", "nonsense")
    assert result.exit_code == 2
    assert result.stderr.startswith("Error: --require: unknown check(s) ['nonsense']")


def test_design_without_remote_is_bad_input(tmp_path):
    out = tmp_path / "local.h5"
    assert CliRunner().invoke(app, ["design-local", str(PLANTS / "triple_maglev.yaml"), "-o", str(out)]).exit_code == 0
    result = _verify(out)
    assert result.exit_code == 2
    assert result.stderr.strip() == "Error: design file has no /remote: run design-remote first"


def test_a_gate_alone_gives_the_full_verdict_without_the_informational_checks(paper_design):
    """design-remote's check before writing (informational=False): the same verdict and failed list as
    verify, and the same entries but for the costly informational checks it skips."""
    from maglevctl.certify.stage import DEFAULT_REQUIRED, verify_design
    from maglevctl.io.specs import load_spec_file
    from maglevctl.io.design_h5 import design_arrays_sha256, read_design
    from tests.conftest import PLANTS

    design, sha = read_design(paper_design), design_arrays_sha256(paper_design)
    loaded = load_spec_file(PLANTS / "triple_maglev.yaml")
    full = verify_design(design, sha, loaded, DEFAULT_REQUIRED)
    gate = verify_design(design, sha, loaded, DEFAULT_REQUIRED, informational=False)
    assert full.passed and gate.passed and full.failed == gate.failed == []
    names = {c["name"] for c in full.certificate["checks"]}
    skipped = {"jsr", "robust", "offset_sampled", "attenuation_output", "amplitude_output"}
    assert {c["name"] for c in gate.certificate["checks"]} == names - skipped
    same = {c["name"]: c for c in full.certificate["checks"]}
    for c in gate.certificate["checks"]:
        assert c == same[c["name"]], c["name"]
