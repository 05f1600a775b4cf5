"""Hardening II: the command line's input handling (issue "Hardening II", items 1-10).

Each case runs the command line and asserts the exit code, that stderr is
exactly one ``Error:`` line without a traceback, and that no file under the
test folder changed or appeared.  Expected messages are written out here,
not taken from the code under test.
"""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path

import pytest
from typer.testing import CliRunner

from maglevctl.cli.main import app

ROOT = Path(__file__).resolve().parent.parent
RIG = ROOT / "plants" / "triple_maglev.yaml"
SINGLE = ROOT / "plants" / "single_maglev.yaml"


# --------------------------------------------------------------------------- helpers


def _tree(root: Path) -> dict[str, str]:
    """sha256 of every regular file under ``root`` (relative path -> hex)."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


from tests.test_hardening_battery import _cli, _one_error_line  # noqa: E402  (one copy of the CLI helpers)


def _refused(root: Path, args: list, code: int = 2, env: dict[str, str] | None = None) -> str:
    """Run a command that must fail: its exit code, one error line, nothing changed or new under ``root``."""
    before = _tree(root)
    result = _cli(args, env)
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    line = _one_error_line(result)
    assert _tree(root) == before
    return line


def _ok(args: list, env: dict[str, str] | None = None):
    result = _cli(args, env)
    assert result.exit_code == 0, (result.stdout, result.stderr)
    return result


@pytest.fixture(autouse=True)
def _limits_restored(monkeypatch):
    """The global limit options (--max-runs ...) set the process's environment: undo it after each test."""
    from maglevctl.domain.limits import ALL

    for limit in ALL:  # setenv first: monkeypatch restores only what it saw (here: absent)
        monkeypatch.setenv(limit.env, "1")
        monkeypatch.delenv(limit.env)


@pytest.fixture(scope="module")
def local_design(tmp_path_factory):
    """A 3-maglev polygon spec from new-plant and its local design (design-local, a few seconds)."""
    folder = tmp_path_factory.mktemp("local")
    _ok(["new-plant", "-n", "3", "-o", folder / "plant.yaml"])
    _ok(["design-local", folder / "plant.yaml", "-o", folder / "design.h5"])
    return folder


@pytest.fixture()
def work(tmp_path, local_design):
    """A fresh folder with copies of the polygon spec and its local design."""
    for name in ("plant.yaml", "design.h5"):
        (tmp_path / name).write_bytes((local_design / name).read_bytes())
    return tmp_path


# --------------------------------------------------------------------------- 1. duplicate keys


def test_duplicate_mapping_key_is_refused_naming_key_and_lines(tmp_path):
    lines = RIG.read_text().splitlines()
    mass_line = next(i for i, line in enumerate(lines) if line.strip().startswith("mass:"))
    indent = lines[mass_line][: len(lines[mass_line]) - len(lines[mass_line].lstrip())]
    lines.insert(mass_line + 1, f"{indent}mass: 9.0")
    (tmp_path / "p.yaml").write_text("\n".join(lines) + "\n")
    line = _refused(tmp_path, ["check", tmp_path / "p.yaml"])
    assert line == (f"Error: {tmp_path / 'p.yaml'}: duplicate key 'mass' at lines {mass_line + 1} and "
                    f"{mass_line + 2} (YAML would keep only the second value); write it once")


def test_duplicate_key_in_a_flow_mapping_and_a_list_item(tmp_path):
    text = RIG.read_text().replace("  - name: maglev1\n", "  - name: maglev1\n    name: maglev9\n", 1)
    (tmp_path / "p.yaml").write_text(text)
    line = _refused(tmp_path, ["design-local", tmp_path / "p.yaml", "-o", tmp_path / "d.h5"])
    assert "duplicate key 'name' at lines" in line
    (tmp_path / "q.yaml").write_text(RIG.read_text() + "x_extra: {a: 1, a: 2}\n")
    line = _refused(tmp_path, ["check", tmp_path / "q.yaml"])
    assert "duplicate key 'a'" in line


def test_merge_keys_may_still_be_overridden(tmp_path):
    from maglevctl.domain.spec.load import _load_yaml

    assert _load_yaml("base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  x: 3\n", "t") == {
        "base": {"x": 1, "y": 2}, "other": {"x": 3, "y": 2}}


