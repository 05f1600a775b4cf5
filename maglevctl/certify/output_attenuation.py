"""The deployed (output-feedback) loop's attenuation of the load: proven at nominal per held delay, sampled over the box.

``attenuation`` proves ``||T_zw(d)||_inf < gamma`` for the *state-feedback* loop ``A(d) - B(d) F`` of
the nominal plant, under switching.  The loop as it runs feeds the remote gain the runtime Kalman
predictor's estimate, and the plant differs from the predictor's model.  This check measures the same
quantity on that loop:

* the joint loop ``z+ = M(d; p) z + e(d; p) w`` of the true lifted state and the runtime controller's
  memory (:func:`maglevctl.certify.robust_proof.deployed_loops`, built by certify from the spec; the
  load entering the plant as its ZOH over the period, as in :mod:`maglevctl.certify.offset`), its
  performance output the gaps in metres ``(C* / K3) Psi`` at the period's start (the one
  ``attenuation`` rebuilds), no feedthrough;
* **at the nominal plant, for each delay held** (not under switching): the peak over frequency of
  ``C_z (zI - M(d))^-1 e(d)`` (a floating-point sweep, a lower bound of the H-infinity norm) and a
  **proof** that the H-infinity norm is below ``(1 + m)`` times that peak (the first
  ``m`` of :data:`OUTPUT_ATTENUATION_MARGINS` proved): the
  bounded-real matrix ``[[P - M'PM - C'C, -M'P e], [-e'PM, g^2 - e'P e]]`` exactly positive definite
  (python-flint), ``P`` the stabilising solution of the bounded-real Riccati equation at that bound
  with ``C'C`` raised by a small multiple of the identity (a float candidate; the proof is about the
  joint matrices as formed in floating point);
* **over the uncertainty box, sampled**: a coarser sweep (:data:`SAMPLED_SWEEP_POINTS`) on
  :data:`OUTPUT_ATTENUATION_SAMPLES` seeded draws of the clipped spreads (the Monte Carlo's law), each
  delay held.

Both against the design's ``gamma``.  What it does not prove: the gain under switching delays, or
over the box.  It is informational in the default gate (the deployable design bounds the
state-feedback loop; a design that meets ``gamma`` with the observer is not yet searched for).
"""

from __future__ import annotations

from collections.abc import Sequence
import numpy as np
from scipy.linalg import solve_discrete_are

from maglevctl.certify import exact
from maglevctl.certify.deployed import _exact_blocks, _scaled_identity
from maglevctl.certify.offset import load_loop
from maglevctl.domain.checks import CheckResult
from maglevctl.domain.design import Array, Design
from maglevctl.domain.linalg import SWEEP_POINTS, SWEEP_REFINE_ITERATIONS, frequency_peak
from maglevctl.domain.spec import PlantSpec
from maglevctl.plant.uncertainty import nominal_scenario, sample_scenarios

__all__ = ["OUTPUT_ATTENUATION_MARGINS", "OUTPUT_ATTENUATION_SAMPLES", "OUTPUT_ATTENUATION_SEED",
           "attenuation_output_check"]

#: The proven bound per held delay is the sweep's peak times (1 + the first of these that is proved):
#: room for the sweep's own error (it samples frequencies) and for the Riccati candidate's strictness.
OUTPUT_ATTENUATION_MARGINS = (1e-3, 1e-2, 5e-2)

#: Seeded draws of the spec's spreads the sweep runs on besides the nominal plant.
OUTPUT_ATTENUATION_SAMPLES = 64

#: Their seed (a stream of its own: not robust_sampled's, offset_sampled's or the Monte Carlo's).
OUTPUT_ATTENUATION_SEED = 0xA77E

#: The Riccati candidate's ``C'C`` is raised by each of these times its largest eigenvalue (times the
#: identity), smallest first, so that the bounded-real matrix is strictly, not only semi-, definite at
#: the candidate (too large a one gives the joint states an output of their own whose gain exceeds the
#: bound; too small a one leaves the strictness to rounding).
RICCATI_REGULARISATIONS = (1e-12, 1e-10, 1e-8)

