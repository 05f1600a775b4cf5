"""The battery of bad inputs (issue 14): every case through the command line.

Each case asserts the exit code, that stderr is exactly one ``Error:`` line,
that no traceback appears, and that every file that existed before the
command is unchanged byte for byte (sha256 before and after) -- and, for a
refusal, that no file appeared either.  Resource limits are exercised with
small configured limits (environment variables), never by allocating
gigabytes.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from maglevctl.cli.main import app

ROOT = Path(__file__).resolve().parent.parent
PLANTS = ROOT / "plants"
RIG = PLANTS / "triple_maglev.yaml"


# --------------------------------------------------------------------------- helpers


def _tree(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (relative path -> hex)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _cli(args: list[str], env: dict[str, str] | None = None):
    return CliRunner().invoke(app, [str(a) for a in args], env=env)


def _one_error_line(result) -> str:
    text = result.stderr
    assert "Traceback" not in text and "Traceback" not in result.stdout, text
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    assert lines[0].startswith("Error: "), text
    assert "internal error" not in lines[0], text
    return lines[0]


def _refused(root: Path, args: list[str], code: int = 2, env: dict[str, str] | None = None,
             new_files_allowed: bool = False) -> str:
    """Run a command that must fail: its exit code, one error line, and nothing changed under ``root``."""
    before = _tree(root)
    result = _cli(args, env)
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    line = _one_error_line(result)
    after = _tree(root)
    assert {k: after.get(k) for k in before} == before  # every pre-existing file unchanged
    if not new_files_allowed:
        assert set(after) == set(before), sorted(set(after) - set(before))
    return line


@pytest.fixture()
def work(tmp_path, paper_design):
    """A folder with a copy of the rig's spec and its certified design."""
    (tmp_path / "plant.yaml").write_bytes(RIG.read_bytes())
    (tmp_path / "design.h5").write_bytes(paper_design.read_bytes())
    return tmp_path


def _certify(work: Path, design: str = "design.h5") -> Path:
    result = _cli(["verify", work / design, "--plant", work / "plant.yaml"])
    assert result.exit_code == 0, result.stderr
    return work / f"{Path(design).stem}.certificate.json"


def _certified(work: Path, paper_design: Path) -> Path:
    """The certificate `maglevctl verify` wrote for the rig's design in its pipeline build, beside the copy
    (the tests that forge or read one need a real certificate, not a second verify of the same design)."""
    cert = work / "design.certificate.json"
    cert.write_bytes(paper_design.with_name("design.certificate.json").read_bytes())
    return cert


# --------------------------------------------------------------------------- nothing a user wrote is overwritten


def test_verify_does_not_replace_the_plant_spec(work):
    line = _refused(work, ["verify", work / "design.h5", "-o", work / "plant.yaml"])
    assert "plant.yaml: exists and was not written by maglevctl" in line and "--force" in line


def test_simulate_and_identify_do_not_replace_the_plant_spec(work, tmp_path):
    from tests.conftest import load_example

    gen = load_example("generate_q_log")
    gen.write_hdf5(work / "log.h5", gen.simulate_q_log(seed=1))
    # The spec is an input of both: refused as one (Hardening II), with --force or not.
    line = _refused(work, ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "hierarchical",
                           "-o", work / "plant.yaml"])
    assert "plant.yaml: is this command's plant spec (an input); refusing to write over it" in line
    line = _refused(work, ["identify", work / "log.h5", "--plant", work / "plant.yaml", "--actuator", "maglev1",
                           "--plot", work / "plant.yaml", "--force"])
    assert "plant.yaml: is this command's plant spec (an input); refusing to write over it" in line


