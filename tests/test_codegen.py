"""Codegen: numbers, names, gate, reproducibility, float safety, LabVIEW files.

Test designs are built here directly (the design-remote stage is not needed):
real local H-infinity controllers from ``run_design_local`` on
plants/triple_maglev.yaml, the lifted models from
``maglevctl.lifted.lifting.lift_dual_rate`` on the design's own local closed
loop, a remote gain F from an LQR on the d = 2 lifted pair (checked
stabilising at every delay below; not an LMI design, which does not matter
for rendering), and the Kalman gains from ``maglevctl.remote.kalman.design_kalman``
with the noise covariances of docs/method.md §2.3.
"""

from __future__ import annotations

import configparser
import csv
import json
import re
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from tests.conftest import PLANTS

#: Paper's delay distribution (docs/method.md §2.3) and slow/fast ratio of the rig.
DELAYS = (1, 2, 3)
PROBABILITIES = (0.0821, 0.723, 0.1949)
N_RIG = 4


@lru_cache(maxsize=None)
def local_design():
    """The real local design of the paper's rig (about 3 s, cached per process)."""
    from maglevctl.io.specs import load_spec_file
    from maglevctl.local.stage import run_design_local

    return run_design_local(load_spec_file(PLANTS / "triple_maglev.yaml")).design


@lru_cache(maxsize=None)
def full_design(integral: bool = False, c_int: tuple[tuple[float, ...], ...] | None = None):
    """Local design plus a synthetic but stabilising remote level and Kalman gains."""
    import scipy.linalg as sl

    from maglevctl.local.closed_loop import spectral_radius
    from maglevctl.domain.design import KalmanGains, RemoteController
    from maglevctl.remote.kalman import design_kalman
    from maglevctl.lifted.lifting import augment_integral, lift_dual_rate, output_map

    d = local_design()
    A0, B0, C0 = (d.local_closed_loop[k] for k in ("A0", "B0", "C0"))
    A_star, B_star = {}, {}
    for delay in DELAYS:
        A_star[delay], B_star[delay] = lift_dual_rate(A0, B0, N_RIG, delay)
    C_star = output_map(C0, B0.shape[1])
    A_aug, B_aug = {}, {}
    if integral:
        for delay in DELAYS:
            C_s = C_star if c_int is None else np.asarray(c_int) @ C_star
            A_aug[delay], B_aug[delay] = augment_integral(A_star[delay], B_star[delay], C_s)
    A, B = (A_aug, B_aug) if integral else (A_star, B_star)
    n = A[2].shape[0]
    Q, R = 1e-2 * np.eye(n), 10.0 * np.eye(B[2].shape[1])
    P = sl.solve_discrete_are(A[2], B[2], Q, R)
    F = np.linalg.solve(R + B[2].T @ P @ B[2], B[2].T @ P @ A[2])
    assert all(spectral_radius(A[k] - B[k] @ F) < 1 for k in DELAYS)
    n_psi = A_star[1].shape[0]
    kd = design_kalman(A_star, C_star, 0.0062 * np.eye(n_psi), 0.01 * np.eye(C_star.shape[0]))
    remote = RemoteController(
        F=F, X=np.eye(n), theta=10.0, theta_max=10.0, backoff=0.0, lam=0.5, N=N_RIG, T0=d.local[0].T0,
        delays=DELAYS, probabilities=PROBABILITIES, A_star=A_star, B_star=B_star, C_star=C_star,
        integral=integral, A_aug=A_aug, B_aug=B_aug, solver="test-lqr", n_solves=0, solve_time_s=0.0,
        theta_open_loop=0.0, theta_per_delay={k: 10.0 for k in DELAYS},
        C_int=None if c_int is None else np.asarray(c_int),
    )
    kalman = KalmanGains(V=kd.V, W=kd.W, C=kd.C, L=kd.L, P=kd.P)
    return replace(d, remote=remote, kalman=kalman)


# --------------------------------------------------------------------------- helpers

