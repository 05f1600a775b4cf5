"""The ``verify`` stage: recompute everything from the spec, then check it independently.

Nothing design-remote wrote is believed: the local closed loop and every
lifted model are rebuilt from the plant spec and the /local controllers and
compared with the stored ones; the closed loops A_cl(d) = A(d) - B(d) F are
formed from the rebuilt matrices; the stored X only proposes a Lyapunov
matrix P = X^-1, which is checked in floating point with a margin and
exactly in rational arithmetic (an independent LMI proposes another P if
X's fails).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from maglevctl.domain.design import Array, Design
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.spec import LoadedSpec, PlantSpec, sha256_text, validate_spec

#: Stored and recomputed model matrices must agree entry by entry to this
#: relative tolerance: both come from the same double-precision formulas, so
#: anything above rounding noise means the file or the spec changed.
MODEL_MATCH_RTOL = 1e-9

#: Entries below this fraction of a matrix's largest entry are compared
#: against that floor instead of their own (rounding-noise) magnitude.
MODEL_MATCH_FLOOR = 1e-13

#: Longest switching products enumerated for the JSR lower bound.
JSR_MAX_LENGTH = 6

#: Checks that gate the verdict unless --require says otherwise.
DEFAULT_REQUIRED = ("model_match", "spectral_radius", "lyapunov_exact", "mean_square")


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


def _rel_diff(a: Array, b: Array) -> float:
    """Largest entrywise difference relative to each recomputed entry (floored, see MODEL_MATCH_FLOOR)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return float("inf")
    if b.size == 0:
        return 0.0
    floor = MODEL_MATCH_FLOOR * max(float(np.max(np.abs(b))), 1e-300)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), floor)))


def _model_match(design: Design, spec: PlantSpec, plant: LoadedSpec | None) -> tuple[dict[str, Any], Any, Any]:
    """Rebuild A0 and every lifted model; compare with the stored matrices."""
    from maglevctl.remote.family import lift_design
    from maglevctl.local.design import local_loop_of

    problems: list[str] = []
    embedded_ok = sha256_text(design.plant_text) == design.plant_sha256
    if not embedded_ok:
        problems.append("embedded plant spec does not match the design's recorded sha256 (edited after design)")
    if plant is not None and plant.sha256 != design.plant_sha256:
        problems.append(f"plant spec {plant.path} sha256 {plant.sha256[:12]}... differs from the design's "
                        f"{design.plant_sha256[:12]}... (spec changed after design)")
    loop = local_loop_of(spec, design)
    fam = lift_design(spec, loop)
    diffs: dict[str, float] = {}
    if design.local_closed_loop is not None:
        for key, mine in (("A0", loop.A0), ("B0", loop.B0), ("C0", loop.C0)):
            diffs[f"local/closed_loop/{key}"] = _rel_diff(design.local_closed_loop[key], mine)
    r = design.remote
    assert r is not None
    if set(r.A_star) != set(fam.A_star):
        problems.append(f"stored delays {sorted(r.A_star)} differ from the spec's {sorted(fam.A_star)}")
    for d in sorted(set(r.A_star) & set(fam.A_star)):
        diffs[f"remote/A_star/{d}"] = _rel_diff(r.A_star[d], fam.A_star[d])
        diffs[f"remote/B_star/{d}"] = _rel_diff(r.B_star[d], fam.B_star[d])
        if r.integral:
            diffs[f"remote/A_aug/{d}"] = _rel_diff(r.A_aug[d], fam.A_aug[d])
            diffs[f"remote/B_aug/{d}"] = _rel_diff(r.B_aug[d], fam.B_aug[d])
    diffs["remote/C_star"] = _rel_diff(r.C_star, fam.C_star)
    if r.integral:
        mine = fam.integrator_map
        if r.integrator_map.shape != mine.shape:
            problems.append(f"remote/C_int has shape {r.integrator_map.shape}, the spec needs {mine.shape}")
        else:
            diffs["remote/C_int"] = _rel_diff(r.integrator_map, mine)
    for name, v in sorted(diffs.items()):
        if not v <= MODEL_MATCH_RTOL:
            problems.append(f"{name} differs from the recomputed matrix (relative difference {v:.3g})")
    entry = {
        "passed": not problems,
        "method": "A0, B0, C0 rebuilt from the plant spec and /local; A*(d), B*(d) rebuilt by lifting; "
                  "largest entrywise relative differences against the stored matrices",
        "tolerances": {"rtol": MODEL_MATCH_RTOL},
        "numbers": {"relative_differences": diffs, "problems": problems},
    }
    return entry, fam, loop


