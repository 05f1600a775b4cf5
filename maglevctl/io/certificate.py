"""certificate.json: what ``maglevctl verify`` proved, in a stable, reproducible form.

The file is the gate between design and hardware (docs/method.md §8): ``codegen``
refuses to run without a passing certificate for the same design hash.

Schema (version :data:`CERTIFICATE_SCHEMA_VERSION` = 2)
--------------------------------------------------------
Top level, an object with exactly these keys:

``schema_version`` : int
    2.  Readers reject any other value.
``maglevctl_version`` : str
    Version of the tool that wrote the file.
``hashes`` : object
    ``design_sha256`` : str -- sha256 (64 lowercase hex digits) of the design
    arrays the checks were run on, computed by the caller;
    ``plant_spec_sha256`` : str -- sha256 of the plant spec the design came
    from; ``arrays`` : object -- optional per-array sha256, name -> hex
    (empty object when not given).
``claim`` : object
    What the design stage claimed: ``theta_per_s`` (decay rate [1/s]),
    ``T_s`` (slow period [s]), ``lam`` (claimed per-period Lyapunov factor,
    ``exp(-2 theta T)``, as a float) and ``lam_checked`` (the exact rational
    actually used by the exact check, ``"p/q"``, or null when none was used).
``checks`` : array of objects, sorted by ``name``
    One entry per check that was run:
    ``name`` (one of :data:`CHECK_NAMES`), ``required`` (bool: listed in
    ``--require``), ``passed`` (bool), ``method`` (str: how the numbers were
    obtained), ``tolerances`` (object: name -> number), ``numbers`` (object:
    the check's results; per-delay maps have the delay, in fast periods, as a
    decimal string key).
``verdict`` : object
    ``passed`` (bool: every required check was run and passed),
    ``failed_required`` (sorted names of required checks that failed or were
    not run), ``missing_required`` (sorted names of required checks that were
    not run; a subset of ``failed_required``).

Changes from version 1
    Check names ``robust``, ``attenuation`` and ``amplitude`` are new, and
    ``observer`` is the output-feedback certificate under switching delays
    (numbers ``radii``, ``pair_radii``, ``switching_certified``, ...);
    ``verify`` requires ``robust``, ``attenuation``, ``amplitude`` and
    ``observer`` by default.  A check that could not run on a design (one made
    before version 2 carries no attenuation or amplitude certificate) has
    ``passed`` false and ``numbers.reason`` saying why.  ``model_match``
    compares against a fast-rate simulation.  The entry layout is unchanged.
    What each check proves: ``docs/verify.md``.

Encoding: UTF-8, ASCII-only JSON, keys sorted, two-space indent, one trailing
newline; floats as Python ``repr`` (shortest string that round-trips); no
timestamps or host names, so the same inputs give the same bytes.  JSON has
no NaN or infinity: NaN is written as ``null`` and +/-infinity as the
strings ``"inf"`` / ``"-inf"``.  Exact rationals are strings ``"p/q"``.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterable, Mapping
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from maglevctl.domain.checks import CheckResult
from maglevctl.domain.errors import InputFileError
from maglevctl.io.atomic import atomic_write_text

__all__ = [
    "CERTIFICATE_SCHEMA_VERSION",
    "CHECK_NAMES",
    "check_entry",
    "build_certificate",
    "dumps_certificate",
    "write_certificate",
    "read_certificate",
    "with_array_hashes",
]

#: Version of the layout described in the module docstring.  Bump it on any
#: change a reader of version 1 would misread.
CERTIFICATE_SCHEMA_VERSION = 2

#: Stable check names, used by ``verify --require``.
CHECK_NAMES: tuple[str, ...] = (
    "spectral_radius",
    "lyapunov_float",
    "lyapunov_exact",
    "mean_square",
    "jsr",
    "observer",
    "out_of_grid",
    "model_match",
    "robust",
    "robust_sampled",
    "attenuation",
    "amplitude",
    # the deployed loop's static offset over a sample of the box (certify/offset.py)
    "offset_sampled",
    # the deployed loop's H-infinity attenuation: proven at nominal per held delay, sampled over the box
    # (certify/output_attenuation.py)
    "attenuation_output",
    # the deployed loop's reference and coil-voltage bounds: proven at nominal per held delay, sampled
    # over the box (certify/output_amplitude.py)
    "amplitude_output",
    # delay policies, objectives and certificates (certify/policies.py)
    "late_packet",
    "mean_square_exact",
    "lyapunov_delay_dependent",
    # the runtime layer: loss of the remote level and reconnection (certify/fallback.py)
    "fallback",
)

_TOP_KEYS = frozenset({"schema_version", "maglevctl_version", "hashes", "claim", "checks", "verdict"})
_ENTRY_KEYS = frozenset({"name", "required", "passed", "method", "tolerances", "numbers"})
_SHA256 = re.compile(r"[0-9a-f]{64}")


def _jsonable(value: Any) -> Any:
    """Map a value to plain JSON types, explicitly and deterministically."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        x = float(value)
        if math.isnan(x):
            return None
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x
    if isinstance(value, Fraction):
        return f"{value.numerator}/{value.denominator}"
    if type(value).__name__ == "fmpq":  # python-flint rational, without importing flint here
        return f"{value.p}/{value.q}"
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    raise TypeError(f"cannot write {type(value).__name__} to certificate.json")