#: A frequency response from two routes (state space vs. SOS product or
#: ascending TF) of the same order-3/4 controller agrees to this relative
#: error: ss2zpk/zpk2sos and ss2tf lose a few digits on the poorly scaled
#: H-infinity realisation (entries from 1e-5 to 3e4), far below any effect
#: on the loop.
FORM_RTOL = 1e-8


def _bits(x) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64)).view(np.uint64)


def _app() -> typer.Typer:
    from maglevctl.cli.codegen import codegen

    app = typer.Typer()
    app.command("codegen")(codegen)
    app.command("noop", hidden=True)(lambda: None)  # two commands keep "codegen" a subcommand
    return app


def _invoke(*args: str):
    return CliRunner().invoke(_app(), ["codegen", *args])


@pytest.fixture(scope="module")
def design_file(tmp_path_factory) -> tuple[Path, str]:
    """design.h5 of the rig with a remote level, and its design-array sha256."""
    from maglevctl.io.design_h5 import design_arrays_sha256, write_design

    path = tmp_path_factory.mktemp("design") / "design.h5"
    write_design(path, full_design(False))
    return path, design_arrays_sha256(path)


def _write_cert(path: Path, design_sha: str, passed: bool = True) -> Path:
    from maglevctl.io.certificate import build_certificate, write_certificate

    cert = build_certificate(
        maglevctl_version="0.1.0", design_sha256=design_sha, plant_spec_sha256=full_design(False).plant_sha256,
        theta=10.0, T=0.02, lam=0.67, checks={}, required=[] if passed else ["spectral_radius"],
    )
    write_certificate(path, cert)
    return path


def _freq(c, z: complex) -> complex:
    n = c.order
    return complex((c.C @ np.linalg.solve(z * np.eye(n) - c.A, c.B))[0, 0] + c.D[0, 0])


# --------------------------------------------------------------------------- numbers


def _special_doubles() -> np.ndarray:
    rng = np.random.default_rng(1)
    random_bits = rng.integers(0, 2**63, size=4000, dtype=np.uint64).view(np.float64)
    specials = [0.0, -0.0, 1.0, -1.0, 0.1, 1e16, 1e17, 1e-4, 9.999999999999999e-5, 5e-324, 2.2250738585072014e-308,
                1.7976931348623157e308, 123456789012345678.0, 3.0, 1e22, 2.0**-1074]
    values = np.concatenate([random_bits[np.isfinite(random_bits)], specials, rng.standard_normal(1000)])
    return values


def test_doubles_round_trip_bit_for_bit():
    from maglevctl.export.render import format_double

    values = _special_doubles()
    texts = [format_double(v) for v in values]
    significant = [t.lstrip("-").split("e")[0].replace(".", "").strip("0") for t in texts]
    assert all(("." in t or "e" in t) for t in texts) and max(len(s) for s in significant) <= 17
    np.testing.assert_array_equal(_bits([float(t) for t in texts]), _bits(values))


def test_float32_literals_round_trip_bit_for_bit():
    from maglevctl.export.render import format_float32

    values = _special_doubles()
    values = values[np.abs(values) < 3.4e38]
    texts = [format_float32(v) for v in values]
    assert all(t.endswith("f") and ("." in t or "e" in t) for t in texts)
    back = np.array([np.float32(t[:-1]) for t in texts])
    np.testing.assert_array_equal(back.view(np.uint32), values.astype(np.float32).view(np.uint32))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_coefficients_are_refused(bad):
    from maglevctl.export.render import format_double, format_float32
    from maglevctl.domain.errors import DesignError

    with pytest.raises(DesignError):
        format_double(bad)
    with pytest.raises(DesignError):
        format_float32(bad)
    with pytest.raises(DesignError, match="float32"):
        format_float32(1e39)


# --------------------------------------------------------------------------- names


@pytest.mark.parametrize(("name", "expected"), [
    ("maglev1", "maglev1"),
    ("Maglev 1", "maglev_1"),
    ("int", "kw_int"),
    ("Static", "kw_static"),
    ("1st", "n1st"),
    ('a"b', "a_b"),
    ("x */ y", "x_y"),
    ("line\n#define X 1", "line_define_x_1"),
    ("__reserved", "reserved"),
    ("", "unnamed"),
    ("***", "unnamed"),
    ("\u00e9t\u00e9", "t"),
    ("a" * 40, "a" * 20),
])
def test_sanitize_identifier(name, expected):
    from maglevctl.export.render import sanitize_identifier

    assert sanitize_identifier(name) == expected
    assert re.fullmatch(r"[a-z][a-z0-9_]*", expected)