def test_codegen_does_not_replace_a_hand_written_header(work, paper_design):
    _certified(work, paper_design)
    out = work / "gen"
    out.mkdir()
    (out / "triple_maglev_local.h").write_text("/* my own header */\n")
    line = _refused(work, ["codegen", work / "design.h5", "--target", "c", "-o", out])
    assert "triple_maglev_local.h: exists and was not written by maglevctl" in line
    # --force replaces it (and a second run replaces its own files without --force).
    assert _cli(["codegen", work / "design.h5", "--target", "c", "-o", out, "--force"]).exit_code == 0
    assert _cli(["codegen", work / "design.h5", "--target", "c", "-o", out]).exit_code == 0
    assert _cli(["codegen", work / "design.h5", "--target", "labview", "-o", out]).exit_code == 0
    assert _cli(["codegen", work / "design.h5", "--target", "labview", "-o", out]).exit_code == 0  # .tsv are ours


def test_two_designs_in_one_folder_get_two_certificates(work, paper_design_integral):
    (work / "design_int.h5").write_bytes(paper_design_integral.read_bytes())
    first = _certify(work)
    first_bytes = first.read_bytes()
    second = _certify(work, "design_int.h5")
    assert first.name == "design.certificate.json" and second.name == "design_int.certificate.json"
    assert first.read_bytes() == first_bytes
    certs = [json.loads(p.read_text()) for p in (first, second)]
    assert certs[0]["hashes"]["design_sha256"] != certs[1]["hashes"]["design_sha256"]


def test_output_that_is_a_folder_or_under_a_file(work):
    os.mkdir(work / "adir")
    for args in (["verify", work / "design.h5", "-o", work / "adir"],
                 ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "hierarchical",
                  "-o", work / "adir"]):
        line = _refused(work, args)
        assert "adir: is a directory" in line and ".tmp" not in line and "/." not in line
    line = _refused(work, ["pipeline", work / "plant.yaml", "--out", work / "plant.yaml"])
    assert "plant.yaml: is a file; the pipeline output directory must be a directory" in line
    line = _refused(work, ["verify", work / "design.h5", "-o", work / "plant.yaml" / "c.json"])
    assert "is a file, not a directory" in line


# --------------------------------------------------------------------------- the gate trusts no file


def test_forged_verdict_is_refused(work, paper_design):
    cert = _certified(work, paper_design)
    doc = json.loads(cert.read_text())
    for c in doc["checks"]:
        if c["name"] == "spectral_radius":
            c["passed"] = False  # the check says false ...
    doc["verdict"]["passed"] = True  # ... the verdict says true
    cert.write_text(json.dumps(doc))
    line = _refused(work, ["codegen", work / "design.h5", "--target", "c", "-o", work / "gen"])
    assert "contradictory" in line and "spectral_radius" in line


def test_certificate_without_array_hashes_or_required_checks_is_refused(work, paper_design):
    cert = _certified(work, paper_design)
    good = json.loads(cert.read_text())
    assert good["hashes"]["arrays"]  # filled ...
    doc = json.loads(json.dumps(good))
    doc["hashes"]["arrays"] = {}
    cert.write_text(json.dumps(doc))
    line = _refused(work, ["codegen", work / "design.h5", "--target", "c", "-o", work / "gen"], code=1)
    assert "hashes.arrays is empty" in line
    doc = json.loads(json.dumps(good))
    doc["checks"] = [c for c in doc["checks"] if c["name"] != "lyapunov_exact"]
    cert.write_text(json.dumps(doc))
    line = _refused(work, ["codegen", work / "design.h5", "--target", "c", "-o", work / "gen"], code=1)
    assert "lyapunov_exact" in line


