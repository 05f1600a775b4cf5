"""``maglevctl new-plant``: write a plant spec for a regular-polygon platform of n maglevs."""

from __future__ import annotations

from pathlib import Path

import typer

from maglevctl.cli._common import echo_json, run
from maglevctl.domain.text import shown

#: Defaults shown in --help; the numbers live in maglevctl.plant.generator
#: (imported lazily so --help stays fast) and a test checks they agree.
_DEFAULT_RADIUS_M = 0.117
_DEFAULT_N = 4
_DEFAULT_ARMATURE_FRACTION = 0.8


def new_plant(
    output: Path = typer.Option(..., "-o", "--output", help="Plant spec (YAML) to write."),
    actuators: int = typer.Option(..., "--actuators", "-n", help="Number of maglevs n (3..64)."),
    shape: str = typer.Option("polygon", "--shape", help="Platform shape (only 'polygon')."),
    radius: float = typer.Option(_DEFAULT_RADIUS_M, "--radius", help="Circumradius: centre to each maglev [m]."),
    mass: float | None = typer.Option(
        None, "--mass", help="Total platform mass [kg] [default: 0.406 * n / 3, the paper's load per maglev]."
    ),
    armature_fraction: float = typer.Option(
        _DEFAULT_ARMATURE_FRACTION, "--armature-fraction",
        help="Share of the mass in point masses at the vertices; the rest is a uniform plate (fraction).",
    ),
    rate_ratio: int = typer.Option(_DEFAULT_N, "--N", help="Rate ratio N: remote period T = N * T0."),
    delays: str | None = typer.Option(None, "--delays", help="Delay set, comma-separated, units of T0 [default: 1..N-1]."),
    probabilities: str | None = typer.Option(
        None, "--probabilities", help="Probability of each delay, comma-separated [default: uniform]."
    ),
    jitter: float = typer.Option(
        0.0, "--jitter", help="Relative uniform jitter of each maglev's R, L, K1, K2, K3, Q (fraction, < 1)."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the jitter."),
    name: str | None = typer.Option(None, "--name", help="Plant name [default: polygon<n>]."),
    force: bool = typer.Option(False, "--force", help="Replace OUTPUT if it exists."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
) -> None:
    """Write a valid plant spec for a regular polygon of n maglevs (the paper's maglev 1 by default).

    Maglev 1 sits at (0, R); the others follow counter-clockwise.  Inertia:
    a uniform n-gon plate plus point masses at the vertices,
    Jxx = Jyy = M_plate R^2 (1 + 2 cos^2(pi/n)) / 12 + M_points R^2 / 2,
    Jzz = Jxx + Jyy.  The local design model carries mass / n per maglev.
    The same arguments always give byte-identical YAML.
    """

    def body() -> None:
        from maglevctl.api import commands  # lazy: the whole library (numpy, scipy, control, h5py): 2.6 s

        summary = commands.new_plant(output, actuators, shape=shape, radius=radius, mass=mass,
                                     armature_fraction=armature_fraction, rate_ratio=rate_ratio, delays=delays,
                                     probabilities=probabilities, jitter=jitter, seed=seed, name=name, force=force)

        if json_out:
            echo_json(summary)
        else:
            typer.echo(f"wrote {shown(output)}: {actuators} maglevs, N = {rate_ratio}, delays {summary['delays']}")

    run(body)
