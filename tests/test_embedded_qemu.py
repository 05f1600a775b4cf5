"""The generated controllers built for a Cortex-M4F and run under QEMU against Python.

``make -C examples/embedded qemu`` on the rig's default designs (the session
fixtures of conftest.py, certified here with ``maglevctl verify``): codegen,
a recorded closed-loop run, arm-none-eabi-gcc with -Wdouble-promotion
-Wfloat-conversion, qemu-system-arm (mps2-an386), and the comparison with
Python's references within the bounds float_safety.json states.  Expected
values: ``LocalControllerState`` / ``RemoteControllerState`` and
``scipy.signal.sosfilt`` (check.py), not the C code.  A perturbed coefficient
in a generated header must make the run fail.

Needs Debian's gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm
(.ci/run installs them): skipped without them locally, failed in CI.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "embedded"
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "qemu-system-arm")

#: Relative size of the deliberate coefficient perturbations.  Local: 1e-3 of
#: one float coefficient moves the output by ~1e-3 of its ~5 V peak, well
#: above the worst-case float32 bound (~7e-4 V at max |e| ~ 1.5 V).  Remote:
#: 1e-9 of one entry of F is ~1e6 times the double-precision bound.
LOCAL_PERTURBATION = 1e-3
REMOTE_PERTURBATION = 1e-9

pytestmark = pytest.mark.slow


def _require_tools() -> None:
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if missing:
        message = f"missing {', '.join(missing)} (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)


def _make_qemu(design: Path, build: Path) -> subprocess.CompletedProcess:
    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    return subprocess.run(
        ["make", "-s", "-C", str(EXAMPLE), "qemu", f"DESIGN={design}", f"QEMU_BUILD={build}",
         f"MAGLEVCTL={bin_dir / 'maglevctl'}", f"PYTHON={sys.executable}"],
        capture_output=True, text=True, env=env)


def _certified_copy(design: Path, directory: Path) -> Path:
    """The design and the certificate `maglevctl verify` wrote beside it in the rig's pipeline build
    (codegen re-runs the gate's checks on the copy whatever the certificate says)."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "design.h5"
    shutil.copyfile(design, path)
    shutil.copyfile(design.with_name(f"{design.stem}.certificate.json"), directory / "design.certificate.json")
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """`make qemu` per design, run once on first use: name -> (name, design, build, result)."""
    done: dict[str, tuple] = {}

    def get(name: str, design: Path) -> tuple:
        if name not in done:
            top = tmp_path_factory.mktemp(f"qemu_{name}")
            path = _certified_copy(design, top / "design")
            done[name] = (name, path, top / "build", _make_qemu(path, top / "build"))
        return done[name]

    return get


@pytest.fixture(params=["plain", "integral"])
def run(request, runs):
    """The whole `make qemu` on one of the rig's default designs (without and with remote integral action)."""
    _require_tools()
    fixture = "paper_design" if request.param == "plain" else "paper_design_integral"
    return runs(request.param, request.getfixturevalue(fixture))


@pytest.fixture
def plain_run(runs, paper_design):
    _require_tools()
    return runs("plain", paper_design)


def test_target_matches_python_within_the_stated_bounds(run):
    from maglevctl.io.specs import spec_of_design
    from maglevctl.io.design_h5 import read_design

    _, design_path, build, proc = run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    design = read_design(design_path)
    checks = [line for line in proc.stdout.splitlines() if line.startswith(("local ", "remote step"))]
    assert len(checks) == 2 * len(design.local) + 1 and all(line.endswith(": ok") for line in checks), proc.stdout
    remote = next(line for line in checks if line.startswith("remote step"))
    assert f"delays {sorted(design.remote.delays)}" in remote  # every delay of the set was replayed
    out = (build / "qemu.out").read_text().splitlines()
    assert out[-1] == "END"
    # The recording spans the load step, with at least 100 T0 steps after it.
    spec = spec_of_design(design)
    load_step = round(spec.disturbances.load.time / spec.sampling.T0)
    assert sum(line.startswith("L ") for line in out) > load_step + 100


def test_runtime_paths_agree_bit_for_bit(run):
    """Saturation with anti-windup, switch requests and a link loss through the generated C on the target,
    against the same float32 arithmetic in Python (check.py runtime_references): bit for bit."""
    _, _, build, proc = run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.startswith("runtime ")]
    assert len(lines) == 2 and all(line.endswith(": ok") for line in lines), proc.stdout
    local = next(line for line in lines if line.startswith("runtime local"))
    saturated = int(re.search(r"(\d+) saturated outputs", local).group(1))
    assert saturated > 30, local  # every edge of the error's square wave drives v beyond the limit
    assert "switch requests at [200, 201, 320]" in local
    link = next(line for line in lines if line.startswith("runtime link"))
    assert int(re.search(r"longest loss (\d+)", link).group(1)) > 15  # longer than hold + ramp


