"""The hostile battery (Hardening II, item 11): bad input of every kind through the command line.

Each case writes its files into a fresh folder, runs one command and checks
the exit code, that stderr is at most one ``Error:`` line without a
traceback, an internal error or a numpy warning, that the line says what
the case expects (written out here, not taken from the code), and that no
file appeared or changed except the outputs the case names.  Inputs that
used to hang (a FIFO, ``/dev/zero``) run in a subprocess with a timeout.

``CASES`` is the battery; docs/outputs.md gives its count (a test keeps the
two equal).
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from maglevctl.cli.main import app

ROOT = Path(__file__).resolve().parent.parent
RIG_TEXT = (ROOT / "plants" / "triple_maglev.yaml").read_text()

#: Seconds a subprocess case may take: a refusal is immediate, a hang is the failure.
HANG_TIMEOUT_S = 30


def rig(old: str = "", new: str = "", extra: str = "") -> str:
    """The rig's spec with ``old`` replaced by ``new`` once (which must occur), plus ``extra`` lines."""
    assert not old or old in RIG_TEXT, old
    return (RIG_TEXT.replace(old, new, 1) if old else RIG_TEXT) + extra


def model(line: str) -> str:
    """The rig's spec with an explicit platform.linear_model line."""
    return rig("  inertia:", f"  linear_model: {line}\n  inertia:")


SPEC = "p.yaml"
SIM = ["simulate", "{d}/polygon.yaml", "{d}/design.h5", "--scenario", "local-only", "-o", "{d}/t.h5",
       "--duration", "0.1"]
IDENT = ["--plant", "{d}/p.yaml", "--actuator", "maglev1"]

