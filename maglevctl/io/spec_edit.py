"""Editing one actuator's Q in a plant spec YAML, keeping everything else.

The file is parsed with ruamel.yaml's round-trip loader only to *locate* the
scalar ``actuators[i].Q``; the new value is then spliced into the original
text at that position, so comments, key order, quoting, indentation and line
endings are untouched byte for byte.  The edited text is parsed again and
compared with the original data (only that Q may differ) before anything is
written.  The original is kept as a backup (``plant.yaml.bak``, or
``.bak.1``, ``.bak.2``, ... when a backup already exists: never overwritten),
and the new file is written atomically with the original's permissions.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import stat
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ruamel.yaml import YAML, YAMLError

from maglevctl.io.atomic import atomic_path
from maglevctl.domain.errors import SpecError

#: A YAML plain scalar as it can appear as a number: up to whitespace, a
#: comment, or the end of a flow collection entry.
_PLAIN_SCALAR = re.compile(r"""[^\s,\]\}#]+|'[^']*'|"[^"]*\"""")
#: Upper bound on ``.bak.N`` probing; a directory with this many backups of
#: one spec is a mistake worth stopping at.
MAX_BACKUPS = 1000


@dataclass(frozen=True)
class SpecEdit:
    """What :func:`set_actuator_q` did.

    Attributes
    ----------
    path : pathlib.Path
        The plant spec edited.
    backup : pathlib.Path
        The backup of the original file.
    old_text, new_text : str
        The scalar's text before and after (e.g. ``"0.5"``, ``"0.49871"``).
    """

    path: Path
    backup: Path
    old_text: str
    new_text: str


def format_q(q: float, stderr: float | None = None) -> str:
    """Text for Q [V s/m]: enough significant digits to resolve 1/100 of ``stderr``.

    At least 4 and at most 17 significant digits; without ``stderr``, 6.
    """
    if not math.isfinite(q):
        raise SpecError(f"Q must be finite, got {q!r}")
    digits = 6
    if stderr is not None and stderr > 0 and q != 0:
        digits = math.ceil(math.log10(abs(q) / stderr)) + 2
    digits = min(max(digits, 4), 17)
    text = f"{q:.{digits}g}"
    # A bare integer would be read back as int; keep it a float for YAML.
    return text if any(ch in text for ch in ".en") else text + ".0"


def _yaml() -> Any:
    return YAML(typ="rt")


def _load(text: str, path: Path) -> Any:
    try:
        return _yaml().load(io.StringIO(text))
    except YAMLError as exc:
        raise SpecError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from exc


def _find_actuator(data: Any, name: str, path: Path) -> tuple[int, Any]:
    actuators = data.get("actuators") if hasattr(data, "get") else None
    if not isinstance(actuators, list):
        raise SpecError(f"{path}: no 'actuators' list")
    names = [str(a.get("name")) for a in actuators if hasattr(a, "get")]
    for i, act in enumerate(actuators):
        if hasattr(act, "get") and act.get("name") == name:
            return i, act
    raise SpecError(f"actuator {name!r} not in plant spec (have: {', '.join(names)})")


def _plain(data: Any) -> Any:
    """Round-trip containers to plain dicts and lists, for comparison."""
    if isinstance(data, dict):
        return {k: _plain(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_plain(v) for v in data]
    return data


def _line_offsets(text: str) -> list[int]:
    offsets = [0]
    for match in re.finditer("\n", text):
        offsets.append(match.end())
    return offsets


def edit_q_text(text: str, actuator: str, q_text: str, path: Path | None = None) -> tuple[str, str]:
    """Return ``(new_text, old_scalar_text)`` with ``actuators[name == actuator].Q`` set.

    Raises
    ------
    SpecError
        Not YAML, no ``actuators`` list, unknown actuator, no ``Q`` key, or a
        ``Q`` that is not a plain scalar (an alias or a nested value).
    """
    where = path if path is not None else Path("<plant spec>")
    data = _load(text, where)
    index, act = _find_actuator(data, actuator, where)
    if "Q" not in act:
        raise SpecError(f"{where}: actuator {actuator!r} has no Q entry to set")
    line, col = act.lc.value("Q")
    start = _line_offsets(text)[line] + col
    match = _PLAIN_SCALAR.match(text, start)
    if match is None or text[start] in "&*!|>[{":
        raise SpecError(f"{where}: actuators[{index}].Q is not a plain number; edit it by hand")
    old = match.group(0)
    end = match.end()
    # Keep a trailing comment in its column: absorb or add spaces after the
    # scalar (never fewer than one before the '#').
    gap = re.match(r"[ \t]*", text[end:]).group(0)  # type: ignore[union-attr]
    after = text[end + len(gap) :]
    if after.startswith("#") and "\t" not in gap:
        gap = " " * max(1, len(gap) + len(old) - len(q_text))
    new_text = text[: match.start()] + q_text + gap + after

    # The splice must change exactly that one value and nothing else.
    expected = _plain(data)
    expected["actuators"][index]["Q"] = float(q_text)
    if _plain(_load(new_text, where)) != expected:
        raise SpecError(f"{where}: could not edit actuators[{index}].Q in place; edit it by hand")
    return new_text, old


def _next_backup(path: Path) -> Path:
    candidate = path.with_name(path.name + ".bak")
    for n in range(1, MAX_BACKUPS + 1):
        if not os.path.lexists(candidate):
            return candidate
        candidate = path.with_name(f"{path.name}.bak.{n}")
    raise SpecError(f"{path}: {MAX_BACKUPS} backups already exist; clean them up")


def _write_backup(path: Path, data: bytes, mode: int) -> Path:
    """Write ``data`` to the first free ``.bak[.N]`` name, never overwriting.

    The bytes go to a temporary file first and are then hard-linked to the
    backup name: ``link`` fails if the name exists, so even a backup created
    by another process between the probe and the write is never replaced,
    and a backup is never seen half written.
    """
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".bak.tmp", dir=path.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, mode)
        while True:
            backup = _next_backup(path)
            try:
                os.link(tmp, backup)
            except FileExistsError:
                continue
            return backup
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def set_actuator_q(
    path: str | os.PathLike[str],
    actuator: str,
    q: float,
    stderr: float | None = None,
    validate: Callable[[Path], object] | None = None,
) -> SpecEdit:
    """Set actuator ``actuator``'s Q [V s/m] in the plant spec at ``path``.

    Parameters
    ----------
    path : path-like
        Plant spec YAML.
    actuator : str
        Actuator name (``actuators[*].name``).
    q : float
        New Q [V s/m].
    stderr : float, optional
        Its standard error [V s/m]; sets the digits written (:func:`format_q`).
    validate : callable, optional
        Called with the path of the edited file before it replaces the
        original (e.g. the spec loader); if it raises, nothing is written.

    Returns
    -------
    SpecEdit

    Raises
    ------
    SpecError
        See :func:`edit_q_text`; the file and backups are then untouched.
    """
    p = Path(path)
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"{p}: not UTF-8 text") from exc
    q_text = format_q(q, stderr)
    new_text, old = edit_q_text(text, actuator, q_text, p)
    mode = stat.S_IMODE(p.stat().st_mode)
    with atomic_path(p, suffix=p.suffix) as tmp:
        tmp.write_bytes(new_text.encode("utf-8"))
        os.chmod(tmp, mode)
        if validate is not None:
            validate(tmp)
        backup = _write_backup(p, raw, mode)
    return SpecEdit(path=p, backup=backup, old_text=old, new_text=q_text)
