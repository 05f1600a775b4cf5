"""``--json``: every document carries its version and schema, errors are JSON too, complex numbers are pairs.

docs/outputs.md ("JSON documents").  The expected version is the installed
package's metadata (not maglevctl's own constant), the schema the documented
number, the exit codes those of the error table.
"""

from __future__ import annotations

import json
from importlib.metadata import version
from pathlib import Path

import pytest
from typer.testing import CliRunner

from maglevctl.cli.main import app

ROOT = Path(__file__).resolve().parent.parent
RIG = ROOT / "plants" / "triple_maglev.yaml"
PROFIBUS = ROOT / "plants" / "triple_maglev_profibus.yaml"

#: The documented schema of the command documents (docs/outputs.md).
SCHEMA = 2


def _cli(args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _stamped(doc: dict) -> None:
    assert doc["maglevctl_version"] == version("maglevctl")
    assert doc["schema"] == SCHEMA


def _json_error(result, code: int) -> dict:
    """The one JSON object on stderr for a failed command, and its exit code."""
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr and "Error:" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    doc = json.loads(lines[0])
    assert set(doc) == {"error", "maglevctl_version", "schema"}
    _stamped(doc)
    assert set(doc["error"]) == {"code", "field", "message"} and doc["error"]["code"] == code
    assert isinstance(doc["error"]["message"], str) and doc["error"]["message"]
    return doc["error"]


def _pairs(values) -> None:
    """Every entry an [re, im] pair of numbers."""
    assert all(isinstance(v, list) and len(v) == 2 and all(isinstance(x, float) for x in v) for v in values), values


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize("command", ["check", "bus", "design-local", "pipeline"])
def test_missing_spec_is_a_json_error_with_exit_2(tmp_path, command):
    missing = tmp_path / "nope.yaml"
    args = [command, missing, "--json"] + (["-o", tmp_path / "out"] if command in ("design-local", "pipeline") else [])
    err = _json_error(_cli(args), 2)
    assert "nope.yaml" in err["message"]
    assert not (tmp_path / "out").exists()


def test_every_json_command_reports_errors_as_json(tmp_path):
    missing = tmp_path / "nope.h5"
    cases = [
        (["design-remote", RIG, missing, "--json"], 2),
        (["verify", missing, "--json"], 2),
        (["simulate", RIG, missing, "--scenario", "local-only", "-o", tmp_path / "t.h5", "--json"], 2),
        (["identify", missing, "--plant", RIG, "--actuator", "maglev1", "--json"], 2),
        (["codegen", missing, "--target", "c", "-o", tmp_path / "c", "--json"], 2),
    ]
    for args, code in cases:
        err = _json_error(_cli(args), code)
        assert "nope.h5" in err["message"], (args, err)


def test_the_error_names_its_option(tmp_path):
    err = _json_error(_cli(["codegen", tmp_path / "d.h5", "--target", "rust", "-o", tmp_path / "c", "--json"]), 2)
    assert err["field"] == "--target" and "unknown target 'rust'" in err["message"]
    # a usage error (a value of the wrong type) is a JSON error too, naming the option
    err = _json_error(_cli(["new-plant", "--actuators", "many", "-o", tmp_path / "p.yaml", "--json"]), 2)
    assert err["field"] == "--actuators"


def test_the_error_names_the_spec_field(tmp_path):
    text = RIG.read_text()
    assert "mass:" in text
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("mass:", "mass_kg:", 1))
    err = _json_error(_cli(["check", bad, "--json"]), 2)
    assert err["field"] is not None and err["field"] in err["message"]


def test_a_failed_verification_is_a_json_error_with_exit_1(paper_design, tmp_path):
    """verify --json prints the certificate on stdout and the failure as the error object on stderr (another
    spec than the design was made from: model_match fails, docs/verify.md)."""
    design = tmp_path / "design.h5"
    design.write_bytes(paper_design.read_bytes())
    result = _cli(["verify", design, "--json", "--require", "model_match", "--plant", PROFIBUS])
    err = _json_error(result, 1)
    assert err["message"].startswith("verification failed: ")
    cert = json.loads(result.stdout)
    assert cert["verdict"]["passed"] is False and cert["maglevctl_version"] == version("maglevctl")


def test_without_json_errors_stay_one_line(tmp_path):
    result = _cli(["check", tmp_path / "nope.yaml"])
    assert result.exit_code == 2 and result.stderr.startswith("Error: ") and len(result.stderr.splitlines()) == 1


# --------------------------------------------------------------------------- documents


def test_check_bus_new_plant_documents_are_stamped_and_poles_are_pairs(tmp_path):
    r = _cli(["check", RIG, "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    _stamped(doc)
    for key in ("platform_poles", "platform_discrete_poles", "unstable_poles"):
        _pairs(doc[key])
    for poles in doc["single_maglev_poles"].values():
        _pairs(poles)
    # the rig's open loop: three unstable real poles (docs/method.md §2.3), stored as pairs with im = 0
    assert len(doc["unstable_poles"]) == 3 and all(im == 0.0 and re > 0 for re, im in doc["unstable_poles"])

    r = _cli(["bus", PROFIBUS, "--json"])
    assert r.exit_code == 0, r.output
    _stamped(json.loads(r.stdout))

    r = _cli(["new-plant", "--actuators", "4", "-o", tmp_path / "square.yaml", "--json"])
    assert r.exit_code == 0, r.output
    _stamped(json.loads(r.stdout))


def test_design_local_simulate_identify_documents_are_stamped(tmp_path):
    from tests.conftest import load_example

    design = tmp_path / "design.h5"
    r = _cli(["design-local", RIG, "-o", design, "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    _stamped(doc)
    for a in doc["actuators"]:
        _pairs(a["poles"])
        _pairs(a["zeros"])

    r = _cli(["simulate", RIG, design, "--scenario", "local-only", "--duration", "0.5", "-o", tmp_path / "t.h5",
              "--json"])
    assert r.exit_code == 0, r.output
    _stamped(json.loads(r.stdout))

    gen = load_example("generate_q_log")
    gen.write_hdf5(tmp_path / "q.h5", gen.simulate_q_log(42, K3=680.0))
    r = _cli(["identify", tmp_path / "q.h5", "--plant", RIG, "--actuator", "maglev1", "--json"])
    assert r.exit_code == 0, r.output
    _stamped(json.loads(r.stdout))


@pytest.mark.slow
def test_design_remote_document_is_stamped(paper_design, tmp_path):
    design = tmp_path / "design.h5"
    design.write_bytes(paper_design.read_bytes())
    r = _cli(["design-remote", RIG, design, "--json", "--no-per-delay"])
    assert r.exit_code == 0, r.output
    _stamped(json.loads(r.stdout))
