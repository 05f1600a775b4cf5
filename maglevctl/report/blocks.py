"""The blocks a report section is made of (key-value lists, tables, figures, text, subsections).

Plain dictionaries the template ``templates/report.html.j2`` renders by their ``kind``; shared by the
design review (:mod:`maglevctl.report.page`) and the reproduction section
(:mod:`maglevctl.report.reproduction`).
"""

from __future__ import annotations

from typing import Any

from markupsafe import Markup

__all__ = ["block", "kv", "table", "fig", "para", "sub"]


def block(kind: str, **kw: Any) -> dict[str, Any]:
    return {"kind": kind, **kw}


def kv(title: str | None, rows: list[tuple[str, Markup, str]]) -> dict[str, Any]:
    return block("kv", title=title, rows=rows)


def table(title: str | None, head: list[str], rows: list[list[Markup]], note: str | Markup | None = None,
          cls: str = "") -> dict[str, Any]:
    return block("table", title=title, head=head, rows=rows, note=note, cls=cls)


def fig(svg: str, caption: str | Markup) -> dict[str, Any]:
    return block("figure", svg=Markup(svg), caption=caption)


def para(html: str | Markup) -> dict[str, Any]:
    return block("text", html=Markup(html))


def sub(title: str, blocks: list[dict[str, Any]], sid: str | None = None) -> dict[str, Any]:
    return block("sub", title=title, blocks=blocks, id=sid)
