"""The deployed (output-feedback) loop's reference and coil-voltage bounds: proven at nominal per held delay, sampled over the box.

``amplitude`` proves ``|r_i| <= r_max_i`` and ``|v_i| <= v_max_i`` on an invariant ellipsoid of the
*state-feedback* loop ``A(d) - B(d) F`` of the nominal plant.  The loop as it runs sends ``F`` times the
runtime Kalman predictor's estimate, and the plant differs from the predictor's model.  This check bounds
the same amplitudes on that loop:

* the joint loop ``z+ = M(d; p) z + e(d; p) w`` of the true lifted state and the runtime controller's
  memory (:func:`maglevctl.certify.offset.load_loop`, built by certify from the spec; ``w`` the spec's
  load, ``|w| <= 1`` at every period: any persistent load up to the spec's, of either sign);
* its outputs: the reference the remote level sends, ``r = E_r J_q z``, and every coil voltage of the
  period's fast steps, ``v_j = G_j(d) z + J_j(d) w`` (``G_j``, ``J_j`` by stepping the fast closed loop of
  plant and local controllers, ``chi+ = A0 chi + B0 r_j + E0 w``, with the held reference before the
  delay and the new one from it: the load's direct effect inside the period is counted);
* **at the nominal plant, for each delay held** (not under switching): an ellipsoid
  ``E_Y = {z : z' Y^-1 z <= 1}`` with ``Y - M Y M' / (1 - a) - e e' / a > 0``, i.e. the matrix
  ``[[(1 - a) Y, 0, Y M'], [0, a, e'], [M Y, e, Y]]`` **proved positive definite in exact rational
  arithmetic** (python-flint; ``Y`` a float candidate, the reachable-set Lyapunov equation's solution
  with a small strictness term, rounded to :data:`Y_SIGNIFICANT_BITS` bits).  By a Schur complement
  ``V(z+) <= (1 - a) V(z) + a w^2``, so from rest the state stays in ``E_Y`` under every load with
  ``|w| <= 1``, and ``|r_i| <= sqrt(g Y g')``, ``|v_j,i| <= sqrt(g Y g') + |J_j,i|`` (``g`` the row; the
  quadratic forms exact, their square roots rounded up in ball arithmetic).  ``a`` is the one of
  :data:`ALPHAS` with the smallest float bound (relative to ``r_max``, ``v_max``); the proof is about the
  joint matrices as formed in floating point;
* **over the uncertainty box, sampled**: the float bound (the smallest ellipsoid at the nominal
  plant's ``a``, all of :data:`ALPHAS` where that exceeds a limit) on :data:`OUTPUT_AMPLITUDE_SAMPLES`
  seeded draws of the clipped spreads, each delay held.

Both against the design's ``r_max`` and ``v_max`` (which ``amplitude`` proves for the nominal
state-feedback loop under switching).  What it does not prove: the bounds under switching delays, or over
the box.  It is informational in the default gate.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from flint import arb
from scipy.linalg import solve_discrete_lyapunov

from maglevctl.certify import exact
from maglevctl.certify.deployed import _exact_blocks, _scaled_identity
from maglevctl.certify.offset import load_loop, load_parts
from maglevctl.certify.robust_loop import _float_output_map, build_loop
from maglevctl.domain.checks import CheckResult
from maglevctl.domain.design import Array, Design
from maglevctl.domain.spec import PlantSpec
from maglevctl.plant.uncertainty import nominal_scenario, sample_scenarios

__all__ = ["ALPHAS", "OUTPUT_AMPLITUDE_SAMPLES", "OUTPUT_AMPLITUDE_SEED", "amplitude_output_check",
           "amplitude_rows", "ellipsoid_candidate"]

#: Decay shares ``a`` of the ellipsoid tried per held delay (those below ``1 - rho(M)^2``).
ALPHAS = (0.02, 0.05, 0.1, 0.2, 0.3, 0.5)

#: The candidate's strictness term: ``Y`` solves ``Y = M Y M' / (1 - a) + e e' / a + s D``, ``D`` the
#: diagonal of the solution without it plus this share of its largest entry, ``s`` this value.
STRICTNESS = 1e-6

#: ``Y`` is rounded to this many significant bits before the exact proof (smaller integers; any ``Y``
#: that passes is a valid certificate).
Y_SIGNIFICANT_BITS = 40

#: Above this joint dimension the exact proof is not attempted (the float bound still is).
OUTPUT_AMPLITUDE_EXACT_MAX_DIM = 160

#: Seeded draws of the spec's spreads besides the nominal plant, and their own seed.
OUTPUT_AMPLITUDE_SAMPLES = 64
OUTPUT_AMPLITUDE_SEED = 0xA3B1


def _fast_pieces(loop: Any, factors: Array, parts: tuple) -> tuple[Array, Array, Array, Array]:
    """``(A0, B0, E0, Cv)`` at the parameter factors, from :func:`maglevctl.certify.offset.load_parts`'
    ``parts``: the fast closed loop, the load's ZOH over one fast step on ``chi`` and the local
    controllers' output map ``u = Cv chi + Dc r``."""
    (_, A0, B0), E0, _ = parts
    C = _float_output_map(loop, factors)
    Cv = np.hstack([-loop.Dc @ C, loop.Cc])  # the local controllers' output u = Cc xc + Dc (r - C x)
    return A0, B0, E0, Cv


