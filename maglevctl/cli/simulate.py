"""``maglevctl simulate``: the paper's experiments, and Monte Carlo (locally or on Dask)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import FORCE_HELP, echo_json, run


def simulate(
    plant: Path = typer.Argument(..., help="Plant spec (YAML) the design was made from."),
    design: Path = typer.Argument(..., help="Design file (design.h5)."),
    scenario: str = typer.Option(..., "--scenario", help="The paper's experiment: preliminary, experiment-1, "
                                                         "experiment-2, experiment-3 or experiment-4; the older names "
                                                         "single, local-only, local-only-integral, hierarchical and "
                                                         "hierarchical-integral are aliases for one release "
                                                         "(docs/simulate.md); remote-only; runtime safety: switch, "
                                                         "saturation, link-loss, late-packets (docs/method.md, "
                                                         "section 10)."),
    output: Path = typer.Option(Path("traces.h5"), "-o", "--output", help="Traces file to write."),
    duration: float | None = typer.Option(None, "--duration", help="Simulated time [s]; default load time + 4 s "
                                          "(longer where a runtime scenario needs it)."),
    seed: int = typer.Option(0, "--seed", help="Seed of delays, noise and parameter draws (an integer >= 0)."),
    runs: int | None = typer.Option(
        None, "--runs", help="Monte Carlo runs over delays, noise and the spec's parameter spreads (>= 1) "
                             "[default: none, one simulated run]."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler address for the Monte Carlo."),
    plant_model: str = typer.Option("nonlinear", "--plant", help="nonlinear (force law, RK4) or linear (the spec's "
                                                                 "linear model, ZOH)."),
    delay_trace: Path | None = typer.Option(None, "--delay-trace", help="Text file of delays (units of T0), one per "
                                                                        "remote period, used cyclically."),
    noise: bool = typer.Option(True, "--noise/--no-noise", help="Sensor noise of variance kalman.W."),
    delays: str = typer.Option("design", "--delays", help="design: i.i.d. draws from the design's delay "
                                                         "probabilities; bus: an event simulation of the spec's "
                                                         "network.profibus (docs/bus.md)."),
    plots: Path | None = typer.Option(None, "--plots", help="Directory for PNG plots."),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
) -> None:
    """Simulate a design on the nonlinear platform with its network, noise and load.

    Reports whether the platform stays up (or when it falls), the peak and
    final centre-of-mass position error, and what the linear model predicts
    for the offset.  With --runs K, a Monte Carlo over delay sequences, noise
    and the spec's parameter spreads reports the share that stays up.
    """

    def body() -> None:
        from maglevctl.domain.errors import InputFileError

        if runs is not None and runs < 1:
            # 0 would be "no Monte Carlo", which is what omitting --runs means: a typo, or a script's empty count.
            raise InputFileError(f"--runs must be >= 1 (omit it for a single run without Monte Carlo), got {runs}")
        summary = simulate_command(plant, design, scenario, output, duration, seed, runs or 0, scheduler, plant_model,
                                   delay_trace, noise, plots, progress=not json_out, delays=delays, force=force)
        if json_out:
            echo_json(summary)
        else:
            print_summary(summary)

    run(body)


#: The largest --seed: it is stored in the traces file as a 64-bit signed integer.
MAX_SEED = 2**63 - 1

#: The largest delay-trace file: one small integer per remote period, so even
#: an hour at 1 kHz is a few hundred kB.
MAX_DELAY_TRACE_BYTES = 64 * 1024 * 1024


def read_delay_trace(path: Path) -> list[int]:
    """Delays from a text file: integers separated by whitespace or commas, '#' comments."""
    from maglevctl.domain.errors import InputFileError

    from maglevctl.io.inputs import require_input_file

    require_input_file(path, "delay trace file")
    if path.stat().st_size > MAX_DELAY_TRACE_BYTES:
        raise InputFileError(f"{path}: delay trace of {path.stat().st_size} bytes exceeds "
                             f"{MAX_DELAY_TRACE_BYTES} bytes (one delay per remote period)")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such delay trace file") from None
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{path}: not a UTF-8 text delay trace ({exc.reason} at byte {exc.start})") from None
    out = []
    for lineno, line in enumerate(text.splitlines(), 1):
        for tok in line.split("#", 1)[0].replace(",", " ").split():
            try:
                out.append(int(tok))
            except ValueError:
                raise InputFileError(f"{path}: line {lineno}: '{tok}' is not an integer delay") from None
    return out


def simulate_command(
    plant: Path, design_path: Path, scenario: str, output: Path, duration: float | None, seed: int, runs: int,
    scheduler: str | None, plant_model: str, delay_trace: Path | None, noise: bool, plots: Path | None,
    progress: bool = False, delays: str = "design", force: bool = False, loaded: Any = None,
) -> dict[str, Any]:
    """Everything ``simulate`` does but printing; returns the JSON summary.

    ``delays`` is 'design' (i.i.d. draws from the design's probabilities) or
    'bus' (the event simulation of the spec's ``network.profibus``).  Every
    argument, output path and resource limit is checked before the
    simulation allocates anything.
    """
    import math

    from maglevctl.io.design_h5 import read_design
    from maglevctl.io.traces import plot_monte_carlo, plot_scenario, write_traces
    from maglevctl.simulate.scenarios import build_scenario, run_scenario
    from maglevctl.simulate.engine import check_delay_trace
    from maglevctl.domain.errors import InputFileError
    from maglevctl.domain.spec import load_spec_file
    from maglevctl.domain.embedded import spec_of_design
    from maglevctl.domain.limits import DURATION_S, RUNS, check_value
    from maglevctl.io.output import guard_directory, guard_not_inputs, guard_output

    if plant_model not in ("nonlinear", "linear"):
        raise InputFileError(f"--plant must be 'nonlinear' or 'linear', got '{plant_model}'")
    if runs < 0:
        raise InputFileError(f"--runs must be >= 0, got {runs}")
    if seed < 0:
        raise InputFileError(f"--seed must be an integer >= 0, got {seed}")
    if seed > MAX_SEED:
        raise InputFileError(f"--seed must be at most {MAX_SEED} (2**63 - 1, stored in the traces file), got {seed}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputFileError(f"--duration must be > 0 [s], got {duration}")
    if duration is not None:
        check_value(duration, DURATION_S, "--duration")
    check_value(runs, RUNS, "--runs")
    if scheduler is not None and runs == 0:
        raise InputFileError("--scheduler runs the Monte Carlo: give --runs K as well")
    plot_files = [] if plots is None else [plots / f"{scenario}.png"] + (
        [plots / f"{scenario}_monte_carlo.png"] if runs > 0 else [])
    guard_not_inputs([output, *plot_files],
                     [("plant spec", plant), ("design file", design_path), ("delay trace", delay_trace)])
    guard_output(output, force=force, what="traces file")
    if plots is not None:
        guard_directory(plots, "--plots directory")
        guard_output(plots / f"{scenario}.png", force=force, what="plot")
        if runs > 0:
            guard_output(plots / f"{scenario}_monte_carlo.png", force=force, what="plot")
    loaded = loaded if loaded is not None else load_spec_file(plant)
    d = read_design(design_path)
    spec = spec_of_design(d, loaded)
    sc = build_scenario(scenario, spec, d)
    load = spec.disturbances.load
    dur = duration if duration is not None else max((load.time if load is not None else 1.0) + 4.0,
                                                    sc.min_duration or 0.0)
    check_value(dur, DURATION_S, "the simulated duration")
    estimate_memory(spec, sc, dur, runs)
    trace = None
    if delay_trace is not None:
        subject_remote = sc.variants[0].remote
        trace = read_delay_trace(delay_trace)
        if subject_remote is None:
            raise InputFileError(f"--delay-trace: scenario '{scenario}' has no remote level and no network delays")
        trace = list(check_delay_trace(trace, subject_remote))
    sampler = _delay_sampler(delays, spec, sc.variants[0].remote, delay_trace is not None)
    result = run_scenario(sc, spec, dur, seed=seed, plant_model=plant_model, noise=noise, delay_trace=trace,
                          delay_sampler=sampler)
    mc = None
    if runs > 0:
        mc = _monte_carlo(result.variants[0].experiment, runs, seed, scheduler, plant_model, progress)
    write_traces(output, result, plant_sha256=loaded.sha256, seed=seed, plant_model=plant_model, monte_carlo=mc)
    summary = scenario_summary(result, seed, plant_model)
    summary["delays"] = delays
    summary["output"] = str(output)
    if mc is not None:
        summary["monte_carlo"] = monte_carlo_summary(mc, scheduler, plant_model)
    if plots is not None:
        plot_scenario(result, plots / f"{scenario}.png")
        summary["plots"] = [str(plots / f"{scenario}.png")]
        if mc is not None:
            plot_monte_carlo(mc, f"{spec.name}: {scenario}", plots / f"{scenario}_monte_carlo.png")
            summary["plots"].append(str(plots / f"{scenario}_monte_carlo.png"))
    return summary


def _delay_sampler(delays: str, spec: Any, remote: Any, has_trace: bool) -> Any:
    """The delay source of ``--delays``: None for the design's i.i.d. draws, the bus event simulation for 'bus'."""
    from maglevctl.domain.errors import InputFileError

    if delays == "design":
        return None
    if delays != "bus":
        raise InputFileError(f"--delays must be 'design' or 'bus', got '{delays}'")
    if has_trace:
        raise InputFileError("--delays bus and --delay-trace both choose the delays: give one")
    if spec.network.profibus is None:
        raise InputFileError("--delays bus: the plant spec has no network.profibus section")
    if remote is None:
        raise InputFileError("--delays bus: the scenario has no remote level and no network delays")
    from maglevctl.network.delays import delay_model
    from maglevctl.network.events import bus_simulator

    # The closed form knows every delay the event simulation can produce:
    # refuse before simulating when the design has no model for one of them.
    model = delay_model(spec.network.profibus, spec.sampling.T0)
    missing = sorted(set(model.delays) - set(remote.delays))
    if missing:
        raise InputFileError(f"--delays bus: the bus model gives delay {missing[0]} (units of T0), not in the "
                             f"design's delay set {list(remote.delays)}")
    return bus_simulator(spec.network.profibus, spec.sampling.T0, spec.sampling.N)


#: Bytes per double, and the factor for temporaries (a step's intermediate
#: arrays, the copy h5py makes while writing) on top of the arrays that live
#: through a run.
_DOUBLE = 8
_TEMPORARIES = 2.0


def estimate_memory(spec: Any, scenario: Any, duration: float, runs: int) -> float:
    """Bytes a simulation allocates (refused above the memory limit before anything is allocated).

    Per variant, the kept traces: states ``(n_steps + 1) x n_x`` with
    ``n_x = n + 6 +`` the local controllers' orders, outputs, controls,
    references and noise ``n_steps x n`` each, delays per remote period; for a
    Monte Carlo, one batch of :data:`maglevctl.simulate.engine.DEFAULT_CHUNK`
    runs of noise and delays (the outcomes are three numbers per run).
    """
    from maglevctl.domain.limits import check_memory
    from maglevctl.simulate.engine import DEFAULT_CHUNK

    n = spec.n_actuators
    n_steps = int(math.ceil(duration / spec.sampling.T0))
    n_periods = -(-n_steps // spec.sampling.N)
    per_variant = 0.0
    for v in scenario.variants:
        n_x = n + 6 + sum(int(c.order) for c in v.local)
        per_variant += (n_steps + 1) * (n_x + 1) + 4 * n_steps * n + n_periods
    batch = min(runs, DEFAULT_CHUNK) * (n_steps * n + n_periods) + 3 * runs if runs > 0 else 0
    estimate = _DOUBLE * _TEMPORARIES * (per_variant + batch)
    check_memory(estimate, f"simulating {duration:g} s ({n_steps} steps of T0"
                           f"{f', {runs} Monte Carlo runs' if runs else ''})")
    return estimate


def _monte_carlo(exp: Any, runs: int, seed: int, scheduler: str | None, plant_model: str, progress: bool) -> Any:
    from dataclasses import replace

    from maglevctl.simulate.engine import monte_carlo

    mc_exp = replace(exp, uncertainty=plant_model == "nonlinear")
    label = f"Monte Carlo ({runs} runs{' on ' + scheduler if scheduler else ''})"
    with typer.progressbar(length=runs, label=label, file=None if progress else _Null()) as bar:
        if scheduler is None:
            return monte_carlo(mc_exp, runs, seed, progress=bar.update)
        from maglevctl.simulate.dask_cluster import monte_carlo_dask

        return monte_carlo_dask(mc_exp, runs, seed, scheduler, progress=bar.update)


class _Null:
    """A sink for the progress bar under --json (stdout carries the JSON)."""

    def write(self, _text: str) -> int:
        return 0

    def flush(self) -> None:
        return None

    def isatty(self) -> bool:
        return False


def _num(x: float | None) -> float | None:
    import math

    return None if x is None or not math.isfinite(x) else float(x)


def scenario_summary(result: Any, seed: int, plant_model: str) -> dict[str, Any]:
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


def monte_carlo_summary(mc: Any, scheduler: str | None, plant_model: str) -> dict[str, Any]:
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


def print_summary(s: dict[str, Any]) -> None:
    """The human-readable simulate summary (the same for ``simulate`` and ``pipeline``)."""
    from maglevctl.cli.format import fmt_mm
    from maglevctl.domain.text import shown_all

    s = shown_all(s)  # names and paths from the input, non-printables escaped
    def mm(x: float | None) -> str:
        return fmt_mm(x, 4, "f")

    typer.echo(f"scenario {s['scenario']} on {s['plant']} ({s['plant_model']} plant, {s['duration_s']:g} s, seed {s['seed']}"
               + (", delays from the bus event simulation)" if s.get("delays") == "bus" else ")"))
    for r in s["variants"]:
        state = "stays up" if r["stays_up"] else f"FALLS at t = {r['fall_time_s']:.3f} s"
        typer.echo(f"  {r['label']}: {state}; peak |z| {mm(r['peak_position_error_m'])}, final z "
                   f"{mm(r['final_position_error_m'])}; linear static prediction {mm(r['predicted_offset_m'])}")
    for note in s["notes"]:
        typer.echo(f"  note: {note}")
    if "monte_carlo" in s:
        m = s["monte_carlo"]
        typer.echo(f"Monte Carlo: {m['runs']} runs ({m['where']}), {100 * m['stays_up_share']:.1f} % stay up")
        for key, name in (("peak_position_error_m", "peak |z|"), ("final_position_error_m", "final z")):
            dd = m[key]
            if dd["count"]:
                typer.echo(f"  {name}: median {mm(dd['p50'])}, 5-95 % [{mm(dd['p05'])}, {mm(dd['p95'])}], "
                           f"max {mm(dd['max'])}")
    typer.echo(f"wrote {s['output']}")
    for p in s.get("plots", []):
        typer.echo(f"wrote {p}")
