"""Small text formatters: the commands' human-readable output and the numbers in their messages."""

from __future__ import annotations

from collections.abc import Iterable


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


def complex_list(values: Iterable[complex]) -> list[list[float]]:
    """JSON form of complex numbers, the one used in every JSON document: an ``[re, im]`` pair each,
    real values included (``[-26.5, 0.0]``), so a reader never tells a number from a pair."""
    return [[complex(v).real, complex(v).imag] for v in values]


#: A length below this [m] is rounding noise of a solve that should give zero
#: (an integrator's static offset is ~1e-17 m): it prints as 0.  The gap is
#: millimetres, so 1e-12 m is nine orders below anything physical.
ZERO_LENGTH_M = 1e-12


def fmt(value: float | str | None, digits: int = 4, kind: str = "f", zero: float = 0.0) -> str:
    """A number for people: ``0`` for zero (never ``-0.000`` or ``8.75e-17``), ``n/a`` for None.

    Parameters
    ----------
    value : float, str or None
        Strings (``"inf"`` from JSON) pass through.
    digits : int
        Digits after the point (``kind="f"``) or significant digits (``"g"``).
    kind : {"f", "g"}
    zero : float
        Magnitudes at or below this print as ``0``.
    """
    import math

    if value is None:
        return "n/a"
    if isinstance(value, str):
        return value
    x = float(value)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if abs(x) <= zero:
        return "0"
    text = f"{x:.{digits}{kind}}"
    return "0" if float(text) == 0.0 else text


def fmt_mm(value_m: float | None, digits: int = 3, kind: str = "g") -> str:
    """A length given in metres, in millimetres with the unit; rounding noise prints as ``0 mm``."""
    if value_m is None:
        return "n/a"
    return f"{fmt(float(value_m) * 1e3, digits, kind, zero=ZERO_LENGTH_M * 1e3)} mm"