# --------------------------------------------------------------------------- 2. physical preconditions on loading


def _rig_with(old: str, new: str, tmp_path: Path, name: str = "p.yaml") -> Path:
    text = RIG.read_text()
    assert old in text
    (tmp_path / name).write_text(text.replace(old, new, 1))
    return tmp_path / name


PRECONDITIONS = [
    # (replace in the rig's spec, by, the one error line's field and cause)
    ("K1: -0.56 ", "K1: 0.56 ", "actuators[0].K1: must be < 0 (more current pulls the platform up; got 0.56)"),
    ("K1: -0.70", "K1: 0.0", "actuators[1].K1: must be < 0 (more current pulls the platform up; got 0)"),
    ("K2: 98.0 ", "K2: -98.0 ", "actuators[0].K2: must be > 0 (the pull weakens as the gap opens; got -98)"),
    ("K2: 98.0 ", "K2: 0.0 ", "actuators[0].K2: must be > 0 (the pull weakens as the gap opens; got 0)"),
    # All three maglevs on one side of the centre of mass: the far one would have to push down.
    ("position: [0.0, 0.117]", "position: [0.0, -0.3]", "actuators[0].position: the centre of mass lies outside "
     "the actuators' support polygon"),
    ("  R: 0.05", "  R: 0.34", "uncertainty.R: must be < 1/3 (got 0.34)"),
]


@pytest.mark.parametrize("old,new,message", PRECONDITIONS)
@pytest.mark.parametrize("command", ["check", "design-local", "design-remote", "bus"])
def test_physical_preconditions_are_refused_on_loading(tmp_path, old, new, message, command):
    plant = _rig_with(old, new, tmp_path)
    args = {"check": ["check", plant], "bus": ["bus", plant],
            "design-local": ["design-local", plant, "-o", tmp_path / "d.h5"],
            "design-remote": ["design-remote", plant, "-o", tmp_path / "d.h5"]}[command]
    line = _refused(tmp_path, args)
    assert line.startswith(f"Error: {message}"), line


def test_the_spread_bound_is_the_clip_of_the_draws():
    """A spread of 1/3 with draws clipped at 3 sigma would reach a factor 0."""
    from maglevctl.domain.spec.model import MAX_SPREAD
    from maglevctl.plant.uncertainty import FACTOR_CLIP_SIGMAS

    assert 1.0 - FACTOR_CLIP_SIGMAS * MAX_SPREAD == pytest.approx(0.0)


def test_profibus_model_beyond_N_is_refused_by_check(tmp_path):
    text = (ROOT / "plants" / "triple_maglev_profibus.yaml").read_text()
    assert "  N: 4 " in text
    (tmp_path / "p.yaml").write_text(text.replace("  N: 4 ", "  N: 2 ", 1))
    line = _refused(tmp_path, ["check", tmp_path / "p.yaml"])
    assert line.startswith("Error: network.profibus: the bus model's delays reach 3 T0") and \
        line.endswith("sampling.N must be at least 4")


def test_a_huge_master_cycle_is_refused_at_once(tmp_path):
    text = (ROOT / "plants" / "triple_maglev_profibus.yaml").read_text()
    assert "      cycle: 0.0046" in text
    (tmp_path / "p.yaml").write_text(text.replace("      cycle: 0.0046", "      cycle: 1.0e6", 1))
    line = _refused(tmp_path, ["check", tmp_path / "p.yaml"])
    assert line.startswith("Error: network.profibus.master.cycle: 1e+06 s (cycle + spread) exceeds the remote "
                           "period N T0 = 0.02 s")


def test_delay_dependent_certificate_needs_the_gridded_worst_case(tmp_path):
    plant = _rig_with("  backoff: 0.9\n", "  backoff: 0.9\n  certificate: delay-dependent\n  objective: mean-square\n",
                      tmp_path)
    line = _refused(tmp_path, ["check", plant])
    assert line.startswith("Error: remote_design.certificate: the delay-dependent certificate is for the gridded "
                           "worst-case design")


# --------------------------------------------------------------------------- 3. empty list items


@pytest.mark.parametrize("option,value", [("--delays", "1,,2"), ("--delays", "1,2,"), ("--delays", ",1"),
                                          ("--delays", ""), ("--probabilities", "0.5,,0.5")])
