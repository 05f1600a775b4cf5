"""design-remote --compare: one row per delay policy / objective / certificate, side by side.

A stage (it runs run_design_remote, the linear static prediction and the
simulator): for each choice it designs the remote level exactly as
``design-remote --policy P --objective O --certificate C`` would (the spec's
rate options, theta_design or backoff, apply to every row) and reports

* ``theta_max``: the largest rate the row's method certifies [1/s] (worst
  case for worst-case rows, mean-square for the mean-square row);
* ``theta_worst_case``: the worst-case rate the written gain's own
  certificate proves (None when it proves none: a mean-square gain);
* ``theta_mean_square``: the written gain's mean-square rate, exactly from
  the spectral radius of the second-moment map under the row's modes (the
  delays with their probabilities; buffered: on time at d_max and late at
  the checked late probability);
* ``gain_norm`` ||F||_2 and ``static_offset_m`` (linear model, the spec's
  load, most probable delay; None without a load or with the integrator's
  zero);
* ``robust_share``: fraction of ROBUST_SAMPLES seeded plants of the spec's
  uncertainty spreads (plant.uncertainty.sample_scenarios) whose lifted
  closed loops, local controllers fixed, are stable at every delay of the
  row's modes and every product of two (buffered: also mean-square stable
  with its dropouts).  The deployable-design constraints are not applied
  here;
* ``settling_time_s``: nonlinear simulation without noise (seeded delays,
  buffered: seeded late packets), time from the load until the centre gap
  stays within SETTLE_FRACTION of its largest deviation from its final value;
  None if the platform falls or no load is given.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from maglevctl.domain.design import Design
from maglevctl.domain.spec import PlantSpec
from maglevctl.lifted.modes import design_modes, restrict_family
from maglevctl.lifted.stability import mean_square_stability
from maglevctl.domain.controllers import most_probable_delay
from maglevctl.lifted.prediction import static_prediction
from maglevctl.local.design import local_loop_of
from maglevctl.plant.uncertainty import perturbed_spec, sample_scenarios
from maglevctl.remote.family import lift_design
from maglevctl.remote.lmi import certified_decay
from maglevctl.remote.stage import run_design_remote
from maglevctl.simulate.engine import Experiment, run_batch

#: Rows of the comparison: (policy, objective, certificate).  The delay-dependent certificate is left
#: out: its LMIs go through a general conic solver, minutes per solve on the rig, and on the rig it did
#: not certify more than the common X within that solver's accuracy (docs/policies.md).
COMPARE_ROWS: tuple[tuple[str, str, str], ...] = (
    ("gridded", "worst-case", "common"),
    ("gridded", "mean-square", "common"),
    ("buffered", "worst-case", "common"),
    ("buffered", "mean-square", "common"),
)

#: Plants drawn from the spec's uncertainty for the robust share (seeded, ROBUST_SEED).
ROBUST_SAMPLES = 50
ROBUST_SEED = 0

#: Settled: within this fraction of the largest deviation from the final value after the load.
SETTLE_FRACTION = 0.05

#: Simulated time after the load [s]: tens of closed-loop time constants (25-70 1/s).
SETTLE_WINDOW_S = 2.0

#: Seed of the settling-time simulation's delay (and late-packet) draws.
SETTLE_SEED = 0


def _modes(spec: PlantSpec, r: Any, fam: Any) -> tuple[dict, dict]:
    """Closed loops of the row's i.i.d. modes and their probabilities, on the spec's (or a scenario's) family."""
    fam, _ = restrict_family(fam, r)
    A, B = fam.pairs(r.integral)
    C_s = (fam.integrator_map @ fam.C_star) if r.integral else None
    Am, Bm, pm = design_modes(r, A, B, fam.A_star, fam.B_star, C_s, spec)
    return {m: Am[m] - Bm[m] @ r.F for m in Am}, pm


def mean_square_rate(spec: PlantSpec, design: Design) -> float:
    """Mean-square decay rate [1/s] of the design's gain under its policy's modes."""
    r = design.remote
    cl, p = _modes(spec, r, lift_design(spec, local_loop_of(spec, design)))
    rho = mean_square_stability(cl, p)["spectral_radius"]
    return float(-np.log(rho) / (2.0 * r.T)) if rho > 0 else float("inf")


def robust_share(spec: PlantSpec, design: Design, samples: int = ROBUST_SAMPLES, seed: int = ROBUST_SEED) -> float:
    """Fraction of sampled plants whose closed loops are stable at every mode and every pair of modes."""
    r = design.remote
    ok = 0
    for sc in sample_scenarios(spec, samples, seed):
        sp = perturbed_spec(spec, sc)
        cl, p = _modes(sp, r, lift_design(sp, local_loop_of(sp, design)))
        on_time = {m: A for m, A in cl.items() if not (r.policy == "buffered" and m == r.N)}
        rho = lambda M: float(np.max(np.abs(np.linalg.eigvals(M))))  # noqa: E731
        stable = all(rho(A) < 1 for A in on_time.values()) and all(
            rho(Ai @ Aj) < 1 for Ai in on_time.values() for Aj in on_time.values())
        if stable and r.policy == "buffered":
            stable = mean_square_stability(cl, p)["spectral_radius"] < 1
        ok += bool(stable)
    return ok / samples


def settling_time(spec: PlantSpec, design: Design) -> float | None:
    """Time [s] from the load until the centre gap stays within SETTLE_FRACTION of its largest deviation."""
    load = spec.disturbances.load
    if load is None:
        return None
    exp = Experiment(spec=spec, local=design.local, remote=design.remote, kalman=design.kalman,
                     duration=load.time + SETTLE_WINDOW_S, noise=False, label="compare")
    res = run_batch(exp, [0], SETTLE_SEED, keep_traces=True)
    if not np.isnan(res.fall_time[0]):
        return None
    T0 = spec.sampling.T0
    z = res.traces["states"][0, :, spec.n_actuators]
    t = np.arange(z.size) * T0
    after = t >= load.time
    z_final = float(res.final_error[0])
    dev = np.abs(z[after] - z_final)
    if dev.size == 0 or dev.max() == 0:
        return 0.0
    outside = np.nonzero(dev > SETTLE_FRACTION * dev.max())[0]
    return float(t[after][outside[-1]] + T0 - load.time) if outside.size else 0.0


def compare_policies(spec: PlantSpec, design: Design, *, integral: bool | None = None,
                     solver: str | None = None, rows=COMPARE_ROWS) -> list[dict[str, Any]]:
    """Design every row of ``rows`` and measure it (see the module docstring); JSON-ready dicts."""
    out = []
    for policy, objective, certificate in rows:
        stage = run_design_remote(spec, design, integral=integral, solver=solver, per_delay=False,
                                  policy=policy, objective=objective, certificate=certificate)
        d = stage.design
        r = d.remote
        wc = r.theta_certified if objective == "worst-case" else None
        if objective == "mean-square":
            A, B = (r.A_aug, r.B_aug) if r.integral else (r.A_star, r.B_star)
            th = certified_decay(A, B, r.F, r.X, r.T)  # does its mean-square P also prove a worst-case rate?
            wc = float(th) if np.isfinite(th) and th > 0 else None
        offset = None
        if spec.disturbances.load is not None and not r.integral:
            pred = static_prediction(spec, d.local, r, d.kalman)
            offset = pred.hierarchical_z.get(most_probable_delay(r))
        out.append({
            "policy": policy, "objective": objective, "certificate": certificate,
            "integral": r.integral,
            "theta_max": r.theta_max, "theta_written": r.theta,
            "theta_worst_case": wc, "theta_mean_square": mean_square_rate(spec, d),
            "gain_norm": float(np.linalg.norm(r.F, 2)), "static_offset_m": offset,
            "robust_share": robust_share(spec, d), "settling_time_s": settling_time(spec, d),
        })
    return out
