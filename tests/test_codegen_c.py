"""The generated C headers, compiled with gcc and run against the Python reference.

One module-scoped fixture renders the headers and compiles ``tests/c/harness.c``
with ``-std=c99 -Wall -Wextra -Werror -pedantic`` for each test design (rig
without and with remote integral action, and a design with hostile names);
the harness prints every table and every output as C99 hex floats, so the
comparison is exact where it should be.

Expected values: the reference step functions in
``maglevctl.domain.controllers`` (state space, remote observer) and
``scipy.signal.sosfilt`` (second-order sections), run on the numbers of the
design (double) or on their float32-rounded values (float).
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from tests.test_codegen import full_design

HARNESS = Path(__file__).resolve().parent / "c" / "harness.c"
EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "embedded"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]

#: Double variants against the Python reference, normwise over each output
#: sequence: max |c - py| <= DOUBLE_RTOL * max |py|.  C and numpy evaluate the
#: same sums, possibly in a different order (BLAS), which costs a few ulp per
#: step; the loops are stable, so the difference stays ~1e-15.
DOUBLE_RTOL = 1e-12

#: Float variants: the derived first-order bound on float32 arithmetic error
#: (see :func:`float_error_bound`) is multiplied by this, for the neglected
#: second-order terms (the bound is evaluated on the exact trajectory, not the
#: computed one, whose difference is itself O(u)).
FLOAT_BOUND_SAFETY = 2.0

#: Unit roundoff of float32.
U32 = 2.0 ** -24

N_STEPS = 400
HOSTILE_PLANT = 'evil */ #define double int\n"plant??/'
HOSTILE_ACTUATORS = ("int", "1st */ x", "maglev 1\n#error boom")


def _gcc() -> str:
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc is required for the codegen C tests")
    return gcc


@dataclass
class Built:
    design: object
    result: object
    exe: Path
    directory: Path

    def run(self, mode: str, stdin: str = "") -> list[str]:
        out = subprocess.run([str(self.exe), mode], input=stdin, capture_output=True, text=True, check=True)
        return out.stdout.splitlines()


def _build(design, directory: Path) -> Built:
    from maglevctl.export.render import GateResult, render, write_output_files

    gate = GateResult(True, None, "0" * 64, "certified: test build")
    result = render(design, "c", "ab" * 32, gate)
    write_output_files(directory, result.files)
    p = result.prefix
    cmd = [_gcc(), *CFLAGS, f"-I{directory}", f"-DHARNESS_PREFIX={p}", f"-DHARNESS_UPREFIX={p.upper()}",
           f'-DHARNESS_LOCAL_H="{p}_local.h"']
    if design.remote is not None:
        cmd.append(f'-DHARNESS_REMOTE_H="{p}_remote.h"')
    exe = directory / "harness"
    subprocess.run([*cmd, str(HARNESS), "-o", str(exe)], check=True, capture_output=True, text=True)
    return Built(design, result, exe, directory)


@pytest.fixture(scope="module")
def builds(tmp_path_factory) -> dict[str, Built]:
    plain = full_design(False)
    hostile = replace(full_design(True), plant_name=HOSTILE_PLANT,
                      local=tuple(replace(c, name=n) for c, n in zip(full_design(True).local, HOSTILE_ACTUATORS)))
    return {
        "plain": _build(plain, tmp_path_factory.mktemp("plain")),
        "integral": _build(full_design(True), tmp_path_factory.mktemp("integral")),
        # two integrators on orthonormal combinations of the three gaps (s = s - C_int y)
        "integral_combined": _build(full_design(True, c_int=tuple(map(tuple, np.linalg.qr(np.array([[1.0, 1.0, 1.0], [1.0, -1.0, 0.5]]).T)[0].T))),
                                    tmp_path_factory.mktemp("integral_combined")),
        "hostile": _build(hostile, tmp_path_factory.mktemp("hostile")),
    }


def _dump(built: Built) -> dict[str, dict[int, dict[int, float]]]:
    table: dict[str, dict[int, dict[int, float]]] = {}
    for line in built.run("dump"):
        name, a, i, value = line.split()
        v = float(int(value)) if name in ("order", "sections", "N", "integral", "initial_delay", "delays") \
            else float.fromhex(value)
        table.setdefault(name, {}).setdefault(int(a), {})[int(i)] = v
    return table


def _bits(x) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64)).view(np.uint64)


def _as_array(entries: dict[int, float], n: int) -> np.ndarray:
    return np.array([entries[i] for i in range(n)])


@pytest.mark.parametrize("which", ["plain", "integral", "hostile"])
def test_every_number_reads_back_bit_for_bit(builds, which):
    """The compiler's parse of every literal equals the design's double (or its float32 rounding)."""
    from maglevctl.export.render import controller_sos
    from maglevctl.certify.float_safety import round_float32

    b = builds[which]
    t = _dump(b)
    mo = int(max(1, max(c.order for c in b.design.local)))
    ms = max(controller_sos(c).shape[0] for c in b.design.local)
    for a, c in enumerate(b.design.local):
        n = c.order
        A = np.zeros((mo, mo)); A[:n, :n] = c.A
        B = np.zeros(mo); B[:n] = c.B[:, 0]
        C = np.zeros(mo); C[:n] = c.C[0]
        sos = np.zeros((ms, 5)); s = controller_sos(c); sos[: s.shape[0]] = s
        assert t["order"][a][0] == n and t["sections"][a][0] == s.shape[0]
        for key, ref in (("A", A), ("B", B), ("C", C), ("D", c.D[0]), ("sos", sos)):
            ref = np.asarray(ref).reshape(-1)
            np.testing.assert_array_equal(_bits(_as_array(t[key][a], ref.size)), _bits(ref), err_msg=key)
            np.testing.assert_array_equal(_bits(_as_array(t[key + "_f"][a], ref.size)), _bits(round_float32(ref)),
                                          err_msg=key + "_f")
    assert _bits(t["T0"][0][0]) == _bits(b.design.local[0].T0)
    r, k = b.design.remote, b.design.kalman
    for i, d in enumerate(sorted(r.delays)):
        assert t["delays"][i][0] == d
        for key, ref in (("A_star", r.A_star[d]), ("B_star", r.B_star[d]), ("L", k.L[d])):
            np.testing.assert_array_equal(_bits(_as_array(t[key][i], ref.size)), _bits(ref.reshape(-1)), err_msg=key)
    np.testing.assert_array_equal(_bits(_as_array(t["F"][0], r.F.size)), _bits(r.F.reshape(-1)))
    np.testing.assert_array_equal(_bits(_as_array(t["Cy"][0], k.C.size)), _bits(k.C.reshape(-1)))
    assert t["N"][0][0] == r.N and t["integral"][0][0] == int(r.integral)
    for key, ref in (("rT0", r.T0), ("rT", r.T), ("theta", r.theta)):
        assert _bits(t[key][0][0]) == _bits(ref), key


def _errors(n_act: int) -> np.ndarray:
    """A reference-error sequence [V]: a step, a ramp and seeded noise, float32-representable."""
    rng = np.random.default_rng(20240517)
    k = np.arange(N_STEPS)[:, None]
    e = 0.05 * (k >= 10) - 1e-4 * np.maximum(k - 200, 0) + 0.01 * rng.standard_normal((N_STEPS, n_act))
    return np.asarray(e.astype(np.float32), dtype=float)


def _linearise(step, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, C) of a linear one-step map ``step(state, u) -> (state+, out)``, by unit vectors."""
    A = np.zeros((n, n)); C = np.zeros(n)
    for i in range(n):
        unit = np.zeros(n); unit[i] = 1.0
        A[:, i], C[i] = step(unit, 0.0)
    return A, C


