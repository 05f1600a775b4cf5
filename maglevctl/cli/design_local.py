"""``maglevctl design-local``: mixed-sensitivity H-infinity controller per actuator."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import FORCE_HELP, echo_json, guard_design_output, run, write_design_output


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
        summary = design_local_command(plant, output, plots, force=force)
        if json_out:
            echo_json(summary)
        else:
            print_local_summary(summary)

    run(body)


def design_local_command(plant: Path, output: Path, plots: Path | None = None, force: bool = False,
                         loaded: Any = None) -> dict[str, Any]:
    """Everything ``design-local`` does but printing; returns the JSON summary.

    Every output path is checked before anything is computed.
    """
    from maglevctl.domain.spec import load_spec_file
    from maglevctl.io.output import guard_directory, guard_not_inputs, guard_outputs
    from maglevctl.local.stage import run_design_local

    loaded = loaded if loaded is not None else load_spec_file(plant)
    plot_files = [] if plots is None else local_plot_paths(loaded.spec, plots)
    guard_not_inputs([output, *plot_files], [("plant spec", plant)])
    guard_design_output(output, force=force)
    if plots is not None:
        guard_directory(plots, "--plots directory")
        guard_outputs(local_plot_paths(loaded.spec, plots), force=force, what="plot")
    stage = run_design_local(loaded)
    write_design_output(output, stage.design)
    if plots is not None:
        write_local_plots(loaded.spec, stage, plots)
    summary = local_summary(loaded.spec, stage)
    summary["output"] = str(output)
    return summary


def local_plot_paths(spec: Any, directory: Path) -> list[Path]:
    """The PNG files :func:`write_local_plots` writes."""
    return [directory / f"{a.name}_{kind}.png" for a in spec.actuators for kind in ("additive_sensitivity", "loop_bode")]


def local_summary(spec: Any, stage: Any) -> dict[str, Any]:
    """JSON-ready summary of a local design stage."""
    from maglevctl.cli.format import complex_list

    rows = []
    for act, d in zip(spec.actuators, stage.syntheses):
        z, p, k = d.local.zpk
        rows.append({
            "actuator": act.name,
            "order": d.local.order,
            "gamma_opt": d.local.gamma_opt,
            "gamma": d.local.gamma,
            "gamma_achieved": d.local.gamma_achieved,
            "backoff": d.local.backoff,
            "method": d.local.method,
            "zeros": complex_list(z),
            "poles": complex_list(p),
            "gain": k,
            "gain_margin": _finite(d.gain_margin),
            "phase_margin_deg": _finite(d.phase_margin_deg),
            "closed_loop_spectral_radius": d.closed_loop_spectral_radius,
        })
    a = stage.analysis
    return {
        "plant": spec.name,
        "T0": spec.sampling.T0,
        "actuators": rows,
        "local_only": {
            "spectral_radius": a.spectral_radius,
            "decay_rate": a.decay_rate,
            "stable": a.stable,
            "load_offset_y_V": None if a.load_offset_y is None else a.load_offset_y.tolist(),
            "load_offset_gap_m": None if a.load_offset_gap is None else a.load_offset_gap.tolist(),
        },
    }


def _finite(value: float) -> float | str:
    import math

    return value if math.isfinite(value) else str(value)


def print_local_summary(s: dict[str, Any]) -> None:
    from maglevctl.cli.format import format_poles
    from maglevctl.domain.text import shown_all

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
        from maglevctl.cli.format import fmt_mm

        gaps = ", ".join(fmt_mm(g, 4, "f") for g in lo["load_offset_gap_m"])
        typer.echo(f"  static offset under the spec's load, per actuator gap: {gaps}")
    typer.echo(f"wrote {s['output']}")


def _c(values: list[Any]) -> list[complex]:
    return [complex(v[0], v[1]) if isinstance(v, list) else complex(v) for v in values]


def write_local_plots(spec: Any, stage: Any, directory: Path) -> None:
    """Per actuator: |K/(1+KG)| at T0 and N*T0 on one figure, and the loop-gain Bode plot."""
    from maglevctl.io.plots import plot_additive_sensitivity, plot_loop_bode
    from maglevctl.local.design import actuator_discrete_model, design_local_controllers

    from maglevctl.domain.parallel import default_workers, fork_map

    slow_T = spec.sampling.N * spec.sampling.T0
    slow = design_local_controllers(spec, T0=slow_T)

    def plots(i: int) -> None:
        act, fast = spec.actuators[i], stage.syntheses[i]
        G_fast = actuator_discrete_model(spec, i)
        G_slow = actuator_discrete_model(spec, i, slow_T)
        plot_additive_sensitivity(act.name, [
            (f"designed at T0 = {spec.sampling.T0 * 1e3:g} ms", fast.controller, G_fast),
            (f"designed at N T0 = {slow_T * 1e3:g} ms", slow[i].controller, G_slow),
        ], directory / f"{act.name}_additive_sensitivity.png")
        plot_loop_bode(act.name, fast.controller, G_fast, directory / f"{act.name}_loop_bode.png")

    # matplotlib is most of this: the actuators' figures are drawn in forked workers
    fork_map(plots, range(len(spec.actuators)), default_workers())