def test_new_plant_refuses_an_empty_list_item(tmp_path, option, value):
    line = _refused(tmp_path, ["new-plant", "-n", "3", "-o", tmp_path / "p.yaml", option, value])
    kind = "integers" if option == "--delays" else "numbers"
    assert line == f"Error: {option}: empty item in {value!r} (expected comma-separated {kind})"


# --------------------------------------------------------------------------- 4. --runs 0


@pytest.mark.parametrize("runs", ["0", "-3"])
def test_simulate_refuses_zero_or_negative_runs(work, runs):
    line = _refused(work, ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "local-only",
                           "-o", work / "t.h5", "--duration", "0.2", "--runs", runs])
    assert line == f"Error: --runs must be >= 1 (omit it for a single run without Monte Carlo), got {runs}"


def test_simulate_without_runs_still_simulates_once(work):
    _ok(["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "local-only", "-o", work / "t.h5",
         "--duration", "0.2"])
    assert (work / "t.h5").is_file()


# --------------------------------------------------------------------------- 5. integer limits as integers


def test_runs_above_the_limit_print_as_integers(work):
    base = ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "local-only", "-o", work / "t.h5"]
    line = _refused(work, [*base, "--runs", "1000001"])
    assert line.startswith("Error: --runs 1000001 runs exceeds the limit of 1000000 runs; raise it with "
                           "'maglevctl --max-runs VALUE <command>'")
    line = _refused(work, ["--max-runs", "2500000", *base, "--runs", "3000000"])
    assert line.startswith("Error: --runs 3000000 runs exceeds the limit of 2500000 runs;")


def test_size_and_memory_limits_print_as_integers(tmp_path, work):
    # A sparse file of 1 GiB + 1 kB: refused by its size before anything is read (and no disk is used).
    big = tmp_path / "sparse" / "big.yaml"
    big.parent.mkdir()
    with open(big, "wb") as f:
        f.truncate(1024**3 + 1024)
    result = _cli(["check", big], env={"MAGLEVCTL_MAX_SPEC_KB": "1000000"})
    assert result.exit_code == 2
    assert "plant spec of 1.049e+06 kB exceeds the limit of 1000000 kB;" in _one_error_line(result)
    base = ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "local-only", "-o", work / "t.h5"]
    line = _refused(work, ["--max-memory-mb", "1", *base, "--duration", "3000"])
    assert "above the limit of 1 MB;" in line


def test_number_helper():
    from maglevctl.domain.text import number

    assert [number(x) for x in (1e6, 1_000_000, 1024.0, 0.5, 2.5e-7, 3600.0)] == [
        "1000000", "1000000", "1024", "0.5", "2.5e-07", "3600"]


# --------------------------------------------------------------------------- 6. control characters escaped


#: A plant name and an actuator name that would recolour the terminal, set its title and forge a line.
EVIL_PLANT = 'name: "evil\\e[31m\\nError: forged"'
EVIL_ACTUATOR = '  - name: "m1\\e]0;pwned\\a\\u202e"'


def _evil_spec(tmp_path: Path) -> Path:
    text = RIG.read_text()
    assert "name: triple_maglev\n" in text and "  - name: maglev1\n" in text
    text = text.replace("name: triple_maglev\n", EVIL_PLANT + "\n", 1).replace("  - name: maglev1\n",
                                                                                EVIL_ACTUATOR + "\n", 1)
    (tmp_path / "evil.yaml").write_text(text)
    return tmp_path / "evil.yaml"


def _no_raw_controls(text: str) -> None:
    assert "\x1b" not in text and "\x07" not in text and "\u202e" not in text and "\r" not in text, repr(text)


def test_check_escapes_control_characters_in_names(tmp_path):
    result = _ok(["check", _evil_spec(tmp_path)])
    _no_raw_controls(result.stdout)
    lines = result.stdout.splitlines()
    assert lines[0].startswith("plant evil\\x1b[31m\\nError: forged: 3 actuator(s)")
    assert not any(line.startswith("Error") for line in lines)
    assert any(line.strip().startswith("m1\\x1b]0;pwned\\x07\\u202e ") for line in lines)


