"""Checks of the remote design as deployed: robustness, attenuation, amplitude, the observer in the loop.

Every check here recomputes what it needs from the plant spec and the stored
controllers (the lifted models by the fast-rate simulation of
:mod:`maglevctl.certify.rebuild`, never by design-remote's lifting code) and
only *reads* the design's certificate data (``X``, ``gamma``, ``E_w``,
``alpha``, ``r_max``, ``v_max``, the scenario set) to check it.  The method,
in words, is ``docs/verify.md``.

Notation: ``xi`` is the state the gain acts on (``Psi``, or ``(Psi, s)`` with
integral action), ``A(d), B(d)`` its pair at delay ``d``, ``F`` the gain,
``X`` the design's matrix (``P = X^-1``), ``M = F X``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from flint import fmpq, fmpq_mat

from maglevctl.certify import exact
from maglevctl.certify.checks import (
    FLOAT_LYAPUNOV_MARGIN,
    HOW_EQUATION,
    common_lyapunov_cheap_first,
    lmi_would_run,
    lyapunov_check_float,
    lyapunov_from_equations,
)
from maglevctl.certify.estimator import estimator_coordinates
from maglevctl.certify.gates import MODEL_MATCH_RTOL, rel_diff
from maglevctl.certify.rebuild import SimulatedFamily, simulate_lifted
from maglevctl.certify.robust_proof import fixed_at_nominal, vacuous_reason
from maglevctl.domain.checks import CheckResult
from maglevctl.domain.design import Array, Design, KalmanGains, RemoteController
from maglevctl.domain.linalg import SWEEP_POINTS, frequency_peak, spectral_radius
from maglevctl.domain.spec import PlantSpec
from maglevctl.lifted import stability
from maglevctl.lifted.stability import PRODUCT_LENGTHS, SwitchingStability
from maglevctl.domain.controllers import RemoteControllerState
from maglevctl.domain.linalg import pow2
from maglevctl.plant.uncertainty import (
    axis_corners,
    nominal_scenario,
    one_at_a_time_points,
    perturbed_spec,
    sample_scenarios,
    vector_size,
    scenario_from_vector,
)

__all__ = [
    "ROBUST_SEED",
    "SwitchingStability",
    "switching_stability",
    "ROBUST_SAMPLES",
    "NO_SCHEMA2_REASON",
    "robust_check",
    "attenuation_check",
    "amplitude_check",
    "observer_check",
    "runtime_joint_loops",
    "design_scenarios",
]

#: Seed of verify's own samples of the uncertainty set.  Deliberately unlike
#: any seed a design would use (the design set is also compared sample by
#: sample, see ``overlap_with_design_set``), so the check looks at plants the
#: design never saw.
ROBUST_SEED = 0x7E51F1ED

#: Number of verify's samples (plus the one-at-a-time points): 64 keeps the whole
#: robust check near a second on the rig (one fast-rate rebuild, three
#: eigenvalue problems, three pair products and one Lyapunov check each).
ROBUST_SAMPLES = 64

#: Safety factor on the a-priori rounding bound ``2 n eps |g|'|X||g|`` of a
#: quadratic form evaluated in floating point (amplitude rows): the bound is
#: first order; the factor covers the dropped constants.
QUADRATIC_FORM_ROUNDING_FACTOR = 10.0

#: Relative margin of the floating-point LMI checks on the design scenarios
#: other than the nominal one (whose LMIs are checked exactly): the smallest
#: eigenvalue of the Jacobi-scaled LMI matrix must exceed this times its
#: 2-norm.  The rebuilt scenario matrices carry ~1e-14 relative error, so
#: 1e-10 leaves four decades.
SCENARIO_LMI_MARGIN = 1e-10

#: Reason of a failed attenuation/amplitude check on a design that carries no such certificate.
NO_SCHEMA2_REASON = "design carries no {what} certificate (made before schema 2)"

# --------------------------------------------------------------------------
# shared pieces


def _gain_map(remote: RemoteController) -> Array | None:
    """The integrator map the design's gain acts with (None: no integral action)."""
    return remote.integrator_map if remote.integral else None


def _closed_loops(fam: SimulatedFamily, remote: RemoteController) -> dict[int, Array]:
    A, B = fam.pairs(_gain_map(remote))
    return {d: A[d] - B[d] @ remote.F for d in sorted(A)}


def design_scenarios(spec: PlantSpec, remote: RemoteController) -> list[Any]:
    """The design's scenario set as :class:`maglevctl.plant.uncertainty.Scenario` objects (nominal if none)."""
    if remote.scenarios is None:
        return [nominal_scenario(spec)]
    rows = np.atleast_2d(np.asarray(remote.scenarios, dtype=float))
    names = list(remote.scenario_names) or [f"design-{k}" for k in range(rows.shape[0])]
    return [scenario_from_vector(spec, v, str(name)) for name, v in zip(names, rows)]


def _scenario_family(spec: PlantSpec, design: Design, scenario: Any, delays: Sequence[int]) -> SimulatedFamily:
    return simulate_lifted(perturbed_spec(spec, scenario), design.local, delays)


def _exact_blocks(rows: list[list[fmpq_mat | None]], sizes: list[int]) -> fmpq_mat:
    """Assemble a symmetric block matrix from its upper blocks (None: zero; lower = transpose)."""
    k = len(sizes)
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    total = int(offs[-1])
    out = fmpq_mat(total, total)
    for i in range(k):
        for j in range(i, k):
            blk = rows[i][j]
            if blk is None:
                continue
            for a in range(sizes[i]):
                for b in range(sizes[j]):
                    q = blk[a, b]
                    if q != 0:
                        out[offs[i] + a, offs[j] + b] = q
                        out[offs[j] + b, offs[i] + a] = q
    return out


