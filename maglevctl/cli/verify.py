"""``maglevctl verify``: independent stability certificates; the exit code is a CI gate."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.api.headlines import check_headline
from maglevctl.cli._common import FORCE_HELP, run
from maglevctl.domain.text import shown_all


def verify(
    design: Path = typer.Argument(..., help="Design file (design.h5 with /local, /remote, /kalman)."),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Certificate to write [default: <design stem>.certificate.json beside the design]."
    ),
    plant: Path | None = typer.Option(
        None, "--plant", help="Plant spec to check against (its sha256 must match the design's)."
    ),
    require: str | None = typer.Option(
        None, "--require",
        help="Comma-separated gating checks [default: model_match,spectral_radius,lyapunov_exact,mean_square,"
             "robust_sampled,attenuation,amplitude,observer,fallback]. Names: spectral_radius, lyapunov_float, "
             "lyapunov_exact, mean_square, jsr, observer, out_of_grid, model_match, robust (proven bracket; required, it "
             "also tries the parameter-dependent Lyapunov functions: tens of seconds), "
             "robust_sampled, attenuation, amplitude, offset_sampled, attenuation_output, amplitude_output, late_packet, mean_square_exact, "
             "lyapunov_delay_dependent, fallback.",
    ),
    junit: Path | None = typer.Option(
        None, "--junit",
        help="Also write the checks as JUnit XML (one testcase per check; a failed required check a failure, "
             "a failed informational one skipped) for a CI system's test report.",
    ),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print the certificate instead of a summary."),
) -> None:
    """Recompute the design from the spec, check it independently, write the certificate.

    Exit 0 when every required check passes, 1 when one fails (named), 2 for bad input.
    """

    def body() -> None:
        from maglevctl.api import commands  # lazy: the whole library (numpy, scipy, control, h5py): 2.6 s

        result = commands.verify(design, output, plant, require, force=force, junit=junit)
        if json_out:
            from maglevctl.io.certificate import dumps_certificate  # lazy: numpy, 0.13 s of start-up

            typer.echo(dumps_certificate(result["certificate"]), nl=False)
        else:
            print_verify(result)
        commands.raise_if_failed(result)  # a failed required check: exit 1

    run(body)


def print_verify(result: dict[str, Any]) -> None:
    """The human-readable verify summary (the same for ``verify`` and ``pipeline``)."""
    result = shown_all(result)  # names and paths from the input, non-printables escaped
    for c in result["certificate"]["checks"]:
        flag = "PASS" if c["passed"] else "FAIL"
        gate = "required" if c["required"] else "info"
        typer.echo(f"  {flag}  {c['name']:<16} ({gate})  {check_headline(c)}")
    typer.echo(f"wrote {result['output']}")
    if result.get("junit"):
        typer.echo(f"wrote {result['junit']}")
    if result["passed"]:
        typer.echo(f"verified: every required check passed ({', '.join(result['required'])})")