#: (id, files {name: text | bytes | "fifo"}, args ({d}: the folder), exit code, the line must contain).
#: A spec is checked with ``check``; a case with exit 0 must print no error line.
CASES: list[tuple[str, dict, list[str], int, str]] = [
    # ---- the spec file itself
    ("spec-empty", {SPEC: ""}, ["check", "{d}/p.yaml"], 2, "a plant spec is a YAML mapping"),
    ("spec-whitespace", {SPEC: "  \n\n"}, ["check", "{d}/p.yaml"], 2, "a plant spec is a YAML mapping"),
    ("spec-comment-only", {SPEC: "# nothing\n"}, ["check", "{d}/p.yaml"], 2, "a plant spec is a YAML mapping"),
    ("spec-list", {SPEC: "- a\n- b\n"}, ["check", "{d}/p.yaml"], 2, "a plant spec is a YAML mapping (got list)"),
    ("spec-scalar", {SPEC: "42\n"}, ["check", "{d}/p.yaml"], 2, "a plant spec is a YAML mapping (got int)"),
    ("spec-binary", {SPEC: bytes(range(256)) * 4}, ["check", "{d}/p.yaml"], 2, "not UTF-8 text"),
    ("spec-utf16", {SPEC: RIG_TEXT.encode("utf-16")}, ["check", "{d}/p.yaml"], 2, "not UTF-8 text"),
    ("spec-utf8-bom", {SPEC: b"\xef\xbb\xbf" + RIG_TEXT.encode()}, ["check", "{d}/p.yaml"], 0, ""),
    ("spec-directory", {}, ["check", "{d}"], 2, "is a directory, not a plant spec"),
    ("spec-missing", {}, ["check", "{d}/nope.yaml"], 2, "nope.yaml: no such file"),
    ("spec-dev-zero", {}, ["check", "/dev/zero"], 2, "/dev/zero: is a character device, not a plant spec"),
    ("spec-fifo", {SPEC: "fifo"}, ["check", "{d}/p.yaml"], 2, "p.yaml: is a FIFO, not a plant spec"),
    ("spec-dangling-symlink", {"p.yaml": ("symlink", "gone.yaml")}, ["check", "{d}/p.yaml"], 2,
     "p.yaml: is a symlink to gone.yaml, which does not exist"),
    ("spec-tabs", {SPEC: rig("  mass: 0.406", "\tmass: 0.406")}, ["check", "{d}/p.yaml"], 2, "malformed YAML at line"),
    ("spec-unclosed-flow", {SPEC: rig(extra="x: [1, 2\n")}, ["check", "{d}/p.yaml"], 2, "malformed YAML"),
    ("spec-deep-lists", {SPEC: rig(extra="x: " + "[" * 20000 + "]" * 20000 + "\n")}, ["check", "{d}/p.yaml"], 2,
     "YAML nested too deeply to read"),
    ("spec-deep-maps", {SPEC: rig(extra="x: " + "{a: " * 5000 + "1" + "}" * 5000 + "\n")},
     ["check", "{d}/p.yaml"], 2, "YAML nested too deeply to read"),
    ("spec-python-tag", {SPEC: rig("name: triple_maglev", "name: !!python/object/apply:os.system [ls]")},
     ["check", "{d}/p.yaml"], 2, "could not determine a constructor"),
    ("spec-int-key", {SPEC: rig(extra="1: x\n")}, ["check", "{d}/p.yaml"], 2, "key '1' at line 94 is read as a number"),
    ("spec-null-key", {SPEC: rig(extra="~: x\n")}, ["check", "{d}/p.yaml"], 2, "key '~' at line 94 is read as null"),
    ("spec-bool-key", {SPEC: rig(extra="on: x\n")}, ["check", "{d}/p.yaml"], 2, "key 'on' at line 94 is read as a boolean"),
    ("spec-list-key", {SPEC: rig(extra="? [a, b]\n: x\n")}, ["check", "{d}/p.yaml"], 2, "found unhashable key"),
    ("spec-duplicate-key", {SPEC: rig("  mass: 0.406", "  mass: 0.406\n  mass: 0.5")}, ["check", "{d}/p.yaml"], 2,
     "duplicate key 'mass' at lines 10 and 11"),
    ("spec-unknown-key", {SPEC: rig(extra="colour: red\n")}, ["check", "{d}/p.yaml"], 2, "colour: unknown key"),
    # ---- types and values
    ("T0-date", {SPEC: rig("T0: 0.005", "T0: 2024-01-01")}, ["check", "{d}/p.yaml"], 2, "sampling.T0: wrong type"),
    ("T0-string", {SPEC: rig("T0: 0.005", "T0: fast")}, ["check", "{d}/p.yaml"], 2, "sampling.T0: wrong type"),
    ("T0-zero", {SPEC: rig("T0: 0.005", "T0: 0")}, ["check", "{d}/p.yaml"], 2, "sampling.T0: must be > 0"),
    ("T0-negative", {SPEC: rig("T0: 0.005", "T0: -0.005")}, ["check", "{d}/p.yaml"], 2, "sampling.T0: must be > 0"),
    ("T0-nan", {SPEC: rig("T0: 0.005", "T0: .nan")}, ["check", "{d}/p.yaml"], 2, "sampling.T0: must be a finite number"),
    ("T0-inf", {SPEC: rig("T0: 0.005", "T0: .inf")}, ["check", "{d}/p.yaml"], 2, "sampling.T0: must be a finite number"),
    ("T0-huge", {SPEC: rig("T0: 0.005", "T0: 1.0e300")}, ["check", "{d}/p.yaml"], 2,
     "actuators[0]: its open-loop model grows by e^"),
    ("mass-huge-int", {SPEC: rig("mass: 0.406", "mass: " + "9" * 400)}, ["check", "{d}/p.yaml"], 2,
     "platform.mass: wrong type"),
    ("mass-zero", {SPEC: rig("mass: 0.406", "mass: 0")}, ["check", "{d}/p.yaml"], 2, "platform.mass: must be > 0"),
    ("mass-tiny", {SPEC: rig("mass: 0.406", "mass: 1.0e-308")}, ["check", "{d}/p.yaml"], 2,
     "platform: its linear model overflows double precision"),
    ("Q-huge", {SPEC: rig("Q: 0.5", "Q: 1.0e300")}, ["check", "{d}/p.yaml"], 2,
     "actuators[0]: its open-loop model grows by e^"),
    ("R-huge-design", {SPEC: rig("R: 4.6", "R: 1.0e300")}, ["design-local", "{d}/p.yaml", "-o", "{d}/d.h5"], 2,
     "numerical failure"),
    ("L-negative", {SPEC: rig("L: 0.052", "L: -0.052")}, ["check", "{d}/p.yaml"], 2, "actuators[0].L: must be > 0"),
    ("K1-positive", {SPEC: rig("K1: -0.56 ", "K1: 0.56 ")}, ["check", "{d}/p.yaml"], 2, "actuators[0].K1: must be < 0"),
    ("K2-zero", {SPEC: rig("K2: 98.0 ", "K2: 0 ")}, ["check", "{d}/p.yaml"], 2, "actuators[0].K2: must be > 0"),
    ("K3-zero", {SPEC: rig("K3: 680.0", "K3: 0.0")}, ["check", "{d}/p.yaml"], 2, "actuators[0].K3: must be non-zero"),
    ("Q-negative", {SPEC: rig("Q: 0.5", "Q: -0.5")}, ["check", "{d}/p.yaml"], 2, "actuators[0].Q: must be >= 0"),
    ("position-nan", {SPEC: rig("position: [0.0, 0.117]", "position: [.nan, 0.117]")}, ["check", "{d}/p.yaml"], 2,
     "actuators[0].position[0]: must be a finite number"),
    ("position-outside", {SPEC: rig("position: [0.0, 0.117]", "position: [0.0, -0.3]")}, ["check", "{d}/p.yaml"],
     2, "the centre of mass lies outside the actuators' support polygon"),
    ("position-one-number", {SPEC: rig("position: [0.0, 0.117]", "position: [0.0]")}, ["check", "{d}/p.yaml"], 2,
     "actuators[0].position"),
    ("N-float", {SPEC: rig("N: 4", "N: 4.5")}, ["check", "{d}/p.yaml"], 2, "sampling.N: wrong type"),
    ("N-one", {SPEC: rig("N: 4", "N: 1")}, ["check", "{d}/p.yaml"], 2, "sampling.N: must be >= 2"),
    ("N-huge", {SPEC: rig("N: 4", "N: 1000000000")}, ["check", "{d}/p.yaml"], 2, "sampling.N: must be <= 1000"),
    ("delays-float", {SPEC: rig("delays: [1, 2, 3]", "delays: [1.5, 2, 3]")}, ["check", "{d}/p.yaml"], 2,
     "network.delays[0]: wrong type"),
    ("delays-empty", {SPEC: rig("delays: [1, 2, 3]", "delays: []")}, ["check", "{d}/p.yaml"], 2,
     "network.delays: must have at least 1 item(s)"),
    ("delays-beyond-N", {SPEC: rig("delays: [1, 2, 3]", "delays: [1, 2, 4]")}, ["check", "{d}/p.yaml"], 2,
     "network.delays[2]: delay 4 outside 1..N-1 = 1..3"),
    ("delays-duplicate", {SPEC: rig("delays: [1, 2, 3]", "delays: [1, 2, 2]")}, ["check", "{d}/p.yaml"], 2,
     "duplicate delay"),
    ("probabilities-negative", {SPEC: rig("probabilities: [0.0821, 0.723, 0.1949]", "probabilities: [-0.1, 0.9, 0.2]")},
     ["check", "{d}/p.yaml"], 2, "network.probabilities[0]: must be >= 0"),
    ("probabilities-sum", {SPEC: rig("probabilities: [0.0821, 0.723, 0.1949]", "probabilities: [0.5, 0.5, 0.5]")},
     ["check", "{d}/p.yaml"], 2, "must sum to 1"),
    ("uncertainty-sign", {SPEC: rig("  K1: 0.05", "  K1: 0.5")}, ["check", "{d}/p.yaml"], 2,
     "uncertainty.K1: must be < 1/3"),
    ("name-int", {SPEC: rig("name: triple_maglev", "name: 123")}, ["check", "{d}/p.yaml"], 2, "name: wrong type"),
    ("name-empty", {SPEC: rig("name: triple_maglev", "name: ''")}, ["check", "{d}/p.yaml"], 2, "name: must not be empty"),
    ("name-huge", {SPEC: rig("name: triple_maglev", "name: " + "x" * 100000)}, ["check", "{d}/p.yaml"], 0, ""),
    ("name-unicode", {SPEC: rig("name: triple_maglev", "name: 'маглев-ü-日本'")}, ["check", "{d}/p.yaml"], 0, ""),
    ("actuator-name-slash", {SPEC: rig("name: maglev1", "name: a/b")}, ["check", "{d}/p.yaml"], 2,
     "actuators[0].name: must not contain '/'"),
    ("actuator-name-duplicate", {SPEC: rig("name: maglev2", "name: maglev1")}, ["check", "{d}/p.yaml"], 2,
     "actuators[1].name: duplicate actuator name 'maglev1'"),
    ("actuators-mapping", {SPEC: re.sub(r"actuators:\n[\s\S]*?\nsampling", "actuators: {a: 1}\nsampling", RIG_TEXT)},
     ["check", "{d}/p.yaml"], 2, "actuators: wrong type"),
    ("weight-unstable", {SPEC: rig("  W1:", "  W1: {num: [1], den: [1, -2]}\n  W1_old:")}, ["check", "{d}/p.yaml"], 2,
     "unstable weight"),
    ("model-csv-dev-zero", {SPEC: model("{A: /dev/zero, B: b.csv, C: c.csv}")}, ["check", "{d}/p.yaml"], 2,
     "platform.linear_model.A: /dev/zero: is a character device"),
    ("model-csv-directory", {SPEC: model("{A: ., B: b.csv, C: c.csv}")}, ["check", "{d}/p.yaml"], 2,
     "platform.linear_model.A: {d}: is a directory, not a comma-separated matrix file"),
    ("model-csv-binary", {SPEC: model("{A: bin.csv, B: b.csv, C: c.csv}"), "bin.csv": bytes(range(256)) * 4},
     ["check", "{d}/p.yaml"], 2, "platform.linear_model.A: cannot read"),
    ("model-csv-missing", {SPEC: model("{A: nope.csv, B: b.csv, C: c.csv}")}, ["check", "{d}/p.yaml"], 2,
     "platform.linear_model.A: file {d}/nope.csv not found"),
    ("model-inline-empty", {SPEC: model("{A: [], B: [], C: []}")}, ["check", "{d}/p.yaml"], 2,
     "platform.linear_model.A: empty matrix, expected 9x9"),
    ("model-inline-ragged", {SPEC: model("{A: [[1, 2], [3]], B: [[1]], C: [[1]]}")}, ["check", "{d}/p.yaml"], 2,
     "platform.linear_model.A: rows have different lengths"),
    # ---- options out of range
    ("simulate-duration-nan", {}, [*SIM, "--duration", "nan"], 2, "--duration must be > 0 [s], got nan"),
    ("simulate-duration-inf", {}, [*SIM, "--duration", "inf"], 2, "--duration must be > 0 [s], got inf"),
    ("simulate-duration-negative", {}, [*SIM, "--duration", "-1"], 2, "--duration must be > 0 [s], got -1"),
    ("simulate-runs-zero", {}, [*SIM, "--runs", "0"], 2, "--runs must be >= 1"),
    ("simulate-seed-huge", {}, [*SIM, "--seed", str(2**80)], 2, "--seed must be at most 9223372036854775807"),
    ("simulate-scenario-empty", {}, [*SIM, "--scenario", ""], 2, "unknown scenario ''"),
    ("simulate-plant-model-junk", {}, [*SIM, "--plant", "quantum"], 2, "--plant must be 'nonlinear' or 'linear'"),
    ("simulate-delay-trace-dev-zero", {}, [*SIM, "--delay-trace", "/dev/zero"], 2,
     "/dev/zero: is a character device, not a delay trace file"),
    ("simulate-delay-trace-directory", {}, [*SIM, "--delay-trace", "{d}"], 2, "is a directory, not a delay trace file"),
    ("simulate-delay-trace-binary", {"trace.txt": bytes(range(256)) * 4}, [*SIM, "--delay-trace", "{d}/trace.txt"],
     2, "not a UTF-8 text delay trace"),
    ("simulate-delay-trace-junk", {"trace.txt": "1 2 x\n"}, [*SIM, "--delay-trace", "{d}/trace.txt"], 2,
     "line 1: 'x' is not an integer delay"),
    ("simulate-plots-is-a-file", {"plots": "mine\n"}, [*SIM, "--plots", "{d}/plots"], 2,
     "plots: is a file; the --plots directory must be a directory"),
    ("limit-runs-zero", {}, ["--max-runs", "0", *SIM], 2, "MAGLEVCTL_MAX_RUNS='0': must be > 0"),
    ("limit-spec-nan", {SPEC: RIG_TEXT}, ["--max-spec-kb", "nan", "check", "{d}/p.yaml"], 2,
     "MAGLEVCTL_MAX_SPEC_KB='nan': must be > 0"),
    ("limit-spec-negative", {SPEC: RIG_TEXT}, ["--max-spec-kb", "-1", "check", "{d}/p.yaml"], 2,
     "MAGLEVCTL_MAX_SPEC_KB='-1.0': must be > 0"),
    ("new-plant-N-huge", {}, ["new-plant", "-n", "3", "--N", "1000000000", "-o", "{d}/o.yaml"], 2,
     "--N: must be in 2..1000 (got 1000000000)"),
    ("new-plant-actuators-huge", {}, ["new-plant", "-n", "100000", "-o", "{d}/o.yaml"], 2, "--actuators: must be in 3..64"),
    ("new-plant-radius-nan", {}, ["new-plant", "-n", "3", "--radius", "nan", "-o", "{d}/o.yaml"], 2,
     "--radius: must be a positive length in metres (got nan)"),
    ("new-plant-mass-inf", {}, ["new-plant", "-n", "3", "--mass", "inf", "-o", "{d}/o.yaml"], 2,
     "--mass: must be a positive mass in kg (got inf)"),
    ("new-plant-jitter-nan", {}, ["new-plant", "-n", "3", "--jitter", "nan", "-o", "{d}/o.yaml"], 2, "--jitter"),
    ("new-plant-name-control", {}, ["new-plant", "-n", "3", "--name", "a\x1bb", "-o", "{d}/o.yaml"], 2,
     "--name: must be printable text (got 'a\\x1bb')"),
    ("new-plant-delays-empty-item", {}, ["new-plant", "-n", "3", "--delays", "1,,2", "-o", "{d}/o.yaml"], 2,
     "--delays: empty item in '1,,2'"),
    ("new-plant-probabilities-junk", {}, ["new-plant", "-n", "3", "--delays", "1,2", "--probabilities", "0.5,abc",
                                           "-o", "{d}/o.yaml"], 2, "--probabilities: expected comma-separated numbers"),
    ("new-plant-output-empty", {}, ["new-plant", "-n", "3", "-o", ""], 2, "is a directory"),
    ("identify-window-even", {SPEC: RIG_TEXT}, ["identify", "{d}/log.csv", *IDENT, "--window", "4"], 2,
     "Savitzky-Golay window must be odd"),
    ("identify-units-junk", {SPEC: RIG_TEXT}, ["identify", "{d}/log.csv", *IDENT, "--position-units", "ft"], 2,
     "position units 'ft' not understood"),
    ("identify-actuator-control", {SPEC: RIG_TEXT}, ["identify", "{d}/log.csv", "--plant", "{d}/p.yaml", "--actuator",
                                                     "x\x1b[2J"], 2, "actuator 'x\\x1b[2J' not in plant spec"),
    ("identify-log-directory", {SPEC: RIG_TEXT}, ["identify", "{d}", *IDENT], 2, "is a directory, not a log"),
    ("identify-log-fifo", {SPEC: RIG_TEXT, "fifo.csv": "fifo"}, ["identify", "{d}/fifo.csv", *IDENT], 2,
     "fifo.csv: is a FIFO, not a log"),
    ("identify-log-empty", {SPEC: RIG_TEXT, "empty.csv": ""}, ["identify", "{d}/empty.csv", *IDENT], 2,
     "log is empty"),
    ("identify-log-nan", {SPEC: RIG_TEXT, "nan.csv": "time,position_V,voltage\n0,0,0\n0.001,nan,0\n"},
     ["identify", "{d}/nan.csv", *IDENT], 2, "non-finite value"),
    ("identify-log-format", {SPEC: RIG_TEXT, "log.txt": "1\n"}, ["identify", "{d}/log.txt", *IDENT], 2,
     "unknown log format '.txt'"),
    ("verify-require-empty", {}, ["verify", "{d}/design.h5", "--require", ","], 2, "--require: unknown check(s)"),
    ("verify-design-directory", {}, ["verify", "{d}"], 2, "is a directory, not a design file"),
    ("verify-design-dev-zero", {}, ["verify", "/dev/zero", "-o", "{d}/c.json"], 2,
     "/dev/zero: is a character device, not a design file"),
    ("verify-design-is-a-spec", {SPEC: RIG_TEXT}, ["verify", "{d}/p.yaml", "-o", "{d}/c.json"], 2,
     "p.yaml: not an HDF5 file"),
    ("verify-design-truncated", {"cut.h5": "truncated"}, ["verify", "{d}/cut.h5", "-o", "{d}/c.json"], 2,
     "corrupt design file: {d}/cut.h5"),
    ("design-remote-solver-empty", {}, ["design-remote", "{d}/polygon.yaml", "--solver", ""], 2, "--solver: unknown solver ''"),
    ("design-remote-tradeoff-negative", {}, ["design-remote", "{d}/polygon.yaml", "--tradeoff", "-1"], 2,
     "Invalid value for '--tradeoff'"),
    ("design-remote-policy-junk", {}, ["design-remote", "{d}/polygon.yaml", "--policy", "random"], 2,
     "--policy: unknown value 'random'"),
    ("bus-without-profibus", {SPEC: RIG_TEXT}, ["bus", "{d}/p.yaml"], 2, "network.profibus: not given"),
    ("output-under-a-file", {SPEC: RIG_TEXT}, ["design-local", "{d}/polygon.yaml", "-o", "{d}/p.yaml/d.h5"], 2,
     "is a file, not a directory"),
    ("output-in-proc", {}, ["new-plant", "-n", "3", "-o", "/proc/x.yaml"], 2, "/proc/x.yaml: cannot write it"),
]

