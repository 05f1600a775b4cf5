"""A proven robust stability margin of the deployed loop over the spec's uncertainty box.

The loop is the output-feedback loop as it runs: the plant with its local
controllers at T0, lifted over the slow period with the delayed reference
switch, the remote gain acting on the runtime Kalman predictor's estimate (its
update with the previous period's known delay), under arbitrary switching of
the delay within the design's delays.  Its joint state ``z = (Psi, q)`` (the
true lifted state and the runtime controller's memory) moves by
``z+ = M(d; p) z``, where the parameters ``p`` enter only the plant.

**The box.**  ``p_i = p_i^nom (1 + sigma_i u_i)`` with ``sigma_i`` the spec's
relative standard deviation of parameter ``i`` and ``|u_i| <= k`` for every
``i`` at once (``k`` in standard deviations); an actuator's position
coordinate moves additively, ``p_i^nom + sigma u_i`` (``uncertainty.position``
[m]: the sensor rows ``J_i`` of ``A`` and ``C``), and the fast period is a
factor (``uncertainty.T0``: the plant is sampled at ``T0 (1 + sigma u)``, the
ZOH's exponent a ball, the controllers' coefficients fixed).  Parameters with
no spread stay at nominal and are listed (``fixed_at_nominal``).

**k_proven.**  One common quadratic Lyapunov function ``V(z) = |W z|^2`` (``W``
computed in floating point from the nominal loop, any way: it is only a
candidate) decreasing on ``M(d; p)`` for every delay ``d`` and every ``p`` in the
box proves stability under arbitrary delay switching for every plant of the
box.  The decrease ``W'W - M'W'W M > 0`` is proved with outward-rounded ball
arithmetic (python-flint's arb): on each sub-box the continuous plant matrices
are enclosed from the parameter balls, discretised by an enclosure of the
matrix exponential (``arb_mat.exp``), lifted over the period and closed with
the observer, all in ball arithmetic; the congruence ``Z'(.)Z`` with a float
``Z`` (which makes the matrix nearly diagonal; positive definiteness of ``Z'SZ``
for any ``Z`` implies that of ``S``) is then shown positive definite by
Gershgorin's theorem on the enclosure (or, when Gershgorin fails, by the scaled diagonal dominance of
``D S D`` for a positive diagonal ``D``: :func:`_scaled_dominance`).  When that *direct* enclosure fails,
the *mean-value* one is tried: ``K(p) = K(c) + sum_i (u_i - c_i) G_i`` with
every entry of ``G_i`` in a ball enclosure of ``dK/du_i`` over the sub-box
(forward-mode derivatives in balls, :mod:`maglevctl.certify.dual_balls`, and
the ZOH's derivative as a block of the exponential of
``[[T0 G, T0 dG], [0, T0 G]]``), expanded so that the first-order term is
formed before it is scaled by the ball ``u_i - c_i``.  A sub-box that fails
both is bisected along the parameter that widens the direct enclosure most,
up to a budget.  ``k`` is tried at the gate's value, then at the candidate's
first-order forecast, lowered by halves until a box is proved, then bisected
geometrically; a ``k`` at which ``V`` does not decrease in floating point at
the search's destabilising vertex (either sign) is skipped without a proof
attempt (no proof could succeed there).  The candidate is the one with the
largest forecast ``(1 - c) / max_d sum_i ||W dM/du_i W^-1||`` (``c`` the
nominal contraction; central differences: a choice, never a proof).

**k_proven by a parameter-dependent function.**  The parameters are constant in time, so the Lyapunov matrix
may depend on them: ``P(u) > 0`` and ``P(u) - M(d; u)' P(u) M(d; u) > 0`` for every delay and every ``u`` of
the box prove stability under arbitrary delay switching for every plant of the box.  When the common
function falls short of the gate, ``P(u) = W'Q(u)W`` is tried, ``Q(u) = I + sum_i u_i Q_i`` (affine) or with
``sum_{i<=j} u_i u_j Q_ij`` added (quadratic; when the spreads move only ``A`` and ``B``), the float ``Q_i``,
``Q_ij`` cancelling the first- and second-order terms at nominal by least squares over the delays; the
proof expands ``Y'Q(u)Y - K(u)'Q(u)K(u)`` about a box's centre with the slopes (affine: their own
mean-value form) or the second-order Taylor form of ``K`` (quadratic), ball second derivatives
(:class:`~maglevctl.certify.dual_balls.Dual2Ball`, the ZOH's by a four-block exponential), each coefficient
formed before its ball ``t_i`` or ``t_i t_j`` scales it (see :func:`_affine_S`, :func:`_quadratic_S`).

**k_unstable.**  The smallest ``k`` at which a search (directions of steepest
increase of the worst spectral radius over constant and periodic delay
sequences of length up to :data:`SEARCH_SEQUENCE_LENGTH`, bisected along each
direction) found a parameter vector whose loop is unstable under a periodic
delay sequence: a counterexample, reported with the vector and the sequence.

The model is built here from the spec (the platform's physics, the ZOH, the
lifting by its closed form), not by design-remote's code; the observer's
equations are read from the runtime controller
(:class:`maglevctl.domain.controllers.RemoteControllerState`) by probing it
with unit states (its maps ``q+ = Phi(d) q + Gamma(d) y``, as the doubles it
computes them in; the proof is for the loop with those matrices, every other
product is formed in balls).
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from flint import ctx


from maglevctl.plant.uncertainty import period_index, position_index
from maglevctl.domain.checks import CheckResult
from maglevctl.domain.design import Design
from maglevctl.domain.spec import PlantSpec
from maglevctl.domain.spec.model import position_move_limit
from maglevctl.certify.robust_loop import (
    SEARCH_SEQUENCE_LENGTH,
    _Box,
    _factors,
    _parameter_box,
    _search_unstable,
    _sequences,
    _worst_growth,
    build_loop,
    deployed_loops,
    fast_loop,
    measurement_maps,
)
from maglevctl.certify.robust_balls import (
    _box_margin,
    _certificate,
    _curvature_supported,
    _lyapunov_candidate,
    _max_norm,
    _prove_box,
    _slopes_float,
    _split_order,
    mean_value_work,
)
from maglevctl.certify.robust_affine import (
    AFFINE_BISECTIONS,
    AFFINE_BOX_BUDGET,
    AFFINE_CANDIDATES,
    K_DESCENT,
    K_FLOOR,
    _affine_choice,
    _affine_search,
    _quadratic_certificate,
    affine_work,
)

__all__ = ["RobustMargin", "robust_margin", "robust_proof_check", "deployed_loops", "fast_loop", "build_loop",
           "measurement_maps", "vacuous_reason", "fixed_at_nominal", "ROBUST_REQUIRED_K", "affine_work"]


ROBUST_REQUIRED_K = 1.0


#: Sub-boxes one proof attempt at one ``k`` may examine before giving up.
BOX_BUDGET = 2


#: The bisection's upper end is at most this multiple of the candidate's first-order forecast.
FORECAST_REACH = 1.6


#: Proof attempts of the (geometric) bisection on ``k`` once a box is proved.
K_BISECTIONS = 2


#: The bisection on ``k`` stops when ``k_unstable / k_proven`` is below this.
BRACKET_RATIO_TARGET = 1.25


#: The mean-value form's work per sub-box grows as (moving parameters) x (joint dimension)^3 (two ball
#: products of the joint size per parameter and delay); above this (about 10 s per sub-box on the 2-core
#: machine) only the direct enclosure is used and the check says so.  The rig is 1.5e6, a jittered
#: hexagon 1.5e7, a 12-maglev polygon 1.7e8.
MEAN_VALUE_WORK_LIMIT = 3e7


#: Above this affine_work (pairs of moving parameters x dimension^3: the rig is 1.2e7, about 2 s per box on the
#: 2-core machine; a jittered hexagon 2.4e8) the affine certificate is not tried and the check says so.
AFFINE_WORK_LIMIT = 3e7


AFFINE_PROBE = 2.0


#: The quadratic function's search starts at this multiple of the affine probe's model root (the second-order
#: terms cancel what limits the affine function: on the rig it proves 2.3 and 6 times the affine root).
QUADRATIC_START = 2.0


#: Working precision of the ball arithmetic [bits].
ARB_PREC = 64


#: Largest ``k`` the search looks at: no factor may reach zero (``1 - sigma k > 0``).
MAX_FACTOR_SHRINK = 0.9


@dataclasses.dataclass(frozen=True)
class RobustMargin:
    """The bracket ``[k_proven, k_unstable]`` and how it was found (see the module docstring)."""

    k_proven: float
    k_unstable: float | None
    unstable_factors: dict[str, float] | None
    unstable_sequence: list[int] | None
    unstable_growth: float | None
    moving: list[str]
    fixed: list[str]
    vacuous: str | None
    sub_boxes: int
    attempts: list[dict[str, Any]]
    nominal_contraction: float
    candidate: str
    seconds: float
    dimension: int
    state_fields: list[str]
    stage_seconds: dict[str, float]
    search_evaluations: int
    mean_value: bool = True
    #: which certificate proves k_proven: "common" (one quadratic function for the whole box), "affine" or
    #: "quadratic" (a Lyapunov matrix affine or quadratic in the parameters); the k the common and the
    #: parameter-dependent one proved (k_proven_affine, whichever its degree), and what became of the latter
    certificate: str = "common"
    k_proven_common: float = 0.0
    k_proven_affine: float | None = None
    affine: str = "not tried"
    #: the common function's candidate (``candidate`` names the certificate that proves k_proven)
    common_candidate: str = ""

    @property
    def ratio(self) -> float | None:
        if self.k_unstable is None or self.k_proven <= 0:
            return None
        return self.k_unstable / self.k_proven


def fixed_at_nominal(spec: PlantSpec) -> list[str]:
    """Labels of what the robust checks leave at nominal: the parameters with no spread (those of the vector
    with sigma 0, then the optional ones the spec gives none: ``K3[a]``, ``x[a]``, ``y[a]`` on a rigid
    platform, ``T0``)."""
    box = _parameter_box(spec)
    return [lab for lab, s in zip(box.labels, box.sigma) if s == 0] + box.fixed_extra


def vacuous_reason(spec: PlantSpec) -> str | None:
    """Why no parameter of the spec moves the model (None: some parameter does)."""
    box = _parameter_box(spec)
    if not np.any(box.sigma > 0):
        return "every spread of the spec's uncertainty is 0: the box is the nominal plant alone"
    if spec.platform.linear_model is not None:
        if period_index(spec) is not None:
            return ("the spec gives an explicit platform.linear_model, whose A, B, C do not move with the "
                    "parameters; its T0 spread moves the sampled plant (robust_sampled checks it), which this "
                    "proof does not cover: nothing is proven over the box")
        return ("the spec gives an explicit platform.linear_model, whose A, B, C do not move with the "
                "parameters: the box is the nominal plant alone")
    return None


_CACHE: dict[str, RobustMargin] = {}


def _cache_key(spec: PlantSpec, design: Design, delays: Sequence[int], k_max: float) -> str:
    h = hashlib.sha256()
    h.update(spec.model_dump_json().encode())
    r, k = design.remote, design.kalman
    for a in [r.F, *(k.L[d] for d in sorted(k.L)), *(r.A_star[d] for d in sorted(r.A_star))]:
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    for c in design.local:
        for a in (c.A, c.B, c.C, c.D):
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    h.update(repr((list(delays), k_max, BOX_BUDGET, K_BISECTIONS, AFFINE_BISECTIONS, AFFINE_BOX_BUDGET,
                   AFFINE_CANDIDATES, AFFINE_PROBE)).encode())
    return h.hexdigest()


def _largest_k(spec: PlantSpec, box: _Box) -> float:
    """Largest ``k`` the search looks at: no factor may reach zero (``1 - sigma k > 0``, by
    :data:`MAX_FACTOR_SHRINK`) and no position move may leave the geometry the schema proves sound
    (:func:`maglevctl.domain.spec.model.position_move_limit`, by the same margin)."""
    relative = box.sigma[box.base == 1.0]
    smax = float(np.max(relative)) if relative.size and np.any(relative > 0) else 0.0
    out = MAX_FACTOR_SHRINK / smax if smax > 0 else 0.0
    if position_index(spec) is not None:
        limit, _ = position_move_limit(list(spec.actuators), spec.platform.linear_model is None)
        reach = MAX_FACTOR_SHRINK * limit / spec.uncertainty.position
        out = reach if smax == 0 else min(out, reach)
    return out


def robust_margin(spec: PlantSpec, design: Design, delays: Sequence[int] | None = None,
                  k_max: float | None = None, parameter_dependent: bool = True) -> RobustMargin:
    """``[k_proven, k_unstable]`` of the deployed loop (cached per spec, design and delays).

    ``parameter_dependent``: also try the parameter-dependent certificates (affine or quadratic P(u))
    when the common function falls short of the gate; False: the common function's k alone (the
    parameter-dependent search costs about 30-40 s on the rig's designs against about 3 s)."""
    r = design.remote
    assert r is not None and design.kalman is not None
    delays = sorted(r.A_star) if delays is None else sorted(delays)
    box = _parameter_box(spec)
    if k_max is None:
        k_max = _largest_k(spec, box)
    key = _cache_key(spec, design, delays, k_max) + ("" if parameter_dependent else ":common")
    if key in _CACHE:
        return _CACHE[key]
    t0 = time.perf_counter()
    moving = [lab for lab, s in zip(box.labels, box.sigma) if s > 0]
    fixed = fixed_at_nominal(spec)
    old = ctx.prec
    ctx.prec = ARB_PREC
    try:
        loop = build_loop(spec, design, delays)
        M = deployed_loops(loop, box.base)
        vacuous = vacuous_reason(spec)
        nominal_stable = _worst_growth(M, _sequences(loop.delays, 2))[0] < 1.0
        t_search = time.perf_counter()
        found = None if vacuous or not nominal_stable else _search_unstable(loop, k_max)
        if not nominal_stable:
            g, seq = _worst_growth(M, _sequences(loop.delays, SEARCH_SEQUENCE_LENGTH))
            u0 = np.zeros(len(box.sigma))
            found = {"k": 0.0, "u": u0, "direction": u0, "growth": g, "sequence": list(seq), "evaluations": 1}
        t_search = time.perf_counter() - t_search
        t_cand = time.perf_counter()
        slopes = _slopes_float(loop) if vacuous is None and nominal_stable else []
        W, how, k_forecast = _lyapunov_candidate(loop, design, M, slopes)
        cert = _certificate(loop, W, how)
        t_cand = time.perf_counter() - t_cand
        t_proof = time.perf_counter()
        attempts: list[dict[str, Any]] = []
        boxes = 0
        k_proven = 0.0
        k_common, k_affine, kind, how, affine_note, t_affine = 0.0, None, "common", cert.how, "not tried", 0.0
        mean_value = mean_value_work(loop) <= MEAN_VALUE_WORK_LIMIT
        if vacuous is None and nominal_stable and cert.contraction < 1.0:
            k_hi = found["k"] if found is not None else k_max
            order = _split_order(loop, cert, min(ROBUST_REQUIRED_K, k_hi))

            def screened(k: float) -> bool:
                """A point of the box (along the search's destabilising direction, both signs) where V does
                not decrease in floating point: no proof on that box can succeed, so none is attempted."""
                if found is None or not np.any(found["direction"]):
                    return False
                return any(_max_norm(W, list(deployed_loops(loop, _factors(loop, sg * k * found["direction"])
                                                           ).values())) >= 1.0 for sg in (1.0, -1.0))

            # The gate's own k first, then the candidate's first-order forecast, then down by factors of
            # K_DESCENT until a box is proved (or K_FLOOR), then bisection between the proved and the failed
            # k.  A k that the float screen rejects costs no proof attempt and no bisection step.
            k_gate = min(ROBUST_REQUIRED_K, 0.5 * k_hi)
            k_try, lo_k, hi_k = k_gate, 0.0, k_hi
            # the bisection's upper end: the failed k, and no more than FORECAST_REACH times the forecast
            # (the mean-value form's reach is first order: far beyond the forecast a proof cannot succeed)
            k_reach = FORECAST_REACH * k_forecast if k_forecast > 0 else k_hi
            bisections = 0
            while bisections <= K_BISECTIONS:
                skip = screened(k_try)
                # while descending, the whole box alone: subdivision is for the bisection's finer steps
                ok, used = (False, 0) if skip else _prove_box(loop, cert, k_try, order,
                                                              BOX_BUDGET if lo_k > 0 else 1, mean_value)
                boxes += used
                attempts.append({"k": k_try, "proved": ok, "sub_boxes": used, "screened": skip,
                                 "certificate": "common"})
                if ok:
                    lo_k = k_proven = k_try
                else:
                    hi_k = min(hi_k, k_try)
                if lo_k > 0:
                    bisections += 0 if skip else 1
                    if hi_k / lo_k < BRACKET_RATIO_TARGET:
                        break
                    k_try = float(np.sqrt(lo_k * min(hi_k, max(k_reach, BRACKET_RATIO_TARGET * lo_k))))
                    continue
                nxt = k_try / K_DESCENT
                if k_try == k_gate and 0.0 < k_forecast < k_gate:
                    nxt = k_forecast
                if nxt < K_FLOOR:
                    break
                k_try = nxt
            k_common = k_proven
            # The parameters are constant in time (only the delay switches), so the Lyapunov matrix may
            # depend on them: the affine P(u), tried when the common function falls short of the gate.
            if k_proven >= ROBUST_REQUIRED_K:
                affine_note = "not tried: the common function reaches the gate"
            elif not parameter_dependent:
                affine_note = NOT_REQUIRED_NOTE
            elif not mean_value or affine_work(loop) > AFFINE_WORK_LIMIT:
                affine_note = f"not tried: work {affine_work(loop):.3g} above {AFFINE_WORK_LIMIT:.3g}"
            elif not slopes:
                affine_note = "not tried: no slopes"
            else:
                t_aff = time.perf_counter()
                # the candidates are probed at a k above the common one (it is the k to beat) and scored by
                # their quadratic models; the search starts at the chosen one's model root
                k_probe = AFFINE_PROBE * max(k_common, k_forecast, K_FLOOR)
                aff, m0, root, probe_ok, att = _affine_choice(loop, design, M, slopes, cert, min(k_probe, k_gate))
                attempts += att
                boxes += len(att)
                probed = min(k_probe, k_gate) if probe_ok else 0.0
                start = root if np.isfinite(root) else k_gate
                if _curvature_supported(spec):
                    # the second-order terms on the chosen W: the search is the quadratic function's (its
                    # proved k is a proved k of the same kind of certificate, a parameter-dependent P(u))
                    aff = _quadratic_certificate(loop, aff)
                    k_affine, att, used = _affine_search(
                        loop, aff, order, QUADRATIC_START * start, k_gate, max(k_common, probed), m0, 0.0,
                        None if found is None else found["direction"])
                    for a in att:
                        a["certificate"] = "quadratic"
                    if probed > k_affine:
                        k_affine, aff = probed, dataclasses.replace(aff, Q2={}, Q2a={}, YQ2Y={}, centres={})
                else:
                    k_affine, att, used = _affine_search(
                        loop, aff, order, start, k_gate, k_common, m0, probed,
                        None if found is None else found["direction"])
                attempts += att
                boxes += used
                affine_note = (f"{aff.kind}: proved k {k_affine:.4g}" if k_affine > 0
                               else "nothing above the common k proved")
                if k_affine > k_proven:
                    k_proven, kind, how = k_affine, aff.kind, aff.how
                t_affine = time.perf_counter() - t_aff
        elif vacuous is not None:
            # Nothing moves: the nominal decrease alone (a point box).
            m = len(box.sigma)
            boxes = 1
            attempts.append({"k": 0.0, "proved": _box_margin(loop, cert, np.zeros(m), np.zeros(m))[0],
                             "sub_boxes": 1})
        t_proof = time.perf_counter() - t_proof - t_affine
    finally:
        ctx.prec = old
    fac = None
    if found is not None:
        fac = {lab: float(v) for lab, v in zip(box.labels, box.base + box.sigma * found["u"])}
    out = RobustMargin(
        k_proven=float(k_proven), k_unstable=None if found is None else float(found["k"]),
        unstable_factors=fac, unstable_sequence=None if found is None else found["sequence"],
        unstable_growth=None if found is None else float(found["growth"]),
        moving=moving, fixed=fixed, vacuous=vacuous, sub_boxes=boxes, attempts=attempts,
        nominal_contraction=cert.contraction, candidate=how, seconds=time.perf_counter() - t0,
        dimension=loop.dim, state_fields=loop.fields,
        stage_seconds={"search": t_search, "candidate": t_cand, "proof": t_proof, "affine": t_affine},
        search_evaluations=0 if found is None else int(found["evaluations"]), mean_value=bool(mean_value),
        certificate=kind, k_proven_common=float(k_common), k_proven_affine=None if k_affine is None
        else float(k_affine), affine=affine_note, common_candidate=cert.how)
    _CACHE[key] = out
    return out