def test_float_controllers_never_touch_double_and_nothing_allocates(run):
    """No soft-double or float->double call in the float units; no allocator, no libm in the program."""
    _, _, build, proc = run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    units = sorted(build.glob("ctl_s*_f_*.o"))
    assert len(units) == 6
    for obj in units:
        undefined = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True, text=True,
                                   check=True).stdout
        assert not re.search(r"__aeabi_(d|f2d)|__extendsfdf2", undefined), (obj.name, undefined)
    symbols = subprocess.run(["arm-none-eabi-nm", str(build / "program.elf")], capture_output=True, text=True,
                             check=True).stdout.split()
    for forbidden in ("malloc", "free", "calloc", "realloc", "_sbrk", "_malloc_r", "sqrt", "sqrtf", "printf"):
        assert forbidden not in symbols


def test_resource_report(run):
    _, _, build, proc = run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = (build / "resources.md").read_text()
    for unit in ("ss_f", "sos_f", "remote"):
        assert unit in text
    assert "5 ms" in text and "20 ms" in text


def _perturb(text: str, name: str, scale: float) -> str:
    """Scale the first number of the initializer of ``name`` in a generated header."""
    start = text.index(f" {name} = ")
    match = re.compile(r"-?\d+\.\d+(?:e[-+]?\d+)?f?").search(text, start)
    literal = match.group(0)
    suffix = "f" if literal.endswith("f") else ""
    value = float(literal.rstrip("f"))
    new = (repr(float(np.float32(value * (1 + scale)))) if suffix else repr(value * (1 + scale))) + suffix
    assert float(new.rstrip("f")) != value
    return text[:match.start()] + new + text[match.end():]


@pytest.mark.parametrize("header, name, scale, failing", [
    ("local", "triple_maglev_local_maglev1_ss_f", LOCAL_PERTURBATION, "local maglev1 ss_f"),
    ("local", "triple_maglev_local_maglev2_sos_f", LOCAL_PERTURBATION, "local maglev2 sos_f"),
    ("remote", "triple_maglev_remote_F[TRIPLE_MAGLEV_REMOTE_N_R][TRIPLE_MAGLEV_REMOTE_N_F_COLS]",
     REMOTE_PERTURBATION, "remote step"),
])
def test_a_perturbed_coefficient_fails(plain_run, tmp_path, header, name, scale, failing):
    _, design, build, proc = plain_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    copy = tmp_path / "build"
    shutil.copytree(build, copy)
    path = copy / "generated" / f"triple_maglev_{header}.h"
    path.write_text(_perturb(path.read_text(), name, scale))
    bad = _make_qemu(design, copy)
    assert bad.returncode != 0, bad.stdout
    assert f"MISMATCH: {failing}" in bad.stdout, bad.stdout


def _float32_ss_run(A, B, C, D, e):
    """The template's float state-space step, in numpy float32 scalars in the C code's order."""
    n = A.shape[0]
    A32, B32, C32, D32 = (np.asarray(M, dtype=np.float32) for M in (A, B, C, D))
    x = [np.float32(0.0)] * n
    out = []
    for ek in np.asarray(e, dtype=np.float32):
        v = np.float32(0.0)
        for j in range(n):
            v = np.float32(v + np.float32(C32[j] * x[j]))
        v = np.float32(v + np.float32(D32 * ek))
        xn = []
        for i in range(n):
            acc = np.float32(0.0)
            for j in range(n):
                acc = np.float32(acc + np.float32(A32[i, j] * x[j]))
            xn.append(np.float32(acc + np.float32(B32[i] * ek)))
        x = xn
        out.append(float(v))
    return np.array(out)