def _scaled_min_eig(S: Array) -> float:
    """Smallest eigenvalue of a symmetric matrix after power-of-two Jacobi scaling, relative to its norm."""
    S = 0.5 * (S + S.T)
    diag = np.diag(S)
    D = pow2(1.0 / np.sqrt(diag)) if np.all(diag > 0) else np.ones(S.shape[0])
    Ss = S * D[:, None] * D[None, :]
    return float(np.linalg.eigvalsh(Ss)[0] / np.linalg.norm(Ss, 2))


def _scaled_identity(k: int, value: fmpq) -> fmpq_mat:
    out = fmpq_mat(k, k)
    for i in range(k):
        out[i, i] = value
    return out


# --------------------------------------------------------------------------
# robust


#: Scenarios of :func:`robust_check` on which a plant's own Lyapunov function may be looked for by
#: an LMI when the design's P, its products and the Lyapunov-equation candidates do not prove
#: switching stability.  The LMI is a conic solve (seconds on the rig, 14 s at 36 states, refused
#: above LYAPUNOV_LMI_MAX_STATES); a design whose own P fails on more plants than this is not robust
#: by this check's standard, and the rest of its scenarios are judged without the LMI (measured:
#: the rig's deployable designs need an own P on 0 and 1 of 96 scenarios).
ROBUST_OWN_P_BUDGET = 3

def _own_lyapunov(lmi: bool) -> stability.OwnSearch:
    """verify's own-P search: discrete Lyapunov equations, else an independent LMI (if ``lmi``)."""

    def search(Acl: Mapping[int, Array], P: Array) -> tuple[Array | None, bool]:
        try:
            own, how = common_lyapunov_cheap_first(Acl, 1.0, lmi=lmi)
        except Exception:  # noqa: BLE001 - a solver failure means "no certificate found"
            own, how = None, ""
        # the LMI ran unless the equations gave a P first (or it was not allowed, or the family is too large)
        return own, how != HOW_EQUATION and lmi_would_run(P.shape[0], lmi)

    return search


def switching_stability(Acl: Mapping[int, Array], P: Array, own: bool = True,
                        rate: float = 1.0, lmi: bool = True) -> SwitchingStability:
    """:func:`maglevctl.lifted.stability.switching_stability` with verify's own-P search
    (:func:`common_lyapunov_cheap_first`; ``own=False``: only ``P`` and its products)."""
    return stability.switching_stability(Acl, P, rate=rate, own_search=_own_lyapunov(lmi) if own else None)


def robust_check(spec: PlantSpec, design: Design, *, samples: int = ROBUST_SAMPLES,
                 seed: int = ROBUST_SEED) -> CheckResult:
    """SAMPLED, state feedback: the fixed design on verify's own samples of the uncertainty set and its
    one-at-a-time points (face centres of the clipped box, not its vertices).  Check ``robust_sampled``.

    Not a proof over the box (that is :mod:`maglevctl.certify.robust_proof`); the loop is
    ``A(d) - B(d) F`` (the true state fed back), not the loop with the runtime observer.
    With no parameter that moves (every spread 0, or an explicit ``platform.linear_model``) the
    check is vacuous: it fails, with the reason in ``vacuous``.

    For every scenario the lifted family is rebuilt (:func:`simulate_lifted`
    on :func:`maglevctl.plant.uncertainty.perturbed_spec`, the design's local
    controllers and gain fixed) and three things are checked: the spectral
    radius of every closed loop ``A_cl(d)``, of every delay-pair product
    ``A_cl(i) A_cl(j)``, and the decrease of the design's common ``P = X^-1``
    on every ``A_cl(d)`` (:func:`lyapunov_check_float` with factor 1: stability
    under arbitrary switching, with its margin).  A scenario failing any of
    them fails the design.

    Returns
    -------
    CheckResult
        numbers: ``samples``, ``seed``, ``one_at_a_time_points``, ``scenarios_checked``, ``vacuous``,
        ``worst_radius`` / ``worst_radius_scenario``, ``worst_pair_radius`` /
        ``worst_pair`` / ``worst_pair_scenario``, ``worst_contraction`` (largest
        ``||A_cl(d)||_P``), ``overlap_with_design_set`` and ``failures`` (each
        with the scenario's name, factors and mass, its worst radius, worst pair
        and whether ``P`` decreased).
    """
    r = design.remote
    assert r is not None
    mine = sample_scenarios(spec, samples, seed)
    corners = list(one_at_a_time_points(spec))
    vacuous = vacuous_reason(spec)
    P = np.linalg.inv(r.X)
    P = 0.5 * (P + P.T)
    delays = sorted(r.delays)
    worst = {"radius": (-1.0, ""), "pair": (-1.0, "", ()), "contraction": -1.0}
    failures: list[dict[str, Any]] = []
    own_certified: list[str] = []
    product_certified: dict[str, int] = {}
    overlap = 0
    if r.scenarios is not None:
        stored = np.atleast_2d(np.asarray(r.scenarios, dtype=float))
        if stored.shape[1] == vector_size(spec):  # a design made before the spec gained a spread has shorter ones
            overlap = int(sum(bool(np.any(np.all(stored == s.as_vector(), axis=1))) for s in mine))
    searches = 0
    # The LMI is spent on confirming a claim: a deployable design states robustness (its scenario set);
    # a decay-rate design does not, and is judged on its P, their products and the equations alone.
    budget = ROBUST_OWN_P_BUDGET if r.gamma is not None else 0
    for sc in mine + corners:
        fam = _scenario_family(spec, design, sc, delays)
        Acl = _closed_loops(fam, r)
        can_search = searches < budget
        st = switching_stability(Acl, P, lmi=can_search)
        needs_own = st.product_length is None and st.worst < 1.0
        searches += int(st.own_lmi_tried)
        radii, pairs, lyap = st.radii, st.pairs, st.lyapunov
        contraction = max(lyap["contraction"].values())
        d_worst = max(radii, key=radii.get)
        if radii[d_worst] > worst["radius"][0]:
            worst["radius"] = (radii[d_worst], sc.name)
        if pairs:
            p_worst = max(pairs, key=pairs.get)
            if pairs[p_worst] > worst["pair"][0]:
                worst["pair"] = (pairs[p_worst], sc.name, p_worst)
        worst["contraction"] = max(worst["contraction"], contraction)
        if st.own_P is not None:
            own_certified.append(sc.name)
        elif st.product_length is not None and st.product_length > 1:
            product_certified[sc.name] = st.product_length
        ok = st.passed
        if not ok:
            failures.append({
                "scenario": sc.name,
                "factors": dict(sc.factors),
                "mass": sc.mass,
                **({} if sc.position is None else {"position_offsets_m": sc.position.tolist()}),
                **({} if sc.T0 is None else {"T0_factor": sc.T0}),
                "worst_radius": radii[d_worst], "worst_radius_delay": d_worst,
                "worst_pair_radius": max(pairs.values()) if pairs else None,
                "worst_pair": list(max(pairs, key=pairs.get)) if pairs else None,
                "P_decreases": lyap.passed,
                "own_P": None if not needs_own else ("none found" if can_search else
                                                     f"none from Lyapunov equations; LMI not tried (budget of "
                                                     f"{budget} spent)"),
            })
    # Worst first, so the summary's first lines are the plants that diverge.
    failures.sort(key=lambda f: (-max(f["worst_radius"], f["worst_pair_radius"] or 0.0), f["scenario"]))
    return CheckResult(
        passed=not failures and vacuous is None,
        method=(("VACUOUS (" + vacuous + "); " if vacuous else "")
                + f"SAMPLED, state feedback A(d) - B(d) F, over a sample of the set (not a proof over the box): "
                f"{samples} seeded samples (seed {seed}) of the spec's clipped-normal spreads and the "
                f"{len(corners)} one-at-a-time points (one parameter at +/-3 sigma: face centres of the clipped "
                f"box, not its vertices); per scenario the lifted family rebuilt by fast-rate simulation "
                "with the design's local controllers and F fixed; rho(A_cl(d)) per delay, rho(A_cl(i) A_cl(j)) "
                "per delay pair, and a Lyapunov function decreasing on every A_cl(d) (float check, factor 1): "
                "the design's P = X^-1; where it does not decrease, the P-norm of every product of up to "
                f"{PRODUCT_LENGTHS} closed loops below 1 (a joint-spectral-radius bound; listed in "
                "product_norm_certified with the length); else the scenario's own P from discrete "
                f"Lyapunov equations or an independent LMI (listed in own_P_certified; the LMI on at most "
                f"{budget} scenarios: {ROBUST_OWN_P_BUDGET} for a deployable design, 0 for a decay-rate one)"),
        tolerances={"margin_rel": lyap.tolerances["margin_rel"]},
        numbers={
            "samples": samples, "seed": seed, "one_at_a_time_points": len(corners),
            "scenarios_checked": len(mine) + len(corners), "vacuous": vacuous,
            "worst_radius": worst["radius"][0], "worst_radius_scenario": worst["radius"][1],
            "worst_pair_radius": worst["pair"][0] if pairs else None,
            "worst_pair": list(worst["pair"][2]) if pairs else None,
            "worst_pair_scenario": worst["pair"][1] if pairs else None,
            "worst_contraction": worst["contraction"],
            "overlap_with_design_set": overlap,
            "fixed_at_nominal": fixed_at_nominal(spec),
            "design_P_certified": (len(mine) + len(corners) - len(own_certified) - len(product_certified)
                                   - len(failures)),
            "product_norm_certified": product_certified,
            "own_P_certified": own_certified,
            "own_P_lmi_solves": searches, "own_P_budget": budget,
            "failures": failures,
        },
    )


