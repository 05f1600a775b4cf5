"""The runtime-safety block of the generated local header, compiled with gcc, against the Python reference.

``_ss_step_sat`` (saturation and anti-windup), ``_ss_switch`` (bumpless switch request) and ``_link_update``
(miss counter, hold, ramp, blend) run on sequences that saturate the amplifiers, request switches and lose
the remote level.  Expected values: :class:`maglevctl.domain.controllers.LocalControllerState` (with
``limit``, ``aw`` and :meth:`switch_to`) and :class:`maglevctl.domain.controllers.SlaveLink`, in double on the
design's numbers, or on their float32-rounded values for the float variants.  The local controllers are
the integral-weight ones (W1 of the paper), the case anti-windup is for.
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

HARNESS = Path(__file__).resolve().parent / "c" / "runtime_harness.c"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]

#: Double variant against the Python reference, normwise: the same sums in possibly another order (BLAS).
DOUBLE_RTOL = 1e-12

#: Float variant against the Python reference run on the float32-rounded coefficients, normwise over a
#: sequence, in units of float32's unit roundoff times the sequence's peak |v|: the loop's own float error
#: bound (tests/test_codegen_c.float_error_bound) is ~1e3 u on these controllers (their near-integrator
#: accumulates the per-step rounding); a saturated step adds none (the clip is exact) as long as both
#: sides saturate together, which the sequences below keep (|v| far from the limit or far beyond it).
FLOAT_ULPS = 4096

N_STEPS = 300


@pytest.fixture(scope="module")
def built(tmp_path_factory, single_spec):
    """Headers of a single-maglev design with integral-weight local controllers, and the compiled harness."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc is required for the codegen C tests")
    from maglevctl.export.render import GateResult, render, write_output_files
    from maglevctl.local.stage import run_design_local
    from maglevctl.io.specs import load_spec_file

    from tests.conftest import PLANTS

    design = run_design_local(load_spec_file(PLANTS / "single_maglev.yaml")).design
    directory = tmp_path_factory.mktemp("runtime_c")
    result = render(design, "c", "ab" * 32, GateResult(True, None, "0" * 64, "certified: test build"))
    write_output_files(directory, result.files)
    p = result.prefix
    exe = directory / "runtime_harness"
    subprocess.run([gcc, *CFLAGS, f"-I{directory}", f"-DHARNESS_PREFIX={p}", f"-DHARNESS_UPREFIX={p.upper()}",
                    f'-DHARNESS_LOCAL_H="{p}_local.h"', str(HARNESS), "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    return design, exe


def _run(exe: Path, mode: str, text: str) -> list[str]:
    return subprocess.run([str(exe), mode], input=text, capture_output=True, text=True, check=True).stdout.splitlines()


def _f32(x):
    return np.asarray(np.asarray(x, dtype=np.float32), dtype=float)


def _errors() -> tuple[np.ndarray, np.ndarray]:
    """Errors [V] that drive v beyond +-10 V for about 100 ticks (the integrator winds), and switch requests."""
    rng = np.random.default_rng(29)
    k = np.arange(N_STEPS)
    e = 0.02 * rng.standard_normal(N_STEPS) + 6.0 * ((k >= 20) & (k < 120)) - 0.05 * (k >= 150)
    switch = np.zeros(N_STEPS, dtype=int)
    switch[[160, 161, 250]] = 1
    return _f32(e), switch


def _reference(ctrl, limit: float, aw: np.ndarray, g: tuple[np.ndarray, np.ndarray], e: np.ndarray, switch: np.ndarray) -> np.ndarray:
    from maglevctl.domain.controllers import LocalControllerState

    st = LocalControllerState(ctrl, limit=limit, aw=aw)
    out, v_prev = [], 0.0
    for ek, sw in zip(e, switch):
        if sw:
            st.switch_to(ctrl, v_prev, float(ek), gains=g)
        v_prev = st.step(float(ek))
        out.append(v_prev)
    return np.array(out)


def test_saturation_anti_windup_and_switch_match_python(built):
    from maglevctl.domain.controllers import anti_windup_gain, bumpless_gains

    design, exe = built
    (ctrl,) = design.local
    limit = 10.0
    aw, g = anti_windup_gain(ctrl), bumpless_gains(ctrl)
    assert np.any(aw != 0), "the integral-weight controller has a slow mode to protect"
    e, switch = _errors()
    text = f"{N_STEPS}\n" + "".join(f"{s} {float(x).hex()}\n" for s, x in zip(switch, e))
    out = np.array([[float.fromhex(v) for v in line.split()] for line in _run(exe, "local", text)])
    ref = _reference(ctrl, limit, aw, g, e, switch)
    wound = _reference(ctrl, limit, np.zeros_like(aw), g, e, np.zeros_like(switch))
    # the sequence saturates: persistently without anti-windup, a few ticks with it (the state then
    # follows the applied output and the unclipped v returns inside the limit)
    assert np.sum(np.abs(wound) >= limit) > 60 and np.sum(np.abs(ref) >= limit) >= 4
    assert np.max(np.abs(out[:, 0] - ref)) <= DOUBLE_RTOL * np.max(np.abs(ref))
    cf = replace(ctrl, A=_f32(ctrl.A), B=_f32(ctrl.B), C=_f32(ctrl.C), D=_f32(ctrl.D))
    ref_f = _reference(cf, float(_f32(limit)), _f32(aw), (_f32(g[0]), _f32(g[1])), e, switch)
    ulp = 2.0 ** -24 * np.max(np.abs(ref_f))
    assert np.max(np.abs(out[:, 1] - ref_f)) <= FLOAT_ULPS * ulp
    # Without the anti-windup term the reference winds up: the same sequence leaves a larger excursion
    # after the saturation ends (the check that the term above did something).
    free = _reference(ctrl, limit, aw, g, e, np.zeros_like(switch))
    after = slice(125, 160)  # past the kick of the error step itself
    assert np.mean(np.abs(wound[after])) > 1.2 * np.mean(np.abs(free[after]))


def test_bumpless_switch_keeps_the_output(built):
    """A switch request keeps v at the switch tick (C x + D e = v_prev), where a zero-state start jumps."""
    from maglevctl.domain.controllers import LocalControllerState, bumpless_gains

    design, _ = built
    (ctrl,) = design.local
    e, _ = _errors()
    st = LocalControllerState(ctrl, limit=10.0)
    vs = [st.step(float(x)) for x in e[:140]]
    zero = LocalControllerState(ctrl, limit=10.0)
    zero_jump = abs(zero.step(float(e[140])) - vs[-1])
    st.switch_to(ctrl, vs[-1], float(e[140]), gains=bumpless_gains(ctrl))
    jump = abs(st.step(float(e[140])) - vs[-1])
    assert jump <= 1e-9 * max(1.0, abs(vs[-1]))
    assert zero_jump > 1e3 * jump  # a zero-state start would have jumped


def test_link_policy_matches_python(built, single_spec):
    from maglevctl.domain.controllers import SlaveLink

    _, exe = built
    rt = single_spec.runtime
    K, M = rt.hold_periods, rt.ramp_periods
    rng = np.random.default_rng(3)
    n = 80
    received = np.ones(n, dtype=int)
    received[10:10 + K + M + 5] = 0  # a loss longer than hold + ramp
    received[50:52] = 0              # a short one, inside the hold
    received[60] = 0
    r = _f32(0.5 + 0.3 * rng.standard_normal(n))
    r[5] = 7.0  # beyond the reference limit: clipped
    text = f"{n}\n" + "".join(f"{a} {float(x).hex()}\n" for a, x in zip(received, r))
    out = [line.split() for line in _run(exe, "link", text)]
    misses = np.array([int(o[0]) for o in out])
    got = np.array([float.fromhex(o[1]) for o in out])
    got_f = np.array([float.fromhex(o[2]) for o in out])
    link = SlaveLink(K, M, single_spec.runtime_reference_limit)
    ref = np.array([link.update(float(x) if a else None) for a, x in zip(received, r)])
    assert np.array_equal(got, ref)  # the same scalar operations in the same order: bit for bit
    assert np.max(np.abs(got_f - ref)) <= 8 * 2.0 ** -24 * np.max(np.abs(ref))
    # Independent checks of the policy itself
    assert got[5] == single_spec.runtime_reference_limit
    assert misses[10 + K + M + 4] == K + M + 5
    held = got[9]
    assert np.all(got[10:10 + K] == held)
    assert np.allclose(got[10 + K:10 + K + M], held * (1 - np.arange(1, M + 1) / M))
    assert np.all(got[10 + K + M:10 + K + M + 5] == 0.0)
    j = 10 + K + M + 5  # reconnection: blended in over M packets, no step
    assert np.allclose(got[j:j + M], (np.arange(1, M + 1) / M) * r[j:j + M])
    assert abs(got[j] - got[j - 1]) <= abs(r[j]) / M + 1e-12


def test_remote_clip_conditioning_and_reinit_match_python(tmp_path):
    """The remote side: _remote_limit (clip, integrator conditioning) and _remote_reinit / _remote_output,
    against RemoteControllerState (r_limit, anti_windup, reinitialise, output) on a synthetic integral design
    with a tight reference clip, so that the clip and the conditioning act."""
    import json

    from maglevctl.domain.controllers import RemoteControllerState, most_probable_delay
    from maglevctl.export.render import GateResult, render, write_output_files

    from tests.test_codegen import full_design

    d = full_design(True)
    spec = json.loads(d.plant_json)
    limit = 0.02
    spec["runtime"] = {**spec.get("runtime", {}), "reference_limit": limit, "anti_windup": "observer"}
    d = replace(d, plant_json=json.dumps(spec))
    result = render(d, "c", "ab" * 32, GateResult(True, None, "0" * 64, "certified: test build"))
    write_output_files(tmp_path, result.files)
    p = result.prefix
    exe = tmp_path / "runtime_harness"
    subprocess.run([shutil.which("gcc"), *CFLAGS, f"-I{tmp_path}", f"-DHARNESS_PREFIX={p}",
                    f"-DHARNESS_UPREFIX={p.upper()}", f'-DHARNESS_LOCAL_H="{p}_local.h"',
                    f'-DHARNESS_REMOTE_H="{p}_remote.h"', str(HARNESS), "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    r, k = d.remote, d.kalman
    rng = np.random.default_rng(11)
    n, n_y, n_r = 120, k.C.shape[0], r.F.shape[0]
    delays = rng.choice(sorted(r.delays), size=n)
    delays[0] = most_probable_delay(r)
    y = 0.3 * np.sin(np.arange(n) / 7.0)[:, None] + 0.01 * rng.standard_normal((n, n_y))
    ops = np.zeros(n, dtype=int)
    ops[[40, 90]] = 1  # reconnections
    ra = 0.5 * limit * rng.standard_normal((n, n_r))
    text = f"{n}\n" + "".join(f"{o} {dd} " + " ".join(float(v).hex() for v in np.concatenate([yk, ak])) + "\n"
                              for o, dd, yk, ak in zip(ops, delays, y, ra))
    lines = [line.split() for line in _run(exe, "remote", text)]
    assert all(int(s[0]) == 0 for s in lines)
    out = np.array([[float.fromhex(v) for v in s[1:]] for s in lines])
    st = RemoteControllerState(r, k, r_limit=limit, anti_windup=True)
    ref = []
    for o, dd, yk, ak in zip(ops, delays, y, ra):
        if o:
            st.reinitialise(yk, ak, int(dd))
            ref.append(st.output(yk))
        else:
            ref.append(st.step(yk, int(dd)))
    ref = np.array(ref)
    assert np.sum(np.abs(ref) >= limit) > 50  # the clip acts (and with it the conditioning)
    assert np.max(np.abs(out - ref)) <= DOUBLE_RTOL * np.max(np.abs(ref))
    # without the conditioning the integrator winds: a different (larger) s
    wound = RemoteControllerState(r, k, r_limit=limit, anti_windup=False)
    for o, dd, yk, ak in zip(ops, delays, y, ra):
        if o:
            wound.reinitialise(yk, ak, int(dd))
            wound.output(yk)
        else:
            wound.step(yk, int(dd))
    assert np.linalg.norm(wound.s) > np.linalg.norm(st.s)