def test_design_local_escapes_names_and_errors_escape_too(tmp_path):
    plant = _evil_spec(tmp_path)
    result = _ok(["design-local", plant, "-o", tmp_path / "d.h5"])
    _no_raw_controls(result.stdout)
    assert "local H-infinity design for evil\\x1b[31m\\nError: forged at T0" in result.stdout
    assert "  m1\\x1b]0;pwned\\x07\\u202e: order" in result.stdout
    # An error line that names the actuator: escaped as well, still one line.
    dup = plant.read_text().replace("  - name: maglev2\n", EVIL_ACTUATOR + "\n", 1)
    (tmp_path / "dup.yaml").write_text(dup)
    line = _refused(tmp_path, ["check", tmp_path / "dup.yaml"])
    _no_raw_controls(line)
    assert line == "Error: actuators[1].name: duplicate actuator name 'm1\\x1b]0;pwned\\x07\\u202e'"


def test_output_paths_are_escaped(tmp_path):
    out = tmp_path / "new\nline\x1b.yaml"
    result = _ok(["new-plant", "-n", "3", "-o", out])
    _no_raw_controls(result.stdout)
    assert result.stdout.strip() == f"wrote {tmp_path}/new\\nline\\x1b.yaml: 3 maglevs, N = 4, delays [1, 2, 3]"


def test_shown_helper():
    from maglevctl.domain.text import shown

    assert shown("maglev-ü 1") == "maglev-ü 1"
    assert shown("a\tb\r\n\x00\x7f\u200b\U000e0041") == "a\\tb\\r\\n\\x00\\x7f\\u200b\\U000e0041"


# --------------------------------------------------------------------------- 7. the user's path, never a temporary file


@pytest.mark.parametrize("target", ["/proc/x.yaml", "/proc/self/no/such/x.yaml"])
def test_an_unwritable_place_names_the_users_path(tmp_path, target):
    line = _refused(tmp_path, ["new-plant", "-n", "3", "-o", target])
    assert line == f"Error: {target}: cannot write it (No such file or directory)"


def test_design_and_traces_in_proc_name_the_users_path(work):
    line = _refused(work, ["design-local", work / "plant.yaml", "-o", "/proc/d.h5"])
    assert line == "Error: /proc/d.h5: cannot write it (No such file or directory)"
    line = _refused(work, ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "local-only",
                           "-o", "/proc/t.h5", "--duration", "0.1"])
    assert line == "Error: /proc/t.h5: cannot write it (No such file or directory)"


def test_a_full_disk_names_the_users_path(tmp_path, monkeypatch):
    import errno

    def full(self, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))

    monkeypatch.setattr(Path, "write_bytes", full)
    line = _refused(tmp_path, ["new-plant", "-n", "3", "-o", tmp_path / "p.yaml"])
    assert line == f"Error: {tmp_path / 'p.yaml'}: cannot write it (No space left on device)"
    assert list(tmp_path.iterdir()) == []  # no temporary file left behind


# --------------------------------------------------------------------------- 8. only new paths or regular files


SPECIAL_REFUSAL = "maglevctl writes only new files or regular files (--force does not change that)"


def test_force_never_replaces_a_fifo_or_a_device(tmp_path, work):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    line = _refused(tmp_path, ["new-plant", "-n", "3", "-o", fifo, "--force"])
    assert line == f"Error: {fifo}: is a FIFO; {SPECIAL_REFUSAL}"
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    # Only once the FIFO is refused (old code replaced it): /dev/null, the device every machine has.
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    try:
        for args in (["new-plant", "-n", "3", "-o", "/dev/null", "--force"],
                     ["design-local", work / "plant.yaml", "-o", "/dev/null", "--force"],
                     ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "local-only",
                      "-o", "/dev/null", "--force", "--duration", "0.1"],
                     ["verify", work / "design.h5", "-o", "/dev/null", "--force"]):
            line = _refused(work, args)
            assert line == f"Error: /dev/null: is a character device; {SPECIAL_REFUSAL}"
    finally:
        assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_a_symlink_is_followed_to_a_regular_file_only(tmp_path):
    _ok(["new-plant", "-n", "3", "-o", tmp_path / "real.yaml"])
    (tmp_path / "link.yaml").symlink_to("real.yaml")
    _ok(["new-plant", "-n", "4", "-o", tmp_path / "link.yaml", "--force"])
    assert (tmp_path / "link.yaml").is_symlink() and "maglev4" in (tmp_path / "real.yaml").read_text()
    (tmp_path / "dangling.yaml").symlink_to("nowhere.yaml")
    line = _refused(tmp_path, ["new-plant", "-n", "3", "-o", tmp_path / "dangling.yaml", "--force"])
    assert line == f"Error: {tmp_path / 'dangling.yaml'}: is a symlink to nowhere.yaml, which does not exist; " \
                   f"{SPECIAL_REFUSAL}"
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "to_fifo.yaml").symlink_to("fifo")
    line = _refused(tmp_path, ["new-plant", "-n", "3", "-o", tmp_path / "to_fifo.yaml", "--force"])
    assert line == f"Error: {tmp_path / 'to_fifo.yaml'}: is a symlink to {tmp_path / 'fifo'}, a FIFO; " \
                   f"{SPECIAL_REFUSAL}"


