"""What every command shares: one output policy, one error line, one exit code.

Commands do ``parse -> stage -> print`` and nothing else; they call
:func:`run` around that body so a :class:`~maglevctl.domain.errors.MaglevError`
becomes ``Error: <message>`` on stderr with its exit code, an interrupt
becomes exit 130, and no traceback is shown unless ``--debug`` was given.
:class:`OneLineGroup` does the same for usage errors (a missing argument, an
unknown option): one line, exit 2.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn, TypeVar

import typer
from typer.core import TyperGroup

T = TypeVar("T")

#: Global options set by the app callback (``maglevctl --debug <command>``).
STATE: dict[str, bool] = {"debug": False, "reported": False}

#: Exit code of an interrupted run (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = 130


def fail(message: str, code: int) -> NoReturn:
    """Print one ``Error:`` line (whitespace collapsed, non-printables escaped) and exit with ``code``."""
    from maglevctl.domain.text import shown

    typer.echo(f"Error: {' '.join(shown(part) for part in str(message).split())}", err=True)
    STATE["reported"] = True
    raise typer.Exit(code)


def run(body: Callable[[], T]) -> T:
    """Run a command body, mapping every failure to one line and an exit code.

    ``MaglevError`` subclasses carry their own exit code (2 for bad input or
    infeasible problems, 1 for failed verification); an interrupt exits 130;
    an operating-system error (a file that cannot be read or written) and any
    unexpected error exit 2.  With ``--debug`` the traceback is shown as well.
    """
    import warnings

    from maglevctl.domain.errors import MaglevError

    try:
        with warnings.catch_warnings():
            if not STATE["debug"]:
                # numpy's overflow warnings are several lines each; the error that follows (or the
                # spec's range checks) says it in one.  --debug shows them.
                warnings.simplefilter("ignore", RuntimeWarning)
            return body()
    except typer.Exit:
        raise
    except KeyboardInterrupt:
        fail("interrupted", EXIT_INTERRUPTED)
    except MaglevError as exc:
        _traceback_if_debug()
        fail(str(exc), exc.exit_code)
    except OSError as exc:
        _traceback_if_debug()
        where = f"{exc.filename}: " if exc.filename else ""
        fail(f"{where}{exc.strerror or exc}", 2)
    except MemoryError:
        _traceback_if_debug()
        fail("out of memory (lower --duration or --runs, or raise the limits: see --help)", 2)
    except Exception as exc:  # noqa: BLE001 - a bug must still end in one line and exit 2, not 1
        _traceback_if_debug()
        if type(exc).__name__ == "LinAlgError":
            # numpy's linear algebra met infinities or a singular matrix: the spec's values, not a bug.
            fail(f"numerical failure: {exc} (the spec's values may be too large or too small for double "
                 "precision together; run 'maglevctl --debug ...' for the traceback)", 2)
        fail(f"internal error: {type(exc).__name__}: {exc} (run 'maglevctl --debug ...' for the traceback)", 2)


def _traceback_if_debug() -> None:
    if STATE["debug"]:
        import traceback

        traceback.print_exc()


class OneLineGroup(TyperGroup):
    """The command group: usage errors as one ``Error:`` line with exit 2, interrupts as exit 130."""

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True, **extra: Any) -> Any:
        try:
            code = super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                                standalone_mode=False, **extra)
        except typer.TyperException as exc:
            # Typer vendors its own click; its usage errors derive from TyperException.
            ctx = getattr(exc, "ctx", None)
            if type(exc).__name__ == "NoArgsIsHelpError":
                typer.echo(ctx.get_help() if ctx is not None else exc.format_message())
                code = 0
            else:
                code = int(getattr(exc, "exit_code", 2) or 2)
                usage = ctx is not None and code == 2
                where = f"{ctx.command_path}: " if usage else ""
                hint = f" (see '{ctx.command_path} --help')" if usage else ""
                typer.echo(f"Error: {where}{' '.join(exc.format_message().split())}{hint}", err=True)
        except (typer.Abort, KeyboardInterrupt):
            typer.echo("Error: interrupted", err=True)
            code = EXIT_INTERRUPTED
        code = code if isinstance(code, int) else 0
        if code == EXIT_INTERRUPTED and not STATE["reported"]:
            # Typer turns an interrupt outside the command body into a silent exit 130.
            typer.echo("Error: interrupted", err=True)
        STATE["reported"] = False
        if standalone_mode:
            sys.exit(code)
        return code


def echo_json(payload: Any) -> None:
    """Print a JSON document (sorted keys, stable for machines and diffs)."""
    sys.stdout.write(json.dumps(payload, indent=2, sort_keys=True, allow_nan=False) + "\n")


def guard_design_output(path: Path, force: bool = False) -> None:
    """Refuse to replace a file at ``path`` that maglevctl did not write (see :mod:`maglevctl.io.output`)."""
    from maglevctl.io.output import guard_output

    guard_output(path, force=force, what="design file")


def write_design_output(path: Path, design: Any, note_replaced: bool = True) -> None:
    """Write a design file (atomically) and say so on stderr if it replaced an earlier one."""
    from maglevctl.io.design_h5 import write_design

    existed = path.exists()
    write_design(path, design)
    if existed and note_replaced:
        from maglevctl.domain.text import shown

        typer.echo(f"note: replaced the earlier {shown(path)}", err=True)


#: Help text of the ``--force`` option, the same on every command that writes.
FORCE_HELP = "Replace output files even if maglevctl did not write them."