# --------------------------------------------------------------------------
# attenuation


def _load_column(remote: RemoteController) -> int | None:
    return remote.w_names.index("load") if "load" in remote.w_names else None


def _brl_exact(A: Array, B: Array, F: Array, X: Array, E: Array, Cz: Array, D: Array,
               gamma: float) -> exact.ExactPDResult:
    """Exact test of the dual bounded-real matrix (module docstring of ``docs/verify.md``).

    The design's X certifies the bounded-real inequality in the form with
    (I, gamma^2) in the last two diagonal blocks; congruence by
    diag(I, I, I, I) / sqrt(gamma) turns that into this (gamma I, gamma I) form
    with X / gamma, which is what is tested (the division is exact in rationals).
    """
    g = exact.to_fmpq(gamma)
    Xq = exact.symmetrise_exact(X) * (fmpq(1) / g)
    Aq, Bq, Fq = exact.rationalise(A), exact.rationalise(B), exact.rationalise(F)
    AclX = Aq * Xq - Bq * (Fq * Xq)
    Eq, Czq, Dq = exact.rationalise(E), exact.rationalise(Cz), exact.rationalise(D)
    n, nw, nz = X.shape[0], E.shape[1], Cz.shape[0]
    S = _exact_blocks(
        [[Xq, AclX, Eq, None],
         [None, Xq, None, Xq * Czq.transpose()],
         [None, None, _scaled_identity(nw, g), Dq.transpose()],
         [None, None, None, _scaled_identity(nz, g)]],
        [n, n, nw, nz],
    )
    return exact.is_positive_definite_exact(S)


def _brl_float(Acl: Array, X: Array, E: Array, Cz: Array, D: Array, gamma: float) -> float:
    """:func:`_brl_exact`'s matrix (with X / gamma) in floating point: its smallest scaled eigenvalue."""
    X = X / gamma
    n, nw, nz = X.shape[0], E.shape[1], Cz.shape[0]
    AclX = Acl @ X
    S = np.block([
        [X, AclX, E, np.zeros((n, nz))],
        [AclX.T, X, np.zeros((n, nw)), X @ Cz.T],
        [E.T, np.zeros((nw, n)), gamma * np.eye(nw), D.T],
        [np.zeros((nz, n)), Cz @ X, D, gamma * np.eye(nz)],
    ])
    return _scaled_min_eig(S)