# --------------------------------------------------------------------------- 9. the kind counts; inputs are never outputs


def _kept(path: Path, kind: str, what: str) -> str:
    return (f"Error: {path}: is a maglevctl {kind}, not a {what}; kept, since one kind of artefact never silently "
            "replaces another (use --force to replace it)")


def test_an_artefact_of_another_kind_is_kept_without_force(work):
    other = work / "other.h5"
    other.write_bytes((work / "design.h5").read_bytes())
    sim = ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "local-only", "--duration", "0.1"]
    line = _refused(work, [*sim, "-o", other])
    assert line == _kept(other, "design file", "traces file")
    _ok([*sim, "-o", work / "traces.h5"])
    line = _refused(work, ["design-local", work / "plant.yaml", "-o", work / "traces.h5"])
    assert line == _kept(work / "traces.h5", "traces file", "design file")
    (work / "check.json").write_text(_ok(["check", work / "plant.yaml", "--json"]).stdout)
    line = _refused(work, ["verify", work / "design.h5", "-o", work / "check.json"])
    assert line == _kept(work / "check.json", "check summary (check.json)", "certificate")
    _ok(["new-plant", "-n", "3", "-o", work / "spec2.yaml"])
    line = _refused(work, ["design-local", work / "plant.yaml", "-o", work / "spec2.yaml"])
    assert line == _kept(work / "spec2.yaml", "plant spec written by new-plant", "design file")
    line = _refused(work, ["new-plant", "-n", "3", "-o", other])
    assert line == _kept(other, "design file", "plant spec")
    # The same kind is replaced as before; another kind with --force.
    _ok([*sim, "-o", work / "traces.h5"])
    _ok([*sim, "-o", other, "--force"])


@pytest.mark.parametrize("force", [[], ["--force"]])
def test_no_command_writes_over_its_own_input(work, force):
    w = work
    cases = [
        (["verify", w / "design.h5", "--plant", w / "plant.yaml", "-o", w / "design.h5"], "design.h5", "design file"),
        (["verify", w / "design.h5", "--plant", w / "plant.yaml", "-o", w / "plant.yaml"], "plant.yaml", "plant spec"),
        (["simulate", w / "plant.yaml", w / "design.h5", "--scenario", "local-only", "-o", w / "design.h5"],
         "design.h5", "design file"),
        (["simulate", w / "plant.yaml", w / "design.h5", "--scenario", "local-only", "-o", w / "plant.yaml"],
         "plant.yaml", "plant spec"),
        (["design-local", w / "plant.yaml", "-o", w / "plant.yaml"], "plant.yaml", "plant spec"),
        (["design-remote", w / "plant.yaml", w / "design.h5", "-o", w / "plant.yaml"], "plant.yaml", "plant spec"),
        (["identify", w / "design.h5", "--plant", w / "plant.yaml", "--actuator", "maglev1", "--plot",
          w / "design.h5"], "design.h5", "log"),
    ]
    for args, name, role in cases:
        line = _refused(w, [*args, *force])
        assert line == f"Error: {w / name}: is this command's {role} (an input); refusing to write over it, " \
                       "even with --force", args
    # Another spelling of the same file (a symlink, a relative path with ..) is the same file.
    (w / "alias.h5").symlink_to("design.h5")
    line = _refused(w, ["verify", w / "design.h5", "-o", w / "alias.h5", *force])
    assert "is this command's design file (an input)" in line
    line = _refused(w, ["verify", w / "design.h5", "-o", w / "sub" / ".." / "design.h5", *force])
    assert "is this command's design file (an input)" in line


