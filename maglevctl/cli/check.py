"""``maglevctl check``: validate a plant spec and summarise its model."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import echo_json, run
from maglevctl.domain.format import format_poles
from maglevctl.domain.text import shown_all


def check(
    plant: Path = typer.Argument(..., help="Plant spec (YAML)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
) -> None:
    """Validate a plant spec; print open-loop poles, controllability and observability."""

    def body() -> None:
        from maglevctl.api import commands  # lazy: the whole library (numpy, scipy, control, h5py): 2.6 s

        summary = commands.check(plant)
        if json_out:
            echo_json(summary)
        else:
            print_check(summary)

    run(body)


def _c(values: list[Any]) -> list[complex]:
    return [complex(v[0], v[1]) if isinstance(v, list) else complex(v) for v in values]


def print_check(s: dict[str, Any]) -> None:
    """The human-readable check summary (the same for ``check`` and ``pipeline``)."""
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
    stable = all(m.real < 0 for m in modes)
    head = f"no, but {word} (the hidden modes are stable)" if stable else f"NO, not {word}"
    return f"{head}: modes {format_poles(modes)}"