def amplitude_rows(spec: PlantSpec, loop: Any, factors: Array, d: int,
                   pieces: tuple[Array, Array, Array, Array] | None = None) -> tuple[Array, Array, Array]:
    """``(R, G, J)``: the sent reference ``r = R z`` and the coil voltages ``v = G z + J w`` of every fast
    step of a period with delay ``d`` (rows ``j * n + i``), on the joint state ``z`` of
    :func:`maglevctl.certify.offset.load_loop` at the parameter factors (``pieces``: :func:`_fast_pieces`
    at those factors, if the caller has them)."""
    if pieces is None:
        pieces = _fast_pieces(loop, factors, load_parts(spec, loop, factors))
    A0, B0, E0, Cv = pieces
    n, n_chi = loop.n, loop.n_chi
    chi0 = loop.Jp[:n_chi]
    held = loop.Jp[n_chi:n_chi + n]
    new = loop.ErJq
    X, W = chi0.copy(), np.zeros(n_chi)
    G, J = [], []
    for j in range(loop.N):
        Rj = held if j < d else new
        G.append(Cv @ X + loop.Dc @ Rj)
        J.append(Cv @ W)
        X, W = A0 @ X + B0 @ Rj, A0 @ W + E0
    return new, np.vstack(G), np.concatenate(J)


def ellipsoid_candidate(M: Array, e: Array, alpha: float, strict: bool = True) -> Array | None:
    """The float ``Y`` of an invariant ellipsoid of ``z+ = M z + e w``, ``|w| <= 1`` (None if ``a`` is too large).

    ``strict``: with the strictness term (the candidate of a proof); without it, the smallest such
    ellipsoid for this ``a`` (the float bound of a sampled plant).
    """
    rho = float(np.max(np.abs(np.linalg.eigvals(M))))
    if not rho * rho < 1.0 - alpha:
        return None
    a = M / np.sqrt(1.0 - alpha)
    Q = e @ e.T / alpha
    Y0 = solve_discrete_lyapunov(a, Q)
    if not strict:
        Y0 = 0.5 * (Y0 + Y0.T)
        return Y0 if np.all(np.isfinite(Y0)) else None
    D = np.abs(np.diag(Y0))
    D = D + STRICTNESS * max(float(np.max(D)), 1e-300)
    Y = solve_discrete_lyapunov(a, Q + STRICTNESS * np.diag(D))
    Y = 0.5 * (Y + Y.T)
    return Y if np.all(np.isfinite(Y)) else None


def _float_bounds(Y: Array, R: Array, G: Array, J: Array) -> tuple[Array, Array]:
    """Per actuator, the float bounds on ``|r_i|`` and ``max_j |v_j,i|`` on ``E_Y`` under ``|w| <= 1``."""
    r = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", R, Y, R), 0.0))
    v = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", G, Y, G), 0.0)) + np.abs(J)
    n = R.shape[0]
    return r, v.reshape(-1, n).max(axis=0)


def _ratio(r_bound: Array, v_bound: Array, r_max: Array, v_max: Array) -> float:
    """The largest bound relative to its limit (<= 1: within every limit)."""
    return max(float(np.max(r_bound / r_max)), float(np.max(v_bound / v_max)))