# --------------------------------------------------------------------------- 10. corrupt HDF5 and CSV inputs


#: One-line refusals a damaged design may get (each names the file); anything else is a failure.
DESIGN_REFUSALS = ("corrupt design file: {p} (", "{p}: not an HDF5 file", "{p}: not a maglevctl design file",
                   "{p}: incomplete design file", "{p}: design format")


def _flipped(src: Path, dst: Path, offset: int) -> Path:
    data = bytearray(src.read_bytes())
    data[offset] ^= 0xFF
    dst.write_bytes(bytes(data))
    return dst


def test_a_flipped_header_byte_is_a_corrupt_design_file(work):
    # Offset 0x30: the root object header (the old code: "internal error: KeyError: 'Unable to synchronously
    # open object (incorrect metadata checksum ...)'" or "bad object header version number").
    for offset in (0x30, 0x100):
        bad = _flipped(work / "design.h5", work / f"flip{offset}.h5", offset)
        for args in (["verify", bad, "-o", work / "c.json"],
                     ["simulate", work / "plant.yaml", bad, "--scenario", "local-only", "-o", work / "t.h5"],
                     ["design-remote", work / "plant.yaml", bad, "-o", work / "out.h5"]):
            line = _refused(work, args)
            assert line.startswith(f"Error: corrupt design file: {bad} ("), line


