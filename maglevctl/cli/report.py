"""``maglevctl report``: the design review of a build directory as one self-contained HTML page."""

from __future__ import annotations

from pathlib import Path

import typer

from maglevctl import api
from maglevctl.cli._common import run


def report(
    directory: Path = typer.Argument(..., help="Build directory (what pipeline / make demo wrote)."),
    output: Path | None = typer.Option(None, "-o", "--output", help="HTML file to write [default: DIR/report.html]."),
    reproduction: Path | None = typer.Option(
        None, "--reproduction", help="Also write the reproduction of the paper as Markdown to this file "
                                     "(docs/reproduction.md), and include it in the page."),
    with_reproduction: bool | None = typer.Option(
        None, "--with-reproduction/--without-reproduction",
        help="Include the paper's reproduction section [default: for the paper's rig only]."),
) -> None:
    """Review a build: plant, local and remote levels, certificates, simulations, generated files.

    One HTML file with inline SVG plots, no scripts and nothing fetched:
    readable offline, printable, usable at phone width.  Every number on the
    page is read from the artefacts in DIR.
    """

    def body() -> None:
        for path in api.report(directory, output, reproduction=reproduction, with_reproduction=with_reproduction):
            typer.echo(f"wrote {path}")

    run(body)
