"""The Python API's stage functions: each stage on specs and stage results held in memory.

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
:func:`maglevctl.certify.stage.verify_design`, the codegen renderer behind
:mod:`maglevctl.export.gate`, :func:`maglevctl.simulate.scenarios.run_scenario`)
and returns that stage's result object; only the argument handling differs
(a path, a loaded spec or a stage result is accepted where the CLI takes a
file).  The commands' work on files (read, run these, write, summarise) is
:mod:`maglevctl.api.commands`, built on these functions.  Errors are
:class:`maglevctl.MaglevError` subclasses, which also derive from the
matching builtin (``ValueError``, ...).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Union

import numpy as np

from maglevctl.api.headlines import check_headline
from maglevctl.certify import stage as certify_stage
from maglevctl.certify.stage import DEFAULT_REQUIRED, Verification
from maglevctl.domain.design import Design
from maglevctl.domain.errors import DesignError, InputFileError, SpecError, VerificationFailed
from maglevctl.domain.solvers import solver_names
from maglevctl.domain.spec import Actuator, LoadedSpec, PlantSpec
from maglevctl.io.specs import load_spec_file
from maglevctl.export.gate import check_verification
from maglevctl.export.render import CodegenResult, render, write_output_files
from maglevctl.identify.fit import QFit, fit_motional_emf
from maglevctl.io.certificate import dumps_certificate, with_array_hashes
from maglevctl.io.design_h5 import design_digests
from maglevctl.io.logs import QLogData, read_q_log
from maglevctl.local.stage import LocalStage, run_design_local
from maglevctl.network.delays import delay_model
from maglevctl.network.events import bus_simulator
from maglevctl.remote.compare import compare_policies as remote_compare
from maglevctl.remote.stage import RemoteStage, rate_tradeoff, run_design_remote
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


#: The values of design-remote's choice options, as ``--policy``, ``--objective`` and ``--certificate`` take them.
REMOTE_CHOICES: dict[str, tuple[str, ...]] = {
    "--policy": ("gridded", "buffered"),
    "--objective": ("worst-case", "mean-square"),
    "--certificate": ("common", "delay-dependent"),
}


def check_remote_choices(policy: str | None = None, objective: str | None = None,
                         certificate: str | None = None) -> None:
    """Refuse an unknown policy, objective or certificate (InputFileError naming the option and the choices)."""
    for (name, allowed), value in zip(REMOTE_CHOICES.items(), (policy, objective, certificate)):
        if value is not None and value not in allowed:
            raise InputFileError(f"{name}: unknown value '{value}' (choose {' or '.join(allowed)})")


def solver_choice(solver: str | None, *, check: bool = True) -> str | None:
    """The SDP solver as the stages name it: ``auto`` in lower case, the others upper case; None for the spec's.

    ``check``: refuse a name that is neither ``auto`` nor one of the margin LMI's solvers
    (:func:`maglevctl.domain.solvers.solver_names`).  The function is idempotent.
    """
    if solver is None:
        return None
    if check:
        names = solver_names("margin")
        if solver.upper() not in ("AUTO", *names):
            raise InputFileError(f"--solver: unknown solver '{solver}' (choose auto, {', '.join(names[:-1])} "
                                 f"or {names[-1]})")
    return solver.lower() if solver.upper() == "AUTO" else solver.upper()


def design_remote(spec: SpecLike, local: LocalStage | Design, *, integral: bool | None = None,
                  solver: str | None = None, policy: str | None = None, objective: str | None = None,
                  certificate: str | None = None, per_delay: bool = True,
                  on_step: Callable[[Any], None] | None = None,
                  on_estimate: Callable[[Any], None] | None = None) -> RemoteStage:
    """``design-remote``: the common remote gain over the delay grid, per-delay limits, Kalman gains.

    Parameters
    ----------
    spec : path or LoadedSpec
    local : LocalStage or Design
        The result of :func:`design_local` (or any design with ``/local``).
    integral, solver, policy, objective, certificate
        As ``--integral/--no-integral``, ``--solver``, ``--policy``, ``--objective`` and
        ``--certificate``; ``None`` takes the spec's.  Unknown values are refused as the CLI refuses them.
    per_delay
        As ``--per-delay/--no-per-delay``: also each delay's best rate alone.
    on_step, on_estimate
        Called with each solve of the rate search and with the size and time estimate made before the
        first solve (what the CLI prints as progress).

    ``--tradeoff`` is :func:`tradeoff`, ``--compare`` :func:`compare_policies` and ``--gate-check``
    :func:`gate_preflight`.

    Returns
    -------
    RemoteStage
        ``.F``, ``.theta_max``, ``.lifted[d] -> (A*(d), B*(d))``, ``.design``.
    """
    check_remote_choices(policy, objective, certificate)
    return run_design_remote(_loaded(spec), _design_of(local), integral=integral, solver=solver_choice(solver),
                             policy=policy, objective=objective, certificate=certificate, per_delay=per_delay,
                             on_step=on_step, on_estimate=on_estimate)


def tradeoff(spec: SpecLike, remote: RemoteStage, points: int) -> list[dict[str, Any]]:
    """``design-remote --tradeoff POINTS``: the rate trade-off table of a remote design (JSON-ready rows).

    The Pareto table of the deployable design, or gain and offset of the decay-rate gains
    (:func:`maglevctl.remote.stage.rate_tradeoff`), solved with the design's own solver.
    """
    return rate_tradeoff(_loaded(spec), remote, points, remote.design.remote.solver)


def compare_policies(spec: SpecLike, local: LocalStage | Design, *, integral: bool | None = None,
                     solver: str | None = None) -> list[dict[str, Any]]:
    """``design-remote --compare``: every policy/objective designed and measured, one JSON-ready row each.

    The solver name is taken as the CLI takes it (``auto`` or a solver name in any case) and not checked
    against the list (:func:`maglevctl.remote.compare.compare_policies` runs each row's design).
    """
    return remote_compare(_loaded(spec).spec, _design_of(local), integral=integral,
                          solver=solver_choice(solver, check=False))


#: The design hash a preflight certificate names: the design is not written yet, and the
#: certificate is not kept (verify writes the one that counts).
PREFLIGHT_DESIGN_SHA256 = "0" * 64


def gate_preflight(spec: SpecLike, remote: RemoteStage | Design) -> None:
    """``design-remote --gate-check``: verify's default gate on a design before it is written.

    The same function as ``verify`` (:func:`maglevctl.certify.stage.verify_design`) with the same
    required checks, scenarios, seeds and tolerances (the informational checks, which decide nothing,
    are skipped): a design that design-remote writes passes verify's default gate, or this names the
    checks that refuse it.

    Raises
    ------
    maglevctl.VerificationFailed
        A check of the gate fails (exit 1 in the CLI); the message names each with its headline.
    """
    # the gate's checks only: the informational ones decide nothing here, and verify runs them on the file
    pre = certify_stage.verify_design(_design_of(remote), PREFLIGHT_DESIGN_SHA256, _loaded(spec), DEFAULT_REQUIRED,
                                      informational=False)
    if pre.passed:
        return
    bad = [c for c in pre.certificate["checks"] if c["name"] in pre.failed]
    detail = "; ".join(f"{c['name']}: {check_headline(c)}" for c in bad)
    raise VerificationFailed(
        f"the design fails verify's default gate ({detail}); nothing written. Re-run with --no-gate-check to "
        "write it anyway (verify will refuse it), or change the spec (docs/remote-design.md: what each "
        "requirement costs)")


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
    result = certify_stage.verify_design(design, total, plant, DEFAULT_REQUIRED if required is None else required)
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


def spec_schema() -> dict[str, Any]:
    """``schema``: the JSON schema of the plant spec (fields, types, units, bounds)."""
    return PlantSpec.model_json_schema()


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


#: Periods of the event simulation :func:`bus` runs beside the closed form (seed 0):
#: enough for ~0.5 percentage point (one standard error) on each delay's share.
EVENT_PERIODS = 10_000


def bus(spec: SpecLike) -> dict[str, Any]:
    """``bus``: the Profibus-DP timing model of the spec's ``network.profibus``, JSON-ready.

    Each slave's message cycle, the token, GAP and bus cycle times (in seconds and bit times), the
    closed-form distribution of the delay from FREEZE to applying r (units of T0) beside an event
    simulation of :data:`EVENT_PERIODS` periods (seed 0), which term dominates the mean delay, the
    smallest N that fits, the delay grid a design uses, and how the spec's measured delays (if any)
    compare with the model.

    Raises
    ------
    maglevctl.SpecError
        The spec has no ``network.profibus`` section.
    """
    loaded = _loaded(spec)
    spec = loaded.spec
    pb = spec.network.profibus
    if pb is None:
        raise SpecError("not given: `maglevctl bus` needs a Profibus-DP configuration", path="network.profibus")
    T0, N = spec.sampling.T0, spec.sampling.N
    model = delay_model(pb, T0)
    b = model.bus
    events = bus_simulator(pb, T0, N).run(np.random.default_rng(0), EVENT_PERIODS)
    values, counts = np.unique(events.delays, return_counts=True)
    event_dist = {int(v): float(c) / EVENT_PERIODS for v, c in zip(values, counts)}
    net = spec.network
    comparison = None
    if net.delays is not None:
        measured = dict(zip(net.delays, net.delay_probabilities))
        modelled = model.distribution
        keys = sorted(set(measured) | set(modelled))
        comparison = {
            "rows": [{"d": d, "measured": measured.get(d, 0.0), "model": modelled.get(d, 0.0)} for d in keys],
            "total_variation": 0.5 * sum(abs(measured.get(d, 0.0) - modelled.get(d, 0.0)) for d in keys),
            "same_set": set(measured) == set(modelled),
        }
    us = b.t_bit
    return {
        "plant": spec.name,
        "plant_sha256": loaded.sha256,
        "baud": b.baud,
        "t_bit_s": us,
        "parameters_bits": b.parameters,
        "defaulted": list(b.defaulted),
        "slaves": [{"name": m.slave, "inputs": m.inputs, "outputs": m.outputs, "tsdr_bits": m.tsdr,
                    "message_cycle_bits": m.bits, "message_cycle_s": m.bits * us,
                    "message_cycle_worst_bits": m.bits_worst, "message_cycle_worst_s": m.bits_worst * us}
                   for m in b.message_cycles],
        "token_bits": b.token_bits, "token_s": b.token_bits * us,
        "gap_bits": b.gap_bits, "gap_s": b.gap_bits * us,
        "global_control_bits": b.global_control_bits, "global_control_with_idle_s": b.global_control_with_idle_s,
        "bus_cycle_bits": b.cycle_bits, "bus_cycle_s": b.cycle_s,
        "bus_cycle_worst_bits": b.cycle_worst_bits, "bus_cycle_worst_s": b.cycle_worst_bits * us,
        "bus_cycle_estimate_s": b.estimate_s,
        "master": {"cycle_s": model.cycle, "spread_s": model.spread, "distribution": "uniform"},
        "T0_s": T0,
        "N": N,
        "slave_clock": pb.slave_clock,
        "freeze_to_unsync": [{"m": a.m, "D_s": a.D, "probability": a.probability,
                              "delays": [{"d": d, "probability": q} for d, q in a.delays],
                              "unsync_phase_in_T0": (a.D / T0) % 1.0} for a in model.atoms],
        "delay_distribution": [{"d": d, "probability": p} for d, p in model.distribution.items()],
        "event_simulation": {"periods": EVENT_PERIODS, "seed": 0,
                             "delay_distribution": [{"d": d, "probability": p} for d, p in event_dist.items()],
                             "freeze_lag_max_s": float(events.freeze_lag.max())},
        "mean_delay_s": model.mean_delay_s,
        "terms": [{"term": t.name, "owner": t.owner, "mean_s": t.mean_s} for t in model.terms],
        "shares": model.shares,
        "dominant": model.dominant,
        "bus_only_delays": list(model.bus_only_delays),
        "d_max": model.d_max,
        "N_min": model.N_min,
        "N_fits": N >= model.N_min,
        "design_grid": {"source": "measured" if net.delays is not None else "profibus",
                        "delays": list(net.delays) if net.delays is not None else list(model.delays),
                        "probabilities": list(net.delay_probabilities) if net.delays is not None
                        else list(model.probabilities)},
        "comparison": comparison,
    }
