"""Numbers on the page, each tagged with the artefact address it was read from.

Every number the report shows goes through :func:`num` (or :func:`flag`,
:func:`text`), which wraps it in an element carrying ``data-src`` (the
address, see :mod:`maglevctl.report.artefacts`), ``data-value`` (the value
as stored, Python ``repr``) and, when the page shows it in other units,
``data-scale`` (displayed = stored x scale).  The browser test reads those
attributes back from the rendered page and compares them with the artefacts.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from markupsafe import Markup, escape

from maglevctl.report.artefacts import Val

#: Significant digits shown by default: enough to compare designs, few
#: enough to read (the artefacts hold every digit).
DIGITS = 4


#: What a cell says for a value that does not apply (stored as null: the integral design's static offset,
#: a bound that does not exist): a word, never ``null``/``None``.
NOT_APPLICABLE = "not applicable"

#: What a cell says for a stored NaN (never ``nan``).
NOT_DEFINED = "not defined"


def _format(x: float, digits: int, style: str) -> str:
    """``x`` with ``digits`` digits; a value that rounds to zero is ``0`` (never ``-0``, docs/outputs.md)."""
    if math.isnan(x):
        return NOT_DEFINED
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if style == "f":
        text = f"{x:.{digits}f}"
    elif style == "e":
        text = f"{x:.{digits - 1}e}"
    else:
        text = f"{x:.{digits}g}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str) and value in ("inf", "-inf"):  # certificate.json's infinities
        return float(value)
    if isinstance(value, np.generic) and np.isreal(value):
        return float(value)
    return None


def num(v: Val | None, digits: int = DIGITS, scale: float = 1.0, style: str = "g", absolute: bool = False) -> Markup:
    """A number read from an artefact, formatted, with its provenance attributes.

    ``scale`` converts units for display (1e3: metres shown in mm); the page
    states the unit beside the number.  ``absolute`` shows ``|x|`` (marked
    ``data-abs``).  A missing value shows as an em dash.
    """
    if v is None:
        return Markup('<span class="missing">&mdash;</span>')
    x = _number(v.value)
    if x is None:
        if v.value is None:
            return Markup(f'<span class="na" data-src="{escape(v.src)}" data-null="1">{NOT_APPLICABLE}</span>')
        return text(v)
    stored = v.value.item() if hasattr(v.value, "item") else v.value
    attrs = f'class="num" data-src="{escape(v.src)}" data-value="{escape(repr(stored))}"'
    if scale != 1.0:
        attrs += f' data-scale="{scale!r}"'
    if absolute:
        attrs += ' data-abs="1"'
        x = abs(x)
    return Markup(f"<span {attrs}>{escape(_format(x * scale, digits, style))}</span>")


def flag(v: Val | None, yes: str = "yes", no: str = "no") -> Markup:
    """A boolean read from an artefact."""
    if v is None:
        return Markup('<span class="missing">&mdash;</span>')
    b = bool(v.value)
    cls = "yes" if b else "no"
    return Markup(f'<span class="flag {cls}" data-src="{escape(v.src)}" data-bool="{str(b).lower()}">'
                  f"{escape(yes if b else no)}</span>")


def text(v: Val | None, code: bool = False) -> Markup:
    """A string (name, method, hash) read from an artefact, shown verbatim."""
    if v is None:
        return Markup('<span class="missing">&mdash;</span>')
    tag = "code" if code else "span"
    return Markup(f'<{tag} class="str" data-src="{escape(v.src)}">{escape(str(v.value))}</{tag}>')


def complex_num(v: Val, digits: int = DIGITS) -> Markup:
    """A complex number stored as an ``[re, im]`` pair (check.json, design_local.json; a bare ``re`` of
    files written before JSON schema 2 is read too).

    Shown as ``re ± |im| j``, or ``re`` when ``im`` is zero; callers pass the member of a conjugate pair
    with ``im > 0`` only.
    """
    if isinstance(v.value, list):
        if v.value[1] == 0:
            return num(v[0], digits)
        return Markup(f"{num(v[0], digits)} &plusmn; {num(v[1], digits, absolute=True)}j")
    return num(v, digits)


def poles(v: Val, digits: int = DIGITS) -> Markup:
    """A list of poles (``complex_list`` form), each conjugate pair once."""
    parts = []
    for e in v.elements():
        if isinstance(e.value, list) and e.value[1] < 0:
            continue
        parts.append(complex_num(e, digits))
    return Markup(", ").join(parts) if parts else Markup("none")


def value(v: Val | None, digits: int = DIGITS) -> Markup:
    """Any artefact value, generically: number, flag, string, short list, or a summary of a long one."""
    if v is None:
        return Markup('<span class="missing">&mdash;</span>')
    x = v.value
    if isinstance(x, bool):
        return flag(v)
    if _number(x) is not None or x is None:
        return num(v, digits)
    if isinstance(x, str):
        return text(v, code=len(x) >= 32 and " " not in x)
    if hasattr(x, "ndim") and not v.pointer:  # an HDF5 array: elements addressed [i]
        if x.ndim == 1 and x.shape[0] <= LIST_SHOWN:
            return Markup(", ").join(value(e, digits) for e in v.elements()) if x.shape[0] else Markup("(none)")
        return Markup(f'<span class="note">array {"×".join(map(str, x.shape))} (in the artefact)</span>')
    if isinstance(x, dict):
        if not x:
            return Markup('<span class="empty">(none)</span>')
        rows = Markup("").join(
            Markup(f"<tr><th>{escape(k)}</th><td>{value(c, digits)}</td></tr>") for k, c in v.items())
        return Markup(f'<table class="inner">{rows}</table>')
    if isinstance(x, list):
        if not x:
            return Markup('<span class="empty">(none)</span>')
        if len(x) <= LIST_SHOWN and all(not isinstance(e, (list, dict)) for e in x):
            return Markup(", ").join(value(e, digits) for e in v.elements())
        flat = all(not isinstance(e, (list, dict)) for e in x)
        if flat:
            head = Markup(", ").join(value(e, digits) for e in v.elements()[:LIST_SHOWN])
            return Markup(f'{head}, &hellip; <span class="note">({len(x)} values in the artefact)</span>')
        return Markup(f'<span class="note">{len(x)} entries (nested; in the artefact)</span>')
    return text(v)


#: Lists longer than this are shown by their first entries and their length.
LIST_SHOWN = 12


def derived(x: float | None, how: str, digits: int = DIGITS, scale: float = 1.0) -> Markup:
    """A number the reproduction computes from artefact or reference values; ``how`` names the computation.

    Marked ``data-derived`` (not ``data-src``): it is not stored anywhere, and
    the page says how it was obtained.
    """
    if x is None:
        return Markup('<span class="missing">&mdash;</span>')
    return Markup(f'<span class="num derived" data-derived="{escape(how)}" data-value="{escape(repr(float(x)))}"'
                  + (f' data-scale="{scale!r}"' if scale != 1.0 else "")
                  + f">{escape(_format(float(x) * scale, digits, 'g'))}</span>")