def _with_scenario_load(remote: RemoteController, E_w: Array, fam: SimulatedFamily) -> Array:
    """E_w with its load column replaced by the scenario's own (other channels as stored)."""
    k = _load_column(remote)
    if k is None:
        return E_w
    E = E_w.copy()
    E[:, k] = fam.load_input(_gain_map(remote))
    return E


def _missing_certificate(what: str, fields: Sequence[str], remote: RemoteController) -> CheckResult | None:
    absent = [f for f in fields if getattr(remote, f, None) is None]
    if not absent:
        return None
    return CheckResult.failed(NO_SCHEMA2_REASON.format(what=what),
                              f"{what} certificate check (not run: design lacks {', '.join(absent)})",
                              missing_fields=absent)


def performance_output(spec: PlantSpec, fam: SimulatedFamily, n_xi: int, n_w: int) -> tuple[Array, Array]:
    """``(C_z, D_zw)`` of the attenuation certificate rebuilt from the spec: the gaps in metres at the
    period's start, ``z = (C* / K3) Psi`` (zero on the integrator states), and no feedthrough."""
    K3 = np.array([a.K3 for a in spec.actuators], dtype=float)
    n = len(K3)
    Cz = np.zeros((n, n_xi))
    Cz[:, :fam.n_psi] = fam.C_star / K3[:, None]
    return Cz, np.zeros((n, n_w))


def attenuation_check(spec: PlantSpec, design: Design, fam: SimulatedFamily) -> CheckResult:
    """The bounded-real certificate ``||T_zw(d)||_inf < gamma``: sweep, load column, exact BRL.

    Parameters
    ----------
    spec : PlantSpec
    design : Design
    fam : SimulatedFamily
        verify's rebuild of the nominal lifted family.

    Returns
    -------
    CheckResult
        numbers: ``gamma``; per delay ``sweep_peak``, ``sweep_peak_omega`` [rad/s] and
        ``dc_gain``; ``load_column_rel_diff`` (stored load column against the
        rebuild); ``brl_exact`` (per delay: the dual BRL matrix exactly positive
        definite) and ``brl_first_nonpositive_index``; ``scenario_brl_min_eig_rel``
        (per design scenario other than nominal, the smallest relative eigenvalue
        of the BRL matrix, worst delay); ``static_offset_bound_m`` (= gamma: the
        offset under the spec's load, in metres, per gap).
    """

    r = design.remote
    assert r is not None
    missing = _missing_certificate("attenuation", ("gamma", "E_w", "C_z", "D_zw"), r)
    if missing is not None:
        return missing
    gamma = float(r.gamma)  # type: ignore[arg-type]
    E, Cz_stored, D_stored = (np.asarray(M, dtype=float) for M in (r.E_w, r.C_z, r.D_zw))
    problems: list[str] = []
    # The performance output is rebuilt, not read: the gaps in metres, y_i / K3_i at the period's start
    # (C* / K3 on Psi, zero on the integrator), with no direct feedthrough of the disturbances.
    Cz, D = performance_output(spec, fam, E.shape[0], E.shape[1])
    for name, stored, mine in (("C_z", Cz_stored, Cz), ("D_zw", D_stored, D)):
        diff = rel_diff(stored, mine) if np.any(mine) else float(np.max(np.abs(stored), initial=0.0))
        if not diff <= MODEL_MATCH_RTOL:
            problems.append(f"stored {name} differs from the one rebuilt from the spec (difference {diff:.3g}); "
                            "the rebuilt one is checked")
    k = _load_column(r)
    load_diff: float | None = None
    if k is None:
        problems.append("E_w has no channel named 'load'")
    else:
        load_diff = rel_diff(E[:, k], fam.load_input(_gain_map(r)))
        if not load_diff <= MODEL_MATCH_RTOL:
            problems.append(f"E_w's load column differs from the rebuilt one (relative difference {load_diff:.3g})")
    A, B = fam.pairs(_gain_map(r))
    peaks, omegas, dc, brl, brl_idx = {}, {}, {}, {}, {}
    for d in sorted(A):
        Acl = A[d] - B[d] @ r.F
        peaks[d], omegas[d], dc[d] = frequency_peak(Acl, E, Cz, D, r.T)
        if not peaks[d] < gamma:
            problems.append(f"frequency sweep at d={d} reaches {peaks[d]:.6g} >= gamma {gamma:.6g}")
        res = _brl_exact(A[d], B[d], r.F, r.X, E, Cz, D, gamma)
        brl[d], brl_idx[d] = res.positive_definite, res.first_nonpositive_index
        if not res.positive_definite:
            problems.append(f"bounded-real matrix at d={d} is not positive definite (exact, pivot {res.first_nonpositive_index})")
    scen: dict[str, float] = {}
    for sc in design_scenarios(spec, r)[1:]:
        sfam = _scenario_family(spec, design, sc, sorted(A))
        As, Bs = sfam.pairs(_gain_map(r))
        Es = _with_scenario_load(r, E, sfam)
        # the scenario's own gaps: its C* carries its sensor gains, so divide by them (K3 with a spread)
        Cz_s, _ = performance_output(perturbed_spec(spec, sc), sfam, E.shape[0], E.shape[1])
        scen[sc.name] = min(_brl_float(As[d] - Bs[d] @ r.F, r.X, Es, Cz_s, D, gamma) for d in sorted(As))
        if not scen[sc.name] > SCENARIO_LMI_MARGIN:
            problems.append(f"bounded-real matrix fails on design scenario {sc.name} (min rel eig {scen[sc.name]:.3g})")
    return CheckResult(
        passed=not problems,
        method=("PROVEN (exact), state feedback A(d) - B(d) F, nominal plant (floating point with a margin on the "
                "design's own scenarios); not the loop with the observer, not over the uncertainty box: "
                "frequency sweep of C_z (zI - A_cl(d))^-1 E_w + D_zw (A_cl from the rebuilt lifted family, E_w "
                f"as stored, C_z, D_zw rebuilt) at {SWEEP_POINTS + 1} frequencies refined by golden section, against gamma; "
                "C_z (the gaps, C* / K3) and D_zw (zero) rebuilt from the spec and compared with the stored ones; "
                "E_w's load column against the fast-rate rebuild; the dual bounded-real matrix "
                "[[X, A X - B M, E_w, 0], [., X, 0, X C_z'], [., ., gamma I, D_zw'], [., ., ., gamma I]] with "
                "M = F X exactly positive definite per delay (python-flint: a ball-arithmetic congruence, else Bareiss); on the other design "
                "scenarios the same matrix in floating point (their own load column) with a margin"),
        tolerances={"load_column_rtol": MODEL_MATCH_RTOL, "scenario_margin_rel": SCENARIO_LMI_MARGIN},
        numbers={"gamma": gamma, "sweep_peak": peaks, "sweep_peak_omega": omegas, "dc_gain": dc,
                 "load_column_rel_diff": load_diff, "brl_exact": brl, "brl_first_nonpositive_index": brl_idx,
                 "scenario_brl_min_eig_rel": scen, "static_offset_bound_m": gamma, "problems": problems},
    )