def test_array_hashes_are_the_datasets_sha256(work, paper_design):
    """hashes.arrays against an independent digest: h5py read here, path|dtype|shape| then the bytes."""
    import h5py

    cert = json.loads(_certified(work, paper_design).read_text())
    mine = {}
    with h5py.File(work / "design.h5", "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                data = obj[()]
                arr = np.ascontiguousarray(np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else data)
                mine[name] = hashlib.sha256(f"{name}|{arr.dtype.str}|{arr.shape}|".encode() + arr.tobytes()).hexdigest()
        f.visititems(visit)
    assert cert["hashes"]["arrays"] == mine and "remote/F" in mine


def test_codegen_reruns_the_checks_whatever_the_certificate_says(work, paper_design):
    """A design whose gain was changed, with a certificate re-forged to match it in every hash: refused."""
    import h5py

    from maglevctl.io.certificate import with_array_hashes, write_certificate
    from maglevctl.io.design_h5 import design_array_digests

    cert = json.loads(_certified(work, paper_design).read_text())
    with h5py.File(work / "design.h5", "r+") as f:
        f["remote/F"][...] = 3.0 * f["remote/F"][()]
    total, each = design_array_digests(work / "design.h5")
    cert["hashes"]["design_sha256"] = total
    write_certificate(work / "design.certificate.json", with_array_hashes(cert, each))
    line = _refused(work, ["codegen", work / "design.h5", "--target", "c", "-o", work / "gen"], code=1)
    assert "re-running the deployed gate (model_match, spectral_radius, " in line and "on this design failed" in line


# --------------------------------------------------------------------------- bounded resources


def test_yaml_alias_bomb_is_refused_at_once(tmp_path):
    text = RIG.read_text().replace("description: ", "description: &d0 ", 1)
    lines = [text, "x_bomb_base: &b0 [a, a, a, a, a, a, a, a, a, a]"]
    for i in range(1, 9):
        lines.append(f"x_bomb{i}: &b{i} [" + ", ".join([f"*b{i - 1}"] * 10) + "]")
    (tmp_path / "bomb.yaml").write_text("\n".join(lines) + "\n")
    start = time.perf_counter()
    line = _refused(tmp_path, ["check", tmp_path / "bomb.yaml"])
    # Generous: the refusal counts nodes once each, the bomb has 10^9 when expanded.
    assert time.perf_counter() - start < 30
    assert "YAML aliases expand the spec" in line


def test_spec_and_log_size_limits(tmp_path):
    big = RIG.read_text() + "".join(f"# padding line {i}\n" for i in range(400))
    (tmp_path / "big.yaml").write_text(big)
    env = {"MAGLEVCTL_MAX_SPEC_KB": "4"}
    line = _refused(tmp_path, ["check", tmp_path / "big.yaml"], env=env)
    assert "exceeds the limit of 4 kB" in line and "--max-spec-kb" in line
    assert _cli(["--max-spec-kb", "64", "check", tmp_path / "big.yaml"], env=env).exit_code == 0
    delays = RIG.read_text().replace("delays: [1, 2, 3]", "delays: [" + ", ".join(["1"] * 3000) + "]")
    (tmp_path / "delays.yaml").write_text(delays)
    line = _refused(tmp_path, ["check", tmp_path / "delays.yaml"], env=env)
    assert "exceeds the limit" in line
    (tmp_path / "log.csv").write_text("t,z,v\n" + "0,0,0\n" * 2000)
    line = _refused(tmp_path, ["identify", tmp_path / "log.csv", "--plant", RIG, "--actuator", "maglev1"],
                    env={"MAGLEVCTL_MAX_LOG_MB": "0.001"})
    assert "log of" in line and "exceeds the limit" in line


def test_simulate_duration_runs_and_memory_limits(work):
    base = ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "hierarchical", "-o", work / "t.h5"]
    line = _refused(work, [*base, "--duration", "1e6"])
    assert "--duration 1e+06 s exceeds the limit of 3600 s" in line
    line = _refused(work, [*base, "--runs", "100"], env={"MAGLEVCTL_MAX_RUNS": "10"})
    assert "--runs 100" in line
    line = _refused(work, [*base, "--duration", "100"], env={"MAGLEVCTL_MAX_MEMORY_MB": "1"})
    assert "needs about" in line and "MB of memory, above the limit of 1 MB" in line