def test_worst_case_float32_gain_bounds_a_float32_evaluation():
    """lti_output_error_gain: the series against direct summation, and the bound against float32 runs.

    Expected values: the gain written out term by term (2000 powers of a
    system whose powers decay as 0.6^k, tail < 1e-400), and the error of the
    step evaluated in numpy float32 scalars (the C code's order) against its
    float64 evaluation, over seeded sequences |e| <= 1 including the
    sign pattern that drives the output hardest.
    """
    from maglevctl.certify.float_safety import U32, gamma, lti_output_error_gain

    A = np.array([[0.6, 0.3, -0.2], [-0.1, 0.5, 0.25], [0.05, -0.3, 0.4]])
    A = np.asarray(A.astype(np.float32), dtype=float)
    B = np.array([1.5, -0.7, 0.3], dtype=np.float32).astype(float)
    C = np.array([-2.0, 0.9, 1.1], dtype=np.float32).astype(float)
    D = float(np.float32(-0.8))
    depth = 4
    gain = lti_output_error_gain(A, B, C, D, np.abs(A), np.abs(B), np.abs(C), abs(D), depth, U32)
    X = sum(np.abs(np.linalg.matrix_power(A, i) @ B) for i in range(2000))
    S = sum(np.abs(C @ np.linalg.matrix_power(A, j)) for j in range(2000))
    direct = gamma(depth, U32) * (S @ (np.abs(A) @ X + np.abs(B)) + np.abs(C) @ X + abs(D))
    assert gain == pytest.approx(direct, rel=1e-5)  # the tail bound adds <= SERIES_TAIL relative
    rng = np.random.default_rng(5)
    impulse = np.array([C @ np.linalg.matrix_power(A, k) @ B for k in range(60)])
    worst = -np.sign(impulse[::-1])  # maximises |v| at the last step
    for e in [rng.uniform(-1, 1, 300), np.sign(rng.standard_normal(300)), np.concatenate([worst, worst])]:
        e = np.asarray(e.astype(np.float32), dtype=float)
        exact = np.zeros(len(e)); x = np.zeros(3)
        for k, ek in enumerate(e):
            exact[k] = C @ x + D * ek
            x = A @ x + B * ek
        err = np.max(np.abs(_float32_ss_run(A, B, C, D, e) - exact))
        assert 0 < err <= gain * np.max(np.abs(e))


def test_the_cmake_build_through_the_generated_library(plain_run, tmp_path):
    """`make qemu BUILD_SYSTEM=cmake`: the program compiled and linked by CMake, the controllers taken
    through the generated CMakeLists.txt (add_subdirectory, target triple_maglev), agrees with Python
    as the Makefile build does; expected: the same checks pass and the same program size (the Makefile
    build's own program.elf, measured by arm-none-eabi-size) and resource table come out."""
    if shutil.which("cmake") is None:
        message = "missing cmake (apt-get install cmake)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)
    _, design, build, proc = plain_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    copy = tmp_path / "build"
    shutil.copytree(build, copy)  # keeps codegen's output and check.py's recording; drops the Makefile's build
    for path in [*copy.glob("*.o"), *copy.glob("*.su"), *copy.glob("program.*"), copy / "qemu.out",
                 copy / "resources.md"]:
        path.unlink()
    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    cm = subprocess.run(
        ["make", "-s", "-C", str(EXAMPLE), "qemu", f"DESIGN={design}", f"QEMU_BUILD={copy}", "BUILD_SYSTEM=cmake",
         f"MAGLEVCTL={bin_dir / 'maglevctl'}", f"PYTHON={sys.executable}"], capture_output=True, text=True, env=env)
    assert cm.returncode == 0, cm.stdout + cm.stderr
    assert "add_library(triple_maglev INTERFACE)" in (copy / "generated" / "CMakeLists.txt").read_text()
    assert (copy / "cmake" / "generated").is_dir()  # the generated directory was added as a subdirectory
    checks = [line for line in cm.stdout.splitlines() if line.startswith(("local ", "remote step"))]
    assert checks and all(line.endswith(": ok") for line in checks), cm.stdout

    def size(elf: Path) -> list[str]:
        return subprocess.run(["arm-none-eabi-size", str(elf)], capture_output=True, text=True,
                              check=True).stdout.splitlines()[1].split()[:3]

    assert size(copy / "program.elf") == size(build / "program.elf")
    assert (copy / "resources.md").read_text() == (build / "resources.md").read_text()
