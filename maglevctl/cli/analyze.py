"""``maglevctl analyze``: what would make the local-only loop fall, and where the usable local period ends."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import echo_json, run
from maglevctl.domain.errors import InputFileError

ANALYSES = ("local-only", "period")


def analyze(
    what: str = typer.Argument(..., help="local-only (destabilising margins of the local-only loop) or period "
                                         "(sweep of the local period T0)."),
    plant: Path = typer.Argument(..., help="Plant spec (YAML)."),
    design: Path | None = typer.Option(None, "--design", help="Use this design's local controllers (local-only; "
                                                               "default: design them from the spec)."),
    periods: str = typer.Option("2.5,5,7.5,10,12.5,15,17.5,20,22.5,25", "--periods",
                                help="Local periods to sweep [ms], comma-separated (period)."),
    runs: int = typer.Option(20, "--runs", help="Monte Carlo draws of the spec's uncertainty per period (period)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the Monte Carlo draws (period)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
) -> None:
    """Analyses of the local level beside the pipeline (docs/method.md §3).

    ``local-only``: the smallest single change of the plant (each physical
    parameter alone, a computation delay, a sensor or amplifier lag, the
    paper's printed model (14)) that makes the linear local-only loop
    unstable with the coin on the platform, for the controllers without and
    with the integral weight.  ``period``: for each local period, the spec's
    H-infinity design of every maglev at that period, its nominal stability,
    its additive-uncertainty margin 1 / max |K/(1+KG)|, and the share of
    Monte Carlo draws of the spec's uncertainty whose local-only platform
    loop stays stable.
    """

    def body() -> None:
        from maglevctl.api import commands  # lazy: the whole library (numpy, scipy, control, h5py): 2.6 s

        if what not in ANALYSES:
            raise InputFileError(f"unknown analysis '{what}'; choose one of {', '.join(ANALYSES)}")
        if what == "local-only":
            summary = commands.analyze_local_only(plant, design)
            echo_json(summary) if json_out else print_local_only(summary)
        else:
            try:
                Ts = [float(p) * 1e-3 for p in periods.split(",") if p.strip()]
            except ValueError:
                raise InputFileError(f"--periods: not a comma-separated list of numbers: {periods!r}") from None
            if not Ts or any(T <= 0 for T in Ts):
                raise InputFileError("--periods: give at least one period > 0 [ms]")
            if runs < 0:
                raise InputFileError(f"--runs: must be >= 0, got {runs}")
            summary = commands.analyze_period(plant, Ts, runs, seed)
            echo_json(summary) if json_out else print_period(summary)

    run(body)


def print_local_only(s: dict[str, Any]) -> None:
    load = f" with the {s['load_kg'] * 1e3:g} g load on the platform" if s["load_kg"] else ""
    typer.echo(f"destabilising margins of the local-only loop of {s['plant']}{load} (linear, nominal; the smallest "
               "single change that makes it unstable)")
    for t in s["tables"]:
        typer.echo(f"  controllers {t['controllers']}: spectral radius {t['spectral_radius']:.4f} at T0")
        for m in t["margins"]:
            label = f"{m['candidate']} {m['direction']}".strip()
            typer.echo(f"    {label:48s} {m['text']}")


def print_period(s: dict[str, Any]) -> None:
    typer.echo(f"local period sweep of {s['plant']}: H-infinity design of every maglev at each period "
               f"(the spec's weights), local-only platform loop; {s['runs']} Monte Carlo draws (seed {s['seed']})")
    typer.echo("   T0 [ms]  nominal  spectral radius  additive margin  MC share stable")
    for r in s["periods"]:
        if not r["designed"]:
            typer.echo(f"  {r['T0'] * 1e3:8.3g}  no design: {r['note']}")
            continue
        share = "-" if r["monte_carlo_stable_share"] is None else f"{r['monte_carlo_stable_share'] * 100:.0f} %"
        typer.echo(f"  {r['T0'] * 1e3:8.3g}  {'stable' if r['nominal_stable'] else 'UNSTABLE':8s} "
                   f"{r['spectral_radius']:15.4f}  {r['additive_margin']:15.4g}  {share:>15s}")