def _best_alpha(M: Array, e: Array, rows: tuple[Array, Array, Array], r_max: Array, v_max: Array,
                alphas: Sequence[float] = ALPHAS, strict: bool = True) -> tuple[float, Array, Array, Array] | None:
    """``(a, Y, r_bound, v_bound)`` of the ``a`` whose float bounds are smallest relative to the limits."""
    best = None
    for alpha in alphas:
        Y = ellipsoid_candidate(M, e, alpha, strict)
        if Y is None:
            continue
        rb, vb = _float_bounds(Y, *rows)
        worst = _ratio(rb, vb, r_max, v_max)
        if best is None or worst < best[0]:
            best = (worst, alpha, Y, rb, vb)
    return None if best is None else best[1:]


def _prove(M: Array, e: Array, Y: Array, alpha: float, rows: tuple[Array, Array, Array]
           ) -> tuple[bool, Array | None, Array | None]:
    """Exact invariance of ``E_Y`` and rigorous upper bounds on ``|r_i|`` and ``max_j |v_j,i|``."""
    Yq = exact.prepare_lyapunov_matrix(Y, Y_SIGNIFICANT_BITS)
    Mq, eq = exact.rationalise(M), exact.rationalise(e)
    aq = exact.to_fmpq(alpha)
    n = Y.shape[0]
    MY = Mq * Yq
    S = _exact_blocks([[Yq * (1 - aq), None, MY.transpose()],
                       [None, _scaled_identity(1, aq), eq.transpose()],
                       [None, None, Yq]], [n, 1, n])
    if not exact.is_positive_definite_exact(S).positive_definite:
        return False, None, None
    R, G, J = rows

    def upper(rowsf: Array) -> Array:
        Rq = exact.rationalise(rowsf)
        Q = Rq * Yq * Rq.transpose()
        return np.array([float(arb(Q[i, i]).sqrt().upper()) for i in range(rowsf.shape[0])])

    rb = upper(R)
    # |J| is added in ball arithmetic, rounded up: the bound stays an upper bound
    vq = upper(G)
    vb = np.array([float((arb(vq[k]) + arb(abs(float(J[k])))).upper()) for k in range(len(J))])
    return True, rb, vb.reshape(-1, R.shape[0]).max(axis=0)