# --------------------------------------------------------------------------
# amplitude


def loaded_operating_voltage(spec: PlantSpec, design: Design, fam: SimulatedFamily) -> Array:
    """Coil-voltage deviation [V] the loop needs to carry the spec's load in steady state, worst delay.

    The simulator's convention: the amplifier adds the bias ``R_i I0_i`` that
    carries the platform, and ``voltage_limit`` bounds the controller's
    command, a deviation from it.  Under the constant load the closed loop
    settles (for each delay held) at ``xi_ss = (I - A_cl(d))^-1 E_load``, where
    the coil equation gives ``v_i = R_i dI_i`` (currents are the first n states).
    """
    r = design.remote
    assert r is not None
    n = spec.n_actuators
    R = np.array([a.R for a in spec.actuators])
    E = fam.load_input(_gain_map(r))
    worst = np.zeros(n)
    for d, Acl in _closed_loops(fam, r).items():
        xi = np.linalg.solve(np.eye(Acl.shape[0]) - Acl, E)
        worst = np.maximum(worst, np.abs(R * xi[:n]))
    return worst


def _quadratic_rows(G: Array, X: Array) -> tuple[Array, Array]:
    """``g_i X g_i'`` for every row and its a-priori rounding bound."""
    q = np.einsum("ij,jk,ik->i", G, X, G)
    eps = float(np.finfo(float).eps)
    bound = QUADRATIC_FORM_ROUNDING_FACTOR * 2 * X.shape[0] * eps * np.einsum("ij,jk,ik->i", np.abs(G), np.abs(X), np.abs(G))
    return q, bound


def _ellipsoid_exact(A: Array, B: Array, F: Array, X: Array, E: Array, alpha: float) -> exact.ExactPDResult:
    Xq = exact.symmetrise_exact(X)
    AclX = exact.rationalise(A) * Xq - exact.rationalise(B) * (exact.rationalise(F) * Xq)
    a = exact.to_fmpq(alpha)
    n, nw = X.shape[0], E.shape[1]
    S = _exact_blocks(
        [[Xq * (fmpq(1) - a), None, AclX.transpose()],
         [None, _scaled_identity(nw, a), exact.rationalise(E).transpose()],
         [None, None, Xq]],
        [n, nw, n],
    )
    return exact.is_positive_definite_exact(S)


def _ellipsoid_float(Acl: Array, X: Array, E: Array, alpha: float) -> float:
    n, nw = X.shape[0], E.shape[1]
    AclX = Acl @ X
    S = np.block([
        [(1 - alpha) * X, np.zeros((n, nw)), AclX.T],
        [np.zeros((nw, n)), alpha * np.eye(nw), E.T],
        [AclX, E, X],
    ])
    return _scaled_min_eig(S)