def test_colliding_names_are_numbered_in_order():
    from maglevctl.export.render import unique_identifiers

    assert unique_identifiers(["maglev 1", "maglev-1", "Maglev_1", "maglev_1_2"]) == \
        ["maglev_1", "maglev_1_2", "maglev_1_3", "maglev_1_2_2"]
    long = ["b" * 30, "b" * 25]
    ids = unique_identifiers(long)
    assert ids == ["b" * 20, "b" * 18 + "_2"] and all(len(i) <= 20 for i in ids)


def test_escape_text_cannot_close_a_comment_or_a_line():
    from maglevctl.export.render import escape_text

    text = escape_text('a */ b "c" \\ ??/ \n\r\t\u00e9')
    assert re.fullmatch(r"[ -~]*", text)
    for bad in ("*/", "/*", '"', "??", "\n"):
        assert bad not in text
    assert escape_text("maglev1 (left)") == "maglev1 (left)"


def test_colliding_actuator_names_render_distinct_code():
    from maglevctl.export.render import GateResult, render

    d = full_design(False)
    d = replace(d, local=tuple(replace(c, name=n) for c, n in zip(d.local, ["m 1", "m-1", "M_1"])))
    res = render(d, "c", "ab" * 32, GateResult(True, None, None, "certified: test"))
    header = res.files["triple_maglev_local.h"].decode()
    assert res.actuator_ids == ["m_1", "m_1_2", "m_1_3"]
    for ident in res.actuator_ids:
        assert header.count(f"static const triple_maglev_local_ss_t triple_maglev_local_{ident}_ss =") == 1


# --------------------------------------------------------------------------- controller forms


@pytest.mark.parametrize("integral_local", [False, True])
def test_sos_and_ascending_tf_equal_the_state_space_controller(integral_local):
    """Frequency responses of the three forms agree (independent evaluation on the unit circle)."""
    from maglevctl.export.render import controller_sos, controller_tf_ascending

    if integral_local:
        from maglevctl.io.specs import load_spec_file
        from maglevctl.local.stage import run_design_local

        controllers = run_design_local(load_spec_file(PLANTS / "single_maglev.yaml")).design.local
        assert controllers[0].order == 4
    else:
        controllers = local_design().local
    for c in controllers:
        sos = controller_sos(c)
        num, den = controller_tf_ascending(c)
        assert den[-1] == 1.0  # monic, highest power last
        for w in np.linspace(0.01, 3.1, 25):
            z = np.exp(1j * w)
            ref = _freq(c, z)
            h_sos = np.prod([(s[0] + s[1] / z + s[2] / z**2) / (1 + s[3] / z + s[4] / z**2) for s in sos])
            h_tf = sum(b * z**k for k, b in enumerate(num)) / sum(a * z**k for k, a in enumerate(den))
            assert abs(h_sos - ref) <= FORM_RTOL * abs(ref)
            assert abs(h_tf - ref) <= FORM_RTOL * abs(ref)


# --------------------------------------------------------------------------- CLI, gate, reproducibility


def test_help_describes_the_command():
    result = CliRunner().invoke(_app(), ["codegen", "--help"])
    assert result.exit_code == 0
    assert "--target" in result.output and "certificate" in result.output and "--force" in result.output


def test_gate_refuses_without_a_certificate(design_file, tmp_path):
    path, _ = design_file
    iso = tmp_path / "iso"
    iso.mkdir()
    lonely = iso / "design.h5"
    lonely.write_bytes(path.read_bytes())
    out = tmp_path / "out"
    result = _invoke(str(lonely), "--target", "c", "-o", str(out))
    assert result.exit_code == 1
    assert result.output.strip() == (f"Error: no certificate given and none found beside {lonely} "
                                     "(design.certificate.json); codegen needs a design that passes "
                                     "the deployed gate (or --uncertified to write files marked UNCERTIFIED)")
    assert not out.exists()


