"""The static offset of the deployed (output-feedback) loop over a sample of the uncertainty box.

``attenuation`` proves ``||T_zw||_inf < gamma`` for the state-feedback loop
``A(d) - B(d) F`` of the nominal plant: it says nothing of the loop as it
runs, where the remote gain acts on the runtime Kalman predictor's estimate
and the plant differs from the predictor's model.  This check measures what
``gamma`` is read as (the static offset of the gaps under the spec's load)
on that loop, at the nominal plant and on a seeded sample of the spec's
spreads, each delay held constant:

* the joint loop ``z+ = M(d; p) z + e(d; p) w`` of the true lifted state and
  the runtime controller's memory (:func:`maglevctl.certify.robust_proof.
  deployed_loops`, built by certify from the spec), the load entering the
  plant as its ZOH over the period, ``e = H(d) [sum_j A0(p)^j E0(p); 0]``;
* its steady state under the constant load ``w = 1``, ``z = (I - M)^-1 e``,
  and the gaps ``(C* / K3) Psi`` in metres; the offset is their Euclidean
  norm, the quantity ``gamma`` bounds for the state-feedback loop.

What it proves: nothing.  It is SAMPLED (the nominal plant and
:data:`OFFSET_SAMPLES` seeded draws of the clipped spreads, the same law as
the Monte Carlo), OUTPUT FEEDBACK (the runtime predictor with its known-delay
update), STATIC (a constant load, each delay held; not the transient, not
under switching).  A sample whose joint loop is not stable for a held delay
is reported and fails the check.  It is informational in the default gate.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from maglevctl.certify.robust_loop import build_loop, deployed_loops, fast_loop, measurement_maps
from maglevctl.domain.checks import CheckResult
from maglevctl.domain.design import Array, Design
from maglevctl.domain.spec import PlantSpec
from maglevctl.plant.model import load_generalised_force, platform_matrices, zoh_disturbance
from maglevctl.plant.uncertainty import nominal_scenario, perturbed_spec, sample_scenarios, scenario_from_vector

__all__ = ["OFFSET_SAMPLES", "OFFSET_SEED", "load_loop", "load_parts", "offset_sampled_check", "static_offsets"]

#: Seeded draws of the spec's spreads the offset is evaluated on (besides the nominal plant).
OFFSET_SAMPLES = 64

#: Seed of those draws (its own stream: not robust_sampled's, not the Monte Carlo's).
OFFSET_SEED = 0x0FF5E7


def load_parts(spec: PlantSpec, loop: Any, factors: Array) -> tuple[tuple[Array, Array, Array], Array, PlantSpec]:
    """``(fast, E0, pspec)`` at the parameter factors: :func:`fast_loop`'s result, the load's ZOH over one
    fast step on the fast closed loop's state ``chi`` (the spec's load, at the period the plant is sampled
    at: the scenario's T0 factor when T0 has a spread) and the moved spec."""
    factors = np.asarray(factors, dtype=float)
    pspec = perturbed_spec(spec, scenario_from_vector(spec, factors, "load"))
    fast = fast_loop(loop, factors)
    A, A0, _ = fast
    Ed = zoh_disturbance(A, platform_matrices(pspec).E, pspec.sampling.T0) @ load_generalised_force(pspec)
    E0 = np.zeros(A0.shape[0])
    E0[:loop.n_x] = Ed
    return fast, E0, pspec


def load_loop(spec: PlantSpec, design: Design, factors: Array, delays: Sequence[int], loop: Any = None,
              parts: tuple[tuple[Array, Array, Array], Array, PlantSpec] | None = None
              ) -> tuple[dict[int, Array], dict[int, Array], Array, Any]:
    """``(M, e, C_z, loop)``: the deployed joint loop ``M(d)``, its load input ``e(d)`` (one column, the
    spec's load) and the gaps' output map ``C_z`` [m] at the parameter factors (``Scenario.as_vector``
    order); ``parts``: :func:`load_parts` at those factors, if the caller has them."""
    loop = build_loop(spec, design, delays) if loop is None else loop
    factors = np.asarray(factors, dtype=float)
    fast, E0, pspec = load_parts(spec, loop, factors) if parts is None else parts
    A0 = fast[1]
    over_period = np.zeros_like(E0)
    for _ in range(loop.N):
        over_period = A0 @ over_period + E0
    e_psi = np.concatenate([over_period, np.zeros(loop.n)])
    H = measurement_maps(loop, factors)
    M = deployed_loops(loop, factors, fast, H)
    K3 = np.array([a.K3 for a in spec.actuators], dtype=float)
    if pspec.uncertainty.position > 0:  # the gaps at the scenario's own actuator positions
        Cz = np.hstack([platform_matrices(pspec).C / np.array([a.K3 for a in pspec.actuators])[:, None],
                        np.zeros((loop.n, loop.C_star.shape[1] - loop.n_x))]) @ loop.Jp
    else:
        Cz = (loop.C_star / K3[:, None]) @ loop.Jp
    return M, {d: (H[d] @ e_psi)[:, None] for d in loop.delays}, Cz, loop


