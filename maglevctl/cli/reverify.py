"""``maglevctl reverify``: re-verify design files against their specs, writing nothing (the pre-commit hook)."""

from __future__ import annotations

from pathlib import Path

import typer

from maglevctl.cli._common import run
from maglevctl.domain.errors import VerificationFailed
from maglevctl.domain.text import shown


def reverify(
    files: list[Path] = typer.Argument(None, help="Files to look at; those that are maglevctl design files are verified."),
    plant: Path | None = typer.Option(
        None, "--plant",
        help="Plant spec to check every design against [default: the repository's tracked *.yaml/*.yml file "
             "whose sha256 the design records].",
    ),
) -> None:
    """Run verify's checks on each design file given, against its plant spec; write no certificate.

    For .pre-commit-hooks.yaml (hook maglevctl-verify): exit 0 when every
    design passes its gate (other files are skipped), 1 naming each design
    that fails (or whose spec is not found), 2 for bad input.
    """

    def body() -> None:
        from maglevctl.api import commands  # lazy: the whole library (numpy, scipy, control, h5py): 2.6 s

        verdicts = commands.reverify(files or [], plant)
        for v in verdicts:
            if v.status == "skipped":
                continue
            against = f" against {shown(str(v.spec))}" if v.spec is not None else ""
            line = f"  {'PASS' if v.status == 'passed' else 'FAIL'}  {shown(str(v.path))}{against}"
            typer.echo(line + ("" if v.status == "passed" else f": {v.reason}"))
        bad = [shown(str(v.path)) for v in verdicts if v.status == "failed"]
        if bad:
            raise VerificationFailed(f"design(s) failing verification: {', '.join(bad)}")

    run(body)
