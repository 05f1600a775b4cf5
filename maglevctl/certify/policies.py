"""verify's checks for the delay policies, the mean-square objective and the delay-dependent certificate.

Called by :func:`maglevctl.certify.stage.verify_design` with matrices it has
rebuilt from the spec; nothing design-remote computed is believed except as a
proposal of a Lyapunov matrix (docs/policies.md).

* ``late_packet`` (buffered policy): the dropout mode ``A_late`` is rebuilt
  and compared with the stored one; the two modes (on time at d_max with
  probability 1 - p, late with p, p the checked late probability) must be
  mean-square stable: the spectral radius of the second-moment map below 1,
  and *exactly*: a P from the mean-square Lyapunov equation
  ``P = sum p_m Acl_m' P Acl_m + I`` is checked in rational arithmetic to
  satisfy ``P - sum p_m Acl_m' P Acl_m > 0``.  The largest late probability
  the design tolerates is reported.
* ``mean_square_exact`` (mean-square objective): ``lam P - sum_d p_d
  Acl(d)' P Acl(d) > 0`` exactly, lam the rational lower bound of
  ``exp(-2 theta T)``, P = X^-1 of the design (or, if that fails, the
  solution of the mean-square Lyapunov equation at lam).
* ``lyapunov_delay_dependent`` (delay-dependent certificate): ``P_i > 0`` and
  ``lam P_i - Acl(i)' P_j Acl(i) > 0`` exactly for every pair (i, j),
  P_d = X_delay[d]^-1.
"""

from __future__ import annotations

from collections.abc import Mapping
from fractions import Fraction
from typing import Any

import numpy as np

from maglevctl.certify import exact
from maglevctl.certify.gates import DEFAULT_REQUIRED, STATE_FEEDBACK_REQUIRED
from maglevctl.domain.checks import CheckResult
from maglevctl.domain.design import Array, RemoteController
from maglevctl.lifted.modes import (
    checked_late_probability,
    design_modes,
    late_key,
    late_pair,
    late_pair_augmented,
)
from maglevctl.lifted.stability import mean_square_stability

#: Stored and rebuilt dropout modes must agree to this relative tolerance (same formula, same doubles
#: up to rounding; as certify.gates.MODEL_MATCH_RTOL).
LATE_MATCH_RTOL = 1e-9

#: The tolerated late probability is bisected to this absolute resolution.
LATE_TOLERANCE_RESOLUTION = 1e-3

#: Largest mean-square Lyapunov equation solved densely ((n^2)^2 entries): 40 states is a 1600 x 1600
#: system, well under a second; above, the exact mean-square check needs the design's own P.
MS_EQUATION_MAX_STATES = 40


def required_for(r: RemoteController, required: tuple[str, ...], late_probability: float = 0.0
                 ) -> tuple[str, ...]:
    """The gate of this design: a named gate (the deployed default or the state-feedback one) with the
    checks its policy, objective and certificate need instead of the worst-case common-P ones; any other
    ``--require`` is kept as given.  ``late_probability`` is the spec's ``network.late_probability``:
    a gridded design whose spec has late packets needs ``late_packet`` too, which it fails (the gridded
    policy does not model a packet later than the largest delay)."""
    if tuple(required) not in (tuple(DEFAULT_REQUIRED), tuple(STATE_FEEDBACK_REQUIRED)):
        return tuple(required)
    out = list(required)
    if r.policy == "gridded" and late_probability > 0:
        out.append("late_packet")
    if r.objective == "mean-square":
        # theta is a mean-square rate: no per-delay radius or common P is claimed (fallback measures in it).
        out = [c for c in out if c not in ("spectral_radius", "lyapunov_exact", "fallback")] + ["mean_square_exact"]
    if r.certificate == "delay-dependent":
        out = [c for c in out if c not in ("lyapunov_exact", "fallback")] + ["lyapunov_delay_dependent"]
    if r.policy == "buffered":
        out.append("late_packet")
    return tuple(out)


