"""``maglevctl new-plant``: write a plant spec for a regular-polygon platform of n maglevs."""

from __future__ import annotations

from pathlib import Path

import typer

from maglevctl.cli._common import echo_json, run

#: Defaults shown in --help; the numbers live in maglevctl.plant.generator
#: (imported lazily so --help stays fast) and a test checks they agree.
_DEFAULT_RADIUS_M = 0.117
_DEFAULT_N = 4
_DEFAULT_ARMATURE_FRACTION = 0.8


def _items(text: str, option: str, kind: str) -> list[str]:
    """The comma-separated items of an option's value; an empty item ('1,,2', '1,2,') is refused, not skipped."""
    from maglevctl.domain.errors import SpecError

    parts = [part.strip() for part in text.split(",")]
    if any(not part for part in parts):
        raise SpecError(f"empty item in {text!r} (expected comma-separated {kind})", path=option)
    return parts


def _int_list(text: str | None, option: str) -> tuple[int, ...] | None:
    from maglevctl.domain.errors import SpecError

    if text is None:
        return None
    parts = _items(text, option, "integers")
    try:
        return tuple(int(part) for part in parts)
    except ValueError:
        raise SpecError(f"expected comma-separated integers (got {text!r})", path=option) from None


def _float_list(text: str | None, option: str) -> tuple[float, ...] | None:
    from maglevctl.domain.errors import SpecError

    if text is None:
        return None
    parts = _items(text, option, "numbers")
    try:
        return tuple(float(part) for part in parts)
    except ValueError:
        raise SpecError(f"expected comma-separated numbers (got {text!r})", path=option) from None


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
        import shlex

        from maglevctl._version import __version__
        from maglevctl.io.atomic import atomic_write_text
        from maglevctl.plant.generator import PolygonOptions, polygon_plant, render_plant_yaml
        from maglevctl.domain.errors import OutputError
        from maglevctl.domain.spec import parse_spec
        from maglevctl.io.output import PLANT_SPEC, artefact_kind, guard_output

        if not force and artefact_kind(output) == PLANT_SPEC:
            # Stricter than other outputs: a generated spec is edited by hand afterwards.
            raise OutputError(f"{output}: exists (a plant spec written by new-plant, perhaps edited since); "
                              "refusing to overwrite it (use --force)")
        guard_output(output, force=force, what="plant spec")
        options = PolygonOptions(
            n=actuators, radius=radius, mass=mass, N=rate_ratio, delays=_int_list(delays, "--delays"),
            probabilities=_float_list(probabilities, "--probabilities"), jitter=jitter, seed=seed,
            name=name, armature_fraction=armature_fraction, shape=shape,
        )
        data = polygon_plant(options)
        args = ["maglevctl", "new-plant", "--actuators", str(actuators), "--shape", shape, "--radius", repr(radius)]
        if mass is not None:
            args += ["--mass", repr(mass)]
        args += ["--armature-fraction", repr(armature_fraction), "--N", str(rate_ratio)]
        if delays is not None:
            args += ["--delays", delays]
        if probabilities is not None:
            args += ["--probabilities", probabilities]
        if jitter:
            args += ["--jitter", repr(jitter), "--seed", str(seed)]
        if name is not None:
            args += ["--name", name]
        header = (
            f"Generated by maglevctl {__version__}:\n  {shlex.join(args)} -o <file>\n"
            "Regular-polygon platform; per-maglev parameters from the paper's maglev 1 (its appendix).\n"
            "Inertia: uniform n-gon plate plus point masses at the vertices (maglevctl/plant/generator.py).\n"
            "SI units throughout."
        )
        text = render_plant_yaml(data, header)
        # Validate the exact text that is written (same path as every reader).
        parse_spec(text, source=str(output))
        atomic_write_text(output, text)
        from maglevctl.domain.text import shown

        if json_out:
            echo_json({"output": str(output), "n_actuators": actuators, "N": rate_ratio,
                       "delays": data["network"]["delays"], "name": data["name"]})  # type: ignore[index]
        else:
            typer.echo(f"wrote {shown(output)}: {actuators} maglevs, N = {rate_ratio}, "
                       f"delays {data['network']['delays']}")  # type: ignore[index]

    run(body)