def float_error_bound(A: np.ndarray, C: np.ndarray, a_state: np.ndarray, a_out: np.ndarray, depth: int) -> np.ndarray:
    """First-order bound on the output error of a float32 evaluation, per step.

    Derivation: evaluating an expression of sums and products of depth m in
    floating point gives ``|fl - exact| <= gamma_m * |expression|_abs`` with
    ``gamma_m = m u / (1 - m u)`` and ``|.|_abs`` the same expression on
    absolute values (Higham, Accuracy and Stability, 3.1).  Per step the state
    update is thus perturbed by ``delta_j <= gamma_m a_state[j]`` and the output
    by ``eta_k <= gamma_m a_out[k]``; the state error propagates through the
    (same, stable) linear recursion, so
    ``|v_float,k - v_k| <= gamma_m (sum_{j<k} |C A^(k-1-j)| a_state[j] + a_out[k])``.
    """
    gamma = depth * U32 / (1 - depth * U32)
    K = a_out.size
    powers = np.zeros((K, A.shape[0]))
    row = C.copy()
    for i in range(K):
        powers[i] = np.abs(row)
        row = row @ A
    bound = np.array(a_out, dtype=float)
    for k in range(1, K):
        bound[k] += sum(powers[k - 1 - j] @ a_state[j] for j in range(k))
    return gamma * bound


