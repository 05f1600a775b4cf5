"""``maglevctl design-local``: mixed-sensitivity H-infinity controller per actuator."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import FORCE_HELP, echo_json, note, run
from maglevctl.domain.format import fmt_mm, format_poles
from maglevctl.domain.text import shown_all


def design_local(
    plant: Path = typer.Argument(..., help="Plant spec (YAML)."),
    output: Path = typer.Option(Path("design.h5"), "-o", "--output", help="Design file to write."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
    plots: Path | None = typer.Option(None, "--plots", help="Directory for PNG plots per actuator."),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
) -> None:
    """Design the local (fast-rate) H-infinity controllers and write /local of a design file.

    Each actuator gets a discrete mixed-sensitivity controller on its own
    single-maglev model (ZOH at T0), at gamma = gamma_opt * (1 + backoff).
    Also reports whether the local level alone holds the coupled platform.
    """

    def body() -> None:
        from maglevctl.api import commands  # lazy: the whole library (numpy, scipy, control, h5py): 2.6 s

        summary = commands.design_local(plant, output, plots, force=force, note=note)
        if json_out:
            echo_json(summary)
        else:
            print_local_summary(summary)

    run(body)


def print_local_summary(s: dict[str, Any]) -> None:
    s = shown_all(s)  # names and paths from the input, non-printables escaped
    typer.echo(f"local H-infinity design for {s['plant']} at T0 = {s['T0'] * 1e3:g} ms")
    for r in s["actuators"]:
        typer.echo(f"  {r['actuator']}: order {r['order']}, gamma_opt {r['gamma_opt']:.5g}, "
                   f"gamma {r['gamma']:.5g} (backoff {r['backoff'] * 100:g} % above gamma_opt), "
                   f"measured by frequency sweep {r['gamma_achieved']:.5g}")
        typer.echo(f"      gain {r['gain']:.5g}; zeros {format_poles(_c(r['zeros']))}; poles {format_poles(_c(r['poles']))}")
        gm = r["gain_margin"]
        gm_text = f"{gm:.4g} ({20 * __import__('math').log10(gm):+.2f} dB)" if isinstance(gm, float) and gm > 0 else str(gm)
        pm = r["phase_margin_deg"]
        typer.echo(f"      gain margin {gm_text}, phase margin {pm if isinstance(pm, str) else f'{pm:.1f} deg'}, "
                   f"closed-loop spectral radius {r['closed_loop_spectral_radius']:.4f}")
    lo = s["local_only"]
    verdict = ("stable: the local level alone holds the platform (linear model)" if lo["stable"]
               else "UNSTABLE: the local level alone does not hold the platform; remote coordination is required")
    typer.echo(f"local-only platform loop: spectral radius {lo['spectral_radius']:.4f} at T0, "
               f"decay rate {lo['decay_rate']:.3g} 1/s: {verdict}")
    if lo["load_offset_gap_m"] is not None:
        gaps = ", ".join(fmt_mm(g, 4, "f") for g in lo["load_offset_gap_m"])
        typer.echo(f"  static offset under the spec's load, per actuator gap: {gaps}")
    typer.echo(f"wrote {s['output']}")


def _c(values: list[Any]) -> list[complex]:
    return [complex(v[0], v[1]) if isinstance(v, list) else complex(v) for v in values]
