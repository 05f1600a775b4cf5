"""Record, compare and report for the Cortex-M4F replay of the generated controllers.

    python check.py prepare DESIGN.h5 GEN BUILD   record a closed-loop run, write record.h, units.h, units.mk
    python check.py compare DESIGN.h5 GEN BUILD   QEMU's output (BUILD/qemu.out) against Python; exit 1 on mismatch
    python check.py report GEN BUILD              flash, RAM and floating-point operations -> BUILD/resources.md

GEN holds what ``maglevctl codegen --target c`` wrote (headers, float_safety.json).

*The recording.*  One closed-loop run of the design on the nonlinear
platform (``maglevctl.simulate.engine``, seeded sensor noise and i.i.d.
delays from the spec's distribution), long enough to include the load step
and, checked, every delay of the delay set.  The local controllers are fed
the errors e = r - y they saw (rounded to float32, the target's input type);
the remote controller the frozen measurements and the previous period's delay.

*The references.*  The local float controllers are compared with the exact
evaluation of their float32 coefficients: the state-space form with
``maglevctl.domain.controllers.LocalControllerState`` on the rounded matrices,
the second-order sections with ``scipy.signal.sosfilt`` on the rounded rows.
The bound is the one float_safety.json states: ``gain * max |e|`` per
controller and form (worst case over all inputs); a second, tighter check
evaluates the same first-order bound (float_safety.json's depth) along the
recorded sequence instead of for the worst input.  The remote step (double precision on the target too) is
compared with ``maglevctl.domain.controllers.RemoteControllerState``; its
bound is the first-order bound of float_safety.json's depth, evaluated along
the sequence (``maglevctl.certify.float_safety.switched_output_error_bound``).

*The runtime replay.*  The recorded errors scaled and stepped so that the float controllers saturate, with
switch requests (bumpless, to the same controllers), through ``_ss_f_step_sat`` / ``_ss_f_switch``; and a
packet / miss sequence with a loss longer than hold + ramp, short losses and a packet beyond the reference
limit through ``_link_f_update``.  The reference is the same arithmetic in numpy float32 scalars, in the C
code's order (``runtime_references``): the target must agree bit for bit.
"""

from __future__ import annotations

import json
import struct
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

#: Seconds recorded: the spec's load step plus this much after it (several
#: closed-loop time constants of 25-70 ms, and ~75 remote periods).
AFTER_LOAD_S = 1.5

#: Seed of the recorded run (sensor noise and delays).
SEED = 20

FORMS = ("ss_f", "sos_f")


def _fail(message: str) -> None:
    """Bad input (no remote level, a run that falls, a delay never drawn): one line, exit 2."""
    sys.stderr.write(f"Error: {message}\n")
    sys.exit(2)


def _design(path: str):
    from maglevctl.io.design_h5 import read_design

    design = read_design(path)
    if design.remote is None or design.kalman is None:
        _fail(f"{path}: the design has no remote level; run design-remote first")
    return design


def record(design) -> dict[str, np.ndarray]:
    """A closed-loop run: local errors e (float32 values), remote y and d_prev per period."""
    from maglevctl.domain.controllers import most_probable_delay
    from maglevctl.io.specs import spec_of_design
    from maglevctl.simulate.engine import Experiment, run_batch

    spec = spec_of_design(design)
    load = spec.disturbances.load
    t_load = 0.0 if load is None else load.time
    exp = Experiment(spec, design.local, design.remote, design.kalman, duration=t_load + AFTER_LOAD_S,
                     plant_model="nonlinear", noise=True, label="embedded replay")
    res = run_batch(exp, [0], SEED, keep_traces=True)
    if not res.stays_up[0]:
        _fail(f"the recorded closed-loop run falls at t = {res.fall_time[0]:.3f} s; nothing to replay")
    tr = res.traces
    y, r = tr["outputs"][0], tr["references"][0]
    e = (r - y).astype(np.float32).astype(np.float64)
    N = design.remote.N
    delays = tr["delays"][0].astype(int)
    n_periods = exp.n_periods
    d_prev = np.array([most_probable_delay(design.remote)] + list(delays[: n_periods - 1]), dtype=int)
    missing = sorted(set(design.remote.delays) - set(int(d) for d in d_prev))
    if missing:
        _fail(f"the recorded run never has delay(s) {missing}; change SEED")
    return {"e": e, "y": y[::N][:n_periods], "d_prev": d_prev}