def test_memory_estimate_bounds_what_the_arrays_take(work):
    """The estimate is not below the traces actually kept (counted from the written file)."""
    import h5py

    from maglevctl.api.simulation import estimate_memory
    from maglevctl.io.specs import load_spec
    from maglevctl.io.design_h5 import read_design
    from maglevctl.simulate.scenarios import build_scenario

    result = _cli(["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "hierarchical",
                   "-o", work / "t.h5", "--duration", "2"])
    assert result.exit_code == 0, result.stderr
    with h5py.File(work / "t.h5") as f:
        kept = sum(f[f"variants/{v}/{k}"].size * 8 for v in f["variants"]
                   for k in ("states", "outputs", "controls", "references", "time"))
    spec = load_spec(work / "plant.yaml")
    estimate = estimate_memory(spec, build_scenario("hierarchical", spec, read_design(work / "design.h5")), 2.0, 0)
    assert kept <= estimate <= 10 * kept


# --------------------------------------------------------------------------- errors a user can act on


def test_negative_seed(work):
    line = _refused(work, ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "hierarchical",
                           "-o", work / "t.h5", "--seed", "-1"])
    assert line == "Error: --seed must be an integer >= 0, got -1"


def test_usage_errors_are_one_line(tmp_path):
    line = _refused(tmp_path, ["design-local"])
    assert "Missing argument" in line and "--help" in line
    line = _refused(tmp_path, ["check", RIG, "--no-such-option"])
    assert "No such option: --no-such-option" in line
    line = _refused(tmp_path, ["simulate", RIG, RIG, "--scenario", "x", "--runs", "many"])
    assert "Invalid value for '--runs'" in line


def test_help_shows_units_and_defaults():
    text = _cli(["new-plant", "--help"]).stdout
    assert "Total platform mass [kg]" in text and "[default: 0.117]" in text and "[m]" in text
    text = _cli(["simulate", "--help"]).stdout
    assert "Simulated time [s]" in text and "-o, --output" in text and "--json" in text


@pytest.mark.parametrize("command", ["design-local", "design-remote", "verify", "codegen", "simulate", "pipeline",
                                     "new-plant"])
def test_output_option_is_the_same_everywhere(command):
    text = _cli([command, "--help"]).stdout
    assert "-o, --output" in text and "--json" in text and "--force" in text


_INTERRUPT_DURING_IMPORT = """
import os, signal, sys, time

# A terminal's Ctrl-C reaches a process whose SIGINT has Python's handler; a run started in the background
# by a non-interactive shell inherits SIGINT ignored (seen in a CI run: the child slept on after the
# signal), so the child takes the handler a terminal session would give it.
signal.signal(signal.SIGINT, signal.default_int_handler)

class _Pause:
    # Holds the import of the command modules until the test's Ctrl-C arrives: the interrupt lands
    # while they are importing on every machine, however fast (a sleep in the test raced the import).
    def find_spec(self, name, path=None, target=None):
        if name == "maglevctl.cli.main":
            os.write(1, b"importing\\n")
            while True:
                time.sleep(60)
        return None

sys.meta_path.insert(0, _Pause())
sys.argv = ["maglevctl", "check", sys.argv[1]]
from maglevctl.cli import entry
entry.main()
"""


def test_interrupt_during_imports_exits_130_without_traceback():
    """Ctrl-C while the command's modules are still importing: one line, exit 130."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", _INTERRUPT_DURING_IMPORT, str(RIG)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "importing\n"  # the event: the command modules are importing now
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (proc.returncode, err)
    assert "Traceback" not in err
    assert err.strip() == "Error: interrupted"
    assert out == ""


_FLAGGED_INTERRUPT = """
import ctypes
from maglevctl.cli import entry

def _run():
    # What an extension's initialisation code does when Ctrl-C lands inside it:
    # the interrupt escapes code run by PyRun_*, which sets the interpreter's flag.
    ctypes.pythonapi.PyRun_SimpleString(b"raise KeyboardInterrupt")
    raise KeyboardInterrupt

