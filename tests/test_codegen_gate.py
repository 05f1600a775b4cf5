"""codegen's one gate (maglevctl/export/gate.py) and the split of --force / --uncertified.

The square (``new-plant --actuators 4``, edited to ``deployable: false``) gets a decay-rate design: verify's
default gate fails it (attenuation, amplitude: it carries no such
certificates; robust).  A certificate edited to say every check passed once
got it through codegen, certified, because codegen re-ran only the
state-feedback checks.  The gate is verify's default gate for every design;
the expected outcomes below are facts of the design (it has no
``gamma``/``alpha``) and of verify's own verdict, not of the gate's code.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from maglevctl.cli.main import app
from maglevctl.certify.stage import DEFAULT_REQUIRED, STATE_FEEDBACK_REQUIRED


def _cli(args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _forge(cert: dict) -> dict:
    """Every check passed and required, the verdict passed: a self-consistent certificate that lies."""
    forged = json.loads(json.dumps(cert))
    for entry in forged["checks"]:
        entry["passed"] = True
        entry["required"] = True
    forged["verdict"].update(passed=True, failed_required=[], missing_required=[])
    return forged


@pytest.fixture(scope="module")
def square(tmp_path_factory):
    """The square's design and its genuine certificate (verify's default gate: failed, exit 1)."""
    tmp = tmp_path_factory.mktemp("square")
    plant, design = tmp / "square.yaml", tmp / "design.h5"
    assert _cli(["new-plant", "--actuators", "4", "-o", plant]).exit_code == 0
    # new-plant's spec gets the deployable design by default; the decay-rate design is the one to forge
    plant.write_text(plant.read_text().replace("deployable: true", "deployable: false"))
    assert _cli(["design-local", plant, "-o", design]).exit_code == 0
    assert _cli(["design-remote", plant, design]).exit_code == 0
    result = _cli(["verify", design])
    assert result.exit_code == 1, result.output
    cert = json.loads((tmp / "design.certificate.json").read_text())
    failed = set(cert["verdict"]["failed_required"])
    assert {"attenuation", "amplitude"} <= failed, failed
    return tmp, design, cert


def test_a_forged_certificate_does_not_get_a_decay_rate_design_through_codegen(square, tmp_path):
    tmp, design, cert = square
    forged = tmp_path / "forged.json"
    forged.write_text(json.dumps(_forge(cert), indent=2))
    out = tmp_path / "out"
    result = _cli(["codegen", design, "--target", "c", "-o", out, "--certificate", forged])
    assert result.exit_code == 1, result.output
    line = result.stderr.strip()
    assert line.startswith("Error: the design carries no attenuation or amplitude certificate")
    assert "the deployed gate (" + ", ".join(DEFAULT_REQUIRED) + ")" in line
    assert "--uncertified" in line
    assert not out.exists()


def test_a_state_feedback_certificate_no_longer_passes_the_gate(square, tmp_path):
    """verify --require <state-feedback gate> passes on the square; codegen's gate is the deployed one."""
    tmp, design, _cert = square
    narrow = tmp_path / "narrow.json"
    assert _cli(["verify", design, "-o", narrow, "--require", ",".join(STATE_FEEDBACK_REQUIRED)]).exit_code == 0
    result = _cli(["codegen", design, "--target", "c", "-o", tmp_path / "out", "--certificate", narrow])
    assert result.exit_code == 1, result.output
    assert "does not hold robust_sampled, attenuation, amplitude, observer, fallback as required and passed, which the deployed gate (" \
        in result.stderr
    assert not (tmp_path / "out").exists()


def test_the_api_applies_the_same_gate(square, tmp_path):
    from maglevctl import api
    from maglevctl.certify.stage import Verification
    from maglevctl.domain.errors import GateError
    from maglevctl.io.design_h5 import read_design

    _tmp, design, cert = square
    forged = Verification(_forge(cert), True, [])
    with pytest.raises(GateError, match=r"carries no attenuation or amplitude certificate.*the deployed gate"):
        api.codegen(read_design(design), forged, target="c", out=tmp_path / "api")
    assert not (tmp_path / "api").exists()


def test_force_overwrites_but_does_not_skip_the_gate(square, tmp_path):
    _tmp, design, cert = square
    forged = tmp_path / "forged.json"
    forged.write_text(json.dumps(_forge(cert)))
    result = _cli(["codegen", design, "--target", "c", "-o", tmp_path / "out", "--certificate", forged, "--force"])
    assert result.exit_code == 1, result.output
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("target", ["c", "labview"])
def test_uncertified_marks_every_generated_file(square, tmp_path, target):
    _tmp, design, cert = square
    out = tmp_path / "out"
    result = _cli(["codegen", design, "--target", target, "-o", out, "--uncertified", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["certified"] is False and summary["gate"].startswith("UNCERTIFIED: ")
    files = sorted(out.iterdir())
    assert files
    for f in files:
        text = f.read_text()
        if f.suffix in (".h", ".ini") or f.name == "CMakeLists.txt":
            head = "\n".join(text.splitlines()[:10])
            assert "UNCERTIFIED: the certificate: verification failed (amplitude, attenuation, robust_sampled)" in head, f.name
            assert str(design.parent) not in text  # the note names no path: reproducible
        elif f.suffix == ".json":
            doc = json.loads(text)
            assert doc["certified"] is False and doc["gate"].startswith("UNCERTIFIED: "), f.name
        else:  # .tsv: a bare numeric grid (no room for a header), listed in float_safety.json
            assert f.suffix == ".tsv" and f.name in json.loads((out / "float_safety.json").read_text())["files"]
    if target == "labview":
        assert "certified = false" in next(out.glob("*.ini")).read_text()


def test_a_verify_run_stands_in_for_the_gate_rerun_only_when_provably_the_same(paper_design, tmp_path, monkeypatch):
    """pipeline hands its verify run to codegen's gate (export.gate.reuse_verification): taken only for the same
    arrays, the same spec and the same gating checks; then the gate's re-run is not made again."""
    from maglevctl.api import commands
    from maglevctl.io.specs import load_spec_file
    from maglevctl.export import gate
    from maglevctl.io.design_h5 import design_array_digests, read_design
    from tests.conftest import PLANTS

    monkeypatch.setattr(gate, "_RECHECKED", {})
    design = read_design(paper_design)
    sha, _ = design_array_digests(paper_design)
    loaded = load_spec_file(PLANTS / "triple_maglev.yaml")
    cert = commands.verify(paper_design, tmp_path / "c.json", None, loaded=loaded)["certificate"]
    assert cert["verdict"]["passed"]
    narrower = {**cert, "checks": [c for c in cert["checks"] if c["name"] != "attenuation"]}
    assert not gate.reuse_verification(design, "0" * 64, loaded, cert)  # other arrays
    assert not gate.reuse_verification(design, sha, loaded, narrower)  # other checks
    assert not gate.reuse_verification(design, sha, load_spec_file(PLANTS / "single_maglev.yaml"), cert)  # other spec
    assert gate._RECHECKED == {}

    assert gate.reuse_verification(design, sha, loaded, cert)

    def rerun(*_a, **_k):
        raise AssertionError("the gate re-ran a verification it was handed")

    monkeypatch.setattr(gate, "verify_design", rerun)
    assert gate.recheck_problem(design, sha) is None
