"""codegen's gate: the one decision whether a design is exported as certified (CLI and API alike).

The gate is verify's default gate
(:data:`maglevctl.certify.stage.DEFAULT_REQUIRED`, which says what each of its checks proves:
nominal state-feedback certificates, the nominal observer loop, a sampled robustness test; with the checks the
design's delay policy, objective and certificate need in place of the
worst-case common-P ones, :func:`maglevctl.certify.policies.required_for`),
for every kind of design.  Nothing a file says is believed:

1. the certificate (a file for the CLI, a :class:`Verification` for the API)
   must name this design's arrays, hold every check of the gate as required
   and passed, and have a passing verdict;
2. a design that does not carry what the gate checks -- no remote level, or
   no attenuation / amplitude certificate (a decay-rate design, written
   because the spec set ``remote_design.theta_design`` or ``deployable:
   false``) -- is refused, naming the gate, whatever its certificate says;
3. every check of the gate is then re-run on the design about to be
   exported (:func:`maglevctl.certify.stage.verify_design`); any failure
   refuses it.

``uncertified`` (``codegen --uncertified``) skips the refusal, never the
checks: the files are then marked ``UNCERTIFIED: <reason>`` in their
headers.  Overwriting files (``--force``) is a separate matter of the
output policy (:mod:`maglevctl.io.output`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maglevctl.domain.design import Design
from maglevctl.domain.errors import GateError
from maglevctl.certify.policies import required_for
from maglevctl.certify.stage import DEFAULT_REQUIRED, robustness_gate, verify_design
from maglevctl.domain.spec import LoadedSpec, sha256_text
from maglevctl.io.specs import validate_spec
from maglevctl.io.certificate import read_certificate

__all__ = [
    "GATE_NAME",
    "CERTIFICATE_NAMES",
    "GateResult",
    "gate_checks",
    "find_certificate",
    "certificate_problem",
    "design_problem",
    "recheck_problem",
    "reuse_verification",
    "gate_result",
    "check_gate",
    "check_verification",
]

#: How messages and headers name the gate (verify's default gate, DEFAULT_REQUIRED).
GATE_NAME = "the deployed gate"

#: Certificate file name looked for beside the design when none is given:
#: ``<stem>.certificate.json``, what ``verify`` writes by default (one per
#: design, so two designs in a folder never share a certificate).
CERTIFICATE_NAMES = ("{stem}.certificate.json",)

#: Design fields each check of the deployed gate needs (as :mod:`maglevctl.certify.deployed` reads them);
#: a design without them fails the check by construction, so codegen refuses it before re-running anything.
CARRIED_CERTIFICATES: Mapping[str, tuple[str, ...]] = {
    "attenuation": ("gamma", "E_w", "C_z", "D_zw"),
    "amplitude": ("alpha", "r_max", "v_max", "E_w"),
}

#: The flag that writes uncertified files (named in every refusal).
UNCERTIFIED_FLAG = "--uncertified"


@dataclass(frozen=True)
class GateResult:
    """Outcome of the gate.

    Attributes
    ----------
    certified : bool
        The design passed the gate (certificate and re-run).
    certificate_path : Path or None
    certificate_sha256 : str or None
        sha256 of the certificate file's bytes (recorded in the output).
    note : str
        One line for every generated file's header: ``certified: ...`` or ``UNCERTIFIED: <reason>``.
    """

    certified: bool
    certificate_path: Path | None
    certificate_sha256: str | None
    note: str


def gate_checks(design: Design) -> tuple[str, ...]:
    """The checks of the gate for ``design``: verify's default gate with its policy's substitutions (and
    without the robustness checks when the design's spec states no uncertainty, as verify does)."""
    if design.remote is None:
        return tuple(DEFAULT_REQUIRED)
    spec = validate_spec(json.loads(design.plant_json))
    return robustness_gate(spec, required_for(design.remote, tuple(DEFAULT_REQUIRED),
                                              spec.network.late_probability))


def _gate_text(design: Design) -> str:
    return f"{GATE_NAME} ({', '.join(gate_checks(design))})"


def find_certificate(design_path: Path, certificate: Path | None = None) -> Path | None:
    """The certificate to check: ``certificate`` if given, else the first of :data:`CERTIFICATE_NAMES` beside the design."""
    if certificate is not None:
        return Path(certificate)
    for pattern in CERTIFICATE_NAMES:
        candidate = design_path.parent / pattern.format(stem=design_path.stem)
        if candidate.is_file():
            return candidate
    return None


def _field(cert: Mapping[str, Any], *keys: str) -> Any:
    node: Any = cert
    for key in keys:
        if not isinstance(node, Mapping) or key not in node:
            return None
        node = node[key]
    return node


def design_problem(design: Design) -> str | None:
    """Why ``design`` cannot pass the gate whatever is re-run (nothing to certify), or None."""
    r = design.remote
    if r is None or design.kalman is None:
        return f"the design has no remote level (run design-remote), so it cannot pass {_gate_text(design)}"
    lacking = [check for check, fields in CARRIED_CERTIFICATES.items()
               if any(getattr(r, f, None) is None for f in fields)]
    if lacking:
        return (f"the design carries no {' or '.join(lacking)} certificate (a decay-rate design), which "
                f"{_gate_text(design)} requires")
    return None


def certificate_problem(cert: Mapping[str, Any], where: str, design: Design, design_sha256: str,
                        array_sha256: Mapping[str, str] | None = None) -> str | None:
    """Why a certificate document does not certify this design for the gate, or None.

    ``where`` names it in the message (its path, or ``certificate`` for the API).
    """
    certified_hash = _field(cert, "hashes", "design_sha256")
    if certified_hash != design_sha256:
        return (f"{where} certifies design {str(certified_hash)[:12]}..., not this design "
                f"({design_sha256[:12]}...); re-run 'maglevctl verify'")
    if _field(cert, "verdict", "passed") is not True:
        failed = _field(cert, "verdict", "failed_required") or []
        return f"{where}: verification failed ({', '.join(map(str, failed)) or 'verdict not passed'})"
    entries = {e.get("name"): e for e in cert.get("checks") or [] if isinstance(e, Mapping)}
    lacking = [n for n in gate_checks(design)
               if not (n in entries and entries[n].get("required") is True and entries[n].get("passed") is True)]
    if lacking:
        return (f"{where}: does not hold {', '.join(lacking)} as required and passed, which {_gate_text(design)} "
                "requires (verify was run with a narrower --require)")
    if array_sha256 is not None:
        arrays = _field(cert, "hashes", "arrays") or {}
        if not arrays:
            return f"{where}: hashes.arrays is empty, so it does not say which arrays it certified; re-run verify"
        if dict(arrays) != dict(array_sha256):
            bad = sorted(k for k in set(arrays) | set(array_sha256) if arrays.get(k) != array_sha256.get(k))
            return f"{where}: hashes.arrays disagrees with the design's arrays ({', '.join(bad[:3])}...)"
    return None


#: Re-runs of the gate already made in this process: (design sha256, gate checks) -> problem or None.
#: The sha256 is that of the design's stored arrays (:func:`maglevctl.io.design_h5.design_array_digests`),
#: which are all the checks read, so a design exported to several targets in one process (the
#: pipeline: C and LabVIEW) is re-checked once; a new process re-checks it again.
_RECHECKED: dict[tuple[str, tuple[str, ...]], str | None] = {}
_RECHECKED_MAX = 16


def recheck_problem(design: Design, design_sha256: str) -> str | None:
    """Re-run every check of the gate on the design about to be exported; the problem, or None."""
    problem = design_problem(design)
    if problem is not None:
        return problem
    checks = tuple(gate_checks(design))
    key = (design_sha256, checks)
    if key not in _RECHECKED:
        result = verify_design(design, design_sha256, None, checks)
        _remember(key, design, result.passed, result.failed)
    return _RECHECKED[key]


def _remember(key: tuple[str, tuple[str, ...]], design: Design, passed: bool, failed: Sequence[str]) -> None:
    if len(_RECHECKED) >= _RECHECKED_MAX:
        _RECHECKED.pop(next(iter(_RECHECKED)))
    _RECHECKED[key] = None if passed else (
        f"re-running {_gate_text(design)} on this design failed ({', '.join(failed)}), whatever "
        "the certificate says")


def reuse_verification(design: Design, design_sha256: str, plant: LoadedSpec | None,
                       certificate: Mapping[str, Any]) -> bool:
    """Take a verify run as the gate's re-run of ``design`` when its inputs provably equal the re-run's.

    The re-run (:func:`recheck_problem`) is :func:`maglevctl.certify.stage.verify_design` on the design's
    stored arrays, with the design's embedded spec copy, gating on :func:`gate_checks`.  A verify run
    that produced ``certificate`` from ``design`` with ``plant`` (None: the embedded copy) was the same
    computation when

    1. it named the same arrays: the certificate's ``hashes.design_sha256`` is ``design_sha256``, the
       key the re-run is looked up by;
    2. it read the same spec: the embedded copy is the spec text the design records (its sha256), and
       ``plant`` has that sha256 and validates to the same model as the embedded copy;
    3. it gated on the same checks: the certificate's required checks are the gate's.

    verify_design is a function of these (its scenarios are seeded, nothing reads a clock), so its
    verdict is the re-run's, which is then not made again in this process.  If any condition fails,
    nothing is recorded and the gate re-runs the checks itself.  Returns whether the run was recorded.
    """
    if design_problem(design) is not None or _field(certificate, "hashes", "design_sha256") != design_sha256:
        return False
    if sha256_text(design.plant_text) != design.plant_sha256:
        return False
    if plant is not None and (plant.sha256 != design.plant_sha256
                              or plant.spec != validate_spec(json.loads(design.plant_json))):
        return False
    checks = tuple(gate_checks(design))
    required = {e.get("name") for e in certificate.get("checks") or [] if isinstance(e, Mapping) and e.get("required")}
    if required != set(checks) or set(_field(certificate, "verdict", "failed_required") or []) - set(checks):
        return False
    passed = _field(certificate, "verdict", "passed") is True
    _remember((design_sha256, checks), design, passed, list(_field(certificate, "verdict", "failed_required") or []))
    return True


def gate_result(design: Design, problem: str | None, path: Path | None, cert_sha: str | None,
                redact: Sequence[tuple[str, str]] = ()) -> GateResult:
    """The gate's outcome and the one-line note every generated file carries (CLI and API alike).

    The note names no path (each ``(text, replacement)`` of ``redact`` is replaced in the reason), so
    uncertified output is as reproducible as certified output.
    """
    if problem is None:
        return GateResult(True, path, cert_sha, f"certified: certificate sha256 {cert_sha}, verdict passed; "
                          f"{GATE_NAME} re-run on this design: {', '.join(gate_checks(design))}")
    reason = " ".join(problem.split())
    for text, replacement in redact:
        reason = reason.replace(text, replacement)
    return GateResult(False, path, cert_sha, f"UNCERTIFIED: {reason}; generated with {UNCERTIFIED_FLAG}, "
                      "do not deploy")


def _refuse_or_mark(design: Design, problem: str | None, path: Path | None, cert_sha: str | None,
                    uncertified: bool, flag: str, redact: Sequence[tuple[str, str]] = ()) -> GateResult:
    if problem is not None and not uncertified:
        raise GateError(f"{problem}; codegen needs a design that passes {GATE_NAME} (or {flag} to write "
                        "files marked UNCERTIFIED)")
    return gate_result(design, problem, path, cert_sha, redact)


def check_gate(design_path: Path, design: Design, design_sha256: str, array_sha256: Mapping[str, str],
               certificate: Path | None, uncertified: bool = False) -> GateResult:
    """The gate of ``maglevctl codegen``: the certificate file, the design, the re-run (module docstring).

    Raises
    ------
    GateError
        No certificate, another design's, one that does not hold the gate, a design that cannot pass
        it, or a failing re-run, unless ``uncertified``.
    InputFileError
        A certificate that exists but is not a valid (or is a contradictory) certificate file.
    """
    path = find_certificate(design_path, certificate)
    cert_sha = None
    if path is None:
        names = " or ".join(p.format(stem=design_path.stem) for p in CERTIFICATE_NAMES)
        problem: str | None = f"no certificate given and none found beside {design_path} ({names})"
    else:
        cert = read_certificate(path)
        cert_sha = hashlib.sha256(path.read_bytes()).hexdigest()
        problem = certificate_problem(cert, str(path), design, design_sha256, array_sha256)
    if problem is None:
        problem = recheck_problem(design, design_sha256)
    redact = ([(str(path), "the certificate")] if path is not None else []) + [(str(design_path), "the design")]
    return _refuse_or_mark(design, problem, path, cert_sha, uncertified, UNCERTIFIED_FLAG, redact)


def check_verification(design: Design, design_sha256: str, array_sha256: Mapping[str, str],
                       certificate: Mapping[str, Any], certificate_sha256: str,
                       uncertified: bool = False) -> GateResult:
    """The gate of :func:`maglevctl.api.codegen`: the same checks on a certificate held in memory.

    Raises
    ------
    GateError
        As :func:`check_gate`, unless ``uncertified``.
    """
    problem = certificate_problem(certificate, "certificate", design, design_sha256, array_sha256)
    if problem is None:
        problem = recheck_problem(design, design_sha256)
    return _refuse_or_mark(design, problem, None, certificate_sha256, uncertified, "uncertified=True")