#: What the check says of the parameter-dependent certificates when it was not asked to try them.
NOT_REQUIRED_NOTE = ("not tried: robust is informational here (not in the gate); verify --require ...,robust "
                     "also tries the parameter-dependent certificates")


def robust_proof_check(spec: PlantSpec, design: Design, delays: Sequence[int] | None = None,
                       required_k: float = ROBUST_REQUIRED_K, parameter_dependent: bool = True) -> CheckResult:
    """The ``robust`` check: passes when ``k_proven >= required_k`` on a box that moves (not vacuous).

    ``parameter_dependent``: :func:`robust_margin`'s (verify passes True when the gate requires ``robust``)."""
    m = robust_margin(spec, design, delays, parameter_dependent=parameter_dependent)
    problems = []
    if m.vacuous:
        problems.append(f"vacuous: {m.vacuous}; nothing is proven about robustness")
    elif m.k_proven < required_k:
        problems.append(f"k_proven {m.k_proven:.3g} < the required {required_k:g} standard deviations")
    return CheckResult(
        passed=not problems,
        method=("PROVEN, output feedback, over the set: the deployed loop (plant, local controllers, lifted remote "
                "gain on the runtime Kalman predictor with its known-delay update, arbitrary delay switching "
                "within the design's delays) on the box p_i = p_i_nom (1 + sigma_i u_i) (a position coordinate "
                "p_i_nom + sigma u_i [m]; T0 a factor on the period the plant is sampled at), |u_i| <= k for every "
                "parameter with a spread at once, the others at nominal (fixed_at_nominal); one common quadratic Lyapunov function (float candidate) whose "
                "decrease is proved on an adaptive subdivision of the box in outward-rounded ball arithmetic "
                "(python-flint arb: parameter balls, arb_mat.exp for the ZOH, lifting and observer in balls, "
                "Gershgorin on a congruence; the direct enclosure, and a mean-value one from ball slopes when "
                "mean_value_form is true); when that falls short of required_k, also a parameter-dependent "
                "quadratic function V_u(z) = z'P(u)z with P(u) quadratic in u (certificate_kind 'quadratic', "
                "when the spreads move only the continuous A and B: a second-order Taylor form of the loop in "
                "balls) or affine in u ('affine': the slopes' mean-value form), P(u) > 0 and "
                "P(u) - M(d; u)'P(u)M(d; u) > 0 proved in balls for every delay and every u of the box (Gershgorin "
                "or scaled diagonal dominance): for parameters constant in time this is still a proof of "
                "stability under arbitrary delay switching for every plant of the box (not for parameters that "
                "vary in time); k_proven is the larger of the proved k (k_proven_common, k_proven_affine); "
                "k_unstable from a search for a destabilising parameter vector and "
                "periodic delay sequence (a counterexample, in floating point)"),
        tolerances={"required_k": required_k, "box_budget": BOX_BUDGET, "arb_prec_bits": ARB_PREC},
        numbers={"k_proven": m.k_proven, "k_unstable": m.k_unstable, "bracket_ratio": m.ratio,
                 "unstable_factors": m.unstable_factors, "unstable_delay_sequence": m.unstable_sequence,
                 "unstable_growth_per_period": m.unstable_growth, "moving_parameters": m.moving,
                 "fixed_at_nominal": m.fixed, "vacuous": m.vacuous, "sub_boxes": m.sub_boxes,
                 "attempt_k": [a["k"] for a in m.attempts], "attempt_proved": [a["proved"] for a in m.attempts],
                 "attempt_sub_boxes": [a["sub_boxes"] for a in m.attempts],
                 "nominal_contraction": m.nominal_contraction,
                 "lyapunov_candidate": m.candidate, "dimension": m.dimension, "state_fields": m.state_fields,
                 "mean_value_form": m.mean_value, "certificate_kind": m.certificate,
                 "k_proven_common": m.k_proven_common, "k_proven_affine": m.k_proven_affine,
                 "affine_certificate": m.affine, "common_candidate": m.common_candidate,
                 "attempt_certificate": [a.get("certificate", "common") for a in m.attempts],
                 "problems": problems},
    )