def test_gate_refuses_another_designs_or_a_failing_certificate(design_file, tmp_path):
    path, sha = design_file
    other = _write_cert(tmp_path / "other.json", "0" * 64)
    result = _invoke(str(path), "--target", "c", "-o", str(tmp_path / "o1"), "--certificate", str(other))
    assert result.exit_code == 1
    assert f"{other} certifies design 000000000000..., not this design ({sha[:12]}...)" in result.output
    failing = _write_cert(tmp_path / "failing.json", sha, passed=False)
    result = _invoke(str(path), "--target", "c", "-o", str(tmp_path / "o2"), "--certificate", str(failing))
    assert result.exit_code == 1
    assert f"Error: {failing}: verification failed (spectral_radius)" in result.output
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    result = _invoke(str(path), "--target", "c", "-o", str(tmp_path / "o3"), "--certificate", str(broken))
    assert result.exit_code == 2 and "not valid JSON" in result.output
    assert not any((tmp_path / o).exists() for o in ("o1", "o2", "o3"))


def test_gate_passes_with_certificate_beside_the_design_and_output_is_reproducible(paper_design, tmp_path):
    from maglevctl.api.commands import verify as verify_command
    from maglevctl.io.design_h5 import design_arrays_sha256

    work = tmp_path / "work"
    work.mkdir()
    design = work / "design.h5"
    design.write_bytes(paper_design.read_bytes())
    sha = design_arrays_sha256(design)
    assert verify_command(design, None, None)["passed"]  # writes work/design.certificate.json
    runs = []
    for target in ("c", "labview"):
        for i in range(2):
            out = tmp_path / f"{target}{i}"
            result = _invoke(str(design), "--target", target, "-o", str(out), "--json")
            assert result.exit_code == 0, result.output
            summary = json.loads(result.stdout)
            assert summary["certified"] is True and summary["float_safety"]["stable"] is True
            runs.append({p.name: p.read_bytes() for p in sorted(out.iterdir())})
        assert runs[-1] == runs[-2]  # byte-identical, and the output directory's name is not in them
    c_files = runs[0]
    assert sorted(c_files) == ["CMakeLists.txt", "float_safety.json", "triple_maglev_local.h", "triple_maglev_remote.h"]
    header = c_files["triple_maglev_local.h"].decode()
    assert f"design arrays sha256: {sha}" in header and "certified: certificate sha256" in header
    assert "maglevctl 0.1.0" in header


def test_uncertified_generates_without_certificate_and_says_so(design_file, tmp_path):
    path, _ = design_file
    iso = tmp_path / "iso"
    iso.mkdir()
    lonely = iso / "design.h5"
    lonely.write_bytes(path.read_bytes())
    # --force only replaces files: it does not open the gate
    result = _invoke(str(lonely), "--target", "c", "-o", str(tmp_path / "out"), "--force")
    assert result.exit_code == 1 and not (tmp_path / "out").exists()
    result = _invoke(str(lonely), "--target", "c", "-o", str(tmp_path / "out"), "--uncertified")
    assert result.exit_code == 0, result.output
    assert "WARNING: UNCERTIFIED: no certificate given and none found beside the design" in result.output
    header = (tmp_path / "out" / "triple_maglev_local.h").read_text()
    assert ("UNCERTIFIED: no certificate given and none found beside the design (design.certificate.json); "
            "generated with --uncertified, do not deploy") in header
    assert str(iso) not in header


def test_bad_target_and_missing_design_exit_2(design_file, tmp_path):
    path, _ = design_file
    result = _invoke(str(path), "--target", "rust", "-o", str(tmp_path / "o"))
    assert result.exit_code == 2
    assert result.output.strip() == "Error: --target: unknown target 'rust'; expected one of c, cmsis, labview"
    result = _invoke(str(tmp_path / "nope.h5"), "--target", "c", "-o", str(tmp_path / "o"))
    assert result.exit_code == 2
    assert result.output.strip() == f"Error: {tmp_path / 'nope.h5'}: no such design file"