def static_offsets(spec: PlantSpec, design: Design, factors: Array, delays: Sequence[int] | None = None,
                   loop: Any = None) -> dict[int, float | None]:
    """Per held delay, the Euclidean norm [m] of the gaps' steady state under the spec's load (w = 1) of
    the deployed loop at the parameter factors (``Scenario.as_vector`` order); None where the joint loop
    of that delay is not Schur stable (no steady state is reached)."""
    r = design.remote
    assert r is not None and design.kalman is not None
    delays = sorted(r.A_star) if delays is None else sorted(delays)
    M, e, Cz, loop = load_loop(spec, design, factors, delays, loop)
    K3 = np.array([a.K3 for a in spec.actuators], dtype=float)
    out: dict[int, float | None] = {}
    for d in delays:
        if not float(np.max(np.abs(np.linalg.eigvals(M[d])))) < 1.0:
            out[d] = None
            continue
        z = np.linalg.solve(np.eye(M[d].shape[0]) - M[d], e[d][:, 0])
        if spec.uncertainty.position > 0:  # the gaps at the scenario's own positions
            out[d] = float(np.linalg.norm(Cz @ z))
        else:
            out[d] = float(np.linalg.norm((loop.C_star @ (loop.Jp @ z)) / K3))
    return out


def offset_sampled_check(spec: PlantSpec, design: Design, delays: Sequence[int] | None = None, *,
                         samples: int = OFFSET_SAMPLES, seed: int = OFFSET_SEED) -> CheckResult:
    """The ``offset_sampled`` check: the deployed loop's static offset against the design's gamma."""
    r = design.remote
    assert r is not None
    problems: list[str] = []
    if r.gamma is None:
        return CheckResult.failed("design carries no attenuation bound gamma (made before schema 2)",
                                  "SAMPLED, output feedback, static offset (not run: no gamma)")
    gamma = float(r.gamma)
    delays = sorted(r.A_star) if delays is None else sorted(delays)
    loop = build_loop(spec, design, delays)
    scenarios = [nominal_scenario(spec)]
    if np.any(loop.box.sigma > 0):
        scenarios += sample_scenarios(spec, samples, seed)
    worst, worst_name, worst_delay = -1.0, "", None
    above: list[str] = []
    unstable: list[str] = []
    nominal: dict[int, float | None] = {}
    for sc in scenarios:
        off = static_offsets(spec, design, sc.as_vector(), delays, loop)
        if sc.name == "nominal":
            nominal = off
        for d, v in off.items():
            if v is None:
                unstable.append(f"{sc.name} d={d}")
                continue
            if v > worst:
                worst, worst_name, worst_delay = v, sc.name, d
        if any(v is not None and v > gamma for v in off.values()):
            above.append(sc.name)
    if unstable:
        problems.append(f"the deployed loop has no steady state (a held delay's joint loop is not stable) on "
                        f"{len(unstable)} of {len(scenarios)} x {len(delays)} plants and delays: "
                        + ", ".join(unstable[:4]))
    if above:
        problems.append(f"the deployed loop's static offset {worst * 1e3:.4g} mm ({worst_name}, d={worst_delay}) "
                        f"exceeds gamma {gamma * 1e3:.4g} mm on {len(above)} of {len(scenarios)} sampled plants")
    nominal_worst = max((v for v in nominal.values() if v is not None), default=None)
    return CheckResult(
        passed=not problems,
        method=("SAMPLED, output feedback (the runtime Kalman predictor with its known-delay update), static: the "
                "steady state of the deployed joint loop z+ = M(d; p) z + e(d; p) w under the spec's constant load "
                "(w = 1), each delay held, at the nominal plant and on "
                f"{samples} seeded draws of the clipped spreads; the gaps' Euclidean norm [m] against the "
                "design's gamma (which attenuation proves for the nominal state-feedback loop); not a proof, "
                "not the transient, not under switching"),
        tolerances={"samples": samples, "seed": seed},
        numbers={"gamma": gamma, "nominal_offset_m": nominal_worst, "nominal_offset_per_delay_m": nominal,
                 "worst_offset_m": worst if worst >= 0 else None, "worst_scenario": worst_name,
                 "worst_delay": worst_delay, "plants_above_gamma": len(above), "plants": len(scenarios),
                 "unstable": unstable, "problems": problems},
    )