def amplitude_check(spec: PlantSpec, design: Design, fam: SimulatedFamily) -> CheckResult:
    """The invariant-ellipsoid certificate: invariance, reference bound, coil-voltage bound, headroom.

    Returns
    -------
    CheckResult
        numbers: ``alpha``; ``ellipsoid_exact`` per delay (nominal, exact) and
        ``scenario_ellipsoid_min_eig_rel`` per other design scenario;
        ``r_max`` with ``r_bound_exact`` (``F_i X F_i' <= r_max_i^2`` exactly) and
        ``r_form`` (``sqrt(F_i X F_i')``); ``v_max`` with ``v_form`` (largest
        ``sqrt((G_j - H_j F)_i X (G_j - H_j F)_i')`` over delays, fast steps and
        design scenarios, per coil), ``v_load_direct`` (largest ``|J_j,i w|``) and
        ``v_bound`` (largest sum of the two on one row: the proven bound, <= v_max); ``voltage_limit``, ``operating_voltage``
        (loaded) and ``headroom`` (their difference, which ``v_max`` must not exceed).
    """
    r = design.remote
    assert r is not None
    missing = _missing_certificate("amplitude", ("alpha", "r_max", "v_max", "E_w"), r)
    if missing is not None:
        return missing
    alpha = float(r.alpha)  # type: ignore[arg-type]
    X = np.asarray(r.X, dtype=float)
    E = np.asarray(r.E_w, dtype=float)
    r_max, v_max = np.asarray(r.r_max, dtype=float), np.asarray(r.v_max, dtype=float)
    n = spec.n_actuators
    problems: list[str] = []
    if not 0.0 < alpha < 1.0:
        problems.append(f"alpha {alpha!r} is not in (0, 1)")
    A, B = fam.pairs(_gain_map(r))
    ell: dict[int, bool] = {}
    for d in sorted(A):
        res = _ellipsoid_exact(A[d], B[d], r.F, X, E, alpha)
        ell[d] = res.positive_definite
        if not res.positive_definite:
            problems.append(f"invariant-ellipsoid matrix at d={d} is not positive definite (exact)")
    # |F_i xi| <= r_max_i on E_P  <=>  F_i X F_i' <= r_max_i^2, exactly.
    Xq, Fq = exact.symmetrise_exact(X), exact.rationalise(r.F)
    FXF = Fq * Xq * Fq.transpose()
    r_ok = [bool(FXF[i, i] <= exact.to_fmpq(float(r_max[i])) ** 2) for i in range(n)]
    r_form = [float(np.sqrt(float(FXF[i, i].p) / float(FXF[i, i].q))) for i in range(n)]
    for i, ok in enumerate(r_ok):
        if not ok:
            problems.append(f"F_{i} X F_{i}' = {r_form[i] ** 2:.6g} exceeds r_max^2 = {r_max[i] ** 2:.6g}")
    n_s = r.integrator_map.shape[0] if r.integral else 0
    # The load's direct effect inside the period, J_j w (|w| <= 1 on E_P), from the fast-rate rebuild's
    # unit-load column; E_w must have no channel but the load, whose direct effect is what is rebuilt.
    k_load = _load_column(r)
    if k_load is None or E.shape[1] != 1:
        problems.append(f"E_w's channels {list(r.w_names)} are not the load alone: the direct effect of a "
                        "channel other than the load is not rebuilt")
    v_form = np.zeros(n)
    v_direct = np.zeros(n)
    v_bound = np.zeros(n)
    scen: dict[str, float] = {}
    scenario_fams = [("nominal", fam)] + [
        (sc.name, _scenario_family(spec, design, sc, sorted(A))) for sc in design_scenarios(spec, r)[1:]]
    for name, sfam in scenario_fams:
        As, Bs = sfam.pairs(_gain_map(r))
        if name != "nominal":
            Es = _with_scenario_load(r, E, sfam)
            scen[name] = min(_ellipsoid_float(As[d] - Bs[d] @ r.F, X, Es, alpha) for d in sorted(As))
            if not scen[name] > SCENARIO_LMI_MARGIN:
                problems.append(f"invariant-ellipsoid matrix fails on design scenario {name} (min rel eig {scen[name]:.3g})")
        for d in sorted(As):
            G, H = sfam.voltage_maps(d, n_s)
            Jw = np.abs(sfam.J[d])
            for j in range(G.shape[0]):
                q, bound = _quadratic_rows(G[j] - H[j] @ r.F, X)
                v_form = np.maximum(v_form, np.sqrt(np.maximum(q, 0.0)))
                v_direct = np.maximum(v_direct, Jw[j])
                v_bound = np.maximum(v_bound, np.sqrt(np.maximum(q, 0.0)) + Jw[j])
                # |v_i| <= sqrt(g X g') + |J_j,i w| on E_P with |w| <= 1: the bound is v_max_i.
                room = v_max - Jw[j]
                for i in np.flatnonzero((room <= 0) | (q + bound > np.maximum(room, 0.0) ** 2)):
                    problems.append(f"coil {spec.actuators[i].name} at d={d}, fast step {j} ({name}): "
                                    f"{np.sqrt(max(q[i], 0.0)):.6g} V + load's direct effect {Jw[j][i]:.6g} V "
                                    f"> v_max {v_max[i]:.6g} V")
    limit = np.array([a.voltage_limit for a in spec.actuators])
    for i in np.flatnonzero(v_max > limit):
        problems.append(f"v_max {v_max[i]:.6g} V of {spec.actuators[i].name} exceeds its voltage_limit "
                        f"{limit[i]:g} V")
    # The steady state under the load lies in E_P (it is reached from rest under w = 1), so the bound
    # above covers it; the loaded operating voltage is reported as a consistency check of that bound.
    v0 = loaded_operating_voltage(spec, design, fam)
    for i in np.flatnonzero(v0 > v_max):
        problems.append(f"the loaded operating voltage {v0[i]:.6g} V of {spec.actuators[i].name} exceeds "
                        f"v_max {v_max[i]:.6g} V")
    headroom = limit - v0
    return CheckResult(
        passed=not problems,
        method=("PROVEN (exact), state feedback A(d) - B(d) F, nominal plant (floating point with a margin on the "
                "design's own scenarios); not the loop with the observer, not over the uncertainty box: "
                "invariant ellipsoid {xi' X^-1 xi <= 1}: [[(1 - alpha) X, 0, (A X - B M)'], [0, alpha I, E_w'], "
                "[A X - B M, E_w, X]] exactly positive definite per delay (nominal, rebuilt pairs, M = F X), in "
                "floating point with a margin on the other design scenarios; F_i X F_i' <= r_max_i^2 exactly; "
                "coil voltages v_j = (G_j - H_j F) xi at every fast step, G_j, H_j from the fast-rate rebuild, "
                "sqrt((G_j - H_j F)_i X (G_j - H_j F)_i' + rounding bound) + |J_j,i w| <= v_max_i with J_j the "
                "load's direct effect inside the period (the rebuild's unit-load column, |w| <= 1), v_max <= "
                "voltage_limit; the loaded steady-state voltage R dI (worst delay) is checked to lie within v_max"),
        tolerances={"scenario_margin_rel": SCENARIO_LMI_MARGIN,
                    "quadratic_form_rounding_factor": QUADRATIC_FORM_ROUNDING_FACTOR},
        numbers={"alpha": alpha, "ellipsoid_exact": ell, "scenario_ellipsoid_min_eig_rel": scen,
                 "r_max": r_max, "r_form": r_form, "r_bound_exact": r_ok, "v_max": v_max, "v_form": v_form,
                 "v_load_direct": v_direct, "v_bound": v_bound,
                 "voltage_limit": limit, "operating_voltage": v0, "headroom": headroom, "problems": problems},
    )


# --------------------------------------------------------------------------
# observer