def amplitude_output_check(spec: PlantSpec, design: Design, delays: Sequence[int] | None = None, *,
                           samples: int = OUTPUT_AMPLITUDE_SAMPLES, seed: int = OUTPUT_AMPLITUDE_SEED
                           ) -> CheckResult:
    """The ``amplitude_output`` check (module docstring): proven at nominal per held delay, sampled over
    the box, against the design's r_max and v_max."""
    r = design.remote
    assert r is not None
    if r.r_max is None or r.v_max is None:
        return CheckResult.failed("design carries no amplitude bounds r_max, v_max (made before schema 2)",
                                  "output feedback amplitude (not run: no r_max, v_max)")
    r_max, v_max = np.asarray(r.r_max, dtype=float), np.asarray(r.v_max, dtype=float)
    delays = sorted(r.A_star) if delays is None else sorted(delays)
    problems: list[str] = []
    nominal = nominal_scenario(spec).as_vector()
    loop = build_loop(spec, design, delays)
    parts = load_parts(spec, loop, nominal)
    M, e, _, _ = load_loop(spec, design, nominal, delays, loop, parts)
    exact_run = loop.dim <= OUTPUT_AMPLITUDE_EXACT_MAX_DIM
    alphas: dict[int, float | None] = {}
    r_float: dict[int, list[float] | None] = {}
    v_float: dict[int, list[float] | None] = {}
    r_proven: dict[int, list[float] | None] = {}
    v_proven: dict[int, list[float] | None] = {}
    pieces = _fast_pieces(loop, nominal, parts)
    for d in delays:
        rows = amplitude_rows(spec, loop, nominal, d, pieces)
        got = _best_alpha(M[d], e[d], rows, r_max, v_max)
        if got is None:
            problems.append(f"no invariant ellipsoid of the nominal joint loop with delay {d} held "
                            f"(its spectral radius leaves no decay share of {ALPHAS})")
            alphas[d] = r_float[d] = v_float[d] = r_proven[d] = v_proven[d] = None
            continue
        alpha, Y, rb, vb = got
        alphas[d], r_float[d], v_float[d] = alpha, rb.tolist(), vb.tolist()
        r_proven[d] = v_proven[d] = None
        if exact_run:
            ok, rp, vp = _prove(M[d], e[d], Y, alpha, rows)
            if ok:
                r_proven[d], v_proven[d] = rp.tolist(), vp.tolist()
            else:
                problems.append(f"the ellipsoid of delay {d} is not proved invariant (exact)")
        bound_r = r_proven[d] if r_proven[d] is not None else r_float[d]
        bound_v = v_proven[d] if v_proven[d] is not None else v_float[d]
        if np.any(np.asarray(bound_r) > r_max) or np.any(np.asarray(bound_v) > v_max):
            problems.append(f"delay {d} held: |r| <= {max(bound_r):.3g} V, |v| <= {max(bound_v):.3g} V on the "
                            f"nominal plant exceed r_max {np.max(r_max):.3g} V or v_max {np.min(v_max):.3g} V")
    worst_ratio, worst_name, worst_delay, failing = 0.0, None, None, 0
    scen = sample_scenarios(spec, samples, seed)
    for sc in scen:
        vec = sc.as_vector()
        parts = load_parts(spec, loop, vec)
        Ms, es, _, _ = load_loop(spec, design, vec, delays, loop, parts)
        bad = False
        pieces = _fast_pieces(loop, vec, parts)
        for d in delays:
            rows = amplitude_rows(spec, loop, vec, d, pieces)
            # the nominal plant's decay share first (one solve), all of them only where it fails
            first = (alphas[d],) if alphas.get(d) is not None else ALPHAS
            got = _best_alpha(Ms[d], es[d], rows, r_max, v_max, first, strict=False)
            if got is None or _ratio(got[2], got[3], r_max, v_max) > 1.0:
                got = _best_alpha(Ms[d], es[d], rows, r_max, v_max, strict=False) or got
            ratio = np.inf if got is None else _ratio(got[2], got[3], r_max, v_max)
            if ratio > worst_ratio:
                worst_ratio, worst_name, worst_delay = ratio, sc.name, d
            bad = bad or not ratio <= 1.0
        failing += bad
    if failing:
        problems.append(f"the float bounds exceed r_max or v_max on {failing} of {len(scen)} sampled plants "
                        f"(worst {worst_ratio:.3g} times the limit: {worst_name}, d={worst_delay})")
    proof = "exact" if exact_run else "float"
    return CheckResult(
        passed=not problems,
        method=("output feedback (runtime Kalman predictor), load |w| <= 1 (the spec's load, persistent, either "
                "sign): PROVEN at the nominal plant for each delay held (not under switching) "
                + ("in exact rational arithmetic: the invariant-ellipsoid matrix [[(1 - a) Y, 0, Y M'], "
                   "[0, a, e'], [M Y, e, Y]] > 0 (python-flint), the bounds sqrt(g Y g') (+ |J w| for the coil "
                   "voltages of every fast step) rounded up in ball arithmetic, about the joint matrices as "
                   "formed in floating point" if exact_run else
                   f"in floating point only (joint loop of {loop.dim} states > {OUTPUT_AMPLITUDE_EXACT_MAX_DIM})")
                + f"; SAMPLED over the box: the float bounds on {len(scen)} seeded draws of the clipped spreads, "
                "each delay held; against the design's r_max and v_max (which amplitude proves for the nominal "
                "state-feedback loop under switching); not under switching, not proven over the box"),
        tolerances={"samples": samples, "seed": seed, "strictness": STRICTNESS},
        numbers={"dimension": loop.dim, "proof": proof, "alpha": alphas, "r_max": r_max.tolist(),
                 "v_max": v_max.tolist(), "r_bound_float": r_float, "v_bound_float": v_float,
                 "r_bound_proven": r_proven, "v_bound_proven": v_proven, "plants": len(scen),
                 "plants_exceeding": int(failing), "worst_sampled_ratio": float(worst_ratio),
                 "worst_scenario": worst_name, "worst_delay": worst_delay, "problems": problems},
    )
