"""Small text formatters shared by the commands' human-readable output."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


def format_complex(value: complex, digits: int = 4) -> str:
    """A complex number compactly: ``-26.52`` or ``0.95±0.12j``."""
    value = complex(value)
    if abs(value.imag) < 1e-12 * max(1.0, abs(value)):
        return f"{value.real:.{digits}g}"
    sign = "+" if value.imag >= 0 else "-"
    return f"{value.real:.{digits}g}{sign}{abs(value.imag):.{digits}g}j"


def format_poles(values: Iterable[complex], digits: int = 4) -> str:
    """Comma-separated poles, conjugate pairs written once as ``a±bj``."""
    out = []
    for v in values:
        v = complex(v)
        if v.imag < -1e-12 * max(1.0, abs(v)):
            continue
        text = format_complex(v, digits)
        if v.imag > 1e-12 * max(1.0, abs(v)):
            text = text.replace("+", "±", 1) if "+" in text[1:] else text
        out.append(text)
    return ", ".join(out) if out else "none"


def complex_list(values: Iterable[complex]) -> list[Any]:
    """JSON-friendly list: floats for real values, [re, im] pairs otherwise."""
    out: list[Any] = []
    for v in values:
        v = complex(v)
        out.append(v.real if v.imag == 0 else [v.real, v.imag])
    return out