def test_failed_write_leaves_no_partial_output(design_file, tmp_path, monkeypatch):
    import maglevctl.io.atomic as atomic
    from maglevctl.export.render import GateResult, render, write_output_files

    res = render(full_design(False), "labview", "ab" * 32, GateResult(True, None, None, "certified: test"))
    real = atomic.atomic_write_bytes
    calls = []

    def flaky(target, data):
        calls.append(target)
        if len(calls) == 5:
            raise OSError(28, "No space left on device")
        real(target, data)

    monkeypatch.setattr(atomic, "atomic_write_bytes", flaky)
    out = tmp_path / "new"
    with pytest.raises(OSError):
        write_output_files(out, res.files)
    assert not out.exists()
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "mine.txt").write_text("user file")
    calls.clear()
    with pytest.raises(OSError):
        write_output_files(kept, res.files)
    assert [p.name for p in kept.iterdir()] == ["mine.txt"]


# --------------------------------------------------------------------------- LabVIEW files


def _ini_matrix(section, key: str) -> np.ndarray:
    rows, cols = int(section[f"{key}_rows"]), int(section[f"{key}_cols"])
    return np.array([float(v) for v in section[key].split(",")]).reshape(rows, cols)


def test_labview_ini_and_tsv_parse_back_to_the_design(tmp_path):
    from maglevctl.export.render import (
        GateResult,
        controller_sos,
        controller_tf_ascending,
        render,
        write_output_files,
    )

    design = full_design(True)
    res = render(design, "labview", "ab" * 32, GateResult(True, None, None, "certified: test"))
    write_output_files(tmp_path, res.files)
    ini = configparser.ConfigParser(interpolation=None)
    ini.read(tmp_path / "triple_maglev.ini", encoding="ascii")
    assert ini["design"]["design_sha256"] == "ab" * 32 and ini["design"]["certified"] == "true"
    assert ini["design"]["actuators"] == "maglev1,maglev2,maglev3"
    assert _bits(float(ini["design"]["t0"])) == _bits(design.local[0].T0)

    def tsv(name: str) -> np.ndarray:
        with open(tmp_path / name, newline="") as fh:
            return np.array([[float(v) for v in row] for row in csv.reader(fh, delimiter="\t")])

    for c in design.local:
        sec = ini[f"local.{c.name}"]
        assert sec["name"] == c.name and int(sec["order"]) == c.order
        sos = controller_sos(c)
        for key, ref in (("a", c.A), ("b", c.B), ("c", c.C), ("d", c.D), ("sos", sos)):
            np.testing.assert_array_equal(_bits(_ini_matrix(sec, key)), _bits(ref), err_msg=key)
            np.testing.assert_array_equal(_bits(tsv(f"local_{c.name}_{key if key == 'sos' else key.upper()}.tsv")),
                                          _bits(ref), err_msg=key)
        num, den = controller_tf_ascending(c)
        np.testing.assert_array_equal(_bits([float(v) for v in sec["tf_num"].split(",")]), _bits(num))
        np.testing.assert_array_equal(_bits([float(v) for v in sec["tf_den"].split(",")]), _bits(den))
        np.testing.assert_array_equal(_bits(tsv(f"local_{c.name}_tf.tsv")), _bits(np.vstack([num, den])))
    r, k = design.remote, design.kalman
    rem = ini["remote"]
    assert int(rem["n"]) == r.N and rem["delays"] == "1,2,3" and int(rem["integral"]) == 1
    assert int(rem["initial_delay"]) == 2
    np.testing.assert_array_equal(_bits(_ini_matrix(rem, "f")), _bits(r.F))
    np.testing.assert_array_equal(_bits(_ini_matrix(rem, "c")), _bits(k.C))
    np.testing.assert_array_equal(_bits(tsv("remote_F.tsv")), _bits(r.F))
    for d in r.delays:
        sec = ini[f"remote.d{d}"]
        for key, ref in (("a_star", r.A_star[d]), ("b_star", r.B_star[d]), ("l", k.L[d])):
            np.testing.assert_array_equal(_bits(_ini_matrix(sec, key)), _bits(ref), err_msg=f"{key} d={d}")
        np.testing.assert_array_equal(_bits(tsv(f"remote_A_star_d{d}.tsv")), _bits(r.A_star[d]))
        np.testing.assert_array_equal(_bits(tsv(f"remote_B_star_d{d}.tsv")), _bits(r.B_star[d]))
        np.testing.assert_array_equal(_bits(tsv(f"remote_L_d{d}.tsv")), _bits(k.L[d]))