#: Above this joint dimension the proof is not attempted; the sweep still runs.  Each candidate's
#: bounded-real matrix is decided by the ball-arithmetic congruence when it holds and by an exact
#: witness ``v' S v <= 0`` when it does not (certify/exact.py), elimination only when neither decides:
#: an 8-maglev polygon's 100 states cost about 1.5 s per candidate.
OUTPUT_ATTENUATION_EXACT_MAX_DIM = 160


#: The sampled plants' sweep: coarser than the nominal one (whose peak sets the proven bound), as
#: design-remote's scenario check sweeps; a lower bound of the norm either way.
SAMPLED_SWEEP_POINTS = 256
SAMPLED_SWEEP_REFINE = 30


def _peak(M: Array, e: Array, Cz: Array, T: float, points: int = SWEEP_POINTS, refine: int = SWEEP_REFINE_ITERATIONS
          ) -> float | None:
    """The sweep's peak of ``C_z (zI - M)^-1 e``; None when ``M`` is not Schur stable (no finite norm)."""
    if not float(np.max(np.abs(np.linalg.eigvals(M)))) < 1.0:
        return None
    return float(frequency_peak(M, e, Cz, np.zeros((Cz.shape[0], e.shape[1])), T, points, refine)[0])


def _bounded_real_exact(M: Array, e: Array, Cz: Array, bound: float, regularisation: float) -> tuple[bool, str]:
    """Prove ``||C_z (zI - M)^-1 e||_inf < bound`` (M Schur stable is implied): (proved, how it failed)."""
    n = M.shape[0]
    q = Cz.T @ Cz
    q = q + regularisation * max(float(np.linalg.eigvalsh(q)[-1]), 1e-300) * np.eye(n)
    try:
        P = solve_discrete_are(M, e, q, -bound * bound * np.eye(e.shape[1]))
    except (np.linalg.LinAlgError, ValueError) as exc:
        return False, f"no Riccati solution at the bound ({exc})"
    if not np.all(np.isfinite(P)):
        return False, "no Riccati solution at the bound (non-finite)"
    Pq = exact.symmetrise_exact(P)
    Mq, eq, Cq = exact.rationalise(M), exact.rationalise(e), exact.rationalise(Cz)
    g2 = exact.to_fmpq(bound) * exact.to_fmpq(bound)
    MtP = Mq.transpose() * Pq
    k = e.shape[1]
    S = _exact_blocks([[Pq - MtP * Mq - Cq.transpose() * Cq, -(MtP * eq)],
                       [None, _scaled_identity(k, g2) - eq.transpose() * Pq * eq]], [n, k])
    if not exact.is_positive_definite_verdict(S):
        return False, "bounded-real matrix not positive definite (exact)"
    return True, ""


