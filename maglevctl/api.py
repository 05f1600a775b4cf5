"""The Python API: the pipeline's stage functions for notebooks and scripts.

::

    import maglevctl as mc
    spec = mc.load_spec("plants/triple_maglev.yaml")
    local = mc.design_local(spec)          # local.controllers["maglev1"]: control.StateSpace, dt = T0
    remote = mc.design_remote(spec, local) # remote.F, remote.theta_max, remote.lifted[d] -> (A*, B*)
    cert = mc.verify(spec, remote)         # cert.passed, cert.checks["lyapunov_exact"].passed
    mc.codegen(remote, cert, target="c", out="generated/")

Each function calls the same stage function as the matching CLI command
(:func:`maglevctl.local.stage.run_design_local`,
:func:`maglevctl.remote.stage.run_design_remote`,
:func:`maglevctl.certify.stage.verify_design`, the codegen renderer) and
returns that stage's result object; only the argument handling differs
(a path, a loaded spec or a stage result is accepted where the CLI takes a
file).  :func:`identify` and :func:`report` (in this module only: the package's
``maglevctl.identify`` and ``maglevctl.report`` are subpackages) are those
commands' whole work: the CLI parses, calls them once and prints.  Errors are :class:`maglevctl.MaglevError`
subclasses, which also derive from the matching builtin (``ValueError``, ...).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Union

from maglevctl.certify.stage import DEFAULT_REQUIRED, Verification, verify_design
from maglevctl.domain.design import Design
from maglevctl.domain.errors import DesignError, InputFileError, SpecError
from maglevctl.domain.spec import Actuator, LoadedSpec, load_spec_file
from maglevctl.export.gate import check_verification
from maglevctl.export.render import CodegenResult, render, write_output_files
from maglevctl.identify.fit import QFit, fit_motional_emf
from maglevctl.io.certificate import dumps_certificate, with_array_hashes
from maglevctl.io.design_h5 import design_digests
from maglevctl.io.logs import QLogData, read_q_log
from maglevctl.local.stage import LocalStage, run_design_local
from maglevctl.remote.stage import RemoteStage, run_design_remote
from maglevctl.report import write_report, write_reproduction_markdown

SpecLike = Union[str, Path, LoadedSpec]


def load_spec(path: str | Path) -> LoadedSpec:
    """Read and validate a plant spec (YAML); ``.spec`` is the frozen pydantic model.

    Raises
    ------
    maglevctl.SpecError
        The spec is malformed or physically invalid (the message names the field).
    """
    return load_spec_file(Path(path))


def _loaded(spec: SpecLike) -> LoadedSpec:
    return spec if isinstance(spec, LoadedSpec) else load_spec(spec)


def _design_of(stage_or_design: object) -> Design:
    design = getattr(stage_or_design, "design", stage_or_design)
    if not isinstance(design, Design):
        raise InputFileError(f"expected a design or a stage result, got {type(stage_or_design).__name__}")
    return design


def design_local(spec: SpecLike) -> LocalStage:
    """``design-local``: one mixed-sensitivity H-infinity controller per actuator, the local-only analysis.

    Returns
    -------
    LocalStage
        ``.controllers`` (actuator name -> :class:`control.StateSpace` at ``dt = T0``),
        ``.design`` (what design.h5 holds), ``.syntheses`` (gamma, margins per actuator),
        ``.analysis`` (local-only spectral radius and static load offset).
    """
    return run_design_local(_loaded(spec))


def design_remote(spec: SpecLike, local: LocalStage | Design, *, integral: bool | None = None,
                  solver: str | None = None, policy: str | None = None, objective: str | None = None,
                  certificate: str | None = None, per_delay: bool = True) -> RemoteStage:
    """``design-remote``: the common remote gain over the delay grid, per-delay limits, Kalman gains.

    Parameters
    ----------
    spec : path or LoadedSpec
    local : LocalStage or Design
        The result of :func:`design_local` (or any design with ``/local``).
    integral, solver, policy, objective, certificate
        As ``--integral/--no-integral``, ``--solver``, ``--policy``, ``--objective`` and
        ``--certificate``; ``None`` takes the spec's.
    per_delay
        As ``--per-delay/--no-per-delay``: also each delay's best rate alone.

    Returns
    -------
    RemoteStage
        ``.F``, ``.theta_max``, ``.lifted[d] -> (A*(d), B*(d))``, ``.design``.
    """
    return run_design_remote(_loaded(spec).spec, _design_of(local), integral=integral, solver=solver,
                             policy=policy, objective=objective, certificate=certificate, per_delay=per_delay)


def design_sha256(design: LocalStage | RemoteStage | Design) -> str:
    """The sha256 a certificate names: of the design's arrays as design.h5 stores them.

    The same function ``verify`` and ``codegen`` use on files, applied to the
    file the design would be written as (built in memory), so an API
    certificate and a CLI certificate of the same design agree.
    """
    return _design_digests(design)[0]


def _design_digests(design: LocalStage | RemoteStage | Design) -> tuple[str, dict[str, str]]:
    """The whole-design sha256 and the per-array ones (``hashes.arrays``), as ``verify`` computes them on a file."""
    return design_digests(_design_of(design))


def verify(spec: SpecLike | None, remote: RemoteStage | Design, *,
           required: Iterable[str] | None = None) -> Verification:
    """``verify``: every independent check; ``.passed``, ``.checks[name].passed``, ``.certificate``.

    Parameters
    ----------
    spec : path, LoadedSpec or None
        The plant spec to rebuild the models from (its hash must match the
        design's); ``None`` uses the copy embedded in the design.
    remote : RemoteStage or Design
    required : names of the checks that gate the verdict (default: verify's).
    """
    design = _design_of(remote)
    plant = None if spec is None else _loaded(spec)
    total, each = _design_digests(design)
    result = verify_design(design, total, plant, DEFAULT_REQUIRED if required is None else required)
    # The same per-array table as the CLI's certificate, so both are byte-identical.
    return replace(result, certificate=with_array_hashes(result.certificate, each))


def codegen(remote: RemoteStage | Design, cert: Verification, *, target: str = "c",
            out: str | Path = "generated", uncertified: bool = False) -> CodegenResult:
    """``codegen``: C headers or LabVIEW files for a verified design, written under ``out``.

    The gate is the CLI's (:mod:`maglevctl.export.gate`): the certificate
    must be the one :func:`verify` returned for this very design (same array
    hashes), hold every check of verify's default gate as required and
    passed, and the design must carry what that gate checks; then every
    check of the gate is re-run on the design.  ``uncertified=True`` writes
    the files anyway, each header marked ``UNCERTIFIED: <reason>``.

    Raises
    ------
    maglevctl.GateError
        The design does not pass the gate (and not ``uncertified``).
    """
    design = _design_of(remote)
    sha, arrays = _design_digests(design)
    # The same note as the CLI's gate for the same certificate bytes, so the
    # files are identical whichever way they were made.
    file_sha = hashlib.sha256(dumps_certificate(cert.certificate).encode()).hexdigest()
    gate = check_verification(design, sha, arrays, cert.certificate, file_sha, uncertified=uncertified)
    result = render(design, target, sha, gate, uncertified=uncertified)
    write_output_files(Path(out), result.files)
    return result


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` fitted: the fit, the log it read and the spec's actuator."""

    fit: QFit
    log: QLogData
    actuator: Actuator


def identify(log: str | Path, spec: SpecLike, actuator: str, *, position_units: str | None = None,
             offset: bool = False, window: int | None = None) -> Identification:
    """``identify``: the motional-EMF constant Q of one actuator from an open-circuit log.

    Parameters
    ----------
    log : path
        HDF5 or CSV open-circuit log (docs/identify.md).
    spec : path or LoadedSpec
        The plant spec: the actuator's K3 converts the sensor's volts to metres.
    actuator : str
        Actuator name in the spec.
    position_units, offset, window
        As ``--position-units``, ``--offset`` and ``--window``.

    Raises
    ------
    maglevctl.SpecError
        The actuator is not in the spec.
    maglevctl.InputFileError
        The log cannot be read or fitted.
    """
    plant = _loaded(spec).spec
    names = [a.name for a in plant.actuators]
    if actuator not in names:
        raise SpecError(f"actuator {actuator!r} not in plant spec (have: {', '.join(names)})")
    act = plant.actuators[names.index(actuator)]
    data = read_q_log(log, position_units)
    try:
        fit = fit_motional_emf(data.time, data.position_m(act.K3), data.voltage, fit_offset=offset, window=window)
    except DesignError as exc:
        raise InputFileError(f"{log}: {exc}") from exc
    return Identification(fit, data, act)


def report(directory: str | Path, output: str | Path | None = None, *, reproduction: str | Path | None = None,
           with_reproduction: bool | None = None) -> list[Path]:
    """``report``: the design review of a build directory as one HTML page; the files written, in order.

    ``reproduction``: also write the paper's reproduction as Markdown there (and include it in the page);
    ``with_reproduction``: include it or not (None: for the paper's rig only).
    """
    root = Path(directory)
    if not root.is_dir():
        raise InputFileError(f"{root}: no such build directory")
    include = with_reproduction
    written = []
    if reproduction is not None:
        include = True if include is None else include
        write_reproduction_markdown(root, Path(reproduction))
        written.append(Path(reproduction))
    written.append(write_report(root, Path(output) if output is not None else root / "report.html", include))
    return written