#: Runtime replay: T0 steps, the error scale (times the largest recorded |e|) and its window.
RUNTIME_STEPS = 400
RUNTIME_KICK = (60, 160)
#: ... steps with a switch request, and the link sequence's length.
RUNTIME_SWITCHES = (200, 201, 320)
LINK_PERIODS = 80


def runtime_sequences(design, e: np.ndarray) -> dict[str, np.ndarray]:
    """Errors that saturate every amplifier for about 100 T0, switch requests, and a link sequence."""
    from maglevctl.io.specs import spec_of_design

    spec = spec_of_design(design)
    lim = min(a.voltage_limit for a in spec.actuators)
    D = max(abs(float(c.D[0, 0])) for c in design.local)
    n = min(RUNTIME_STEPS, e.shape[0])
    k = np.arange(n)[:, None]
    # a square wave of +-2 limit / |D| flipping every 8 T0: every edge drives v far beyond the limit
    square = np.where((k // 8) % 2 == 0, 1.0, -1.0)
    kick = ((k >= RUNTIME_KICK[0]) & (k < RUNTIME_KICK[1])) * square * (2.0 * lim / max(D, 1e-12))
    e_rt = (e[:n] + kick).astype(np.float32).astype(np.float64)
    switch = np.zeros(n, dtype=np.int64)
    switch[[s for s in RUNTIME_SWITCHES if s < n]] = 1
    K, M = spec.runtime.hold_periods, spec.runtime.ramp_periods
    received = np.ones(LINK_PERIODS, dtype=np.int64)
    received[10:min(LINK_PERIODS, 10 + K + M + 5)] = 0
    received[[p for p in (60, 61, 70) if p < LINK_PERIODS]] = 0
    rng = np.random.default_rng(SEED)
    r = (0.5 * spec.runtime_reference_limit * rng.standard_normal(LINK_PERIODS)).astype(np.float32)
    r[5] = np.float32(3.0 * spec.runtime_reference_limit)  # beyond the limit: clipped
    return {"rt_e": e_rt, "rt_switch": switch, "link_received": received, "link_r": r.astype(np.float64)}


def runtime_references(design, seq: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The float runtime functions of the generated header, in numpy float32 scalars in the C code's order."""
    from maglevctl.domain.controllers import anti_windup_gain, bumpless_gains
    from maglevctl.io.specs import spec_of_design

    f32 = np.float32
    spec = spec_of_design(design)
    rt = spec.runtime
    v_out = np.zeros((seq["rt_e"].shape[0], len(design.local)), dtype=np.float32)
    for a, (c, act) in enumerate(zip(design.local, spec.actuators)):
        n = c.order
        A, B, C = (np.asarray(M, dtype=np.float32) for M in (c.A, c.B[:, 0], c.C[0]))
        D, lim = f32(c.D[0, 0]), f32(act.voltage_limit)
        aw = np.asarray(anti_windup_gain(c) if rt.anti_windup == "observer" else np.zeros(n), dtype=np.float32)
        g_v, g_e = (np.asarray(g, dtype=np.float32) for g in bumpless_gains(c))
        x = [f32(0.0)] * n
        v_prev = f32(0.0)
        for j, (ek, sw) in enumerate(zip(seq["rt_e"][:, a], seq["rt_switch"])):
            ek = f32(ek)
            if sw:
                x = [f32(f32(g_v[i] * v_prev) + f32(g_e[i] * ek)) for i in range(n)]
            v = f32(0.0)
            for i in range(n):
                v = f32(v + f32(C[i] * x[i]))
            v = f32(v + f32(D * ek))
            xn = []
            for i in range(n):
                acc = f32(0.0)
                for m in range(n):
                    acc = f32(acc + f32(A[i, m] * x[m]))
                xn.append(f32(acc + f32(B[i] * ek)))
            vs = -lim if v < -lim else v
            vs = lim if vs > lim else vs
            if vs != v:
                xn = [f32(xn[i] + f32(aw[i] * f32(vs - v))) for i in range(n)]
            x = xn
            v_prev = vs
            v_out[j, a] = vs
    lim_r, ramp = f32(spec.runtime_reference_limit), f32(rt.ramp_periods)
    K, M = rt.hold_periods, rt.ramp_periods
    r = r_hold = r_base = f32(0.0)
    misses = blend = 0
    out_r, out_m = [], []
    for got, packet in zip(seq["link_received"], seq["link_r"]):
        if not got:
            if misses == 0:
                r_hold = r
            misses += 1
            blend = 0
            if misses <= K:
                r = r_hold
            elif misses < K + M:
                r = f32(r_hold * f32(f32(1.0) - f32(f32(misses - K) / ramp)))
            else:
                r = f32(0.0)
        else:
            p = f32(packet)
            r_new = -lim_r if p < -lim_r else p
            r_new = lim_r if r_new > lim_r else r_new
            if misses > 0:
                misses, r_base, blend = 0, r, 1
            if blend:
                w = f32(f32(blend) / ramp)
                r = f32(f32(f32(f32(1.0) - w) * r_base) + f32(w * r_new))
                blend = 0 if blend >= M else blend + 1
            else:
                r = r_new
        out_r.append(r)
        out_m.append(misses)
    return v_out, np.array(out_m), np.array(out_r, dtype=np.float32)


def _c_float(x: float) -> str:
    return float(np.float32(x)).hex() + "f"


def prepare(design_path: str, gen: str, build: str) -> None:
    design = _design(design_path)
    out = Path(build)
    out.mkdir(parents=True, exist_ok=True)
    rec = record(design)
    rec.update(runtime_sequences(design, rec["e"]))
    np.savez(out / "record.npz", **rec)
    e, y, d = rec["e"], rec["y"], rec["d_prev"]
    n_act = e.shape[1]
    rows_e = ",\n".join("    { " + ", ".join(_c_float(v) for v in row) + " }" for row in e)
    rows_y = ",\n".join("    { " + ", ".join(float(v).hex() for v in row) + " }" for row in y)
    (out / "record.h").write_text(
        "/* Recorded closed-loop sequence (check.py prepare): exact hex literals. */\n"
        "#ifndef RECORD_H\n#define RECORD_H\n\n"
        f"#define RECORD_N_FAST {e.shape[0]}\n#define RECORD_N_PERIODS {y.shape[0]}\n"
        f"#define RECORD_N_ACT {n_act}\n#define RECORD_N_Y {y.shape[1]}\n\n"
        f"static const float record_e[RECORD_N_FAST][RECORD_N_ACT] = {{\n{rows_e}\n}};\n\n"
        f"static const double record_y[RECORD_N_PERIODS][RECORD_N_Y] = {{\n{rows_y}\n}};\n\n"
        "static const int record_d_prev[RECORD_N_PERIODS] = { " + ", ".join(str(int(v)) for v in d) + " };\n\n"
        + _runtime_record(rec) + "#endif /* RECORD_H */\n")
    units = [(f"ctl_{form}_{a}", form, a) for a in range(n_act) for form in FORMS]
    decl = "".join(f"void {u}_init(void);\nfloat {u}_step(float e);\n" for u, _, _ in units)
    table = ",\n".join(f'    {{ {u}_init, {u}_step, {a}, "{u}" }}' for u, _, a in units)
    (out / "units.h").write_text(
        "/* The controller units linked into the program (check.py prepare). */\n"
        "#ifndef UNITS_H\n#define UNITS_H\n\n"
        f"#define N_LOCAL_UNITS {len(units)}\n#define REMOTE_N_R {design.remote.F.shape[0]}\n\n"
        f"{decl}void ctl_remote_init(void);\nint ctl_remote_step(const double *y, int d_prev, double *r);\n"
        "void ctl_runtime_init(void);\nfloat ctl_runtime_step(int a, int switch_request, float e);\n"
        "float ctl_runtime_link(int received, float r, int *misses);\n\n"
        "typedef struct { void (*init)(void); float (*step)(float e); int actuator; const char *name; } local_unit_t;\n\n"
        f"static const local_unit_t local_units[N_LOCAL_UNITS] = {{\n{table}\n}};\n\n"
        "#define remote_unit_init ctl_remote_init\n#define remote_unit_step ctl_remote_step\n\n"
        "#endif /* UNITS_H */\n")
    from maglevctl.export.render import sanitize_identifier

    mk = [f"PREFIX := {sanitize_identifier(design.plant_name, fallback='plant')}",
          "LOCAL_UNITS := " + " ".join(f"{u}:{form}:{a}" for u, form, a in units)]
    (out / "units.mk").write_text("\n".join(mk) + "\n")
    print(f"recorded {e.shape[0]} fast steps and {y.shape[0]} remote periods "
          f"(delays {sorted(set(int(v) for v in d))}) into {out / 'record.h'}")


def _runtime_record(rec: dict[str, np.ndarray]) -> str:
    """The runtime replay's sequences as C arrays (exact hex literals)."""
    e, sw = rec["rt_e"], rec["rt_switch"]
    rows = ",\n".join("    { " + ", ".join(_c_float(v) for v in row) + " }" for row in e)
    return (f"#define RECORD_RT_N {e.shape[0]}\n#define RECORD_LINK_N {rec['link_r'].shape[0]}\n\n"
            f"static const float record_rt_e[RECORD_RT_N][RECORD_N_ACT] = {{\n{rows}\n}};\n\n"
            "static const int record_rt_switch[RECORD_RT_N] = { " + ", ".join(str(int(v)) for v in sw) + " };\n\n"
            "static const int record_link_received[RECORD_LINK_N] = { "
            + ", ".join(str(int(v)) for v in rec["link_received"]) + " };\n\n"
            "static const float record_link_r[RECORD_LINK_N] = { "
            + ", ".join(_c_float(v) for v in rec["link_r"]) + " };\n\n")


def parse_runtime(text: str, n_act: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The runtime replay's lines: v per step (steps, n_act) as float32, the link's miss counter and r."""
    v, misses, r = [], [], []
    for line in text.splitlines():
        f = line.split()
        if f and f[0] == "S" and len(f) == 2 + n_act:
            v.append([struct.unpack("<f", struct.pack("<I", int(h, 16)))[0] for h in f[2:]])
        elif f and f[0] == "K" and len(f) == 4:
            misses.append(int(f[2]))
            r.append(struct.unpack("<f", struct.pack("<I", int(f[3], 16)))[0])
    return np.array(v, dtype=np.float32), np.array(misses), np.array(r, dtype=np.float32)


def parse_output(text: str, n_units: int, n_r: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """QEMU's semihosting lines -> local outputs (steps, units), remote status and r (periods, n_r)."""
    local, status, remote = [], [], []
    ended = False
    for line in text.splitlines():
        f = line.split()
        if not f:
            continue
        if f[0] == "L" and len(f) == 2 + n_units:
            local.append([struct.unpack("<f", struct.pack("<I", int(h, 16)))[0] for h in f[2:]])
        elif f[0] == "R" and len(f) == 3 + n_r:
            status.append(int(f[2]))
            remote.append([struct.unpack("<d", struct.pack("<Q", int(h, 16)))[0] for h in f[3:]])
        elif f[0] in ("C", "T", "S", "K"):
            continue  # timing lines (resources.py), the runtime replay (parse_runtime)
        elif f[0] == "END":
            ended = True
        else:
            raise ValueError(f"unexpected output line: {line[:80]!r}")
    if not ended:
        raise ValueError("the program did not finish (no END line)")
    return np.array(local), np.array(status), np.array(remote)


def local_references(design, e: np.ndarray) -> dict[tuple[str, int], np.ndarray]:
    """Exact evaluation of every float controller's rounded coefficients, per (form, actuator)."""
    from scipy.signal import sosfilt

    from maglevctl.certify.float_safety import round_float32
    from maglevctl.export.render import controller_sos
    from maglevctl.domain.controllers import LocalControllerState

    out = {}
    for a, c in enumerate(design.local):
        cf = replace(c, A=round_float32(c.A), B=round_float32(c.B), C=round_float32(c.C), D=round_float32(c.D))
        st = LocalControllerState(cf)
        out[("ss_f", a)] = np.array([st.step(float(v)) for v in e[:, a]])
        s = round_float32(controller_sos(c))
        full = np.column_stack([s[:, :3], np.ones(s.shape[0]), s[:, 3:]])
        out[("sos_f", a)] = sosfilt(full, e[:, a])
    return out


def lti_trajectory_bound(A, B, C, D, A_abs, B_abs, C_abs, D_abs, e: np.ndarray, gamma: float) -> np.ndarray:
    """First-order bound on a step function's output error along the input sequence e, per step.

    ``gamma (sum_{j<k} |C A^(k-1-j)| a_j + b_k)`` with ``a_j = A_abs |x_j| +
    B_abs |e_j|``, ``b_k = C_abs |x_k| + D_abs |e_k|`` on the exact
    trajectory x (see float_safety.lti_output_error_gain for the derivation).
    """
    K, n = len(e), A.shape[0]
    x = np.zeros((K, n))
    for k in range(K - 1):
        x[k + 1] = A @ x[k] + B * e[k]
    a = np.abs(x) @ A_abs.T + np.abs(e)[:, None] * B_abs[None, :]
    bound = np.abs(x) @ C_abs + D_abs * np.abs(e)
    row = np.asarray(C, dtype=float)
    for i in range(K - 1):  # the kernel |C A^i| applied to every earlier step at once
        bound[i + 1:] += a[: K - 1 - i] @ np.abs(row)
        row = row @ A
    return gamma * bound


def remote_reference(design, y: np.ndarray, d_prev: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """RemoteControllerState's r per period, and the first-order bound on a double evaluation's error."""
    from maglevctl.certify.float_safety import remote_step_abs, switched_output_error_bound
    from maglevctl.domain.controllers import RemoteControllerState

    remote, kalman = design.remote, design.kalman
    st = RemoteControllerState(remote, kalman)
    n_psi, n_r, n_s = st.psi_hat.size, st.r_prev.size, st.s.size if remote.integral else 0
    n = n_psi + n_r + n_s
    T_by_d = {}
    for d in remote.delays:  # the controller's own recursion on (Psi_hat, r_prev, s), read off the class
        T = np.zeros((n, n))
        for i in range(n):
            z = np.zeros(n); z[i] = 1.0
            probe = RemoteControllerState(remote, kalman, psi_hat=z[:n_psi].copy(), r_prev=z[n_psi:n_psi + n_r].copy(),
                                          s=z[n_psi + n_r:].copy() if n_s else np.zeros(st.s.size))
            probe.step(np.zeros(y.shape[1]), int(d))
            T[:, i] = np.concatenate([probe.psi_hat, probe.r_prev, probe.s[:n_s]])
        T_by_d[int(d)] = T
    r_out, Ts, deltas = [], [], []
    for yk, d in zip(y, d_prev):
        d = int(d)
        a = remote_step_abs(remote, kalman.L[d], kalman.C, d, st.psi_hat, st.r_prev, st.s, yk)
        deltas.append(gamma * a[:n])
        Ts.append(T_by_d[d])
        r_out.append(st.step(yk, d))
    bound = switched_output_error_bound(Ts, deltas, slice(n_psi, n_psi + n_r))
    return np.array(r_out), bound


def local_maps(c) -> dict[str, tuple]:
    """(A, B, C, D, A_abs, B_abs, C_abs, D_abs) of each float form's step on the float32 coefficients."""
    from maglevctl.certify.float_safety import round_float32, sos_cascade_maps
    from maglevctl.export.render import controller_sos

    A, B, C, D = (round_float32(M) for M in (c.A, c.B[:, 0], c.C[0], c.D[0, 0]))
    D = float(D)
    return {"ss_f": (A, B, C, D, np.abs(A), np.abs(B), np.abs(C), abs(D)),
            "sos_f": sos_cascade_maps(round_float32(controller_sos(c)))}


def compare(design_path: str, gen: str, build: str) -> int:
    from maglevctl.certify.float_safety import ARITHMETIC_SAFETY, U32, gamma

    design = _design(design_path)
    safety = json.loads((Path(gen) / "float_safety.json").read_text())["float_safety"]["arithmetic_error"]
    rec = np.load(Path(build) / "record.npz")
    n_act = len(design.local)
    n_r = design.remote.F.shape[0]
    try:
        local, status, remote = parse_output((Path(build) / "qemu.out").read_text(), n_act * len(FORMS), n_r)
    except ValueError as exc:
        print(f"MISMATCH: {exc}")
        return 1
    failures = []
    if local.shape[0] != rec["e"].shape[0] or remote.shape[0] != rec["y"].shape[0]:
        failures.append(f"output has {local.shape[0]} fast steps and {remote.shape[0]} periods, "
                        f"the recording {rec['e'].shape[0]} and {rec['y'].shape[0]}")
        print("MISMATCH: " + failures[0])
        return 1
    refs = local_references(design, rec["e"])
    col = 0
    for a, c in enumerate(design.local):
        maps = local_maps(c)
        for form in FORMS:
            entry = safety["local"][a][form]
            ea = rec["e"][:, a]
            bound = np.inf if entry["gain"] is None else entry["gain"] * float(np.max(np.abs(ea)))
            along = ARITHMETIC_SAFETY * lti_trajectory_bound(*maps[form], ea, gamma(entry["depth"], U32))
            diff = np.abs(local[:, col] - refs[(form, a)])
            err = float(np.max(diff))
            peak = float(np.max(np.abs(refs[(form, a)])))
            ok = err <= bound and bool(np.all(diff <= along))
            print(f"local {c.name} {form}: max |v_target - v_python| = {err:.3g} V (peak |v| {peak:.3g} V), "
                  f"worst-case bound {bound:.3g} V, largest ratio to the bound along the sequence "
                  f"{float(np.max(diff / along)):.3g}: {'ok' if ok else 'MISMATCH'}")
            if not ok:
                failures.append(f"local {c.name} {form}")
            col += 1
    r_ref, r_bound = remote_reference(design, rec["y"], rec["d_prev"], safety["remote"]["gamma"])
    r_bound = ARITHMETIC_SAFETY * r_bound
    err = np.abs(remote - r_ref)
    ok = bool(np.all(status == 0)) and bool(np.all(err <= r_bound))
    print(f"remote step ({len(r_ref)} periods, delays {sorted(set(int(v) for v in rec['d_prev']))}): "
          f"max |r_target - r_python| = {float(np.max(err)):.3g} V (peak |r| {float(np.max(np.abs(r_ref))):.3g} V), "
          f"largest ratio to the bound {float(np.max(err / r_bound)):.3g}: {'ok' if ok else 'MISMATCH'}")
    if not ok:
        failures.append("remote step")
    v_t, m_t, r_t = parse_runtime((Path(build) / "qemu.out").read_text(), n_act)
    v_p, m_p, r_p = runtime_references(design, {k: rec[k] for k in ("rt_e", "rt_switch", "link_received", "link_r")})
    lims = np.array([a.voltage_limit for a in _spec(design).actuators], dtype=np.float32)
    saturated = int(np.sum(np.abs(v_p) >= lims[None, :]))
    ok = v_t.shape == v_p.shape and np.array_equal(v_t.view(np.uint32), v_p.view(np.uint32))
    print(f"runtime local ({v_p.shape[0]} steps, {saturated} saturated outputs, switch requests at "
          f"{[int(i) for i in np.flatnonzero(rec['rt_switch'])]}): bit for bit with the float32 reference: "
          f"{'ok' if ok else 'MISMATCH'}")
    if not ok:
        failures.append("runtime local")
    ok = m_t.shape == m_p.shape and np.array_equal(m_t, m_p) and np.array_equal(r_t.view(np.uint32), r_p.view(np.uint32))
    print(f"runtime link ({m_p.shape[0]} periods, longest loss {int(m_p.max()) if m_p.size else 0}): bit for bit "
          f"with the float32 reference: {'ok' if ok else 'MISMATCH'}")
    if not ok:
        failures.append("runtime link")
    if failures:
        print("MISMATCH: " + ", ".join(failures))
        return 1
    print("target outputs agree with Python within float_safety.json's bounds")
    return 0


def _spec(design):
    from maglevctl.io.specs import spec_of_design

    return spec_of_design(design)


def main(argv: list[str]) -> int:
    if len(argv) == 4 and argv[0] == "prepare":
        prepare(*argv[1:])
        return 0
    if len(argv) == 4 and argv[0] == "compare":
        return compare(*argv[1:])
    if len(argv) == 3 and argv[0] == "report":
        import resources

        return resources.main(*argv[1:])
    sys.stderr.write(__doc__.split("\n\n")[1] + "\n")
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
