"""How numbers and names from the user's input are written into messages and summaries.

Two helpers every human-readable output shares:

* :func:`number`: an integer-valued quantity (a limit, a count) as an
  integer, ``1000000`` rather than ``1e+06``; other values in ``%g``.
* :func:`shown`: a name or path from the user's input with its
  non-printable characters escaped (``\\n``, ``\\x1b``, ``\\u202e``), so a
  plant name cannot move the cursor, recolour the terminal or forge a line
  of output.
"""

from __future__ import annotations

from typing import Any

#: Integer-valued floats up to this magnitude print as integers: beyond
#: 2**53 a double no longer holds every integer, and 16 digits is as many
#: as anyone reads.
_LARGEST_EXACT_INTEGER = 2.0**53

#: Escapes of the common control characters, as Python writes them.
_NAMED_ESCAPES = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def number(value: float | int) -> str:
    """``value`` for a message: an integer-valued number without exponent or point, else ``%g``."""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int):
        return str(value)
    try:
        as_float = float(value)
    except (TypeError, ValueError):
        return str(value)
    if as_float.is_integer() and abs(as_float) <= _LARGEST_EXACT_INTEGER:
        return str(int(as_float))
    return f"{as_float:g}"


def shown(text: object) -> str:
    """``str(text)`` with every non-printable character escaped as Python's repr does (``\\n``, ``\\x1b``).

    Printable characters, including non-ASCII letters (``maglev-ü``), are
    kept; a backslash is kept as it is (names and paths rarely hold one, and
    doubling it would misprint Windows-style paths).
    """
    s = str(text)
    if s.isprintable():
        return s
    out = []
    for ch in s:
        if ch.isprintable():
            out.append(ch)
        elif ch in _NAMED_ESCAPES:
            out.append(_NAMED_ESCAPES[ch])
        else:
            code = ord(ch)
            out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}")
    return "".join(out)


def shown_all(value: Any) -> Any:
    """A JSON-like summary (dicts, lists, strings, numbers) with :func:`shown` applied to every string and key.

    The human-readable printers start from the same summary the ``--json``
    output prints; passing it through here first escapes every name and path
    it holds, whatever line prints it.
    """
    if isinstance(value, str):
        return shown(value)
    if isinstance(value, dict):
        return {shown(k) if isinstance(k, str) else k: shown_all(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(shown_all(v) for v in value)
    return value
