"""``maglevctl pipeline``: every stage on one plant spec, artefacts under one directory.

The run is :func:`maglevctl.api.pipeline.pipeline`, composed of the commands' API calls
(:mod:`maglevctl.api.commands`); this module prints each stage's summary through the command's own
printer, and the closing table.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import FORCE_HELP, echo_json, note, run
from maglevctl.cli.check import print_check
from maglevctl.cli.codegen import print_codegen
from maglevctl.cli.design_local import print_local_summary
from maglevctl.cli.design_remote import print_remote_summary
from maglevctl.cli.simulate import print_summary
from maglevctl.cli.verify import print_verify
from maglevctl.domain.format import fmt, fmt_mm


def pipeline(
    plant: Path = typer.Argument(..., help="Plant spec (YAML)."),
    output: Path = typer.Option(Path("build"), "-o", "--output", "--out",
                                help="Directory for all artefacts and plots."),
    integral: bool = typer.Option(True, "--integral/--no-integral",
                                  help="Also run the stages with remote integral action."),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
) -> None:
    """Run the whole toolchain: check, design-local, design-remote, verify, codegen, simulate, report.

    Artefacts: OUTPUT/check.json, OUTPUT/design.h5 and design.certificate.json
    (and design_integral.*), the stage summaries OUTPUT/design_local.json and
    OUTPUT/design_remote*.json, OUTPUT/codegen/, OUTPUT/traces/, OUTPUT/plots/
    and the design review OUTPUT/report.html.  Ends with a summary table
    (rates, verdicts, offsets, stays up).
    """

    def body() -> None:
        summary = pipeline_command(plant, output, integral=integral, force=force, quiet=json_out)
        if json_out:
            echo_json(summary)
        else:
            print_pipeline_summary(summary)

    run(body)


def _printers() -> dict[str, Any]:
    """The printer of each kind of :func:`maglevctl.api.pipeline.pipeline`'s ``on_stage`` (the command's own)."""
    return {"say": typer.echo, "check": print_check, "design_local": print_local_summary,
            "design_remote": print_remote_summary, "verify": print_verify, "codegen": print_codegen,
            "simulate": print_summary}


def pipeline_command(plant: Path, out: Path, integral: bool = True, force: bool = False,
                     quiet: bool = False) -> dict[str, Any]:
    """:func:`maglevctl.api.pipeline.pipeline` with each stage printed as its command prints it; the summary.

    ``quiet`` suppresses the per-stage printouts (``--json``: stdout carries only the summary).
    """
    from maglevctl.api.pipeline import pipeline as run_pipeline  # lazy: the whole library, ~2.6 s

    printers = _printers()

    def on_stage(kind: str, payload: Any) -> None:
        printers[kind](payload)

    return run_pipeline(plant, out, integral=integral, force=force, on_stage=None if quiet else on_stage, note=note)


def print_pipeline_summary(s: dict[str, Any]) -> None:
    """The closing table of ``pipeline``."""
    typer.echo(f"== summary for {s['plant']} in {s['output']}")
    head = (f"  {'variant':<9} {'theta_max':>9} {'theta':>7} {'||F||':>8} {'verify':>6} {'codegen':>9} "
            f"{'offset (linear)':>15} {'offset (sim)':>12}  stays up")
    typer.echo(head)
    typer.echo(f"  {'':<9} {'[1/s]':>9} {'[1/s]':>7}")
    for r in s["summary"]:
        up = "yes" if r["stays_up"] else f"no, falls at {fmt(r['fall_time_s'], 2)} s"
        typer.echo(f"  {r['variant']:<9} {fmt(r['theta_max_per_s'], 2):>9} {fmt(r['theta_used_per_s'], 2):>7} "
                   f"{fmt(r['gain_norm'], 3, 'g'):>8} {'PASS' if r['verified'] else 'FAIL':>6} "
                   f"{'certified' if r['certified_codegen'] else 'NOT':>9} {fmt_mm(r['predicted_offset_m']):>15} "
                   f"{fmt_mm(r['final_offset_m']):>12}  {up}")
    if not s["integral"]:
        typer.echo("  (integral stage skipped: --no-integral)")