def _sym(M: Array) -> Array:
    return 0.5 * (M + M.T)


def mean_square_equation(Acls: Mapping[int, Array], probs: Mapping[int, float], lam: float) -> Array | None:
    """P solving ``P = sum_m (p_m / lam) Acl_m' P Acl_m + I`` (dense), or None if too large / singular / not PD."""
    mats = [(float(probs[m]), A) for m, A in Acls.items() if probs[m] > 0]
    n = mats[0][1].shape[0]
    if n > MS_EQUATION_MAX_STATES:
        return None
    K = sum((p / lam) * np.kron(A.T, A.T) for p, A in mats)
    try:
        vecP = np.linalg.solve(np.eye(n * n) - K, np.eye(n).ravel())
    except np.linalg.LinAlgError:
        return None
    P = _sym(vecP.reshape(n, n))
    if not np.all(np.isfinite(P)) or np.linalg.eigvalsh(P)[0] <= 0:
        return None
    return P


def mean_square_exact(Acls_exact: Mapping[int, Any], probs: Mapping[int, float], P: Array,
                      lam: Fraction | float) -> dict[str, Any]:
    """Exactly decide ``P > 0`` and ``lam P - sum_m p_m Acl_m' P Acl_m > 0`` (p_m the exact values of the doubles)."""
    Pq = exact.prepare_lyapunov_matrix(np.asarray(P, dtype=np.float64))
    p_res = exact.is_positive_definite_exact(Pq)
    lam_q = exact.to_fmpq(lam)
    S = Pq * lam_q
    for m in sorted(Acls_exact):
        if probs[m] == 0:
            continue
        A = Acls_exact[m]
        S = S - (A.transpose() * Pq * A) * exact.to_fmpq(probs[m])
    dec = exact.is_positive_definite_exact(S)
    return {"p_positive_definite": p_res.positive_definite, "decrease_positive_definite": dec.positive_definite,
            "decrease_first_nonpositive_index": dec.first_nonpositive_index,
            "lam_exact": f"{lam_q.p}/{lam_q.q}", "p_sha256": exact.exact_matrix_sha256(Pq),
            "passed": bool(p_res.positive_definite and dec.positive_definite)}


def _second_moment_radius(Acls: Mapping[int, Array], probs: Mapping[int, float]) -> float:
    return float(mean_square_stability(Acls, probs)["spectral_radius"])


def gridded_late_check(late_probability: float, d_max: int) -> dict[str, Any]:
    """A gridded design under a spec with late packets: not modelled, so it fails, naming the share."""
    reason = (f"network.late_probability {late_probability:g}: packets later than the largest delay "
              f"d_max = {d_max} are not modelled by the gridded policy (which applies every reference on "
              "arrival within the period); design with network.policy: buffered, whose dropout mode is "
              "designed and verified")
    return {"passed": False,
            "method": "NOT MODELLED: the gridded policy has no mode for a packet later than the largest delay",
            "tolerances": {},
            "numbers": {"reason": reason, "late_probability_spec": float(late_probability), "problems": [reason]}}