#: Cases that hung before (a FIFO, /dev/zero, a billion delays): run in a subprocess with a timeout.
HANGS = {c[0] for c in CASES if "fifo" in c[0] or "dev-zero" in c[0]} | {"new-plant-N-huge"}

#: Files every case gets: a polygon spec and its local design (made once), the rig's log.
SHARED = ("polygon.yaml", "design.h5", "log.csv")


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    from tests.conftest import load_example

    folder = tmp_path_factory.mktemp("hostile")
    runner = CliRunner()
    assert runner.invoke(app, ["new-plant", "-n", "3", "-o", str(folder / "polygon.yaml")]).exit_code == 0
    assert runner.invoke(app, ["design-local", str(folder / "polygon.yaml"), "-o", str(folder / "design.h5")]).exit_code == 0
    gen = load_example("generate_q_log")
    gen.write_csv(folder / "log.csv", gen.simulate_q_log(seed=1))
    return folder


def _tree(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and not p.is_symlink()}


def _run(case_id: str, args: list[str]) -> tuple[int, str]:
    if case_id in HANGS:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        try:
            proc = subprocess.run([sys.executable, "-m", "maglevctl", *args], capture_output=True, text=True,
                                  timeout=HANG_TIMEOUT_S, env=env)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{case_id}: still running after {HANG_TIMEOUT_S} s")
        return proc.returncode, proc.stderr
    result = CliRunner().invoke(app, args)
    return result.exit_code, result.stderr


