"""The ``verify`` stage: recompute everything from the spec, then check it independently.

Nothing design-remote wrote is believed: the local closed loop and every
lifted model are rebuilt from the plant spec and the /local controllers, by a
fast-rate simulation independent of design-remote's lifting code
(:mod:`maglevctl.certify.rebuild`), and compared with the stored ones; the
closed loops A_cl(d) = A(d) - B(d) F are formed from the rebuilt matrices; the stored X only proposes a Lyapunov
matrix P = X^-1, which is checked in floating point with a margin and
exactly in rational arithmetic (an independent LMI proposes another P if
X's fails).  The design as deployed is checked by :mod:`maglevctl.certify.deployed`:
robustness over the spec's uncertainty, the attenuation and amplitude
certificates, and the output-feedback loop with the runtime observer.  The
method is ``docs/verify.md``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any
from dataclasses import fields, replace

import numpy as np

from maglevctl.domain.threads import small_dense_blas
from maglevctl.certify.rebuild import SimulatedFamily
from maglevctl.lifted.integrators import integrator_map
from maglevctl.lifted.modes import restrict_family
from maglevctl.network.grid import design_grid
from maglevctl.domain.checks import CheckResult
from maglevctl.domain.design import Array, Design
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.spec import LoadedSpec, PlantSpec, sha256_text
from maglevctl.io.specs import validate_spec
from maglevctl.certify.gates import (
    DEFAULT_REQUIRED,
    JSR_MAX_LENGTH,
    MODEL_MATCH_FLOOR,
    MODEL_MATCH_RTOL,
    ROBUSTNESS_CHECKS,
    STATE_FEEDBACK_REQUIRED,
    rel_diff,
)
from maglevctl._version import __version__
from maglevctl.certify import deployed, exact
from maglevctl.certify import checks as certify
from maglevctl.certify.policies import policy_checks, required_for
from maglevctl.certify.rebuild import simulate_lifted
from maglevctl.certify.fallback import fallback_check
from maglevctl.certify.offset import offset_sampled_check
from maglevctl.certify.output_amplitude import amplitude_output_check
from maglevctl.certify.output_attenuation import attenuation_output_check
from maglevctl.certify.robust_proof import robust_proof_check, vacuous_reason
from maglevctl.io.certificate import build_certificate

@dataclass(frozen=True)
class Verification:
    """verify's outcome: the certificate (as certificate.json holds it) and its verdict."""

    certificate: dict[str, Any]
    passed: bool
    failed: list[str]

    @property
    def checks(self) -> dict[str, SimpleNamespace]:
        """Check name -> its certificate entry with attribute access (``.passed``, ``.numbers``, ...)."""
        return {c["name"]: SimpleNamespace(**c) for c in self.certificate["checks"]}


def _model_match(design: Design, spec: PlantSpec, plant: LoadedSpec | None) -> tuple[CheckResult, SimulatedFamily]:
    """Rebuild A0 and every lifted model by fast-rate simulation; compare with the stored matrices."""
    problems: list[str] = []
    embedded_ok = sha256_text(design.plant_text) == design.plant_sha256
    if not embedded_ok:
        problems.append("embedded plant spec does not match the design's recorded sha256 (edited after design)")
    if plant is not None and plant.sha256 != design.plant_sha256:
        problems.append(f"plant spec {plant.path} sha256 {plant.sha256[:12]}... differs from the design's "
                        f"{design.plant_sha256[:12]}... (spec changed after design)")
    if not design.local:
        raise InputFileError("design file has no /local controllers; run design-local first")
    r = design.remote
    assert r is not None
    # buffered: the d_max pair alone
    fam, policy_problems = restrict_family(simulate_lifted(spec, design.local, design_grid(spec).delays), r)
    problems += policy_problems
    diffs: dict[str, float] = {}
    if design.local_closed_loop is not None:
        diffs["local/closed_loop/A0"] = rel_diff(design.local_closed_loop["A0"], fam.A0)
        if "C0" in design.local_closed_loop:
            diffs["local/closed_loop/C0"] = rel_diff(design.local_closed_loop["C0"], fam.C_star[:, :fam.A0.shape[0]])
        if "B0" in design.local_closed_loop:
            # One fast step from rest with a unit reference: the B* of d = 0 over one step.
            diffs["local/closed_loop/B0"] = rel_diff(design.local_closed_loop["B0"], fam.B0)
    if set(r.A_star) != set(fam.A_star):
        problems.append(f"stored delays {sorted(r.A_star)} differ from the spec's {sorted(fam.A_star)}")
    aug_A, aug_B = fam.pairs(r.integrator_map) if r.integral else ({}, {})
    for d in sorted(set(r.A_star) & set(fam.A_star)):
        diffs[f"remote/A_star/{d}"] = rel_diff(r.A_star[d], fam.A_star[d])
        diffs[f"remote/B_star/{d}"] = rel_diff(r.B_star[d], fam.B_star[d])
        if r.integral:
            diffs[f"remote/A_aug/{d}"] = rel_diff(r.A_aug[d], aug_A[d])
            diffs[f"remote/B_aug/{d}"] = rel_diff(r.B_aug[d], aug_B[d])
    diffs["remote/C_star"] = rel_diff(r.C_star, fam.C_star)
    if r.integral:
        # Which gap combinations to integrate is a definition (the outputs' range), not a lifting: the
        # one definition is integrators.integrator_map, applied to the rebuilt output map.
        got = integrator_map(fam.C_star)
        mine = np.eye(fam.C_star.shape[0]) if got is None else got
        if r.integrator_map.shape != mine.shape:
            problems.append(f"remote/C_int has shape {r.integrator_map.shape}, the spec needs {mine.shape}")
        else:
            diffs["remote/C_int"] = rel_diff(r.integrator_map, mine)
    for name, v in sorted(diffs.items()):
        if not v <= MODEL_MATCH_RTOL:
            problems.append(f"{name} differs from the recomputed matrix (relative difference {v:.3g})")
    entry = CheckResult(
        passed=not problems,
        method="A0, B0, C0 and A*(d), B*(d) (and the integral augmentation) rebuilt by a fast-rate simulation of "
               "the plant at T0 with the /local controllers and the delayed reference switch, column by column "
               "(not by design-remote's lifting formulas); largest entrywise relative differences against the "
               "stored matrices",
        tolerances={"rtol": MODEL_MATCH_RTOL},
        numbers={"relative_differences": diffs, "problems": problems},
    )
    return entry, fam


