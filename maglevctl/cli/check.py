"""``maglevctl check``: validate a plant spec and summarise its model."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import echo_json, run


def check(
    plant: Path = typer.Argument(..., help="Plant spec (YAML)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
) -> None:
    """Validate a plant spec; print open-loop poles, controllability and observability."""

    def body() -> None:
        summary = check_command(plant)
        if json_out:
            echo_json(summary)
        else:
            print_check(summary)

    run(body)


def check_command(plant: Path, loaded: Any = None) -> dict[str, Any]:
    """Everything ``check`` does but printing: the JSON summary of the spec's model.

    ``pipeline`` writes this document as check.json (``maglevctl_version``
    marks it as maglevctl's).
    """
    from maglevctl._version import __version__
    from maglevctl.cli.format import complex_list
    from maglevctl.domain.spec import load_spec_file
    from maglevctl.plant.analysis import summarise

    loaded = loaded if loaded is not None else load_spec_file(plant)
    s = summarise(loaded.spec)
    return {
        "maglevctl_version": __version__,
        "name": s.name,
        "plant_sha256": loaded.sha256,
        "n_actuators": s.n_actuators,
        "n_states": s.n_states,
        "model": s.model_source,
        "single_maglev_poles": {k: complex_list(v) for k, v in s.single_poles.items()},
        "platform_poles": complex_list(s.platform_poles),
        "platform_discrete_poles": complex_list(s.platform_discrete_poles),
        "unstable_poles": complex_list(s.unstable_poles),
        "controllable": s.controllable,
        "observable": s.observable,
        "uncontrollable_modes": complex_list(s.uncontrollable_modes),
        "unobservable_modes": complex_list(s.unobservable_modes),
        "detectable": bool(all(m.real < 0 for m in s.unobservable_modes)),
        "stabilisable": bool(all(m.real < 0 for m in s.uncontrollable_modes)),
        "T0": s.T0,
        "N": s.N,
    }


def _c(values: list[Any]) -> list[complex]:
    return [complex(v[0], v[1]) if isinstance(v, list) else complex(v) for v in values]


def print_check(s: dict[str, Any]) -> None:
    """The human-readable check summary (the same for ``check`` and ``pipeline``)."""
    from maglevctl.cli.format import format_poles
    from maglevctl.domain.text import shown_all

    s = shown_all(s)  # names and paths from the input, non-printables escaped
    typer.echo(f"plant {s['name']}: {s['n_actuators']} actuator(s), {s['n_states']} states, model {s['model']}")
    typer.echo(f"sampling: T0 = {s['T0'] * 1e3:g} ms, N = {s['N']}, T = {s['N'] * s['T0'] * 1e3:g} ms")
    typer.echo("single-maglev open-loop poles [1/s]:")
    for name, poles in s["single_maglev_poles"].items():
        typer.echo(f"  {name:<12} {format_poles(_c(poles))}")
    typer.echo(f"platform open-loop poles [1/s]:  {format_poles(_c(s['platform_poles']))}")
    typer.echo(f"  unstable: {len(s['unstable_poles'])}  {format_poles(_c(s['unstable_poles']))}")
    typer.echo(f"platform discrete poles at T0:   {format_poles(_c(s['platform_discrete_poles']))}")
    typer.echo(f"controllable: {'yes' if s['controllable'] else _hidden(_c(s['uncontrollable_modes']), 'stabilisable')}")
    typer.echo(f"observable:   {'yes' if s['observable'] else _hidden(_c(s['unobservable_modes']), 'detectable')}")
    if s["model"].startswith("explicit"):
        typer.echo("note: explicit platform model; its physical consistency is the spec author's responsibility")


def _hidden(modes: list[complex], word: str) -> str:
    """'no, but <word>' when every hidden mode is stable (continuous time), else 'NO' with the modes."""
    from maglevctl.cli.format import format_poles

    stable = all(m.real < 0 for m in modes)
    head = f"no, but {word} (the hidden modes are stable)" if stable else f"NO, not {word}"
    return f"{head}: modes {format_poles(modes)}"