def _observer_entry(design: Design, fam: Any, P: Array | None, lam: float) -> Any:
    from maglevctl.certify import checks as certify

    r, k = design.remote, design.kalman
    assert r is not None and k is not None
    if not r.integral:
        return certify.observer_in_loop(fam.A_star, fam.B_star, fam.C_star, r.F, k.L, P=P, lam=lam)
    # With integral action s_{k+1} = s_k - y_k uses the measured y, so only Psi
    # is estimated: in (Psi, s, e) the loop is [[A_aug - B_aug F, [B F_psi; 0]], [0, (I - L C) A]].
    n_psi = fam.C_star.shape[1]
    loops = {}
    for d in sorted(fam.A_star):
        A, B, C, L = fam.A_star[d], fam.B_star[d], fam.C_star, k.L[d]
        top = fam.A_aug[d] - fam.B_aug[d] @ r.F
        coupling = np.vstack([B @ r.F[:, :n_psi], np.zeros((r.integrator_map.shape[0], n_psi))])
        est = (np.eye(n_psi) - L @ C) @ A
        loops[d] = np.block([[top, coupling], [np.zeros((n_psi, top.shape[0])), est]])
    radii = certify.spectral_radii(loops)
    Pc = _independent_lyapunov(loops, 1.0)[0] if max(radii.values()) < 1 else None
    switching = Pc is not None and certify.lyapunov_check_float(loops, Pc, 1.0).passed
    return {
        "passed": all(v < 1.0 for v in radii.values()),
        "method": "state (Psi, s, e = Psi - Psihat) with the integrator fed by measured y; radii by eigvals; "
                  "switching: common Lyapunov function from Lyapunov equations or an independent LMI, float-checked",
        "tolerances": {"margin_rel": certify.FLOAT_LYAPUNOV_MARGIN},
        "numbers": {"radii": radii, "switching_certified": switching},
    }


def verify_design(
    design: Design,
    design_sha256: str,
    plant: LoadedSpec | None,
    required: Iterable[str] = DEFAULT_REQUIRED,
) -> Verification:
    """Run every check of docs/method.md §4 / issue 'verify' and assemble the certificate."""
    from maglevctl import __version__
    from maglevctl.io.certificate import build_certificate
    from maglevctl.certify import checks as certify
    from maglevctl.certify import exact

    if design.remote is None:
        raise InputFileError("design file has no /remote: run design-remote first")
    if design.kalman is None:
        raise InputFileError("design file has no /kalman: run design-remote first")
    # The spec the checks rebuild from: the one given, else the design's
    # embedded copy; a hash mismatch of either is a failed model_match, not
    # a reason to stop.
    spec = plant.spec if plant is not None else validate_spec(json.loads(design.plant_json))
    r = design.remote
    checks: dict[str, Any] = {}
    checks["model_match"], fam, loop = _model_match(design, spec, plant)
    A, B = fam.pairs(r.integral)
    Acls = {d: A[d] - B[d] @ r.F for d in sorted(A)}
    T = r.T
    lam = float(np.exp(-2.0 * r.theta * T))
    checks["spectral_radius"] = certify.spectral_radius_check(Acls, lam)

    P = np.linalg.inv(r.X)
    P = 0.5 * (P + P.T)
    source = "P = X^-1 from the design"
    lam_q = exact.decay_factor_lower_bound(r.theta, T)
    # The exact check proves the decrease for the exact A*(d) - B*(d) F of the
    # stored doubles, not for its floating-point rounding.  It is tried on the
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
    checks["lyapunov_float"] = _with_source(certify.lyapunov_check_float(Acls, P, lam), source)
    checks["lyapunov_exact"] = _with_source(exact_check, source)

    probs = dict(zip(r.delays, r.probabilities))
    checks["mean_square"] = certify.mean_square_stability(Acls, probs)
    # Shorter products for many delays (N = 8 has 7): an informational bound never stops the command.
    checks["jsr"] = certify.jsr_bounds(Acls, max_length=certify.jsr_affordable_length(len(Acls), JSR_MAX_LENGTH), P=P)
    checks["observer"] = _observer_entry(design, fam, P if not r.integral else None, 1.0)

    outside = [d for d in sorted({0, spec.sampling.N - 1}) if d not in r.A_star]
    if outside:
        from maglevctl.remote.lifting import augment_integral, lift_dual_rate

        extra = {}
        for d in outside:
            Ad, Bd = lift_dual_rate(loop.A0, loop.B0, spec.sampling.N, d, allow_zero_delay=True)
            if r.integral:
                Ad, Bd = augment_integral(Ad, Bd, r.integrator_map @ fam.C_star)
            extra[d] = Ad - Bd @ r.F
        checks["out_of_grid"] = certify.out_of_grid_radii(extra, P=P)

    cert = build_certificate(
        maglevctl_version=__version__, design_sha256=design_sha256, plant_spec_sha256=design.plant_sha256,
        theta=r.theta, T=T, lam=lam, checks=checks, required=required, lam_checked=lam_q,
    )
    failed = cert["verdict"]["failed_required"]
    return Verification(cert, not failed, failed)


def _independent_lyapunov(Acls: dict[int, Array], lam: float) -> tuple[Array | None, str]:
    """A P found independently of the design, and how: discrete Lyapunov equations first, then (for
    families small enough) an LMI; None if neither passes the float check (a solver failure is a
    status, not an error)."""
    from maglevctl.certify import checks as certify

    try:
        return certify.common_lyapunov_cheap_first(Acls, lam)
    except Exception:  # noqa: BLE001 - any solver failure means "no independent P"
        return None, ""


def _with_source(check: Any, source: str) -> Any:
    from dataclasses import replace

    return replace(check, method=f"{check.method}; {source}")