def attenuation_output_check(spec: PlantSpec, design: Design, delays: Sequence[int] | None = None, *,
                             samples: int = OUTPUT_ATTENUATION_SAMPLES, seed: int = OUTPUT_ATTENUATION_SEED
                             ) -> CheckResult:
    """The ``attenuation_output`` check (module docstring): proven at nominal per held delay, sampled over
    the box, against the design's gamma."""
    r = design.remote
    assert r is not None
    if r.gamma is None:
        return CheckResult.failed("design carries no attenuation bound gamma (made before schema 2)",
                                  "output feedback attenuation (not run: no gamma)")
    gamma = float(r.gamma)
    delays = sorted(r.A_star) if delays is None else sorted(delays)
    T = spec.remote_period
    problems: list[str] = []
    M, e, Cz, loop = load_loop(spec, design, nominal_scenario(spec).as_vector(), delays)
    nominal_peak: dict[int, float | None] = {d: _peak(M[d], e[d], Cz, T) for d in delays}
    proven: dict[int, float | None] = {}
    exact_run = loop.dim <= OUTPUT_ATTENUATION_EXACT_MAX_DIM
    for d in delays:
        pk = nominal_peak[d]
        if pk is None:
            problems.append(f"the nominal joint loop with delay {d} held is not Schur stable")
            proven[d] = None
            continue
        if not exact_run:
            proven[d] = None
            continue
        ok, why, bound = False, "", pk
        for margin in OUTPUT_ATTENUATION_MARGINS:
            bound = pk * (1.0 + margin)
            for reg in RICCATI_REGULARISATIONS:
                ok, why = _bounded_real_exact(M[d], e[d], Cz, bound, reg)
                if ok:
                    break
            if ok:
                break
        proven[d] = bound if ok else None
        if not ok:
            problems.append(f"d={d}: no bound up to {bound * 1e3:.4g} mm is proved (last candidate: {why})")
        elif not bound < gamma:
            problems.append(f"d={d}: the deployed loop's proven H-infinity bound {bound * 1e3:.4g} mm exceeds "
                            f"gamma {gamma * 1e3:.4g} mm")
    scenarios = sample_scenarios(spec, samples, seed) if np.any(loop.box.sigma > 0) else []
    worst, worst_name, worst_delay = max((v for v in nominal_peak.values() if v is not None), default=-1.0), \
        "nominal", None
    above, unstable = [], []
    for sc in scenarios:
        Ms, es, Czs, _ = load_loop(spec, design, sc.as_vector(), delays, loop)
        for d in delays:
            pk = _peak(Ms[d], es[d], Czs, T, SAMPLED_SWEEP_POINTS, SAMPLED_SWEEP_REFINE)
            if pk is None:
                unstable.append(f"{sc.name} d={d}")
                continue
            if pk > worst:
                worst, worst_name, worst_delay = pk, sc.name, d
            if pk >= gamma and sc.name not in above:
                above.append(sc.name)
    if unstable:
        problems.append(f"a held delay's joint loop is not stable on {len(unstable)} sampled plant-delay pairs: "
                        + ", ".join(unstable[:4]))
    if above:
        problems.append(f"the deployed loop's peak {worst * 1e3:.4g} mm ({worst_name}, d={worst_delay}) reaches "
                        f"gamma {gamma * 1e3:.4g} mm on {len(above)} of {len(scenarios)} sampled plants")
    proof_words = ("PROVEN (exact) at the nominal plant for each delay held, not under switching: the "
                   "bounded-real matrix [[P - M'PM - C'C, -M'P e], [., g^2 - e'P e]] exactly positive definite "
                   "(python-flint) at g = (1 + m) x the sweep's peak for the first m of "
                   f"{', '.join(f'{m:g}' for m in OUTPUT_ATTENUATION_MARGINS)} that is proved, P from the "
                   "regularised bounded-real Riccati equation (a float candidate)"
                   if exact_run else
                   f"the nominal bound NOT PROVEN (joint dimension {loop.dim} above "
                   f"{OUTPUT_ATTENUATION_EXACT_MAX_DIM}): the floating-point sweep only")
    return CheckResult(
        passed=not problems,
        method=("output feedback (the runtime Kalman predictor with its known-delay update): the joint loop "
                "z+ = M(d; p) z + e(d; p) w of the true lifted state and the runtime controller's memory, the "
                "load w entering as its ZOH over the period, the gaps (C* / K3) Psi [m] as output; "
                + proof_words + "; SAMPLED over the box: the frequency sweep (a lower bound of the H-infinity "
                f"norm) per held delay on {len(scenarios)} seeded draws of the clipped spreads; all against the "
                "design's gamma (which attenuation proves for the nominal state-feedback loop under switching); "
                "not under switching, not proven over the box"),
        tolerances={"margin_rel_first": OUTPUT_ATTENUATION_MARGINS[0], "margin_rel_last": OUTPUT_ATTENUATION_MARGINS[-1],
                    "samples": samples, "seed": seed, "riccati_regularisation_first": RICCATI_REGULARISATIONS[0],
                    "riccati_regularisation_last": RICCATI_REGULARISATIONS[-1]},
        numbers={"gamma": gamma, "nominal_peak_m": nominal_peak, "nominal_proven_bound_m": proven,
                 "proof": "exact" if exact_run else "none", "dimension": loop.dim,
                 "worst_sampled_peak_m": worst if worst >= 0 else None, "worst_scenario": worst_name,
                 "worst_delay": worst_delay, "plants_reaching_gamma": len(above), "plants": len(scenarios),
                 "unstable": unstable, "problems": problems},
    )

