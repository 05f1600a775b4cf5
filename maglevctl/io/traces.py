"""traces.h5 and the simulation plots.

Layout of traces.h5::

    /            attrs: format_version, maglevctl_version, plant_name, plant_sha256, scenario,
                        seed, plant_model, T0, N, duration_s, agrees_with_paper (only when the
                        spec is the paper's rig and the run covers its experiment), notes (JSON list)
    /variants/<label>   attrs: role (subject | comparison), stays_up, fall_time_s (NaN if up),
                               peak_position_error_m, final_position_error_m, predicted_offset_m
        time        (n_steps+1,)        [s]
        states      (n_steps+1, n_x)    deviations from the operating point, contract order
                                        (attr state_names); NaN after a fall
        outputs     (n_steps, n)        measured sensor outputs y [V] (with noise)
        controls    (n_steps, n)        applied coil voltages v (deviation, saturated) [V]
        references  (n_steps, n)        references r applied to the local loops [V]
        delays      (n_periods,)        network delay of each remote period [T0] (0: no remote)
        events      table (time [s], name): load placed, fall
    /monte_carlo   (with --runs)  fall_time_s, peak_position_error_m, final_position_error_m per run
                   attrs: runs, seed, stays_up_share, uncertainty (JSON)

Written whole to a temporary file renamed into place, with a fixed order
and no timestamps, so the same inputs give the same bytes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import h5py

from maglevctl._version import __version__
from maglevctl.io.atomic import atomic_path
from maglevctl.plant.model import state_names
from maglevctl.simulate.scenarios import ScenarioResult
from maglevctl.simulate.engine import MonteCarloResult, time_axis
from maglevctl.io.plots import pyplot, save_figure

FORMAT_VERSION = 1

_EVENT_DTYPE = np.dtype([("time", "<f8"), ("name", "S32")])


def _nan(value: float | None) -> float:
    return float("nan") if value is None else float(value)


def write_traces(
    path: str | Path,
    result: ScenarioResult,
    *,
    plant_sha256: str,
    seed: int,
    plant_model: str,
    monte_carlo: MonteCarloResult | None = None,
) -> None:
    """Write a scenario's traces (and Monte Carlo outcomes) to ``path`` atomically."""
    first = result.variants[0].experiment
    spec = first.spec
    with atomic_path(path, suffix=".h5") as tmp:
        with h5py.File(tmp, "w", libver=("earliest", "v110"), track_order=True) as f:
            a = f.attrs
            a["format_version"] = FORMAT_VERSION
            a["maglevctl_version"] = __version__
            a["plant_name"] = spec.name
            a["plant_sha256"] = plant_sha256
            a["scenario"] = result.scenario.name
            a["seed"] = int(seed)
            a["plant_model"] = plant_model
            a["T0"] = float(spec.sampling.T0)
            a["N"] = int(spec.sampling.N)
            a["duration_s"] = float(first.duration)
            if result.agrees_with_paper is not None:  # absent: not the paper's rig, or a run too short to compare
                a["agrees_with_paper"] = bool(result.agrees_with_paper)
            a["notes"] = json.dumps(list(result.notes))
            g = f.create_group("variants", track_order=True)
            for i, vr in enumerate(result.variants):
                _write_variant(g.create_group(vr.variant.label, track_order=True), vr, "subject" if i == 0 else "comparison")
            if monte_carlo is not None:
                mc = f.create_group("monte_carlo", track_order=True)
                mc.attrs["runs"] = int(monte_carlo.runs)
                mc.attrs["seed"] = int(monte_carlo.seed)
                mc.attrs["stays_up_share"] = monte_carlo.stays_up_share
                mc.attrs["uncertainty"] = json.dumps(spec.uncertainty.model_dump(), sort_keys=True)
                for name, arr in (("fall_time_s", monte_carlo.fall_time), ("peak_position_error_m", monte_carlo.peak_error),
                                  ("final_position_error_m", monte_carlo.final_error)):
                    mc.create_dataset(name, data=np.asarray(arr, dtype=float), track_times=False)