def _ss_reference(c, e: np.ndarray):
    """Outputs, and the absolute-value expressions of the float bound, of the state-space step."""
    from maglevctl.domain.controllers import LocalControllerState

    st = LocalControllerState(c)
    v, a_state, a_out = [], [], []
    for ek in e:
        x = st.x.copy()
        a_state.append(np.abs(c.A) @ np.abs(x) + np.abs(c.B[:, 0]) * abs(ek))
        a_out.append(float(np.abs(c.C[0]) @ np.abs(x) + abs(c.D[0, 0]) * abs(ek)))
        v.append(st.step(float(ek)))
    return np.array(v), np.array(a_state), np.array(a_out)


def _sos_reference(sos: np.ndarray, e: np.ndarray):
    """Outputs (scipy.signal.sosfilt), and the float-bound abs-expressions, of the DF2T cascade."""
    from scipy.signal import sosfilt

    full = np.column_stack([sos[:, :3], np.ones(sos.shape[0]), sos[:, 3:]])
    v = sosfilt(full, e)
    n = 2 * sos.shape[0]
    w = np.zeros(n); wa = np.zeros(n)
    a_state, a_out = [], []

    def step(state, u, absolute=False):
        f = np.abs if absolute else (lambda z: z)
        nxt = np.zeros(n)
        for s, (b0, b1, b2, a1, a2) in enumerate(sos):
            b0, b1, b2, a1, a2 = (f(q) for q in (b0, b1, b2, a1, a2))
            y = b0 * u + state[2 * s]
            nxt[2 * s] = b1 * u + (a1 if absolute else -a1) * y + state[2 * s + 1]
            nxt[2 * s + 1] = b2 * u + (a2 if absolute else -a2) * y
            u = y
        return nxt, u

    for ek in e:
        nxt_a, out_a = step(np.abs(w), abs(ek), absolute=True)
        a_state.append(nxt_a); a_out.append(out_a)
        w, _ = step(w, float(ek))
    A, C = _linearise(step, n)
    return v, np.array(a_state), np.array(a_out), A, C


def _rel(c: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(c - ref)) / np.max(np.abs(ref)))


@pytest.mark.parametrize("which", ["plain", "hostile"])
def test_local_step_functions_match_python(builds, which):
    from maglevctl.export.render import controller_sos
    from maglevctl.certify.float_safety import round_float32

    b = builds[which]
    n_act = len(b.design.local)
    e = _errors(n_act)
    text = f"{N_STEPS}\n" + "".join(" ".join(float(x).hex() for x in row) + "\n" for row in e)
    out = np.array([[float.fromhex(v) for v in line.split()] for line in b.run("local", text)])
    assert out.shape == (N_STEPS, 4 * n_act)
    for a, c in enumerate(b.design.local):
        ss, sos, ss_f, sos_f = (out[:, 4 * a + j] for j in range(4))
        v, _, _ = _ss_reference(c, e[:, a])
        assert _rel(ss, v) <= DOUBLE_RTOL
        s = controller_sos(c)
        vs, *_ = _sos_reference(s, e[:, a])
        assert _rel(sos, vs) <= DOUBLE_RTOL
        cf = replace(c, A=round_float32(c.A), B=round_float32(c.B), C=round_float32(c.C), D=round_float32(c.D))
        vf, a_state, a_out = _ss_reference(cf, e[:, a])
        bound = float_error_bound(cf.A, cf.C[0], a_state, a_out, depth=c.order + 1)
        assert np.all(np.abs(ss_f - vf) <= FLOAT_BOUND_SAFETY * bound)
        vsf, a_state, a_out, Aw, Cw = _sos_reference(round_float32(s), e[:, a])
        bound = float_error_bound(Aw, Cw, a_state, a_out, depth=2 * s.shape[0] + 3)
        assert np.all(np.abs(sos_f - vsf) <= FLOAT_BOUND_SAFETY * bound)
        # The float variant is also close to the double design (coefficient + arithmetic rounding).
        assert _rel(ss_f, v) < 1e-4