@small_dense_blas
def verify_design(
    design: Design,
    design_sha256: str,
    plant: LoadedSpec | None,
    required: Iterable[str] = DEFAULT_REQUIRED,
    informational: bool = True,
) -> Verification:
    """Run every check (docs/method.md §4, docs/verify.md) and assemble the certificate.

    Parameters
    ----------
    design : Design
        With /local, /remote and /kalman.
    design_sha256 : str
        Hash of the design arrays (:func:`maglevctl.io.design_h5.design_arrays_sha256`).
    plant : LoadedSpec or None
        The spec to check against; None uses the design's embedded copy.
    required : iterable of str
        Checks that gate the verdict.
    informational : bool
        Also run the costly informational checks (``jsr``, ``robust``, ``offset_sampled``,
        ``attenuation_output``) when they are not required.  False for a gate alone (design-remote's
        check before writing): the verdict is the same, the certificate lacks those entries.

    Returns
    -------
    Verification
    """
    if design.remote is None:
        raise InputFileError("design file has no /remote: run design-remote first")
    if design.kalman is None:
        raise InputFileError("design file has no /kalman: run design-remote first")
    design = _c_contiguous(design)
    # The spec the checks rebuild from: the one given, else the design's
    # embedded copy; a hash mismatch of either is a failed model_match, not
    # a reason to stop.
    spec = plant.spec if plant is not None else validate_spec(json.loads(design.plant_json))
    r = design.remote

    default_gate = tuple(required) == tuple(DEFAULT_REQUIRED)
    required = required_for(r, tuple(required), spec.network.late_probability)
    if default_gate:
        required = robustness_gate(spec, required)
    checks: dict[str, CheckResult] = {}
    checks["model_match"], fam = _model_match(design, spec, plant)
    C_int = r.integrator_map if r.integral else None
    A, B = fam.pairs(C_int)
    if r.F.shape != (next(iter(B.values())).shape[1], next(iter(A.values())).shape[0]):
        raise InputFileError(f"remote/F has shape {r.F.shape}, the rebuilt lifted model needs "
                             f"({next(iter(B.values())).shape[1]}, {next(iter(A.values())).shape[0]})")
    Acls = {d: A[d] - B[d] @ r.F for d in sorted(A)}
    T = r.T
    lam = float(np.exp(-2.0 * r.theta * T))
    checks["spectral_radius"] = certify.spectral_radius_check(Acls, lam)

    P = np.linalg.inv(r.X)
    P = 0.5 * (P + P.T)
    source = "P = X^-1 from the design"
    lam_q = exact.decay_factor_lower_bound(r.theta, T)
    # The exact check proves the decrease for the exact A(d) - B(d) F of the
    # rebuilt doubles, not for its floating-point rounding.  It is tried on the
    # design's own P first (its float check is informational: a badly
    # conditioned X fails the relative margin while the exact check holds);
    # only if the exact check fails is an independent P looked for.
    Acls_exact = {d: exact.closed_loop_exact(A[d], B[d], r.F) for d in sorted(A)}
    exact_check = certify.lyapunov_check_exact(Acls_exact, P, lam_q)
    if not exact_check.passed:
        alt, how = _independent_lyapunov(Acls, lam)
        if alt is not None:
            alt_check = certify.lyapunov_check_exact(Acls_exact, alt, lam_q)
            if alt_check.passed:
                P, source, exact_check = alt, f"{how} (X^-1 failed the exact check)", alt_check
    checks["lyapunov_float"] = certify.lyapunov_check_float(Acls, P, lam).with_method_note(source)
    checks["lyapunov_exact"] = exact_check.with_method_note(source)

    probs = dict(zip(r.delays, r.probabilities))
    checks["mean_square"] = certify.mean_square_stability(Acls, probs)
    # Shorter products for many delays (N = 8 has 7): an informational bound never stops the command.
    def wanted(name: str) -> bool:
        return informational or name in required

    if wanted("jsr"):
        checks["jsr"] = certify.jsr_bounds(Acls, max_length=certify.jsr_affordable_length(len(Acls), JSR_MAX_LENGTH),
                                           P=P)
    checks["observer"] = deployed.observer_check(design, fam)
    checks["robust_sampled"] = deployed.robust_check(spec, design)
    if wanted("robust"):
        # The parameter-dependent certificates (tens of seconds) only when the gate asks for the proof;
        # as an informational entry the common function's bracket is reported, and says so.
        checks["robust"] = robust_proof_check(spec, design, sorted(fam.A_star),
                                              parameter_dependent="robust" in required)
    if wanted("offset_sampled"):
        checks["offset_sampled"] = offset_sampled_check(spec, design, sorted(fam.A_star))
    if wanted("attenuation_output"):
        checks["attenuation_output"] = attenuation_output_check(spec, design, sorted(fam.A_star))
    if wanted("amplitude_output"):
        checks["amplitude_output"] = amplitude_output_check(spec, design, sorted(fam.A_star))
    checks["attenuation"] = deployed.attenuation_check(spec, design, fam)
    checks["amplitude"] = deployed.amplitude_check(spec, design, fam)

    checks.update(policy_checks(r, fam, Acls, Acls_exact, T, spec))
    # the runtime layer's loss of the remote level and reconnection (certify/fallback.py)
    checks["fallback"] = fallback_check(A, B, r.F, P, fam.A0, fam.B0, fam.N, spec.runtime.hold_periods,
                                        spec.runtime.ramp_periods, T, 0 if C_int is None else C_int.shape[0])
    # Under the buffered policy every delay up to d_max is applied at d_max: no other delay occurs.
    outside = [d for d in sorted({0, spec.sampling.N - 1}) if d not in r.A_star] if r.policy == "gridded" else []
    if outside:
        A_out, B_out = simulate_lifted(spec, design.local, outside).pairs(C_int)
        checks["out_of_grid"] = certify.out_of_grid_radii({d: A_out[d] - B_out[d] @ r.F for d in outside}, P=P)
        checks["out_of_grid"] = checks["out_of_grid"].with_method_note(
            f"floating point, state feedback, nominal plant, each delay held; a packet later than the period "
            f"(d >= N) is not modelled under the gridded policy (the spec's late_probability "
            f"{spec.network.late_probability:g})")

    cert = build_certificate(
        maglevctl_version=__version__, design_sha256=design_sha256, plant_spec_sha256=design.plant_sha256,
        theta=r.theta, T=T, lam=lam, checks=checks, required=required, lam_checked=lam_q,
    )
    failed = cert["verdict"]["failed_required"]
    return Verification(cert, not failed, failed)