def _runtime_state_fields(state: Any) -> list[str]:
    """The array fields of the runtime controller's state (its memory between periods), in field order."""
    return [f.name for f in dataclasses.fields(state) if isinstance(getattr(state, f.name), np.ndarray)]


def runtime_joint_loops(remote: RemoteController, kalman: KalmanGains, A: Mapping[int, Array],
                        B: Mapping[int, Array], C: Array) -> tuple[dict[int, Array], list[str], list[int]]:
    """Joint transition of the lifted plant and the runtime controller, one matrix per delay.

    The state is ``(Psi_k, q_k)``: the true lifted state and the runtime
    controller's memory after its update at period k
    (:class:`maglevctl.domain.controllers.RemoteControllerState`: its array
    fields, e.g. the estimate, the reference it sent and the integrator).
    One period with delay ``d = d_k``: the plant moves with the reference the
    controller sent, ``Psi_{k+1} = A(d) Psi_k + B(d) r_k`` (``r_k`` is its
    field ``r_prev``), and the controller runs its own step on
    ``y_{k+1} = C Psi_{k+1}`` with ``d_prev = d`` (the bus reveals ``d_k`` at
    ``k + 1``).  The transition depends on ``d_k`` alone, so this family
    covers every sequence, hence every pair ``(d_k, d_{k-1})``.  The matrices
    are obtained by running the runtime's ``step`` on unit states (it is
    linear): the observer's equations come from the runtime and the design's
    Kalman gains only.

    Returns
    -------
    loops : dict[int, ndarray]
    fields : list[str]
        The runtime state fields, in the order they follow ``Psi``.
    sizes : list[int]
    """
    probe = RemoteControllerState(remote, kalman)
    fields = _runtime_state_fields(probe)
    sizes = [int(getattr(probe, f).size) for f in fields]
    if "r_prev" not in fields:
        raise ValueError("the runtime controller keeps no r_prev: the joint loop cannot be formed")
    n_psi = C.shape[1]
    dim = n_psi + sum(sizes)
    offs = np.concatenate([[n_psi], n_psi + np.cumsum(sizes)]).astype(int)
    loops: dict[int, Array] = {}
    for d in sorted(A):
        M = np.zeros((dim, dim))
        for col in range(dim):
            z = np.zeros(dim)
            z[col] = 1.0
            st = RemoteControllerState(remote, kalman, **{f: z[offs[k]:offs[k + 1]].copy() for k, f in enumerate(fields)})
            psi_next = A[d] @ z[:n_psi] + B[d] @ st.r_prev
            st.step(C @ psi_next, d)
            M[:, col] = np.concatenate([psi_next] + [np.asarray(getattr(st, f), dtype=float).ravel() for f in fields])
        loops[d] = M
    return loops, fields, sizes


#: Largest joint-loop dimension whose Lyapunov decrease is proved in exact
#: arithmetic.  The candidate composed from X^-1 carries entries of hundreds
#: of bits; forming ``P - M'PM`` exactly and proving it positive definite by the
#: ball-arithmetic congruence (certify/exact.py) took 2.5 s for the three delays
#: at 100 states (an 8-maglev polygon) and 3.1 s at 144 (12 maglevs), against
#: minutes for the fraction-free elimination alone, which now runs only when the
#: congruence cannot decide.  Above it the decrease is checked in floating point
#: with the margin of lyapunov_check_float, and the method says so.
OBSERVER_EXACT_MAX_DIM = 160

#: Largest block weight tried when composing the observer loop's Lyapunov candidate.
OBSERVER_MAX_WEIGHT = 2.0**60


def _drop_inert(loops: dict[int, Array], fields: list[str], sizes: list[int], n_psi: int
                ) -> tuple[dict[int, Array], list[str], list[int], list[str]]:
    """Remove runtime fields nothing else depends on (e.g. the integrator without integral action).

    Such a field is an output of the loop, not part of it: its columns are zero
    outside its own rows in every delay's matrix.
    """
    keep_idx = list(range(n_psi))
    kept, kept_sizes, inert = [], [], []
    off = n_psi
    for f, k in zip(fields, sizes):
        cols = slice(off, off + k)
        outside = [M[np.r_[0:off, off + k:M.shape[0]], cols] for M in loops.values()]
        if all(not np.any(o) for o in outside):
            inert.append(f)
        else:
            kept.append(f)
            kept_sizes.append(k)
            keep_idx.extend(range(off, off + k))
        off += k
    idx = np.array(keep_idx)
    return {d: M[np.ix_(idx, idx)] for d, M in loops.items()}, kept, kept_sizes, inert


def _composed_candidate(loops: dict[int, Array], T: Array, X: Array, n_xi: int, n_e: int
                        ) -> tuple[fmpq_mat, Array] | None:
    """``T' diag(X^-1, kappa P_e, mu I) T`` with the smallest weights (powers of 4) passing the float check.

    The congruence is formed exactly (rationals): in floating point its
    rounding would spoil the small directions of a matrix this badly scaled.
    Returns the exact ``P`` and the float ``Pt`` in the coordinates ``T``
    (where it passed the float check), or None.
    """
    Tinv = np.linalg.inv(T)
    Mt = {d: T @ M @ Tinv for d, M in loops.items()}
    P1 = np.linalg.inv(X)
    P1 = 0.5 * (P1 + P1.T)
    err = slice(n_xi, n_xi + n_e)
    P2 = common_lyapunov_cheap_first({d: M[err, err] for d, M in Mt.items()}, 1.0)[0]
    if P2 is None:
        return None
    dim = T.shape[0]
    n_delta = dim - n_xi - n_e
    sub = slice(0, n_xi + n_e)
    kappa = 1.0
    while kappa <= OBSERVER_MAX_WEIGHT:
        Q = np.block([[P1, np.zeros((n_xi, n_e))], [np.zeros((n_e, n_xi)), kappa * P2]])
        if lyapunov_check_float({d: M[sub, sub] for d, M in Mt.items()}, Q, 1.0).passed:
            mu = 1.0
            while mu <= OBSERVER_MAX_WEIGHT * kappa:
                Pt = np.block([[Q, np.zeros((n_xi + n_e, n_delta))],
                               [np.zeros((n_delta, n_xi + n_e)), mu * np.eye(n_delta)]])
                if lyapunov_check_float(Mt, Pt, 1.0).passed:
                    Tq = exact.rationalise(T)
                    return exact.symmetrise_exact(Tq.transpose() * exact.symmetrise_exact(Pt) * Tq), Pt
                mu *= 4.0
            return None
        kappa *= 4.0
    return None