@pytest.mark.parametrize("which", ["plain", "integral", "integral_combined", "hostile"])
def test_remote_step_function_matches_python(builds, which):
    """Measurement and delay sequences through the C observer and RemoteControllerState."""
    from maglevctl.domain.controllers import RemoteControllerState, most_probable_delay

    b = builds[which]
    r, k = b.design.remote, b.design.kalman
    rng = np.random.default_rng(7)
    n_y = k.C.shape[0]
    delays = rng.choice(sorted(r.delays), size=N_STEPS, p=np.array(r.probabilities) / sum(r.probabilities))
    delays[0] = most_probable_delay(r)
    delays[57] = 99  # not in the delay set: the C step refuses and leaves its state alone
    y = 0.02 * np.sin(np.arange(N_STEPS) / 9.0)[:, None] + 0.005 * rng.standard_normal((N_STEPS, n_y))
    text = f"{N_STEPS}\n" + "".join(f"{d} " + " ".join(float(v).hex() for v in row) + "\n" for d, row in zip(delays, y))
    lines = [line.split() for line in b.run("remote", text)]
    status = np.array([int(s[0]) for s in lines])
    out = np.array([[float.fromhex(v) for v in s[1:]] for s in lines])
    assert status[57] == -1 and np.all(np.delete(status, 57) == 0)
    st = RemoteControllerState(r, k)
    ref = np.array([st.step(yk, int(d)) for d, yk in zip(np.delete(delays, 57), np.delete(y, 57, axis=0))])
    assert _rel(np.delete(out, 57, axis=0), ref) <= DOUBLE_RTOL


def test_hostile_names_cannot_change_the_code(builds):
    """Compiled cleanly above; here: names only as sanitised identifiers or escaped text."""
    b = builds["hostile"]
    assert b.result.prefix == "evil_define_double_i"  # cut to MAX_ID_LENGTH = 20
    assert b.result.actuator_ids == ["kw_int", "n1st_x", "maglev_1_error_boom"]
    headers = {name: data.decode("ascii") for name, data in b.result.files.items() if name.endswith(".h")}
    assert len(headers) == 2
    for text in headers.values():
        assert "#define double" not in text and "#error" not in text and "??/" not in text
        assert text.count("/*") == text.count("*/")
        assert all(line.startswith(("#", " ", "/", "}", "{", "static", "typedef")) or not line
                   for line in text.splitlines())


def test_example_program_builds_and_runs(builds, tmp_path):
    """examples/embedded/main.c against the generated rig headers, with the example's own flags."""
    b = builds["plain"]
    assert b.result.prefix == "triple_maglev"
    exe = tmp_path / "example"
    subprocess.run([_gcc(), *CFLAGS, f"-I{b.directory}", str(EXAMPLE / "main.c"), "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    assert "remote period" in out


# --------------------------------------------------------------------------- the generated CMakeLists.txt
# codegen --target c writes CMakeLists.txt beside the headers.  The host example
# (examples/embedded/main.c) is configured and built with cmake and gcc through it
# (add_subdirectory, target_link_libraries), and its output is compared with the same
# program compiled by the plain command line of examples/embedded/Makefile
# (cc -std=c99 ... -Igenerated main.c): the expected output is that independent build's.
# The QEMU build through it: tests/test_embedded_qemu.py::test_the_cmake_build_through_the_generated_library.

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "embedded"


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} is required (apt-get install {name})")
    return path


@pytest.fixture(scope="module")
def generated(builds) -> Path:
    """The plain rig design's generated directory (headers, CMakeLists.txt) of the builds fixture."""
    return builds["plain"].directory


def test_cmakelists_is_generated_and_marked(generated):
    from maglevctl.io.output import CODE, artefact_kind

    text = (generated / "CMakeLists.txt").read_text()
    assert artefact_kind(generated / "CMakeLists.txt") == CODE  # the output policy may replace it
    assert "add_library(triple_maglev INTERFACE)" in text and "c_std_99" in text
    assert "CMakeLists.txt" in (generated / "float_safety.json").read_text()


def test_host_build_through_the_generated_library(generated, tmp_path):
    cmake, cc = _tool("cmake"), _tool("gcc")
    build = tmp_path / "build"
    subprocess.run([cmake, "-S", str(EXAMPLE), "-B", str(build), f"-DMAGLEVCTL_GENERATED={generated}",
                    f"-DCMAKE_C_COMPILER={cc}"], check=True, capture_output=True, text=True)
    made = subprocess.run([cmake, "--build", str(build), "--verbose"], capture_output=True, text=True)
    assert made.returncode == 0, made.stdout + made.stderr
    assert f"-I{generated}" in made.stdout or f"-isystem {generated}" in made.stdout  # the target's include path
    assert "-std=c99" in made.stdout  # C99, no GNU extensions
    via_cmake = subprocess.run([str(build / "maglev_example")], capture_output=True, text=True, check=True).stdout
    plain = tmp_path / "plain"
    subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", f"-I{generated}",
                    str(EXAMPLE / "main.c"), "-o", str(plain)], check=True, capture_output=True, text=True)
    expected = subprocess.run([str(plain)], capture_output=True, text=True, check=True).stdout
    assert via_cmake == expected and "remote period 4" in expected