def check_entry(name: str, check: CheckResult, required: bool) -> dict[str, Any]:
    """One ``checks`` entry from a check result.

    Parameters
    ----------
    name : str
        One of :data:`CHECK_NAMES`.
    check : CheckResult
        What the check returned (:mod:`maglevctl.certify`).
    required : bool

    Returns
    -------
    dict
        JSON-ready entry.
    """
    if name not in CHECK_NAMES:
        raise ValueError(f"unknown check name {name!r}; expected one of {CHECK_NAMES}")
    if not isinstance(check, CheckResult):
        raise TypeError(f"check {name!r} must be a CheckResult, got {type(check).__name__}")
    return {
        "name": name,
        "required": bool(required),
        "passed": bool(check.passed),
        "method": str(check.method),
        "tolerances": _jsonable(dict(check.tolerances)),
        "numbers": _jsonable(dict(check.numbers)),
    }


def _check_sha(label: str, value: str) -> str:
    if not isinstance(value, str) or not _SHA256.fullmatch(value):
        raise ValueError(f"{label} must be 64 lowercase hex digits, got {value!r}")
    return value


def build_certificate(
    *,
    maglevctl_version: str,
    design_sha256: str,
    plant_spec_sha256: str,
    theta: float,
    T: float,
    lam: float,
    checks: Mapping[str, CheckResult],
    required: Iterable[str],
    lam_checked: Fraction | None = None,
    array_sha256: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Assemble a certificate (schema in the module docstring).

    Parameters
    ----------
    maglevctl_version : str
    design_sha256, plant_spec_sha256 : str
        Hex sha256 digests computed by the caller.
    theta : float
        Claimed decay rate [1/s].
    T : float
        Slow period [s].
    lam : float
        Claimed ``exp(-2 theta T)``.
    checks : Mapping[str, CheckResult]
        Check name -> result (see :func:`check_entry`).
    required : Iterable[str]
        Names that must pass for the verdict to pass; a required name absent
        from ``checks`` fails the verdict.
    lam_checked : Fraction or None
        Exact rational used by the exact Lyapunov check.
    array_sha256 : Mapping[str, str] or None
        Optional per-array digests.

    Returns
    -------
    dict
        JSON-ready; pass to :func:`dumps_certificate` or :func:`write_certificate`.
    """
    required_set = set(required)
    unknown = sorted(required_set - set(CHECK_NAMES))
    if unknown:
        raise ValueError(f"unknown required check(s) {unknown}; expected names from {CHECK_NAMES}")
    entries = [check_entry(name, checks[name], name in required_set) for name in sorted(checks)]
    run = {e["name"]: e["passed"] for e in entries}
    missing = sorted(required_set - set(run))
    failed = sorted(set(missing) | {n for n in required_set if n in run and not run[n]})
    arrays = {str(k): _check_sha(f"array_sha256[{k!r}]", v) for k, v in (array_sha256 or {}).items()}
    return {
        "schema_version": CERTIFICATE_SCHEMA_VERSION,
        "maglevctl_version": str(maglevctl_version),
        "hashes": {
            "design_sha256": _check_sha("design_sha256", design_sha256),
            "plant_spec_sha256": _check_sha("plant_spec_sha256", plant_spec_sha256),
            "arrays": arrays,
        },
        "claim": {
            "theta_per_s": _jsonable(float(theta)),
            "T_s": _jsonable(float(T)),
            "lam": _jsonable(float(lam)),
            "lam_checked": None if lam_checked is None else _jsonable(Fraction(lam_checked)),
        },
        "checks": entries,
        "verdict": {"passed": not failed, "failed_required": failed, "missing_required": missing},
    }


def with_array_hashes(cert: Mapping[str, Any], array_sha256: Mapping[str, str]) -> dict[str, Any]:
    """A copy of ``cert`` with ``hashes.arrays`` set to the per-array digests of the checked design file.

    The checks run on a Design object; the caller that read it from a file
    (``verify``) knows the file and fills the table
    (:func:`maglevctl.io.design_h5.design_array_sha256s`).
    """
    out = json.loads(json.dumps(_jsonable(cert)))
    out["hashes"]["arrays"] = {str(k): _check_sha(f"array_sha256[{k!r}]", v) for k, v in sorted(array_sha256.items())}
    return out


def dumps_certificate(cert: Mapping[str, Any]) -> str:
    """Deterministic JSON text of a certificate (encoding in the module docstring).

    Parameters
    ----------
    cert : Mapping
        From :func:`build_certificate` (or read back).

    Returns
    -------
    str
        Ends with a newline.
    """
    return json.dumps(_jsonable(cert), sort_keys=True, indent=2, ensure_ascii=True, allow_nan=False) + "\n"


def write_certificate(path: str | os.PathLike[str], cert: Mapping[str, Any]) -> None:
    """Write a certificate atomically (temporary file, then rename)."""
    atomic_write_text(path, dumps_certificate(cert))


def _require(cond: bool, path: Path, message: str) -> None:
    if not cond:
        raise InputFileError(f"{path}: not a valid maglevctl certificate: {message}")


def read_certificate(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and validate a certificate.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    dict
        The parsed certificate.

    Raises
    ------
    InputFileError
        If the file is missing or unreadable, is not JSON, has a schema
        version other than :data:`CERTIFICATE_SCHEMA_VERSION`, or lacks a
        required field.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError(f"{path}: certificate not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read certificate: {exc}") from None
    try:
        cert = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{path}: certificate is not valid JSON ({exc.msg}, line {exc.lineno})") from None
    _require(isinstance(cert, dict), path, "top level is not an object")
    version = cert.get("schema_version")
    _require(
        isinstance(version, int) and not isinstance(version, bool),
        path,
        "schema_version missing or not an integer",
    )
    if version != CERTIFICATE_SCHEMA_VERSION:
        raise InputFileError(
            f"{path}: certificate schema_version {version} is not supported "
            f"(this maglevctl reads version {CERTIFICATE_SCHEMA_VERSION}); re-run 'maglevctl verify'"
        )
    missing = sorted(_TOP_KEYS - set(cert))
    _require(not missing, path, f"missing field(s) {missing}")
    hashes = cert["hashes"]
    _require(isinstance(hashes, dict), path, "hashes is not an object")
    for key in ("design_sha256", "plant_spec_sha256"):
        _require(isinstance(hashes.get(key), str) and bool(_SHA256.fullmatch(hashes[key])), path, f"hashes.{key} is not a sha256")
    _require(isinstance(cert["checks"], list), path, "checks is not a list")
    for i, entry in enumerate(cert["checks"]):
        _require(isinstance(entry, dict) and set(entry) == _ENTRY_KEYS, path, f"checks[{i}] has the wrong fields")
        _require(entry["name"] in CHECK_NAMES, path, f"checks[{i}].name {entry['name']!r} is unknown")
        _require(isinstance(entry["passed"], bool), path, f"checks[{i}].passed is not a boolean")
    verdict = cert["verdict"]
    _require(
        isinstance(verdict, dict)
        and isinstance(verdict.get("passed"), bool)
        and isinstance(verdict.get("failed_required"), list)
        and isinstance(verdict.get("missing_required"), list),
        path,
        "verdict must have passed, failed_required and missing_required",
    )
    # A verdict must follow from the checks it sits beside: an edited verdict
    # (or an edited check) is a forgery or a corruption, never a pass.
    entries = {e["name"]: e for e in cert["checks"]}
    failed_checks = sorted(n for n, e in entries.items() if e["required"] and not e["passed"])
    listed_failed = set(verdict["failed_required"])
    missing = sorted(set(verdict["missing_required"]) | (listed_failed - set(entries)))
    if verdict["passed"]:
        _require(not failed_checks, path,
                 f"contradictory: verdict.passed is true but required check(s) {failed_checks} failed")
        _require(not listed_failed and not missing, path,
                 "contradictory: verdict.passed is true but verdict.failed_required or missing_required is not empty")
    _require(set(failed_checks) <= listed_failed, path,
             f"contradictory: required check(s) {failed_checks} failed but verdict.failed_required does not say so")
    arrays = hashes.get("arrays")
    _require(isinstance(arrays, dict) and all(isinstance(v, str) and _SHA256.fullmatch(v) for v in arrays.values()),
             path, "hashes.arrays is not an object of sha256 digests")
    return cert
