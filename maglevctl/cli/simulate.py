"""``maglevctl simulate``: the paper's experiments, and Monte Carlo (locally or on Dask)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import FORCE_HELP, echo_json, run
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.format import fmt_mm
from maglevctl.domain.text import shown_all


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
        from maglevctl.api import commands  # lazy: the whole library (numpy, scipy, control, h5py): 2.6 s

        if runs is not None and runs < 1:
            # 0 would be "no Monte Carlo", which is what omitting --runs means: a typo, or a script's empty count.
            raise InputFileError(f"--runs must be >= 1 (omit it for a single run without Monte Carlo), got {runs}")
        summary = commands.simulate(plant, design, scenario, output, duration, seed, runs or 0, scheduler, plant_model,
                                    delay_trace, noise, plots, delays=delays, force=force,
                                    progress=None if json_out else _bar)
        if json_out:
            echo_json(summary)
        else:
            print_summary(summary)

    run(body)


def _bar(runs: int, label: str) -> Any:
    """The Monte Carlo's progress bar (the API's ``progress``)."""
    return typer.progressbar(length=runs, label=label)


def print_summary(s: dict[str, Any]) -> None:
    """The human-readable simulate summary (the same for ``simulate`` and ``pipeline``)."""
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
