"""The commands' JSON summaries, built from the stage results (what ``--json`` prints and ``pipeline`` writes).

Each builder reads a stage's result and formats nothing: numbers stay numbers (complex ones as
``[re, im]`` pairs, :func:`maglevctl.domain.format.complex_list`; a non-finite margin as its string), so the
documents are byte-stable.  The one computation here is the linear model's static load offset of a
remote design (:func:`maglevctl.lifted.prediction.static_prediction`), which the summary reports beside
the design's rates.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from maglevctl._version import __version__
from maglevctl.api.stages import Identification
from maglevctl.domain.design import Design
from maglevctl.domain.format import complex_list
from maglevctl.domain.spec import LoadedSpec, PlantSpec
from maglevctl.lifted.prediction import static_prediction
from maglevctl.local.stage import LocalStage
from maglevctl.plant.analysis import summarise
from maglevctl.remote.family import per_delay_cap
from maglevctl.remote.stage import RemoteStage
from maglevctl.simulate.engine import MonteCarloResult
from maglevctl.simulate.scenarios import ScenarioResult


def check_summary(loaded: LoadedSpec) -> dict[str, Any]:
    """The JSON summary of ``check``: the spec's model, its poles, controllability and observability.

    ``pipeline`` writes this document as check.json (``maglevctl_version``
    marks it as maglevctl's).
    """
    s = summarise(loaded.spec)
    return {
        "maglevctl_version": __version__,
        "name": s.name,
        "plant_sha256": loaded.sha256,
        "n_actuators": s.n_actuators,
        "n_states": s.n_states,
        "model": s.model_source,
        "single_maglev_poles": {k: complex_list(v) for k, v in s.single_poles.items()},
        "platform_poles": complex_list(s.platform_poles),
        "platform_discrete_poles": complex_list(s.platform_discrete_poles),
        "unstable_poles": complex_list(s.unstable_poles),
        "controllable": s.controllable,
        "observable": s.observable,
        "uncontrollable_modes": complex_list(s.uncontrollable_modes),
        "unobservable_modes": complex_list(s.unobservable_modes),
        "detectable": bool(all(m.real < 0 for m in s.unobservable_modes)),
        "stabilisable": bool(all(m.real < 0 for m in s.uncontrollable_modes)),
        "T0": s.T0,
        "N": s.N,
    }


def local_summary(spec: PlantSpec, stage: LocalStage) -> dict[str, Any]:
    """JSON-ready summary of a local design stage."""
    rows = []
    for act, d in zip(spec.actuators, stage.syntheses):
        z, p, k = d.local.zpk
        rows.append({
            "actuator": act.name,
            "order": d.local.order,
            "gamma_opt": d.local.gamma_opt,
            "gamma": d.local.gamma,
            "gamma_achieved": d.local.gamma_achieved,
            "backoff": d.local.backoff,
            "method": d.local.method,
            "zeros": complex_list(z),
            "poles": complex_list(p),
            "gain": k,
            "gain_margin": _finite(d.gain_margin),
            "phase_margin_deg": _finite(d.phase_margin_deg),
            "closed_loop_spectral_radius": d.closed_loop_spectral_radius,
        })
    a = stage.analysis
    return {
        "plant": spec.name,
        "T0": spec.sampling.T0,
        "actuators": rows,
        "local_only": {
            "spectral_radius": a.spectral_radius,
            "decay_rate": a.decay_rate,
            "stable": a.stable,
            "load_offset_y_V": None if a.load_offset_y is None else a.load_offset_y.tolist(),
            "load_offset_gap_m": None if a.load_offset_gap is None else a.load_offset_gap.tolist(),
        },
    }


def _finite(value: float) -> float | str:
    return value if math.isfinite(value) else str(value)


def _static_offsets(spec: PlantSpec, design: Design) -> dict[str, Any] | None:
    """Centre-of-mass gap offset [m] the linear model predicts under the spec's load, per delay."""
    if spec.disturbances.load is None:
        return None
    p = static_prediction(spec, design.local, design.remote, design.kalman)
    return {"local_only": p.local_only_z, "hierarchical": {str(d): z for d, z in sorted(p.hierarchical_z.items())}}


def remote_summary(spec: PlantSpec, stage: RemoteStage) -> dict[str, Any]:
    """JSON-ready summary of a remote design stage."""
    r = stage.design.remote
    res = stage.result
    return {
        "plant": spec.name,
        "N": r.N,
        "T": r.T,
        "delays": list(r.delays),
        "integral": r.integral,
        "n_states": int(r.F.shape[1]),
        "F_shape": list(r.F.shape),
        "theta_max": r.theta_max,
        "theta_search_bounds": [spec.remote_design.theta_search_min, spec.remote_design.theta_search_max],
        "theta_used": r.theta,
        "theta_certified": r.theta_certified,
        "backoff": r.backoff,
        "spectral_radius": {str(d): v for d, v in sorted(res.spectral_radii.items())},
        "bound_exp_minus_theta_T": float(math.exp(-r.theta * r.T)),
        "theta_open_loop": r.theta_open_loop,
        # null: that delay alone cannot be stabilised (no verified gain even at theta = 0)
        "theta_per_delay_alone": {str(d): (v.theta_max if np.isfinite(v.theta_max) else None)
                                  for d, v in sorted(stage.per_delay.items())},
        # the per-delay searches stop here: a value at the cap means "at least"
        "theta_per_delay_cap": per_delay_cap(r.theta_max, r.T) if stage.per_delay else None,
        "per_delay_gain_radii": {
            str(d): {str(k): x for k, x in sorted(v.spectral_radii.items())} for d, v in sorted(stage.per_delay.items())
        },
        "gain_norm": float(np.linalg.norm(r.F, 2)),
        "static_load_offset_m": _static_offsets(spec, stage.design),
        "symmetry": None if stage.symmetry is None else {
            "group": f"C{stage.symmetry.n}", "frequencies": list(stage.symmetry.frequencies),
            "block_states": list(stage.symmetry.sizes)},
        "deployable": None if stage.deployable is None else {
            "theta": stage.deployable.theta,
            "gamma_m": stage.deployable.gamma,
            "gamma_required_m": stage.deployable.requirements.gamma,
            "gamma_ratio": stage.deployable.requirements.gamma_ratio,
            "amplitude_margin": stage.deployable.amplitude_margin,
            "r_max_V": [float(v) for v in stage.deployable.requirements.r_max],
            "v_max_V": [float(v) for v in stage.deployable.requirements.v_max],
            "alpha": stage.deployable.requirements.alpha,
            "design_scenarios": [m.scenario.name for m in stage.deployable.models],
            "rounds": stage.deployable.rounds,
            "checked_scenarios": stage.deployable.checked,
            "failing_scenarios": list(stage.deployable.failures),
            "common_x_scenarios": stage.deployable.common_x,
            "solves": stage.deployable.n_solves,
        },
        "observer_error_decay": None if stage.observer_decay is None else {
            str(d): v for d, v in sorted(stage.observer_decay.items())},
        "policy": r.policy,
        "objective": r.objective,
        "certificate": r.certificate,
        "late_probability": r.late_probability if r.policy == "buffered" else None,
        # the common worst-case design's rate, when the written gain is another objective's / certificate's
        "theta_max_worst_case": stage.theta_worst_case,
        "solver": r.solver,
        "n_solves": r.n_solves,
        "solve_time_s": round(res.solve_time_s, 3),
    }


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def scenario_summary(result: ScenarioResult, seed: int, plant_model: str) -> dict[str, Any]:
    """JSON-ready summary of a simulated scenario."""
    rows = []
    for vr in result.variants:
        res = vr.result
        rows.append({
            "label": vr.variant.label,
            "remote": vr.variant.remote is not None,
            "remote_integral": bool(vr.variant.remote is not None and vr.variant.remote.integral),
            "stays_up": bool(res.stays_up[0]),
            "fall_time_s": _num(float(res.fall_time[0])),
            "peak_position_error_m": _num(float(res.peak_error[0])),
            "final_position_error_m": _num(float(res.final_error[0])),
            "predicted_offset_m": _num(vr.predicted_offset),
        })
    first = result.variants[0]
    return {
        "scenario": result.scenario.name,
        "plant": first.experiment.spec.name,
        "plant_model": plant_model,
        "duration_s": first.experiment.duration,
        "seed": seed,
        "rk4_substeps": first.experiment.substeps if plant_model == "nonlinear" else None,
        "stays_up": rows[0]["stays_up"],
        "fall_time_s": rows[0]["fall_time_s"],
        "peak_position_error_m": rows[0]["peak_position_error_m"],
        "final_position_error_m": rows[0]["final_position_error_m"],
        "agrees_with_paper": result.agrees_with_paper,
        "variants": rows,
        "notes": list(result.notes),
    }


def _dist(d: Any) -> dict[str, Any]:
    return {k: _num(getattr(d, k)) if k != "count" else d.count for k in ("count", "mean", "std", "p05", "p50", "p95", "max")}


def monte_carlo_summary(mc: MonteCarloResult, scheduler: str | None, plant_model: str) -> dict[str, Any]:
    """JSON-ready Monte Carlo summary."""
    return {
        "runs": mc.runs,
        "seed": mc.seed,
        "where": scheduler or "local",
        "parameter_spreads": plant_model == "nonlinear",
        "stays_up_share": mc.stays_up_share,
        "peak_position_error_m": _dist(mc.peak),
        "final_position_error_m": _dist(mc.final),
        "fall_time_s": _dist(mc.falls),
    }


def identify_summary(found: Identification, written: dict[str, str] | None) -> dict[str, Any]:
    """The JSON document of ``identify`` (SI units; key names carry them where ambiguous)."""
    fit, log = found.fit, found.log
    return {
        "actuator": found.actuator.name,
        "log": str(log.path),
        "position_units": log.position_units,
        "K3": found.actuator.K3,
        "Q": fit.Q,
        "Q_stderr": fit.stderr,
        "Q_ci95": list(fit.ci95),
        "offset_V": fit.offset,
        "offset_stderr_V": fit.offset_stderr,
        "r_squared": fit.r_squared,
        "residual_rms_V": fit.residual_rms,
        "n_samples": fit.n_samples,
        "n_used": fit.n_used,
        "n_effective": fit.n_effective,
        "sample_rate_Hz": fit.sample_rate,
        "savgol_window": fit.window,
        "savgol_window_s": fit.window / fit.sample_rate,
        "savgol_polyorder": fit.polyorder,
        "position_noise_m": fit.position_noise,
        "eiv_attenuation": fit.eiv_attenuation,
        "filter_gain_error": fit.filter_gain_error,
        "durbin_watson_decimated": fit.durbin_watson,
        "lag_s": fit.lag,
        "lag_z": fit.lag_z,
        "warnings": list(fit.warnings),
        "written": written,
    }