def test_hostile_names_in_the_ini_stay_one_escaped_value(tmp_path):
    from maglevctl.export.render import GateResult, escape_text, render

    d = full_design(False)
    nasty = "x\n[remote]\nf_rows = 99 ; */"
    d = replace(d, plant_name="p\n[design]", local=(replace(d.local[0], name=nasty), *d.local[1:]))
    res = render(d, "labview", "ab" * 32, GateResult(True, None, None, "certified: test"))
    ini = configparser.ConfigParser(interpolation=None)
    ini.read_string(res.files["p_design.ini"].decode("ascii"))
    assert ini["design"]["plant_name"] == escape_text("p\n[design]")
    assert ini["local.x_remote_f_rows_99"]["name"] == escape_text(nasty)
    assert int(ini["remote"]["f_rows"]) == d.remote.F.shape[0]


# --------------------------------------------------------------------------- float safety


def test_float_safety_numbers_match_an_independent_rebuild_from_the_spec():
    """Lifted spectral radii with float32 controllers, rebuilt via the plant spec (not from A0)."""
    from maglevctl.export.render import controller_sos
    from maglevctl.local.closed_loop import spectral_radius
    from maglevctl.certify.float_safety import analyse_float_safety, round_float32
    from maglevctl.lifted.lifting import lift_dual_rate
    from maglevctl.io.specs import load_spec_file
    from maglevctl.local.design import local_only_analysis

    d = full_design(False)
    rep = analyse_float_safety(d.local, {c.name: controller_sos(c) for c in d.local}, d.local_closed_loop, d.remote)
    spec = load_spec_file(PLANTS / "triple_maglev.yaml").spec
    rounded = [replace(c, A=round_float32(c.A), B=round_float32(c.B), C=round_float32(c.C), D=round_float32(c.D))
               for c in d.local]
    loop = local_only_analysis(spec, rounded).loop
    for delay in d.remote.delays:
        A, B = lift_dual_rate(loop.A0, loop.B0, d.remote.N, delay)
        assert rep.lifted_rho_float[delay] == pytest.approx(spectral_radius(A - B @ d.remote.F), rel=1e-9)
        assert rep.lifted_rho_double[delay] == pytest.approx(spectral_radius(d.remote.closed_loop(delay)), rel=1e-12)
    assert rep.stable
    for r in rep.local:
        # float32 has 24 bits; poles of modulus ~0.75 move by a few 1e-8 (measured 1.6e-8 .. 3.5e-8)
        assert 0 < r.ss_pole_shift < 1e-6 and 0 < r.sos_pole_shift < 1e-6


def test_rounding_that_breaks_stability_is_refused(tmp_path):
    """A controller pole at 1 - 1e-9 rounds to exactly 1 in float32: codegen refuses unless --uncertified."""
    from maglevctl.export.render import GateResult, render
    from maglevctl.domain.errors import GateError

    c = local_design().local[0]
    A = np.diag([1 - 1e-9, 0.5, 0.25])
    d = replace(local_design(), local=(replace(c, A=A), *local_design().local[1:]), local_closed_loop=None)
    gate = GateResult(True, None, None, "certified: test")
    with pytest.raises(GateError, match="float32 rounding .* breaks stability: actuator maglev1"):
        render(d, "c", "ab" * 32, gate)
    res = render(d, "c", "ab" * 32, gate, uncertified=True)
    assert "UNCERTIFIED: float32 rounding of the coefficients breaks stability" in \
        res.files["triple_maglev_local.h"].decode()
    report = json.loads(res.files["float_safety.json"])
    assert report["certified"] is False and report["gate"].startswith("UNCERTIFIED: float32 rounding")
    assert report["float_safety"]["stable"] is False
    assert report["float_safety"]["local"][0]["crossed_unit_circle"] is True
