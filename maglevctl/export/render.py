"""Code generation: C headers and LabVIEW-ready coefficient files from a design.

Everything is rendered in memory from the Jinja2 templates shipped in
``maglevctl/templates`` (StrictUndefined, no autoescape), then written file by
file atomically; on an error nothing of this run is left in the output
directory.  The output is byte-for-byte reproducible: no timestamps, no
paths, fixed order.

Numbers
-------
Every double is written as Python's ``repr`` of it: the shortest decimal
string (at most 17 significant digits) that parses back to the same bits
under correct rounding (C99 compilers, ``strtod``, ``float()``), with a
``.0`` appended when it would otherwise read as a C integer.  Float
coefficients are the float32-nearest values of the doubles, written as the
shortest decimal that parses back to the same float32 bits, with an ``f``
suffix.  NaN and infinity are refused.

Names
-----
C identifiers come from the plant and actuator names through
:func:`sanitize_identifier` (ASCII letters, digits, ``_``; lower case; no
leading digit; no C keyword; at most :data:`MAX_ID_LENGTH` characters), and
actuators that sanitise alike are numbered ``_2``, ``_3`` in actuator order
(:func:`unique_identifiers`).  The original names appear only in comments and
strings, escaped by :func:`escape_text` to printable ASCII without ``*/``,
``?``, quotes or backslash sequences that could end a comment or a string.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import jinja2
from scipy.signal import ss2tf, ss2zpk, zpk2sos

from maglevctl._version import __version__
from maglevctl.domain.design import Array, Design, LocalController
from maglevctl.certify.float_safety import FloatSafetyReport, analyse_float_safety
from maglevctl.domain.errors import DesignError, GateError, InputFileError
# The gate is its own module, shared by the CLI and the API; its names stay importable from here.
from maglevctl.export.gate import CERTIFICATE_NAMES, GateResult, check_gate, find_certificate, gate_result  # noqa: F401
from maglevctl.domain.controllers import (
    anti_windup_gain,
    bumpless_gains,
    integrator_conditioning_gain,
    most_probable_delay,
    reinitialisation_gain,
)
from maglevctl.io.specs import validate_spec
from maglevctl.io import atomic
from maglevctl.io.design_h5 import design_array_digests, read_design
from maglevctl.io.output import guard_directory, guard_outputs

__all__ = [
    "MAX_ID_LENGTH",
    "TARGETS",
    "C_KEYWORDS",
    "format_double",
    "format_float32",
    "sanitize_identifier",
    "unique_identifiers",
    "escape_text",
    "controller_sos",
    "controller_tf_ascending",
    "GateResult",
    "find_certificate",
    "check_gate",
    "CodegenResult",
    "render",
    "write_output_files",
    "generate",
]

#: Longest sanitised plant or actuator identifier.  C99 guarantees 63
#: significant characters in internal identifiers and macro names; the longest
#: composed symbol is prefix + ``_local_`` + actuator + a 14-character member.
MAX_ID_LENGTH = 20

#: Code generation targets.
TARGETS: tuple[str, ...] = ("c", "cmsis", "labview")

#: C99 keywords (ISO/IEC 9899:1999 6.4.1) and C11 additions that must never be
#: an identifier, plus names of common macros that would be expanded.
C_KEYWORDS = frozenset("""
auto break case char const continue default do double else enum extern float for goto if inline int long
register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while
_Bool _Complex _Imaginary _Alignas _Alignof _Atomic _Generic _Noreturn _Static_assert _Thread_local
bool complex imaginary true false NULL EOF assert errno
""".split())


def template_dir() -> Path:
    """The Jinja2 templates: the repository's top-level ``templates/`` (the only copy).

    A wheel ships that folder as ``maglevctl/templates`` (pyproject's
    package-dir mapping); a source checkout or an editable install reads it
    where it lives, beside the package.
    """
    package = Path(__file__).resolve().parent.parent
    for candidate in (package / "templates", package.parent / "templates"):
        if (candidate / "c_local.h.j2").is_file():
            return candidate
    raise DesignError(f"code templates not found beside {package} (broken installation)")



# --------------------------------------------------------------------------- numbers


def format_double(x: float) -> str:
    """Shortest decimal text of a double that parses back to the same bits (C and Python).

    Raises
    ------
    DesignError
        For NaN or infinity (no portable literal; never a valid coefficient).
    """
    x = float(x)
    if not np.isfinite(x):
        raise DesignError(f"cannot write the non-finite coefficient {x!r}")
    text = repr(x)
    if "." not in text and "e" not in text:
        text += ".0"  # "3" would be a C int literal; "-0" would lose the sign of zero
    return text


def format_float32(x: float) -> str:
    """Float32-nearest value of ``x`` as a C float literal (``f`` suffix) that parses back to the same bits.

    Raises
    ------
    DesignError
        If ``x`` is non-finite or overflows float32.
    """
    with np.errstate(over="ignore"):
        f = np.float32(x)
    if not np.isfinite(f):
        raise DesignError(f"coefficient {float(x)!r} does not fit in float32")
    text = np.format_float_positional(f, unique=True, trim="0") if 1e-4 <= abs(f) < 1e16 or f == 0 else \
        np.format_float_scientific(f, unique=True, trim="0")
    if "." not in text and "e" not in text:
        text += ".0"
    return text + "f"


# --------------------------------------------------------------------------- names


def sanitize_identifier(name: str, fallback: str = "unnamed") -> str:
    """A C identifier fragment from an arbitrary name.

    Runs of characters other than ASCII letters and digits become one ``_``;
    leading and trailing ``_`` are dropped (a leading ``_`` + capital is
    reserved in C); the result is lower case, prefixed with ``n`` if it starts
    with a digit and with ``kw_`` if it is a C keyword, and cut to
    :data:`MAX_ID_LENGTH` characters.  An empty result becomes ``fallback``.
    """
    s = re.sub(r"[^A-Za-z0-9]+", "_", str(name)).strip("_").lower()
    if not s:
        s = fallback
    if s[0].isdigit():
        s = "n" + s
    if s in {k.lower() for k in C_KEYWORDS}:
        s = "kw_" + s
    return s[:MAX_ID_LENGTH].rstrip("_")


def unique_identifiers(names: Sequence[str]) -> list[str]:
    """Sanitised identifiers for ``names``, made distinct deterministically.

    The first name to claim an identifier keeps it; later ones get ``_2``,
    ``_3``, ... (the base shortened to stay within :data:`MAX_ID_LENGTH`), in
    the order given.
    """
    used: set[str] = set()
    out = []
    for name in names:
        base = sanitize_identifier(name)
        candidate, k = base, 2
        while candidate in used:
            suffix = f"_{k}"
            candidate = base[: MAX_ID_LENGTH - len(suffix)].rstrip("_") + suffix
            k += 1
        used.add(candidate)
        out.append(candidate)
    return out


def escape_text(text: str) -> str:
    """Printable-ASCII form of a name for comments and ini strings.

    Letters, digits, space and ``_ . - + : , ( ) [ ]`` pass through; every
    other character (including ``*``, ``/``, ``?``, quotes, backslash and
    control characters) becomes ``\\xHH`` per UTF-8 byte, so the text can end
    neither a C comment (``*/``), nor a line, nor form a trigraph (``??/``).
    """
    keep = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 _.-+:,()[]")
    return "".join(ch if ch in keep else "".join(f"\\x{b:02X}" for b in ch.encode("utf-8")) for ch in str(text))


# --------------------------------------------------------------------------- controller forms


def controller_sos(ctrl: LocalController) -> Array:
    """Second-order sections of a local controller, rows ``[b0, b1, b2, a1, a2]``.

    Each section is ``(b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)``
    (a0 = 1, the denominator's own signs, as ``scipy.signal.sosfilt`` and
    MATLAB); the gain is in the first section; poles and zeros are paired
    nearest-first by :func:`scipy.signal.zpk2sos`.  A static gain gives one
    section ``[D, 0, 0, 0, 0]``.
    """
    if ctrl.order == 0:
        return np.array([[float(ctrl.D[0, 0]), 0.0, 0.0, 0.0, 0.0]])
    z, p, k = ss2zpk(ctrl.A, ctrl.B, ctrl.C, ctrl.D)
    sos = zpk2sos(z, p, float(k), pairing="nearest")
    return np.ascontiguousarray(sos[:, [0, 1, 2, 4, 5]], dtype=float)


def controller_tf_ascending(ctrl: LocalController) -> tuple[Array, Array]:
    """Transfer function of a local controller in ascending powers of z.

    For ``K(z) = (b_0 z^n + ... + b_n) / (z^n + a_1 z^(n-1) + ... + a_n)``
    returns ``num = [b_n, ..., b_0]`` and ``den = [a_n, ..., a_1, 1]`` (the
    coefficient of z^0 first), the order LabVIEW's Control Design functions
    take.
    """
    if ctrl.order == 0:
        return np.array([float(ctrl.D[0, 0])]), np.array([1.0])
    num, den = ss2tf(ctrl.A, ctrl.B, ctrl.C, ctrl.D)
    return np.ascontiguousarray(np.asarray(num[0], dtype=float)[::-1]), np.ascontiguousarray(np.asarray(den, dtype=float)[::-1])


# --------------------------------------------------------------------------- rendering


def _environment() -> Any:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(template_dir())),
        undefined=jinja2.StrictUndefined,
        autoescape=False,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
    )


def _mat(M: Array, fmt: Any = format_double) -> list[list[str]]:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    return [[fmt(v) for v in row] for row in M]


def _vec(v: Iterable[float], fmt: Any = format_double) -> list[str]:
    return [fmt(x) for x in np.asarray(list(v), dtype=float).reshape(-1)]


def _padded(M: Array, rows: int, cols: int) -> Array:
    """``M`` (2-D) in the top-left corner of a zero matrix of shape (rows, cols)."""
    out = np.zeros((rows, cols))
    M = np.atleast_2d(np.asarray(M, dtype=float))
    if M.size:
        out[: M.shape[0], : M.shape[1]] = M
    return out


@dataclass(frozen=True)
class _Context:
    design: Design
    design_sha256: str
    gate: GateResult
    prefix: str
    actuator_ids: list[str]
    sos: dict[str, Array]


def _common(ctx: _Context) -> dict[str, Any]:
    return {
        "version": __version__,
        "design_sha256": ctx.design_sha256,
        "plant_text": escape_text(ctx.design.plant_name),
        "plant_sha256": ctx.design.plant_sha256,
        "gate_note": ctx.gate.note,
        "p": ctx.prefix,
        "P": ctx.prefix.upper(),
        "certified": ctx.gate.certified,
    }


def _local_context(ctx: _Context) -> dict[str, Any]:
    local = ctx.design.local
    max_order = max(1, max(c.order for c in local))
    max_sections = max(s.shape[0] for s in ctx.sos.values())
    acts = []
    for ident, c in zip(ctx.actuator_ids, local):
        n = c.order
        A = _padded(np.reshape(c.A, (n, n)), max_order, max_order)
        B = _padded(np.reshape(c.B, (n, 1)), max_order, 1)[:, 0]
        C = _padded(np.reshape(c.C, (1, n)), 1, max_order)[0]
        sos = np.zeros((max_sections, 5))
        s = ctx.sos[c.name]
        sos[: s.shape[0]] = s
        acts.append({
            "id": ident,
            "ID": ident.upper(),
            "text": escape_text(c.name),
            "order": n,
            "n_sections": int(s.shape[0]),
            "gamma": format_double(c.gamma),
            "A": _mat(A), "B": _vec(B), "C": _vec(C), "D": format_double(c.D[0, 0]),
            "A_f": _mat(A, format_float32), "B_f": _vec(B, format_float32), "C_f": _vec(C, format_float32),
            "D_f": format_float32(c.D[0, 0]),
            "sos": _mat(sos), "sos_f": _mat(sos, format_float32),
        })
    r = ctx.design.remote
    return {
        **_common(ctx),
        "runtime": _runtime_context(ctx, acts),
        # buffered policy: each slave applies a new reference at the d_max-th T0 tick (docs/policies.md)
        "buffer": {"d_max": r.d_max, "N": int(r.N)} if r is not None and r.policy == "buffered" else None,
        "T0": format_double(local[0].T0),
        "n_actuators": len(local),
        "max_order": max_order,
        "max_sections": max_sections,
        "actuators": acts,
        "guard": f"MAGLEVCTL_{ctx.prefix.upper()}_LOCAL_H",
    }


def cmsis_coefficients(sos: Array) -> Array:
    """Second-order sections ``[b0, b1, b2, a1, a2]`` (scipy's signs) in CMSIS-DSP's biquad layout.

    ``arm_biquad_cascade_df2T_f32`` computes ``y = b0 x + w1; w1 = b1 x + a1 y + w2; w2 = b2 x + a2 y``,
    so its a1 and a2 are the negated denominator coefficients: rows ``[b0, b1, b2, -a1, -a2]``.
    """
    sos = np.atleast_2d(np.asarray(sos, dtype=float))
    a = sos[:, 3:5]
    return np.column_stack([sos[:, :3], np.where(a == 0.0, 0.0, -a)])  # +0.0, not -0.0, for a zero a_k


def _cmsis_context(ctx: _Context) -> dict[str, Any]:
    """The CMSIS-DSP header: each actuator's own sections (not zero-padded: a zero stage would zero the output)."""
    base = _local_context(ctx)
    acts = []
    for a, c in zip(base["actuators"], ctx.design.local):
        rows = cmsis_coefficients(ctx.sos[c.name])
        acts.append({**a, "cmsis": _mat(rows, format_float32)})
    return {**base, "actuators": acts, "guard": f"MAGLEVCTL_{ctx.prefix.upper()}_CMSIS_H"}

def _runtime_context(ctx: _Context, acts: list[dict[str, Any]]) -> dict[str, Any]:
    """The spec's runtime section for the headers (docs/method.md §10); adds each actuator's amplifier limit,
    anti-windup and bumpless gains (domain/controllers.py) to ``acts`` in place."""
    spec = validate_spec(json.loads(ctx.design.plant_json))
    rt = spec.runtime
    local = ctx.design.local
    max_order = max(1, max(c.order for c in local))
    for a, c, act in zip(acts, local, spec.actuators):
        aw = anti_windup_gain(c) if rt.anti_windup == "observer" else np.zeros(c.order)
        aw_p, gv_p, ge_p = np.zeros(max_order), np.zeros(max_order), np.zeros(max_order)
        aw_p[:c.order] = aw
        gv_p[:c.order], ge_p[:c.order] = bumpless_gains(c)
        a.update({"limit": format_double(act.voltage_limit), "limit_f": format_float32(act.voltage_limit),
                  "aw": _vec(aw_p), "aw_f": _vec(aw_p, format_float32),
                  "g_v": _vec(gv_p), "g_v_f": _vec(gv_p, format_float32),
                  "g_e": _vec(ge_p), "g_e_f": _vec(ge_p, format_float32)})
    return {"anti_windup": int(rt.anti_windup == "observer"), "hold": rt.hold_periods, "ramp": rt.ramp_periods,
            "reference_limit": format_double(spec.runtime_reference_limit),
            "reference_limit_f": format_float32(spec.runtime_reference_limit)}


def _modes(r: Any) -> tuple[list[int], list[float]]:
    """The observer's modes and their probabilities: the delays, and under the buffered policy also the
    dropout mode keyed N (previous reference held; the remote side is told d_prev = N after a late packet)."""
    delays = sorted(r.delays)
    probs = [r.probabilities[list(r.delays).index(d)] for d in delays]
    if r.policy == "buffered":
        return delays + [int(r.N)], [1.0 - r.late_probability, r.late_probability]
    return delays, probs


def _remote_context(ctx: _Context) -> dict[str, Any]:
    r, k = ctx.design.remote, ctx.design.kalman
    assert r is not None and k is not None
    delays, probs = _modes(r)
    n_psi = next(iter(r.A_star.values())).shape[0]
    n_r = r.F.shape[0]
    n_y = k.C.shape[0]
    n_s = r.integrator_map.shape[0] if r.integral else 0

    return {
        **_common(ctx),
        "guard": f"MAGLEVCTL_{ctx.prefix.upper()}_REMOTE_H",
        "T0": format_double(r.T0), "T": format_double(r.T), "N": int(r.N),
        "n_delays": len(delays), "n_psi": n_psi, "n_r": n_r, "n_y": n_y, "n_s": n_s,
        "n_f": r.F.shape[1], "integral": int(r.integral),
        "delays": [str(int(d)) for d in delays],
        "initial_delay": most_probable_delay(r),
        "probabilities": [format_double(p) for p in probs],
        "theta": format_double(r.theta),
        "F": _mat(r.F), "C": _mat(k.C),
        "C_int": _mat(r.C_int) if r.integral and r.C_int is not None else None,
        "A_star": [_mat(r.mode_pair(d)[0]) for d in delays],
        "B_star": [_mat(r.mode_pair(d)[1]) for d in delays],
        "L": [_mat(k.L[d]) for d in delays],
        "runtime": _remote_runtime_context(ctx, delays),
    }


def _remote_runtime_context(ctx: _Context, delays: list[int]) -> dict[str, Any]:
    """The remote side of the runtime layer (docs/method.md, section 10): reference clip, integrator
    conditioning gain, predictor re-initialisation gains per mode."""
    spec = validate_spec(json.loads(ctx.design.plant_json))
    r, k = ctx.design.remote, ctx.design.kalman
    aw = int(spec.runtime.anti_windup == "observer" and r.integral)
    return {"reference_limit": format_double(spec.runtime_reference_limit), "anti_windup": aw,
            "G": _mat(integrator_conditioning_gain(r)) if r.integral else None,
            "reinit": [_mat(reinitialisation_gain(k, d)) for d in delays]}


def _ini_array(M: Array) -> dict[str, Any]:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    return {"rows": M.shape[0], "cols": M.shape[1], "text": ",".join(format_double(v) for v in M.reshape(-1))}


def _tsv(M: Array) -> bytes:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    return "".join("\t".join(format_double(v) for v in row) + "\n" for row in M).encode("ascii")


def _labview_files(ctx: _Context) -> dict[str, bytes]:
    env = _environment()
    design = ctx.design
    files: dict[str, bytes] = {}
    acts = []
    for ident, c in zip(ctx.actuator_ids, design.local):
        num, den = controller_tf_ascending(c)
        mats = {"A": c.A, "B": c.B, "C": c.C, "D": c.D, "sos": ctx.sos[c.name],
                "tf": np.vstack([np.pad(num, (0, max(0, den.size - num.size))),
                                 np.pad(den, (0, max(0, num.size - den.size)))])}
        for key, M in mats.items():
            if np.size(M):
                files[f"local_{ident}_{key}.tsv"] = _tsv(M)
        acts.append({
            "id": ident, "text": escape_text(c.name), "order": c.order,
            "arrays": {key.lower(): _ini_array(M) for key, M in mats.items() if key != "tf" and np.size(M)},
            "tf_num": ",".join(_vec(num)), "tf_den": ",".join(_vec(den)),
        })
    runtime = _runtime_context(ctx, acts)
    for a in acts:  # the runtime gains as 1 x order rows (docs/method.md, section 10)
        a["runtime"] = {"voltage_limit": a.pop("limit"), "aw": ",".join(a.pop("aw")[:a["order"]]),
                        "g_v": ",".join(a.pop("g_v")[:a["order"]]), "g_e": ",".join(a.pop("g_e")[:a["order"]])}
        for key in ("limit_f", "aw_f", "g_v_f", "g_e_f"):
            a.pop(key)
    remote: dict[str, Any] | None = None
    r, k = design.remote, design.kalman
    if r is not None and k is not None:
        delays, probs = _modes(r)
        files["remote_F.tsv"] = _tsv(r.F)
        files["remote_C.tsv"] = _tsv(k.C)
        per_delay = []
        for d in delays:
            A_d, B_d = r.mode_pair(d)
            files[f"remote_A_star_d{d}.tsv"] = _tsv(A_d)
            files[f"remote_B_star_d{d}.tsv"] = _tsv(B_d)
            files[f"remote_L_d{d}.tsv"] = _tsv(k.L[d])
            per_delay.append({"d": d, "arrays": {"a_star": _ini_array(A_d), "b_star": _ini_array(B_d),
                                                 "l": _ini_array(k.L[d])}})

        remote = {
            "N": int(r.N), "T": format_double(r.T), "T0": format_double(r.T0), "integral": int(r.integral),
            "delays": ",".join(str(d) for d in delays), "initial_delay": most_probable_delay(r),
            "probabilities": ",".join(format_double(p) for p in probs),
            "theta": format_double(r.theta),
            "arrays": {"f": _ini_array(r.F), "c": _ini_array(k.C)},
            "per_delay": per_delay,
        }
        if r.integral:  # s = s - c_int y (the identity unless the platform has more maglevs than directions)
            files["remote_C_int.tsv"] = _tsv(r.integrator_map)
            remote["arrays"]["c_int"] = _ini_array(r.integrator_map)
    ini = env.get_template("labview.ini.j2").render(
        **_common(ctx), T0=format_double(design.local[0].T0), actuators=acts, remote=remote, runtime=runtime,
        buffer=None if r is None or r.policy != "buffered" else {"d_max": r.d_max, "N": int(r.N)},
        actuator_ids=",".join(ctx.actuator_ids),
    )
    files[f"{ctx.prefix}.ini"] = ini.encode("ascii")
    return files


def cmake_lists(ctx: _Context, headers: list[str]) -> bytes:
    """The generated directory's CMakeLists.txt: an INTERFACE library named after the plant (``<prefix>``,
    alias ``maglevctl::<prefix>``) with the directory as its include path and C99 required."""
    return _environment().get_template("CMakeLists.txt.j2").render(**_common(ctx), headers=headers).encode("ascii")


@dataclass(frozen=True)
class CodegenResult:
    """What :func:`generate` wrote (or would write).

    Attributes
    ----------
    files : dict[str, bytes]
        File name (inside the output directory) -> contents, sorted by name.
    gate : GateResult
    float_safety : FloatSafetyReport
    design_sha256 : str
    prefix : str
        Sanitised plant name that prefixes every C identifier.
    actuator_ids : list of str
        Sanitised, disambiguated actuator identifiers, in actuator order.
    """

    files: dict[str, bytes]
    gate: GateResult
    float_safety: FloatSafetyReport
    design_sha256: str
    prefix: str
    actuator_ids: list[str]


def render(design: Design, target: str, design_sha256: str, gate: GateResult,
           uncertified: bool = False) -> CodegenResult:
    """Render every output file of ``target`` for ``design`` in memory.

    Parameters
    ----------
    design : Design
    target : {"c", "cmsis", "labview"}
    design_sha256 : str
        Hash of the design arrays (recorded in every file).
    gate : GateResult
        From :func:`check_gate` (its note goes into the headers).
    uncertified : bool
        Render even when float32 rounding breaks stability (the files are
        then marked ``UNCERTIFIED`` with that reason).

    Raises
    ------
    DesignError
        No local controllers, a remote design without Kalman gains, an
        unknown target, or a non-finite coefficient.
    GateError
        float32 rounding breaks stability and not ``uncertified``.
    """
    if target not in TARGETS:
        raise DesignError(f"unknown codegen target {target!r}; expected one of {', '.join(TARGETS)}")
    if not design.local:
        raise DesignError("the design has no local controllers; run design-local first")
    if design.remote is not None and design.kalman is None:
        raise DesignError("the design has a remote controller but no Kalman gains (/kalman)")
    for c in design.local:
        if np.shape(c.B)[1:] not in ((1,), ()) or np.size(c.D) != 1:
            raise DesignError(f"local controller {c.name} is not SISO")
    prefix = sanitize_identifier(design.plant_name, fallback="plant")
    ids = unique_identifiers([c.name for c in design.local])
    sos = {c.name: controller_sos(c) for c in design.local}
    safety = analyse_float_safety(design.local, sos, design.local_closed_loop, design.remote)
    if not safety.stable:
        problem = "float32 rounding of the coefficients breaks stability: " + "; ".join(safety.problems)
        if not uncertified:
            raise GateError(f"{problem} (use --uncertified to write files marked UNCERTIFIED)")
        if gate.certified:
            gate = gate_result(design, problem, gate.certificate_path, gate.certificate_sha256)
    ctx = _Context(design, design_sha256, gate, prefix, ids, sos)
    files: dict[str, bytes] = {}
    if target == "c":
        env = _environment()
        files[f"{prefix}_local.h"] = env.get_template("c_local.h.j2").render(**_local_context(ctx)).encode("ascii")
        if design.remote is not None:
            files[f"{prefix}_remote.h"] = env.get_template("c_remote.h.j2").render(**_remote_context(ctx)).encode("ascii")
        files["CMakeLists.txt"] = cmake_lists(ctx, sorted(files))
    elif target == "cmsis":
        env = _environment()
        files[f"{prefix}_cmsis.h"] = env.get_template("cmsis.h.j2").render(**_cmsis_context(ctx)).encode("ascii")
        if design.remote is not None:
            files[f"{prefix}_remote.h"] = env.get_template("c_remote.h.j2").render(**_remote_context(ctx)).encode("ascii")
    else:
        files.update(_labview_files(ctx))
    report = {"design_sha256": design_sha256, "maglevctl_version": __version__, "float_safety": safety.as_dict(),
              "actuator_ids": dict(zip(ids, [escape_text(c.name) for c in design.local])),
              "certified": gate.certified,
              # the header line of the other files: "certified: ..." or "UNCERTIFIED: <reason>"
              "gate": gate.note,
              # The files of this run: the output policy (maglevctl.io.output) recognises
              # the .tsv matrices, which have no room for a marker line, by this list.
              "files": sorted(files)}
    files["float_safety.json"] = (json.dumps(report, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("ascii")
    return CodegenResult(dict(sorted(files.items())), gate, safety, design_sha256, prefix, ids)


def write_output_files(directory: Path, files: dict[str, bytes]) -> list[Path]:
    """Write ``files`` into ``directory``, each atomically; on error remove what this call wrote.

    A directory this call created is removed again on error.
    """
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise InputFileError(f"{directory}: exists and is not a directory")
    created = not directory.exists()
    written: list[Path] = []
    try:
        directory.mkdir(parents=True, exist_ok=True)
        for name, data in files.items():
            target = directory / name
            atomic.atomic_write_bytes(target, data)
            written.append(target)
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        if created:
            try:
                directory.rmdir()
            except OSError:
                pass
        raise
    return written


def generate(
    design_path: Path, target: str, out_dir: Path, certificate: Path | None = None, force: bool = False,
    uncertified: bool = False,
) -> CodegenResult:
    """Gate, analyse, render and write: what ``maglevctl codegen`` does.

    Parameters
    ----------
    design_path : Path
        design.h5.
    target : {"c", "labview"}
    out_dir : Path
        Output directory (created if missing; only the generated names are replaced).
    certificate : Path or None
        certificate.json; without it, :data:`CERTIFICATE_NAMES` beside the design are tried.
    force : bool
        Replace files in ``out_dir`` that maglevctl did not write (the output policy); nothing else.
    uncertified : bool
        Generate although the design fails the gate or float32 rounding breaks
        stability; every file's header then says ``UNCERTIFIED: <reason>``.

    Returns
    -------
    CodegenResult
    """
    design_path = Path(design_path)
    guard_directory(out_dir, "codegen output directory")
    design = read_design(design_path)
    sha, arrays = design_array_digests(design_path)
    gate = check_gate(design_path, design, sha, arrays, certificate, uncertified=uncertified)
    result = render(design, target, sha, gate, uncertified=uncertified)
    guard_outputs([Path(out_dir) / name for name in result.files], force=force, what="generated file")
    write_output_files(out_dir, result.files)
    return result