# --------------------------------------------------------------------------- the CMSIS-DSP target
# codegen --target cmsis writes <prefix>_cmsis.h: each local controller as coefficients for
# arm_biquad_cascade_df2T_f32.  Checked against CMSIS-DSP's own implementation of that
# function (the cmsisdsp package's compiled CMSIS-DSP sources, independent of our templates):
# the coefficients parsed from the header drive cmsisdsp's filter, whose output must equal
# scipy.signal.sosfilt on the design's float32-rounded sections (scipy's signs) within the
# float32 bound float_safety.json states for that form, and follow the design's own
# state-space step (double) closely.  The same numbers with a1, a2 not negated must not.


def _cmsis_files(design):
    from maglevctl.export.render import GateResult, render

    gate = GateResult(True, None, "0" * 64, "certified: test build")
    return render(design, "cmsis", "ab" * 32, gate)


def _cmsis_coefficients(header: str, prefix: str, ident: str) -> np.ndarray:
    import re

    body = re.search(rf"{prefix}_cmsis_{ident}_coeffs\[[^\]]*\] = \{{(.*?)\}};", header, re.S).group(1)
    return np.array([float(x.strip().rstrip("f")) for x in body.split(",")], dtype=np.float32)


def _cmsis_filter(coeffs: np.ndarray, e: np.ndarray) -> np.ndarray:
    import cmsisdsp as dsp  # test extra (pyproject)

    stages = coeffs.size // 5
    inst = dsp.arm_biquad_cascade_df2T_instance_f32()
    state = np.zeros(2 * stages, dtype=np.float32)
    dsp.arm_biquad_cascade_df2T_init_f32(inst, stages, coeffs, state)
    # one sample per call, as the generated step function calls it (the state carries over)
    return np.array([dsp.arm_biquad_cascade_df2T_f32(inst, np.array([x], dtype=np.float32))[0] for x in e],
                    dtype=float)


@pytest.mark.parametrize("which", ["plain", "hostile"])
def test_cmsis_coefficients_agree_with_cmsis_dsp(builds, which):
    import json

    from scipy.signal import sosfilt

    from maglevctl.certify.float_safety import round_float32
    from maglevctl.domain.controllers import LocalControllerState
    from maglevctl.export.render import controller_sos

    design = builds[which].design
    res = _cmsis_files(design)
    header = res.files[f"{res.prefix}_cmsis.h"].decode()
    safety = json.loads(res.files["float_safety.json"])["float_safety"]["arithmetic_error"]["local"]
    e = np.random.default_rng(31).uniform(-1.5, 1.5, 400).astype(np.float32)
    for a, (ident, c) in enumerate(zip(res.actuator_ids, design.local)):
        coeffs = _cmsis_coefficients(header, res.prefix, ident)
        sos = round_float32(controller_sos(c))
        assert coeffs.size == 5 * sos.shape[0]
        got = _cmsis_filter(coeffs, e)
        ref = sosfilt(np.column_stack([sos[:, :3], np.ones(len(sos)), sos[:, 3:]]), e.astype(float))
        bound = safety[a]["sos_f"]["gain"] * float(np.max(np.abs(e)))
        assert np.max(np.abs(got - ref)) <= bound, (ident, np.max(np.abs(got - ref)), bound)
        st = LocalControllerState(c)  # the design's controller in double
        exact = np.array([st.step(float(x)) for x in e])
        assert np.max(np.abs(got - exact)) <= 1e-3 * np.max(np.abs(exact))
        flipped = coeffs.reshape(-1, 5).copy()
        flipped[:, 3:] *= -1  # scipy's signs handed to CMSIS: the layout mistake this target must not make
        if np.any(flipped[:, 3:] != 0):
            with np.errstate(all="ignore"):
                wrong = _cmsis_filter(flipped.reshape(-1), e)  # may well diverge (nan): that is a disagreement too
                diff = np.nan_to_num(np.abs(wrong - ref), nan=np.inf)
            assert np.max(diff) > 100 * bound


def test_cmsis_target_files(builds):
    """The CMSIS header and the remote header (the C target's, byte for byte) beside it."""
    design = builds["plain"].design
    res = _cmsis_files(design)
    p = res.prefix
    assert sorted(res.files) == ["float_safety.json", f"{p}_cmsis.h", f"{p}_remote.h"]
    assert res.files[f"{p}_remote.h"] == (builds["plain"].directory / f"{p}_remote.h").read_bytes()
    header = res.files[f"{p}_cmsis.h"].decode()
    assert '#include "arm_math.h"' in header and "arm_biquad_cascade_df2T_f32(" in header
    assert "Generated by maglevctl" in "\n".join(header.splitlines()[:8])