def _write_variant(g: Any, vr: Any, role: str) -> None:
    exp, res = vr.experiment, vr.result
    g.attrs["role"] = role
    g.attrs["stays_up"] = bool(res.stays_up[0])
    g.attrs["fall_time_s"] = float(res.fall_time[0])
    g.attrs["peak_position_error_m"] = float(res.peak_error[0])
    g.attrs["final_position_error_m"] = float(res.final_error[0])
    g.attrs["predicted_offset_m"] = _nan(vr.predicted_offset)
    tr = res.traces

    def ds(name: str, data: np.ndarray) -> Any:
        return g.create_dataset(name, data=data, track_times=False)

    ds("time", time_axis(exp))
    states = ds("states", tr["states"][0])
    states.attrs["state_names"] = json.dumps(state_names(exp.spec))
    for key in ("outputs", "controls", "references"):
        ds(key, tr[key][0])
    ds("delays", tr["delays"][0].astype(np.int64))
    ds("events", np.array(scenario_events(vr), dtype=_EVENT_DTYPE))


def scenario_events(vr: Any) -> list[tuple[float, bytes]]:
    """(time, name) of the events of a simulated variant: load placement and fall."""
    exp, res = vr.experiment, vr.result
    events: list[tuple[float, bytes]] = []
    load = exp.spec.disturbances.load
    if load is not None:
        T0 = exp.spec.sampling.T0
        t_load = math.ceil(load.time / T0 - 1e-9) * T0
        if t_load <= exp.duration:
            events.append((t_load, b"load placed"))
    if not bool(res.stays_up[0]):
        events.append((float(res.fall_time[0]), b"fall"))
    return events


def plot_scenario(result: ScenarioResult, path: str | Path) -> None:
    """Four panels on a shared time axis: centre-of-mass position error (every variant),
    actuator 1's control signal (every variant), the supervisory signal r and the delays
    of the subject variant."""
    plt = pyplot()
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 9))
    first = result.variants[0]
    spec = first.experiment.spec
    names = [a.name for a in spec.actuators]
    zc = spec.n_actuators
    for vr in result.variants:
        t = time_axis(vr.experiment)
        tr = vr.result.traces
        label = vr.variant.label
        if not bool(vr.result.stays_up[0]):
            label += f" (falls at {float(vr.result.fall_time[0]):.2f} s)"
        axes[0].plot(t, tr["states"][0][:, zc] * 1e3, lw=0.9, label=label)
        axes[1].step(t[:-1], tr["controls"][0][:, 0], where="post", lw=0.8, label=vr.variant.label)
    axes[0].set_ylabel("z error [mm]")
    axes[0].set_title(f"{spec.name}: scenario {result.scenario.name}")
    axes[1].set_ylabel(f"v ({names[0]}) [V]")
    t = time_axis(first.experiment)
    tr = first.result.traces
    if first.variant.remote is not None:
        for i, name in enumerate(names):
            axes[2].step(t[:-1], tr["references"][0][:, i], where="post", lw=0.8, label=f"r ({name})")
        T = spec.remote_period
        d = tr["delays"][0]
        axes[3].step(np.arange(len(d)) * T, d, where="post", lw=0.8)
        axes[3].set_ylim(0, spec.sampling.N)
    else:
        axes[2].text(0.5, 0.5, "no remote level (local-only)", ha="center", va="center", transform=axes[2].transAxes)
        axes[3].text(0.5, 0.5, "no network delays (local-only)", ha="center", va="center", transform=axes[3].transAxes)
    axes[2].set_ylabel("supervisory r [V]")
    axes[3].set_ylabel("delay [T0]")
    axes[3].set_xlabel("time [s]")
    for time, name in scenario_events(first):
        for ax in axes:
            ax.axvline(time, color="k", lw=0.5, ls=":")
    for ax in axes[:3]:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    axes[3].grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def plot_monte_carlo(mc: MonteCarloResult, title: str, path: str | Path) -> None:
    """Histograms of peak and final centre-of-mass position error over the runs."""
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, data, name in ((a1, mc.peak_error, "peak |z| [mm]"), (a2, mc.final_error, "final z [mm]")):
        v = np.asarray(data)[np.isfinite(data)] * 1e3
        if v.size:
            ax.hist(v, bins=min(40, max(5, v.size // 5)))
        ax.set_xlabel(name)
        ax.grid(True, alpha=0.3)
    a1.set_ylabel("runs")
    fig.suptitle(f"{title}: {mc.runs} runs, {100 * mc.stays_up_share:.1f} % stay up")
    fig.tight_layout()
    save_figure(fig, path)
