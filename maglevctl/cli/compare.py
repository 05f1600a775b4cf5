"""Printing ``design-remote --compare`` (the rows come from :func:`maglevctl.remote.compare.compare_policies`)."""

from __future__ import annotations

from typing import Any

import typer


def _num(v: float | None, fmt: str) -> str:
    return "none" if v is None else format(v, fmt)


def comparison_table(plant: str, rows: list[dict[str, Any]]) -> list[str]:
    """The comparison as text lines (a Markdown table, so it pastes into a README)."""
    lines = [
        f"policy comparison for {plant} ({'with' if rows and rows[0]['integral'] else 'without'} integral action)",
        "",
        "| policy | objective | certificate | θ_max [1/s] | written θ [1/s] | worst-case θ [1/s] "
        "| mean-square θ [1/s] | ‖F‖₂ | offset [mm] | robust share | settling [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        off = "–" if r["static_offset_m"] is None else f"{r['static_offset_m'] * 1e3:.3g}"
        settle = "falls" if r["settling_time_s"] is None else f"{r['settling_time_s']:.3f}"
        lines.append(
            f"| {r['policy']} | {r['objective']} | {r['certificate']} | {r['theta_max']:.1f} | "
            f"{r['theta_written']:.1f} | {_num(r['theta_worst_case'], '.1f')} | {_num(r['theta_mean_square'], '.1f')} | "
            f"{r['gain_norm']:.3g} | {off} | {r['robust_share'] * 100:.0f} % | {settle} |")
    return lines


def print_comparison(plant: str, rows: list[dict[str, Any]]) -> None:
    for line in comparison_table(plant, rows):
        typer.echo(line)
