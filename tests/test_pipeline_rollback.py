"""A failed ``pipeline`` leaves the output folder as it was (docs/outputs.md, "all or nothing").

Whatever stops the run -- bad input (exit 2), a failed verification (exit 1),
Ctrl-C (exit 130) -- every file the run wrote is removed and every earlier
artefact is back, byte for byte.  The output folder is given as a relative
path, as ``maglevctl pipeline spec.yaml -o build`` does: the transaction
once looked for ``build/build/...`` and removed nothing.

The expected state is the folder before the run (sha256 of every file), not
anything the code computes.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from maglevctl.cli.main import app
from maglevctl.io.transaction import OutputTransaction

ROOT = Path(__file__).resolve().parent.parent
RIG = ROOT / "plants" / "triple_maglev.yaml"


def _tree(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (relative path -> hex); folders as ``<dir>``."""
    return {str(p.relative_to(root)): (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "<dir>")
            for p in sorted(root.rglob("*"))}


def _earlier_artefacts(out: Path) -> None:
    """An earlier run's artefacts (each with maglevctl's marker) and a file of the user's."""
    import h5py

    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    for name in ("check.json", "design.certificate.json", "design_local.json"):
        (out / name).write_text(json.dumps({"maglevctl_version": "0.0.1", "earlier": name}) + "\n")
    (out / "codegen" / "plain" / "c").mkdir(parents=True)
    (out / "codegen" / "plain" / "c" / "float_safety.json").write_text(
        json.dumps({"maglevctl_version": "0.0.1", "files": []}) + "\n")
    (out / "traces").mkdir()
    with h5py.File(out / "traces" / "hierarchical.h5", "w") as f:
        f.attrs["format_version"] = 1
        f.attrs["maglevctl_version"] = "0.0.1"


# --------------------------------------------------------------------------- the transaction alone


def _write_like_a_run(out: Path) -> None:
    (out / "check.json").write_text("new\n")
    (out / "plots" / "local").mkdir(parents=True, exist_ok=True)
    (out / "plots" / "local" / "bode.png").write_bytes(b"new")
    (out / "codegen" / "plain" / "c").mkdir(parents=True, exist_ok=True)
    (out / "codegen" / "plain" / "c" / "triple_maglev_local.h").write_text("new\n")


@pytest.mark.parametrize("stop", [RuntimeError("stage failed"), typer.Exit(1), KeyboardInterrupt()],
                         ids=["error", "exit-1", "ctrl-c"])
@pytest.mark.parametrize("earlier", [False, True], ids=["new-folder", "earlier-artefacts"])
def test_transaction_with_relative_paths_restores_the_folder(tmp_path, monkeypatch, stop, earlier):
    monkeypatch.chdir(tmp_path)
    out = Path("build")
    if earlier:
        _earlier_artefacts(out)
    before = _tree(tmp_path)
    paths = [out / "check.json", out / "plots" / "local", out / "codegen" / "plain"]
    with pytest.raises(type(stop)):
        with OutputTransaction(out, paths):
            _write_like_a_run(out)
            raise stop
    assert _tree(tmp_path) == before
    assert not list(tmp_path.rglob(".maglevctl-previous-*"))


def test_transaction_refuses_a_path_outside_its_folder(tmp_path):
    with pytest.raises(ValueError, match="not inside"):
        OutputTransaction(tmp_path / "build", [tmp_path / "elsewhere.json"])


# --------------------------------------------------------------------------- the pipeline


@pytest.fixture
def failing_spec(tmp_path) -> Path:
    """The single maglev (plants/single_maglev.yaml, ``deployable: false``): a decay-rate design, which verify's
    default gate fails (exit 1) for want of attenuation and amplitude certificates (docs/verify.md), after
    check, design-local and design-remote have written their artefacts (the rig with a theta_design does
    the same in three times the time)."""
    plant = tmp_path / "plant.yaml"
    text = (ROOT / "plants" / "single_maglev.yaml").read_text()
    assert "  deployable: false\n" in text
    plant.write_text(text)
    return plant


@pytest.mark.slow
@pytest.mark.parametrize("earlier", [False, True], ids=["new-folder", "earlier-artefacts"])
def test_pipeline_failing_verification_leaves_the_folder_as_it_was(tmp_path, monkeypatch, failing_spec, earlier):
    monkeypatch.chdir(tmp_path)
    if earlier:
        _earlier_artefacts(Path("build"))
    before = _tree(tmp_path)
    result = CliRunner().invoke(app, ["pipeline", str(failing_spec), "-o", "build", "--no-integral"])
    assert result.exit_code == 1, result.output
    assert result.stderr.strip().startswith("Error: verification failed: amplitude, attenuation")
    assert _tree(tmp_path) == before
    assert Path("build").exists() is earlier


@pytest.mark.slow
def test_pipeline_interrupted_at_the_last_stage_restores_every_artefact(tmp_path, monkeypatch):
    """Ctrl-C while the report is written: codegen, traces and plots of the run are gone, the earlier ones back."""
    import maglevctl.report

    def interrupted(*_args, **_kwargs):
        assert Path("build/codegen/plain/c").is_dir() and Path("build/traces/hierarchical.h5").is_file()
        # --no-integral: no integral design, certificate or headers were made
        assert not Path("build/design_integral.h5").exists() and not Path("build/codegen/integral").exists()
        raise KeyboardInterrupt

    monkeypatch.setattr(maglevctl.report, "write_report", interrupted)
    monkeypatch.chdir(tmp_path)
    _earlier_artefacts(Path("build"))
    before = _tree(tmp_path)
    result = CliRunner().invoke(app, ["pipeline", str(RIG), "-o", "build", "--no-integral"])
    assert result.exit_code == 130, result.output
    assert _tree(tmp_path) == before
