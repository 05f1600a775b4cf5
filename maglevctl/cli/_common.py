"""What every command shares: one output policy, one error line, one exit code.

Commands do ``parse -> one call into maglevctl.api -> print`` and nothing else; they call
:func:`run` around that body so a :class:`~maglevctl.domain.errors.MaglevError`
becomes ``Error: <message>`` on stderr with its exit code, an interrupt
becomes exit 130, and no traceback is shown unless ``--debug`` was given.
:class:`OneLineGroup` does the same for usage errors (a missing argument, an
unknown option): one line, exit 2.

Under ``--json`` an error is one JSON object on stderr instead of the
``Error:`` line (stdout keeps only the command's own document, if any):
``{"error": {"code": <exit code>, "field": <field or null>, "message": ...},
"maglevctl_version": ..., "schema": ...}``, with the same exit codes.
Every JSON document a command prints (:func:`echo_json`) or ``pipeline``
writes carries ``maglevctl_version`` and ``schema`` (:func:`stamped`).
"""

from __future__ import annotations

import json
import sys
import traceback
import warnings
from collections.abc import Callable, Sequence
from typing import Any, NoReturn, TypeVar

import typer
from typer.core import TyperGroup

from maglevctl.domain.documents import stamped
from maglevctl.domain.errors import MaglevError
from maglevctl.domain.text import shown

T = TypeVar("T")

#: Global options set by the app callback (``maglevctl --debug <command>``) and,
#: for ``json``, by :class:`OneLineGroup` when the command line has ``--json``.
STATE: dict[str, bool] = {"debug": False, "reported": False, "json": False}

#: Exit code of an interrupted run (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = 130


def report_error(message: str, code: int, field: str | None = None) -> None:
    """Print one error: the ``Error:`` line, or under ``--json`` the error object (both on stderr)."""
    # whitespace collapsed to one line, non-printables escaped (a name may hold a newline or an escape)
    text = " ".join(shown(part) for part in str(message).split())
    if STATE["json"]:
        doc = stamped({"error": {"code": code, "field": field, "message": text}})
        sys.stderr.write(json.dumps(doc, sort_keys=True) + "\n")
    else:
        typer.echo(f"Error: {text}", err=True)


def fail(message: str, code: int, field: str | None = None) -> NoReturn:
    """Print one error (:func:`report_error`) and exit with ``code``."""
    report_error(message, code, field)
    STATE["reported"] = True
    raise typer.Exit(code)


def error_field(exc: BaseException) -> str | None:
    """The spec field or option an error names: a SpecError's dotted path, or the ``--option`` a message
    starts with (``--target: unknown target ...``); None when it names neither."""
    path = getattr(exc, "path", None)
    if isinstance(path, str) and path:
        return path
    head = str(exc).split(":", 1)[0]
    if head.startswith("--") and " " not in head:
        return head
    return None


def run(body: Callable[[], T]) -> T:
    """Run a command body, mapping every failure to one line and an exit code.

    ``MaglevError`` subclasses carry their own exit code (2 for bad input or
    infeasible problems, 1 for failed verification); an interrupt exits 130;
    an operating-system error (a file that cannot be read or written) and any
    unexpected error exit 2.  With ``--debug`` the traceback is shown as well.
    """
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
        fail(str(exc), exc.exit_code, error_field(exc))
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
        traceback.print_exc()


class OneLineGroup(TyperGroup):
    """The command group: usage errors as one ``Error:`` line with exit 2, interrupts as exit 130."""

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True, **extra: Any) -> Any:
        argv = list(sys.argv[1:] if args is None else args)
        STATE["json"] = "--json" in (argv[:argv.index("--")] if "--" in argv else argv)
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
                param = getattr(exc, "param", None)
                opts = [o for o in getattr(param, "opts", []) if o.startswith("--")] or getattr(param, "opts", [])
                field = opts[0] if opts else getattr(param, "name", None)
                report_error(f"{where}{' '.join(exc.format_message().split())}{hint}", code, field)
        except (typer.Abort, KeyboardInterrupt):
            report_error("interrupted", EXIT_INTERRUPTED)
            code = EXIT_INTERRUPTED
            STATE["reported"] = True
        code = code if isinstance(code, int) else 0
        if code == EXIT_INTERRUPTED and not STATE["reported"]:
            # Typer turns an interrupt outside the command body into a silent exit 130.
            report_error("interrupted", EXIT_INTERRUPTED)
        STATE["reported"] = False
        STATE["json"] = False
        if standalone_mode:
            sys.exit(code)
        return code


def echo_json(payload: Any) -> None:
    """Print a JSON document (sorted keys, stable for machines and diffs), stamped with version and schema."""
    sys.stdout.write(json.dumps(stamped(payload), indent=2, sort_keys=True, allow_nan=False) + "\n")


def note(text: str) -> None:
    """One note on stderr (a command replaced an earlier file): the API's ``note`` callback."""
    typer.echo(text, err=True)


#: Help text of the ``--force`` option, the same on every command that writes.
FORCE_HELP = "Replace output files even if maglevctl did not write them."