entry._run = _run
entry.main()
"""


def test_interrupt_inside_extension_init_still_exits_130(tmp_path):
    """``python -m`` re-raises SIGINT at exit once that flag is set; the entry point must not let it."""
    import ctypes

    try:
        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt")
    except ValueError:
        pytest.skip("not a CPython with the unhandled-interrupt flag")
    (tmp_path / "flagged_interrupt.py").write_text(_FLAGGED_INTERRUPT)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    proc = subprocess.run([sys.executable, "-m", "flagged_interrupt"], env=env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 130, (proc.returncode, proc.stderr)
    assert proc.stderr.strip().endswith("Error: interrupted")


# --------------------------------------------------------------------------- names that mean one thing


def test_old_search_bound_name_is_refused_with_a_hint(tmp_path):
    (tmp_path / "p.yaml").write_text(RIG.read_text().replace("theta_search_max: 200.0", "theta_max: 5"))
    line = _refused(tmp_path, ["check", tmp_path / "p.yaml"])
    assert line.startswith("Error: remote_design.theta_max: renamed to theta_search_max")


def test_search_bound_is_respected_and_the_result_named(tmp_path, paper_design):
    (tmp_path / "p.yaml").write_text(RIG.read_text().replace("theta_search_max: 200.0", "theta_search_max: 5")
                                     .replace("  backoff: 0.9\n", "  backoff: 0.9\n  theta_design: 4\n"))
    from maglevctl.io.design_h5 import read_design

    result = _cli(["design-remote", tmp_path / "p.yaml", "-o", tmp_path / "d.h5", "--no-per-delay"])
    assert result.exit_code == 0, result.stderr
    solves = [float(line.split()[2]) for line in result.stderr.splitlines() if line.strip().startswith("solve:")]
    assert solves and max(solves) <= 5.0
    assert "largest certified common decay rate" in result.stdout and "theta_max" not in result.stdout
    assert read_design(tmp_path / "d.h5").remote.theta == pytest.approx(4.0)


def test_zero_prints_as_zero_and_a_delay_without_limit_says_why(capsys):
    from maglevctl.cli.design_remote import print_remote_summary
    from maglevctl.domain.format import fmt, fmt_mm

    assert fmt(-0.0001, 3) == "0" and fmt(0.0) == "0" and fmt(-2.5, 1) == "-2.5"
    assert fmt_mm(8.75e-20) == "0 mm" and fmt_mm(2.17e-3) == "2.17 mm"
    summary = {
        "plant": "p", "N": 4, "T": 0.02, "delays": [1, 2], "integral": True, "F_shape": [3, 24], "theta_max": 30.0,
        "theta_search_bounds": [0.0, 200.0], "theta_used": 25.0, "backoff": 0.83, "theta_certified": 25.1,
        "spectral_radius": {"1": 0.6, "2": 0.6}, "bound_exp_minus_theta_T": 0.61, "theta_open_loop": -1e-5,
        "theta_per_delay_alone": {"1": 40.0, "2": None}, "theta_per_delay_cap": 60.0,
        "per_delay_gain_radii": {"1": {"1": 0.5, "2": 1.2}}, "gain_norm": 600.0,
        "static_load_offset_m": {"local_only": 5.7e-4, "hierarchical": {"1": 8.75e-17, "2": -3e-18}},
        "symmetry": None, "solver": "IPM", "n_solves": 3, "solve_time_s": 1.0, "output": "d.h5",
    }
    print_remote_summary(summary)
    text = capsys.readouterr().out
    assert "d=1: 0 mm, d=2: 0 mm" in text and "e-17" not in text and "-0.000" not in text
    assert "open loop (F = 0) 0 1/s" in text
    assert "d=2: no stabilising gain even at theta = 0" in text and "none" not in text


def test_published_experiment_notes_only_for_the_rig_covering_the_experiment(work, tmp_path):
    args = ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "hierarchical", "--json"]
    short = _cli([*args, "-o", work / "short.h5", "--duration", "0.5"])
    assert short.exit_code == 0, short.stderr
    doc = json.loads(short.stdout)
    assert doc["agrees_with_paper"] is None and not any("published" in n for n in doc["notes"])
    plant = tmp_path / "quad.yaml"
    assert _cli(["new-plant", "-n", "4", "-o", plant]).exit_code == 0
    assert _cli(["design-local", plant, "-o", tmp_path / "quad.h5"]).exit_code == 0
    other = _cli(["simulate", plant, tmp_path / "quad.h5", "--scenario", "local-only", "--json",
                  "-o", tmp_path / "q.h5", "--duration", "5.5"])
    assert other.exit_code == 0, other.stderr
    doc = json.loads(other.stdout)
    assert doc["agrees_with_paper"] is None and not any("published" in n for n in doc["notes"])


# --------------------------------------------------------------------------- pipeline


@pytest.mark.slow
def test_pipeline_that_cannot_finish_leaves_the_folder_as_it_was(tmp_path):
    """theta_design 40: the plain design reaches it (about 47 1/s), the integral one cannot (about 32 1/s)."""
    plant = tmp_path / "plant.yaml"
    plant.write_text(RIG.read_text().replace("  backoff: 0.9\n", "  backoff: 0.9\n  theta_design: 40\n"))
    out = tmp_path / "build"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    # An earlier run's artefact (maglevctl's marker): replaced during the run, restored after the failure.
    (out / "check.json").write_text(json.dumps({"maglevctl_version": "0.0.1", "earlier": True}) + "\n")
    line = _refused(tmp_path, ["pipeline", plant, "-o", out])
    assert "integral action" in line and "40" in line and "--no-integral" in line
    assert sorted(p.name for p in out.iterdir()) == ["check.json", "notes.txt"]


@pytest.mark.slow
def test_pipeline_runs_the_single_commands_bodies(rig_build, tmp_path):
    """The rig's pipeline build (conftest.py's rig_build, pipeline --json): its artefacts are what the single
    commands write from the same inputs, and a second run (--no-integral) into that folder replaces its own
    artefacts with the same bytes and leaves the integral design's alone."""
    doc = json.loads((rig_build.parent / "pipeline.json").read_text())
    rows = {row["variant"]: row for row in doc["summary"]}
    assert sorted(rows) == ["integral", "plain"]
    for row in rows.values():
        assert row["verified"] and row["certified_codegen"] and row["stays_up"], row
    # README: the rig's common gain certifies about 47 1/s without the integrator.
    assert 40.0 < rows["plain"]["theta_max_per_s"] < 55.0
    assert not any(rig_build.glob(".maglevctl-previous-*"))
    check = _cli(["check", RIG, "--json"])
    assert json.loads((rig_build / "check.json").read_text()) == json.loads(check.stdout)
    again = _cli(["verify", rig_build / "design.h5", "-o", tmp_path / "again.json"])
    assert again.exit_code == 0, again.stderr
    assert (tmp_path / "again.json").read_bytes() == (rig_build / "design.certificate.json").read_bytes()
    # A second run replaces its own artefacts (every one carries the marker) and gives the same bytes.
    out = tmp_path / "build"
    shutil.copytree(rig_build, out)
    before = _tree(out)
    second = _cli(["pipeline", RIG, "-o", out, "--no-integral", "--json"])
    assert second.exit_code == 0, second.stderr
    (row,) = json.loads(second.stdout)["summary"]
    assert row["variant"] == "plain" and row["theta_max_per_s"] == rows["plain"]["theta_max_per_s"]
    assert _tree(out) == before
    assert not any(out.glob(".maglevctl-previous-*"))


@pytest.mark.slow
def test_pipeline_refuses_a_foreign_file_before_any_stage(tmp_path, monkeypatch):
    import maglevctl.api.commands

    def no_stage(*_a, **_k):
        raise AssertionError("a stage ran before the output folder was checked")

    monkeypatch.setattr(maglevctl.api.commands, "check", no_stage)
    monkeypatch.setattr(maglevctl.api.commands, "design_local", no_stage)
    out = tmp_path / "build"
    (out / "codegen" / "plain" / "c").mkdir(parents=True)
    (out / "codegen" / "plain" / "c" / "triple_maglev_local.h").write_text("/* mine */\n")
    line = _refused(tmp_path, ["pipeline", RIG, "-o", out])
    assert "triple_maglev_local.h: exists and was not written by maglevctl" in line
