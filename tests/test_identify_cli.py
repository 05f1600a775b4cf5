"""``maglevctl identify`` through the CLI: report, JSON, plot, --write, bad logs.

Every bad log exits 2 with one exact ``Error:`` line, and the plant spec (and
its directory: no backup appears) is untouched even with ``--write``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from maglevctl.cli.identify import identify
from maglevctl.io.specs import load_spec
from tests.conftest import load_example

ROOT = Path(__file__).resolve().parent.parent
PLANT = ROOT / "plants" / "triple_maglev.yaml"


gen = load_example("generate_q_log")


def _app() -> typer.Typer:
    """The real app once ``identify`` is registered there; a local one until then."""
    from maglevctl.cli import main

    if any(module == "identify" for module, _ in main._COMMANDS):
        return main.app
    local = typer.Typer(add_completion=False, pretty_exceptions_enable=False)

    @local.callback()
    def _root() -> None:
        """Test app holding only ``identify``."""

    local.command("identify")(identify)
    return local


APP = _app()


def _invoke(*args: str):
    return CliRunner().invoke(APP, ["identify", *map(str, args)])


@pytest.fixture(scope="module")
def log_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    log = gen.simulate_q_log(42, K3=680.0)
    gen.write_hdf5(d / "q.h5", log)
    gen.write_csv(d / "q.csv", log)
    return d, log


@pytest.fixture()
def plant(tmp_path):
    p = tmp_path / "plant.yaml"
    shutil.copyfile(PLANT, p)
    return p


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_help_mentions_every_option():
    result = _invoke("--help")
    assert result.exit_code == 0
    for option in ("--plant", "--actuator", "--position-units", "--offset", "--window", "--json", "--plot", "--write"):
        assert option in result.output


def test_text_report(log_files, plant):
    d, log = log_files
    result = _invoke(d / "q.h5", "--plant", plant, "--actuator", "maglev1")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].startswith("maglev1: Q = ") and "95% CI [" in lines[0]
    assert lines[2].startswith("samples: 9980 used of 10000")
    assert "Savitzky-Golay, window 21 samples (21 ms)" in lines[3]
    assert result.stderr == ""  # no warnings on a clean log


def test_json_is_sorted_deterministic_and_covers_true_q(log_files, plant):
    d, log = log_files
    a = _invoke(d / "q.h5", "--plant", plant, "--actuator", "maglev1", "--json")
    b = _invoke(d / "q.h5", "--plant", plant, "--actuator", "maglev1", "--json")
    assert a.exit_code == 0 and a.stdout == b.stdout
    payload = json.loads(a.stdout)
    assert list(payload) == sorted(payload)
    lo, hi = payload["Q_ci95"]
    assert lo <= log.Q <= hi
    assert payload["written"] is None and payload["warnings"] == []
    assert payload["K3"] == 680.0 and payload["position_units"] == "V"


def test_hdf5_and_csv_give_the_same_q(log_files, plant):
    d, _ = log_files
    q = [
        json.loads(_invoke(d / name, "--plant", plant, "--actuator", "maglev1", "--json").stdout)["Q"]
        for name in ("q.h5", "q.csv")
    ]
    assert q[0] == q[1]


def test_plot_writes_a_png(log_files, plant, tmp_path):
    d, _ = log_files
    out = tmp_path / "fit.png"
    result = _invoke(d / "q.h5", "--plant", plant, "--actuator", "maglev1", "--plot", out)
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_write_changes_only_q_and_keeps_comments(log_files, plant):
    d, _ = log_files
    before = plant.read_text()
    result = _invoke(d / "q.h5", "--plant", plant, "--actuator", "maglev2", "--write", "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    after = plant.read_text()
    diff = [(a, b) for a, b in zip(before.splitlines(), after.splitlines(), strict=True) if a != b]
    assert len(diff) == 1
    old_line, new_line = diff[0]
    assert old_line.strip() == "Q: 0.5"
    assert new_line.strip() == f"Q: {payload['written']['new']}"
    # Comments survive (all of them: every '#' line is identical).
    assert [ln for ln in before.splitlines() if "#" in ln] == [ln for ln in after.splitlines() if "#" in ln]
    spec = load_spec(plant)
    q = {a.name: a.Q for a in spec.actuators}
    assert q["maglev1"] == q["maglev3"] == 0.5
    assert abs(q["maglev2"] - payload["Q"]) < payload["Q_stderr"] / 100
    assert Path(payload["written"]["backup"]) == plant.with_name("plant.yaml.bak")
    assert plant.with_name("plant.yaml.bak").read_text() == before
    again = _invoke(d / "q.h5", "--plant", plant, "--actuator", "maglev2", "--write")
    assert again.exit_code == 0
    assert plant.with_name("plant.yaml.bak.1").read_text() == after
    assert plant.with_name("plant.yaml.bak").read_text() == before


def test_unknown_actuator(log_files, plant):
    d, _ = log_files
    result = _invoke(d / "q.h5", "--plant", plant, "--actuator", "maglev9", "--write")
    assert result.exit_code == 2
    assert result.stderr == "Error: actuator 'maglev9' not in plant spec (have: maglev1, maglev2, maglev3)\n"


# --- bad logs -------------------------------------------------------------


def _h5(path: Path, units: str | None = "V", **columns: np.ndarray) -> Path:
    with h5py.File(path, "w") as f:
        for name, data in columns.items():
            ds = f.create_dataset(name, data=data)
            if name == "position" and units is not None:
                ds.attrs["units"] = units
    return path


def _csv(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


T = np.arange(1000) * 1e-3
Y = 0.5 + 0.01 * np.sin(2 * np.pi * 2 * T)
V = 0.5 * 0.01 / 680 * 2 * np.pi * 2 * np.cos(2 * np.pi * 2 * T)


def _with(array: np.ndarray, index: int, value: float) -> np.ndarray:
    out = array.copy()
    out[index] = value
    return out


BAD_LOGS = {
    "empty-h5": (
        lambda d: _h5(d / "x.h5", time=np.zeros(0), position=np.zeros(0), voltage=np.zeros(0)),
        "{p}: log is empty (no samples)",
    ),
    "empty-csv": (lambda d: _csv(d / "x.csv", ""), "{p}: log is empty (no header row)"),
    "header-only-csv": (lambda d: _csv(d / "x.csv", "time,position_V,voltage\n"), "{p}: log is empty (no samples)"),
    "too-short": (
        lambda d: _h5(d / "x.h5", time=T[:40], position=Y[:40], voltage=V[:40]),
        "{p}: log too short: 40 samples, the derivative filter (21 samples) and the fit need at least 70",
    ),
    "nan": (
        lambda d: _h5(d / "x.h5", time=T, position=_with(Y, 17, np.nan), voltage=V),
        "{p}: position has a non-finite value (nan) at sample 17",
    ),
    "inf-csv": (
        lambda d: _csv(d / "x.csv", "time,position_V,voltage\n0.0,1.0,0.0\n0.001,1.0,inf\n"),
        "{p}: voltage has a non-finite value (inf) at sample 1",
    ),
    "time-backwards": (
        lambda d: _h5(d / "x.h5", time=_with(T, 300, 0.1), position=Y, voltage=V),
        "{p}: time goes backwards at sample 300 (t = 0.1 s); time stamps must increase",
    ),
    "time-repeated": (
        lambda d: _h5(d / "x.h5", time=_with(T, 300, T[299]), position=Y, voltage=V),
        "{p}: time repeated at sample 300 (t = 0.299 s); time stamps must increase",
    ),
    "lengths-h5": (
        lambda d: _h5(d / "x.h5", time=T, position=Y[:-1], voltage=V),
        "{p}: columns have different lengths (time 1000, position 999, voltage 1000)",
    ),
    "lengths-csv": (
        lambda d: _csv(d / "x.csv", "time,position_V,voltage\n0.0,1.0,0.0\n0.001,1.0\n"),
        "{p}: line 3 has 2 fields, the header has 3 (columns of different lengths)",
    ),
    "missing-h5": (
        lambda d: _h5(d / "x.h5", time=T, position=Y),
        "{p}: missing dataset 'voltage' (need time, position, voltage)",
    ),
    "missing-csv": (
        lambda d: _csv(d / "x.csv", "time,voltage\n0.0,0.0\n"),
        "{p}: missing column 'position' (header has time, voltage)",
    ),
    "no-units": (
        lambda d: _h5(d / "x.h5", units=None, time=T, position=Y, voltage=V),
        "{p}: dataset 'position' has no 'units' attribute ('V' or 'm')",
    ),
    "bad-units": (
        lambda d: _h5(d / "x.h5", units="mm", time=T, position=Y, voltage=V),
        "{p}: position units 'mm' not understood (expected 'V' or 'm')",
    ),
    "no-motion": (
        lambda d: _h5(d / "x.h5", time=T, position=np.full_like(T, 1.5), voltage=np.zeros_like(T)),
        "{p}: position is constant: no motion, Q cannot be identified",
    ),
    "noise-only": (
        lambda d: _h5(
            d / "x.h5",
            time=T,
            position=1.5 + 2e-3 * np.random.default_rng(0).standard_normal(T.size),
            voltage=1e-3 * np.random.default_rng(1).standard_normal(T.size),
        ),
        None,  # the share printed depends on the noise draw; checked by prefix
    ),
    "not-a-number-csv": (
        lambda d: _csv(d / "x.csv", "time,position_V,voltage\n0.0,one,0.0\n"),
        "{p}: line 2: position 'one' is not a number",
    ),
    "no-such-file": (lambda d: d / "absent.h5", "{p}: no such file"),
    "unknown-format": (lambda d: _csv(d / "x.txt", "time,position,voltage\n"), "{p}: unknown log format '.txt' (use .h5 or .csv)"),
}


@pytest.mark.parametrize("case", sorted(BAD_LOGS))
def test_bad_log_exits_2_with_one_line_and_leaves_spec_untouched(case, tmp_path, plant):
    make, expected = BAD_LOGS[case]
    logdir = tmp_path / "log"
    logdir.mkdir()
    path = make(logdir)
    before = _digest(plant)
    result = _invoke(path, "--plant", plant, "--actuator", "maglev1", "--write", "--plot", tmp_path / "p.png")
    assert result.exit_code == 2, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1
    if expected is None:
        assert lines[0].startswith(f"Error: {path}: motion too small to identify Q: differentiated position noise is ")
    else:
        assert lines[0] == "Error: " + expected.format(p=path)
    assert result.stdout == ""
    assert _digest(plant) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log", "plant.yaml"]  # no backup, no plot


def test_units_option_must_agree_with_the_file(log_files, plant):
    d, _ = log_files
    result = _invoke(d / "q.h5", "--plant", plant, "--actuator", "maglev1", "--position-units", "m")
    assert result.exit_code == 2
    assert result.stderr == f"Error: {d / 'q.h5'}: position units are 'V' in the file but 'm' was given\n"


def test_units_option_supplies_missing_csv_units(log_files, plant, tmp_path):
    d, _ = log_files
    text = (d / "q.csv").read_text().replace("position_V", "position", 1)
    plain = _csv(tmp_path / "plain.csv", text)
    missing = _invoke(plain, "--plant", plant, "--actuator", "maglev1")
    assert missing.exit_code == 2
    assert missing.stderr == (
        f"Error: {plain}: position units unknown: name the column position_V or position_m, or give --position-units\n"
    )
    given = _invoke(plain, "--plant", plant, "--actuator", "maglev1", "--position-units", "V", "--json")
    ref = _invoke(d / "q.csv", "--plant", plant, "--actuator", "maglev1", "--json")
    assert json.loads(given.stdout)["Q"] == json.loads(ref.stdout)["Q"]


def test_negative_q_is_not_written(log_files, plant, tmp_path):
    d, log = log_files
    flipped = gen.QLog(log.time, log.position_V, -log.voltage, log.z, log.z_dot, -log.Q, log.K3)
    path = tmp_path / "neg.h5"
    gen.write_hdf5(path, flipped)
    before = _digest(plant)
    result = _invoke(path, "--plant", plant, "--actuator", "maglev1", "--write")
    assert result.exit_code == 2
    assert result.stderr.startswith("Error: fitted Q is negative (")
    assert _digest(plant) == before
