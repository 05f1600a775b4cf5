"""``maglevctl check`` and ``schema`` on the reference plants; help on every command."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from maglevctl.cli.main import _COMMANDS, app
from tests.conftest import PLANTS


@pytest.mark.parametrize("plant", ["triple_maglev", "single_maglev", "triple_maglev_paper_printed"])
def test_reference_plants_check(plant):
    result = CliRunner().invoke(app, ["check", str(PLANTS / f"{plant}.yaml"), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["controllable"] and summary["observable"]
    if plant == "triple_maglev":
        assert summary["n_states"] == 9
        assert len(summary["unstable_poles"]) == 3


def test_check_text_output_names_the_model():
    result = CliRunner().invoke(app, ["check", str(PLANTS / "triple_maglev.yaml")])
    assert result.exit_code == 0
    assert "plant triple_maglev: 3 actuator(s), 9 states, model geometric" in result.stdout
    assert "unstable: 3" in result.stdout


def test_printed_plant_is_labelled_inconsistent():
    result = CliRunner().invoke(app, ["check", str(PLANTS / "triple_maglev_paper_printed.yaml")])
    assert "physically inconsistent" in result.stdout


def test_schema_is_json_schema_with_units():
    result = CliRunner().invoke(app, ["schema"])
    assert result.exit_code == 0
    schema = json.loads(result.stdout)
    assert schema["title"] == "PlantSpec"
    assert "[ohm]" in schema["$defs"]["Actuator"]["properties"]["R"]["description"]


@pytest.mark.parametrize("command", [c for _, c in _COMMANDS])
def test_every_command_has_help(command):
    result = CliRunner().invoke(app, [command, "--help"])
    assert result.exit_code == 0
    assert "Usage:" in result.stdout


def test_version():
    from maglevctl import __version__

    result = CliRunner().invoke(app, ["--version"])
    assert result.stdout.strip() == f"maglevctl {__version__}"


def test_python_dash_m_runs_the_same_cli():
    import subprocess
    import sys

    for module in ("maglevctl", "maglevctl.cli.main"):
        proc = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, proc.stderr
        assert "design-remote" in proc.stdout and "simulate" in proc.stdout