def observer_check(design: Design, fam: SimulatedFamily) -> CheckResult:
    """The output-feedback loop (lifted plant, Kalman predictor, F) under switching delays.

    Per delay the spectral radius of the joint loop (:func:`runtime_joint_loops`)
    and of every pair product; a common Lyapunov matrix from discrete
    Lyapunov equations (balanced; float-checked on the whole family) whose
    decrease ``P - M(d)' P M(d) > 0`` is then proved exactly (python-flint) for
    the joint matrices as formed in floating point.

    Returns
    -------
    CheckResult
        numbers: ``radii``, ``pair_radii`` (``"i,j"`` -> rho(M(i) M(j))),
        ``estimator_radii`` (the joint loop with ``F = 0`` restricted to the
        estimation error: rho of the joint matrix with the plant driven by the
        estimate error only, reported for reading), ``state_fields``,
        ``dimension``, ``switching_certified`` (exact), ``decrease_exact`` per
        delay, ``p_positive_definite``, ``p_sha256``.
    """
    r, k = design.remote, design.kalman
    assert r is not None and k is not None
    A, B = fam.A_star, fam.B_star
    loops, fields, sizes = runtime_joint_loops(r, k, A, B, fam.C_star)
    loops, fields, sizes, inert = _drop_inert(loops, fields, sizes, fam.n_psi)
    delays = sorted(loops)
    radii = {d: spectral_radius(M) for d, M in loops.items()}
    pair_radii = {f"{i},{j}": spectral_radius(loops[i] @ loops[j]) for i in delays for j in delays if i < j}
    n_psi = fam.n_psi
    # The estimation error alone: e+ = (I - L C) A e with the design's gains, as the runtime predicts.
    est = {d: spectral_radius((np.eye(n_psi) - k.L[d] @ k.C) @ r.A_star[d]) for d in delays}
    stable = max(radii.values()) < 1.0 and all(v < 1.0 for v in pair_radii.values())
    P, how = None, ""
    float_family, float_P = None, None  # where the float check runs (the proof above the exact size)
    if stable:
        coords = estimator_coordinates(r, fam.C_star, fields, sizes)
        got = None
        if coords is not None:
            T, n_e = coords
            got = _composed_candidate(loops, T, np.asarray(r.X, dtype=float), r.X.shape[0], n_e)
        if got is not None:
            P, float_P = got
            Tinv = np.linalg.inv(T)
            float_family = {d: T @ M @ Tinv for d, M in loops.items()}
            how = "T' diag(X^-1, kappa P_e, mu I) T in coordinates (xi, e, delta)"
        else:
            Pf = lyapunov_from_equations(loops, 1.0)
            if Pf is not None:
                P, float_P, float_family = exact.prepare_lyapunov_matrix(Pf), Pf, loops
                how = "discrete Lyapunov equations"
    decrease: dict[int, bool] = {}
    p_pd, p_sha = False, None
    dim = n_psi + sum(sizes)
    proof = "exact" if dim <= OBSERVER_EXACT_MAX_DIM else "float"
    if P is not None and proof == "exact":
        Pq = P
        p_res = exact.is_positive_definite_exact(Pq)
        p_pd, p_sha = p_res.positive_definite, exact.exact_matrix_sha256(Pq)
        for d in delays:
            decrease[d] = exact.lyapunov_decrease_exact(loops[d], Pq, 1, p_result=p_res).passed
    elif P is not None:
        # In the coordinates the candidate was built in: mapped back in floating point, its
        # badly scaled directions would drown in rounding (the reason the exact route maps exactly).
        res = lyapunov_check_float(float_family, float_P, 1.0)
        p_pd = res["p_min_eig_rel"] > res.tolerances["margin_rel"]
        decrease = {d: v > max(res.tolerances["margin_rel"], res["rounding_bound_rel"][d])
                    for d, v in res["decrease_min_eig_rel"].items()}
    certified = P is not None and p_pd and all(decrease.values())
    return CheckResult(
        passed=stable and certified,
        method=(("PROVEN (exact)" if proof == "exact" else "floating point with a margin")
                + ", output feedback (runtime Kalman predictor), nominal plant, arbitrary delay switching, "
                "stability only: joint state (Psi, runtime controller memory " + ", ".join(fields) + ") after the controller's "
                "update; one period with delay d: plant by the rebuilt A*(d), B*(d) with the reference sent, "
                "then the runtime RemoteControllerState.step with the Kalman gain of that (the previous) "
                "period's delay; matrices by probing the runtime with unit states; radii per delay and per "
                "delay pair by eigvals; a common Lyapunov matrix proposed (composed from X^-1 and the "
                "error dynamics' own, or from discrete Lyapunov equations), its decrease P - M(d)' P M(d) > 0 "
                + ("proved in exact rational arithmetic" if proof == "exact" else
                   f"checked in floating point with a margin (joint loop of {dim} states > "
                   f"{OBSERVER_EXACT_MAX_DIM}: the exact proof too costly)")),
        tolerances={} if proof == "exact" else {"margin_rel": FLOAT_LYAPUNOV_MARGIN},
        numbers={"radii": radii, "pair_radii": pair_radii, "estimator_radii": est, "state_fields": fields,
                 "inert_fields": inert, "candidate": how, "dimension": dim, "proof": proof, "switching_certified": certified, "decrease_exact": decrease,
                 "p_positive_definite": p_pd, "p_sha256": p_sha},
    )