def robustness_gate(spec: PlantSpec, required: tuple[str, ...]) -> tuple[str, ...]:
    """The default gate without its robustness checks when the spec states no uncertainty that moves the
    model (they are vacuous: reported as such, and failed, so an explicit ``--require`` refuses them)."""
    if vacuous_reason(spec) is None:
        return required
    return tuple(c for c in required if c not in ROBUSTNESS_CHECKS)


def _contiguous_value(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return np.ascontiguousarray(value)
    if isinstance(value, dict):
        return {k: _contiguous_value(v) for k, v in value.items()}
    return value


def _c_contiguous(design: Design) -> Design:
    """The design with every array of /remote and /kalman in C order.

    A matrix-vector product sums in an order that depends on the operands'
    memory layout, so a design fresh from the solver (transposed views) and
    the same design read back from design.h5 would otherwise give results
    differing in the last bits, and certificates that differ in bytes.
    """
    out = {}
    for name in ("remote", "kalman"):
        part = getattr(design, name)
        out[name] = replace(part, **{f.name: _contiguous_value(getattr(part, f.name)) for f in fields(part)})
    return replace(design, **out)


def _independent_lyapunov(Acls: dict[int, Array], lam: float) -> tuple[Array | None, str]:
    """A P found independently of the design, and how: discrete Lyapunov equations first, then (for
    families small enough) an LMI; None if neither passes the float check (a solver failure is a
    status, not an error)."""
    try:
        return certify.common_lyapunov_cheap_first(Acls, lam)
    except Exception:  # noqa: BLE001 - any solver failure means "no independent P"
        return None, ""
