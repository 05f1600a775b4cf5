"""The ``maglevctl`` command-line entry point.

Heavy libraries (numpy, control, cvxpy, h5py) are imported inside the command
bodies, never here, so ``maglevctl --help`` starts fast.
"""

from __future__ import annotations

import importlib
import os

# BLAS threads are the library's business (maglevctl.domain.threads), not an
# environment variable set here: the Python API gets the same limit.
import typer

from maglevctl._version import __version__
from maglevctl.cli._common import STATE, OneLineGroup

app = typer.Typer(
    name="maglevctl",
    help="Plant description to certified dual-rate networked controller coefficients.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Plain help: Rich markup would eat every "[...]" (units, defaults), and
    # not importing Rich keeps start-up fast.
    rich_markup_mode=None,
    cls=OneLineGroup,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"maglevctl {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks for errors."),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
    max_spec_kb: float | None = typer.Option(None, "--max-spec-kb", help="Largest plant spec [kB] [default: 1024]."),
    max_log_mb: float | None = typer.Option(None, "--max-log-mb", help="Largest identify log [MB] [default: 256]."),
    max_memory_mb: float | None = typer.Option(
        None, "--max-memory-mb", help="Memory a simulation may allocate [MB] [default: 2048]."),
    max_duration_s: float | None = typer.Option(
        None, "--max-duration-s", help="Longest simulate --duration [s] [default: 3600]."),
    max_runs: int | None = typer.Option(None, "--max-runs", help="Most simulate --runs [default: 1000000]."),
    max_design_s: float | None = typer.Option(
        None, "--max-design-s", help="Longest estimated design-remote [s] [default: 3600]."),
) -> None:
    """maglevctl: identify, design-local, design-remote, verify, codegen, simulate."""
    STATE["debug"] = debug
    # The limits live in the environment (maglevctl.domain.limits), so a
    # Dask worker or a subprocess sees the same ones.
    for env, value in (("MAGLEVCTL_MAX_SPEC_KB", max_spec_kb), ("MAGLEVCTL_MAX_LOG_MB", max_log_mb),
                       ("MAGLEVCTL_MAX_MEMORY_MB", max_memory_mb), ("MAGLEVCTL_MAX_DURATION_S", max_duration_s),
                       ("MAGLEVCTL_MAX_RUNS", max_runs), ("MAGLEVCTL_MAX_DESIGN_S", max_design_s)):
        if value is not None:
            os.environ[env] = repr(value)


def _register() -> None:
    # Each command lives in its own module; importing them is cheap because
    # they import numerics lazily inside the command body.
    for module_name, command_name in _COMMANDS:
        module = importlib.import_module(f"maglevctl.cli.{module_name}")
        app.command(command_name)(getattr(module, module_name))


#: (module in maglevctl.cli, command name).  The module defines a function of
#: the module's name.
_COMMANDS: list[tuple[str, str]] = [
    ("check", "check"),
    ("schema", "schema"),
    ("design_local", "design-local"),
    ("design_remote", "design-remote"),
    ("identify", "identify"),
    ("verify", "verify"),
    ("reverify", "reverify"),
    ("codegen", "codegen"),
    ("simulate", "simulate"),
    ("pipeline", "pipeline"),
    ("new_plant", "new-plant"),
    ("bus", "bus"),
    ("report", "report"),
    ("analyze", "analyze"),
]

_register()

if __name__ == "__main__":  # python -m maglevctl.cli.main
    app()