def late_packet_check(r: RemoteController, fam: Any, Acl_on_time: Array, Acl_on_time_exact: Any,
                      late_probability: float) -> dict[str, Any]:
    """The buffered policy's dropout mode: rebuilt, mean-square stable with the on-time mode, exactly."""
    d = max(fam.A_star)
    problems: list[str] = []
    A_late, B_late = late_pair(fam.A_star[d], fam.B_star[d])
    if r.A_late is None or r.B_late is None:
        problems.append("the design has no stored dropout mode (remote/A_late, remote/B_late)")
    else:
        diff = float(np.max(np.abs(r.A_late - A_late)) / max(float(np.max(np.abs(A_late))), 1e-300))
        if not (r.A_late.shape == A_late.shape and diff <= LATE_MATCH_RTOL and not np.any(r.B_late)):
            problems.append(f"stored dropout mode differs from the rebuilt one (relative difference {diff:.3g})")
    C_s = (r.integrator_map @ fam.C_star) if r.integral else None
    A_g, B_g = late_pair_augmented(fam.A_star[d], fam.B_star[d], C_s)
    Acl_late = A_g - B_g @ r.F  # B_g = 0: the gain does not act in a late period
    k = late_key(r.N)
    p = checked_late_probability(late_probability)
    modes = {d: Acl_on_time, k: Acl_late}
    probs = {d: 1.0 - p, k: p}
    rho = _second_moment_radius(modes, probs)
    P = mean_square_equation(modes, probs, 1.0)
    exact_res = None
    if P is not None:
        exact_res = mean_square_exact({d: Acl_on_time_exact, k: exact.rationalise(Acl_late)}, probs, P, 1)
    # Largest late probability still mean-square stable (rho is increasing in p here: the late mode
    # holds the reference, so more dropouts never help); bisected, reported only.
    lo, hi = 0.0, 1.0
    if rho < 1.0:
        lo = p
        while hi - lo > LATE_TOLERANCE_RESOLUTION:
            mid = 0.5 * (lo + hi)
            if _second_moment_radius(modes, {d: 1.0 - mid, k: mid}) < 1.0:
                lo = mid
            else:
                hi = mid
    passed = not problems and rho < 1.0 and exact_res is not None and exact_res["passed"]
    if exact_res is None:
        problems.append("no mean-square Lyapunov matrix for the exact check (equation singular or too large)")
    return {
        "passed": bool(passed),
        "method": "dropout mode rebuilt (previous reference held for the period) and compared; modes d_max "
                  "(1 - p) and late (p) i.i.d.: spectral radius of sum p_m kron(Acl_m, Acl_m) < 1, and "
                  "P = sum p_m Acl_m' P Acl_m + I checked exactly (P - sum p_m Acl_m' P Acl_m > 0, rational)",
        "tolerances": {"late_match_rtol": LATE_MATCH_RTOL, "late_probability_resolution": LATE_TOLERANCE_RESOLUTION},
        "numbers": {"late_probability_spec": float(late_probability), "late_probability_checked": p,
                    "late_key": k, "second_moment_radius": rho, "exact": exact_res,
                    "late_probability_tolerated": lo, "problems": problems},
    }


def mean_square_exact_check(r: RemoteController, modes: Mapping[int, Array], modes_exact: Mapping[int, Any],
                            probs: Mapping[int, float], T: float) -> dict[str, Any]:
    """The mean-square objective's claim: decay of E[Psi' P Psi] by exp(-2 theta T), exactly."""
    lam_q = exact.decay_factor_lower_bound(r.theta, T)
    rho = _second_moment_radius(modes, probs)
    P = _sym(np.linalg.inv(r.X))
    source = "P = X^-1 from the design"
    res = mean_square_exact(modes_exact, probs, P, lam_q)
    if not res["passed"]:
        alt = mean_square_equation(modes, probs, float(lam_q))
        if alt is not None:
            alt_res = mean_square_exact(modes_exact, probs, alt, lam_q)
            if alt_res["passed"]:
                res, source = alt_res, "P from the mean-square Lyapunov equation at lam (X^-1 failed)"
    rate = float(-np.log(rho) / (2.0 * T)) if rho > 0 else float("inf")
    return {
        "passed": bool(res["passed"]),
        "method": "exact rational check of lam P - sum_d p_d Acl(d)' P Acl(d) > 0 and P > 0, lam a rational "
                  f"lower bound of exp(-2 theta T); {source}; the true mean-square rate from the spectral "
                  "radius of the second-moment map",
        "tolerances": {},
        "numbers": {"theta_claimed": r.theta, "probabilities": {str(k): v for k, v in sorted(probs.items())},
                    "second_moment_radius": rho, "mean_square_rate": rate, "exact": res},
    }


