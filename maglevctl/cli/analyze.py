"""``maglevctl analyze``: what would make the local-only loop fall, and where the usable local period ends."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import echo_json, run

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
        from maglevctl.domain.errors import InputFileError

        if what not in ANALYSES:
            raise InputFileError(f"unknown analysis '{what}'; choose one of {', '.join(ANALYSES)}")
        if what == "local-only":
            summary = local_only_summary(plant, design)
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
            summary = period_summary(plant, Ts, runs, seed)
            echo_json(summary) if json_out else print_period(summary)

    run(body)


def local_only_summary(plant: Path, design_path: Path | None) -> dict[str, Any]:
    from maglevctl.domain.spec import load_spec_file
    from maglevctl.domain.threads import small_dense_blas
    from maglevctl.report.paper import margin_tables
    from maglevctl.report.reproduction import PAPER_VALUES

    spec = load_spec_file(plant).spec
    if design_path is not None:
        from maglevctl.io.design_h5 import read_design
        from maglevctl.local.design import local_loop_of

        d = read_design(design_path)
        local_loop_of(spec, d)  # the design's controllers match the spec's actuators
        own = d.local
    else:
        from maglevctl.local.design import design_local_controllers, to_local_controller

        own = tuple(to_local_controller(a.name, s, spec)
                    for a, s in zip(spec.actuators, design_local_controllers(spec)))
    reference = PAPER_VALUES.parent if PAPER_VALUES.parent.is_dir() else None
    tables = small_dense_blas(margin_tables)(spec, own, reference)
    return {"plant": spec.name, "load_kg": None if spec.disturbances.load is None else spec.disturbances.load.mass,
            "tables": [{"controllers": t.controllers, "spectral_radius": t.rho_nominal,
                        "margins": [{"candidate": m.candidate, "kind": m.kind, "direction": m.direction,
                                     "value": m.value, "text": m.text} for m in t.margins]} for t in tables]}


def print_local_only(s: dict[str, Any]) -> None:
    load = f" with the {s['load_kg'] * 1e3:g} g load on the platform" if s["load_kg"] else ""
    typer.echo(f"destabilising margins of the local-only loop of {s['plant']}{load} (linear, nominal; the smallest "
               "single change that makes it unstable)")
    for t in s["tables"]:
        typer.echo(f"  controllers {t['controllers']}: spectral radius {t['spectral_radius']:.4f} at T0")
        for m in t["margins"]:
            label = f"{m['candidate']} {m['direction']}".strip()
            typer.echo(f"    {label:48s} {m['text']}")


def period_summary(plant: Path, periods: list[float], runs: int, seed: int) -> dict[str, Any]:
    from maglevctl.domain.spec import load_spec_file
    from maglevctl.domain.threads import small_dense_blas
    from maglevctl.local.period import period_sweep

    spec = load_spec_file(plant).spec
    rows = small_dense_blas(period_sweep)(spec, periods, runs, seed)
    return {"plant": spec.name, "runs": runs, "seed": seed,
            "periods": [{"T0": r.T0, "designed": r.designed, "nominal_stable": r.nominal_stable,
                         "spectral_radius": r.spectral_radius, "additive_margin": r.additive_margin,
                         "monte_carlo_stable_share": r.mc_share, "note": r.note} for r in rows]}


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