@pytest.mark.parametrize("case_id,files,args,code,expected", CASES, ids=[c[0] for c in CASES])
def test_hostile_input(tmp_path, shared, monkeypatch, case_id, files, args, code, expected):
    from maglevctl.domain.limits import ALL

    for limit in ALL:  # the global options set these for the process; restored after the case
        monkeypatch.setenv(limit.env, "1")  # (setenv first: monkeypatch restores only what it saw)
        monkeypatch.delenv(limit.env)
    for name in SHARED:
        (tmp_path / name).write_bytes((shared / name).read_bytes())
    for name, content in files.items():
        path = tmp_path / name
        if content == "fifo":
            os.mkfifo(path)
        elif content == "truncated":
            path.write_bytes((shared / "design.h5").read_bytes()[:5000])
        elif isinstance(content, tuple):
            path.symlink_to(content[1])
        else:
            path.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8"))
    before = _tree(tmp_path)
    argv = [a.replace("{d}", str(tmp_path)) for a in args]
    exit_code, stderr = _run(case_id, argv)
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert exit_code == code, (exit_code, stderr)
    assert "Traceback" not in stderr and "Warning" not in stderr, stderr
    if code == 0:
        assert not lines, stderr
        return
    assert len(lines) == 1 and lines[0].startswith("Error: "), stderr
    assert "internal error" not in lines[0], lines[0]
    assert expected.replace("{d}", str(tmp_path)) in lines[0], lines[0]
    assert _tree(tmp_path) == before  # a refusal writes nothing


def test_the_documented_count_is_the_battery():
    text = (ROOT / "docs" / "outputs.md").read_text()
    match = re.search(r"The hostile battery[\s\S]*?(\d+) cases", text)
    assert match and int(match.group(1)) == len(CASES), (match and match.group(1), len(CASES))
    assert len({c[0] for c in CASES}) == len(CASES)