def delay_dependent_check(r: RemoteController, Acls: Mapping[int, Array], Acls_exact: Mapping[int, Any],
                          T: float) -> dict[str, Any]:
    """The delay-dependent certificate: P_i > 0 and lam P_i - Acl(i)' P_j Acl(i) > 0 for every pair, exactly."""
    lam_q = exact.to_fmpq(exact.decay_factor_lower_bound(r.theta, T))
    problems: list[str] = []
    if set(r.X_delay) != set(Acls):
        problems.append(f"X_delay given for delays {sorted(r.X_delay)}, the design has {sorted(Acls)}")
        return {"passed": False, "method": "delay-dependent certificate", "tolerances": {},
                "numbers": {"problems": problems}}
    Pq, pd = {}, {}
    for d in sorted(Acls):
        Pq[d] = exact.prepare_lyapunov_matrix(_sym(np.linalg.inv(r.X_delay[d])))
        pd[str(d)] = exact.is_positive_definite_exact(Pq[d]).positive_definite
    pairs: dict[str, bool] = {}
    lam_f = float(Fraction(int(lam_q.p), int(lam_q.q)))
    contraction: dict[str, float] = {}
    for i in sorted(Acls):
        A = Acls_exact[i]
        At = A.transpose()
        for j in sorted(Acls):
            S = Pq[i] * lam_q - At * Pq[j] * A
            pairs[f"{i},{j}"] = exact.is_positive_definite_exact(S).positive_definite
            Pi, Pj = _sym(np.linalg.inv(r.X_delay[i])), _sym(np.linalg.inv(r.X_delay[j]))
            ev = np.linalg.eigvals(np.linalg.solve(Pi, Acls[i].T @ Pj @ Acls[i]))
            contraction[f"{i},{j}"] = float(np.sqrt(np.max(np.abs(ev))))
    passed = not problems and all(pd.values()) and all(pairs.values())
    return {
        "passed": bool(passed),
        "method": "exact rational arithmetic on the stored doubles: P_d = X_delay[d]^-1 symmetrised exactly, "
                  "P_d > 0 and lam P_i - Acl(i)' P_j Acl(i) > 0 for every delay pair (i, j) (a ball-arithmetic "
                  "congruence, else fraction-free elimination); lam a rational lower bound of exp(-2 theta T)",
        "tolerances": {},
        "numbers": {"lam_exact": f"{lam_q.p}/{lam_q.q}", "lam": lam_f, "p_positive_definite": pd,
                    "pair_decrease_positive_definite": pairs, "pair_contraction_float": contraction,
                    "problems": problems},
    }


def policy_checks(r: RemoteController, fam: Any, Acls: Mapping[int, Array], Acls_exact: Mapping[int, Any],
                  T: float, spec: Any) -> dict[str, Any]:
    """Every check this design's policy, objective and certificate call for (empty for the defaults)."""
    out: dict[str, Any] = {}
    if r.policy == "buffered":
        d = max(Acls)
        out["late_packet"] = late_packet_check(r, fam, Acls[d], Acls_exact[d], spec.network.late_probability)
    elif spec.network.late_probability > 0:
        out["late_packet"] = gridded_late_check(spec.network.late_probability, max(Acls))
    if r.objective == "mean-square":
        C_s = (r.integrator_map @ fam.C_star) if r.integral else None
        A, B = fam.pairs(r.integrator_map if r.integral else None)
        Am, Bm, pm = design_modes(r, A, B, fam.A_star, fam.B_star, C_s, spec)
        modes = {m: Am[m] - Bm[m] @ r.F for m in Am}
        modes_exact = {m: (Acls_exact[m] if m in Acls_exact else exact.closed_loop_exact(Am[m], Bm[m], r.F))
                       for m in Am}
        out["mean_square_exact"] = mean_square_exact_check(r, modes, modes_exact, pm, T)
    if r.certificate == "delay-dependent":
        out["lyapunov_delay_dependent"] = delay_dependent_check(r, Acls, Acls_exact, T)
    return {name: CheckResult(**entry) for name, entry in out.items()}