def test_flipped_bytes_anywhere_are_one_line(work, monkeypatch):
    """A sample of offsets through the file: a clean read, or one of the one-line refusals; never a crash.

    On this design, offset 17325 crashed the HDF5 library (SIGSEGV) and 5424 sent it into an endless loop.
    """
    import maglevctl.io.hdf5 as hdf5

    monkeypatch.setattr(hdf5, "PROBE_BASE_S", 3.0)
    size = (work / "design.h5").stat().st_size
    offsets = sorted(set(range(0, 4096, 61)) | set(range(4096, size, size // 40)) | {17325 % size, 5424 % size})
    for offset in offsets:
        bad = _flipped(work / "design.h5", work / "flip.h5", offset)
        result = _cli(["verify", bad, "-o", work / "c.json"])
        line = _one_error_line(result)
        assert result.exit_code == 2 and not (work / "c.json").exists(), (offset, line)
        assert any(line.startswith("Error: " + r.format(p=bad)) for r in DESIGN_REFUSALS) or \
            "no /remote" in line or "remote level" in line or "embedded plant spec" in line, (offset, line)


def test_a_crash_of_the_hdf5_library_is_a_corrupt_file(work, monkeypatch):
    """The child that reads the file first dies of a signal (as on a real header flip): refused, one line."""
    import maglevctl.io.hdf5 as hdf5

    def crash(path):
        os.kill(os.getpid(), 11)

    monkeypatch.setattr(hdf5, "_walk", crash)
    line = _refused(work, ["verify", work / "design.h5", "-o", work / "c.json"])
    assert line == f"Error: corrupt design file: {work / 'design.h5'} (the HDF5 library crashed reading it, signal 11)"


def test_an_hdf5_library_that_never_finishes_is_a_corrupt_file(work, monkeypatch):
    import time

    import maglevctl.io.hdf5 as hdf5

    monkeypatch.setattr(hdf5, "_walk", lambda path: time.sleep(3600))
    monkeypatch.setattr(hdf5, "PROBE_BASE_S", 0.5)
    line = _refused(work, ["simulate", work / "plant.yaml", work / "design.h5", "--scenario", "local-only",
                           "-o", work / "t.h5"])
    # 0.5 s and 0.5 s per MB of a 20 kB file.
    assert line == (f"Error: corrupt design file: {work / 'design.h5'} (the HDF5 library did not finish reading "
                    "it within 0.51 s)")


@pytest.fixture(scope="module")
def q_log(tmp_path_factory):
    from tests.conftest import load_example

    folder = tmp_path_factory.mktemp("log")
    gen = load_example("generate_q_log")
    log = gen.simulate_q_log(seed=1)
    gen.write_hdf5(folder / "log.h5", log)
    gen.write_csv(folder / "log.csv", log)
    return folder


def test_corrupt_identify_logs_are_one_line(tmp_path, q_log):
    src = q_log / "log.h5"
    size = src.stat().st_size
    ident = ["--plant", RIG, "--actuator", "maglev1"]
    for offset in sorted(set(range(0, 2048, 97)) | {0x30, 0x60, 0x100, size // 2}):
        bad = _flipped(src, tmp_path / "log.h5", offset)
        result = _cli(["identify", bad, *ident])
        if result.exit_code == 0:
            continue  # a flipped data byte: still a readable log
        line = _one_error_line(result)
        assert result.exit_code == 2 and line.startswith(f"Error: {bad}: ") or \
            line.startswith(f"Error: corrupt log file: {bad} ("), (offset, line)
    for name, data in (("nul.csv", b"time,position_V,voltage\n0,0.1,0\x00\n"), ("bin.csv", bytes(range(256)) * 8),
                       ("empty.csv", b""), ("bin.h5", b"\x89HDF\r\n\x1a\n" + b"\xff" * 600)):
        (tmp_path / name).write_bytes(data)
        line = _refused(tmp_path, ["identify", tmp_path / name, *ident])
        assert line.startswith(f"Error: {tmp_path / name}: ") or \
            line.startswith(f"Error: corrupt log file: {tmp_path / name} ("), line


@pytest.mark.parametrize("change,cause", [
    ("nan", "/local/maglev1/A holds NaN or infinity"),
    ("text", "/local/maglev1/A is not a numeric dataset"),
    ("shape", "/local/maglev1/B has shape (2, 2), expected (3, 1)"),
])
def test_a_design_with_foreign_arrays_is_corrupt(work, change, cause):
    """A valid HDF5 file with maglevctl's marker whose arrays are not a controller's (old code: internal errors)."""
    import h5py
    import numpy as np

    bad = work / "tampered.h5"
    bad.write_bytes((work / "design.h5").read_bytes())
    with h5py.File(bad, "r+") as f:
        A = f["local/maglev1/A"]
        if change == "nan":
            A[0, 0] = np.nan
        elif change == "text":
            del f["local/maglev1/A"]
            f["local/maglev1/A"] = "hello"
        else:
            k = A.shape[0]
            assert k == 3  # the polygon's local controllers are of order 3 (the expected shape above)
            del f["local/maglev1/B"]
            f["local/maglev1/B"] = np.zeros((2, 2))
    for args in (["simulate", work / "plant.yaml", bad, "--scenario", "local-only", "-o", work / "t.h5"],
                 ["design-remote", work / "plant.yaml", bad, "-o", work / "out.h5"]):
        line = _refused(work, args)
        assert line == f"Error: corrupt design file: {bad} ({cause})"


def test_a_large_design_is_estimated_and_refused_above_the_limit_before_any_solve(tmp_path):
    """Issue 26: N = 50 with delays 1..49 started solving without any estimate.  The estimate is the
    measured cost of one solve (2.0 s CPU at 46 states, 3 delays; exponent 4.6) times the solve count;
    here 21 states and 49 delays: 0.667 * 49 * (21/46)^4.6 * 138 = 1.2e2 s."""
    import math

    import yaml as _yaml

    from maglevctl.domain.limits import design_time_estimate

    spec = _yaml.safe_load((ROOT / "plants" / "triple_maglev.yaml").read_text())
    spec["sampling"]["N"] = 50
    spec["network"]["delays"] = list(range(1, 50))
    spec["network"].pop("probabilities", None)
    path = tmp_path / "n50.yaml"
    path.write_text(_yaml.safe_dump(spec, sort_keys=False))
    expected = (2.0 / 3.0) * 49 * (21 / 46) ** 4.6 * (12 + 6 + 120)
    assert math.isclose(design_time_estimate(21, 49, True).seconds, expected, rel_tol=1e-12)
    out = tmp_path / "d.h5"
    result = CliRunner().invoke(app, ["--max-design-s", "10", "design-remote", str(path), "-o", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stderr.strip() == (
        f"Error: design-remote: 21 lifted states, 49 delay(s): about {expected:.2g} s of solves (an order of "
        "magnitude, from the measured cost of one solve), above the limit of 10 s; fewer delays (network.policy: "
        "buffered) or a smaller N shrink it, or raise it with 'maglevctl --max-design-s VALUE <command>' or "
        "MAGLEVCTL_MAX_DESIGN_S")
    assert not out.exists()
