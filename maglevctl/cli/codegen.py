"""``maglevctl codegen``: C headers or LabVIEW-ready files from a certified design."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import FORCE_HELP, echo_json, run


def codegen(
    design: Path = typer.Argument(..., help="Design file (design.h5)."),
    target: str = typer.Option(..., "--target", help="What to generate: c, cmsis (CMSIS-DSP biquads) or labview."),
    output: Path = typer.Option(..., "-o", "--output", help="Output directory (created if missing)."),
    certificate: Path | None = typer.Option(
        None, "--certificate",
        help="Certificate for this design [default: <design stem>.certificate.json beside it].",
    ),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
    uncertified: bool = typer.Option(
        False, "--uncertified",
        help="Write the files although the design fails the gate or float32 rounding breaks stability; "
             "every file's header then says UNCERTIFIED and why. Never for deployment.",
    ),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
) -> None:
    """Generate embedded-target artefacts from a design, gated on its certificate.

    --target c: <plant>_local.h (per-actuator state-space and second-order
    sections, double and float, static inline step functions) and, with a
    remote design, <plant>_remote.h (lifted models, Kalman gains, observer
    step) and a CMakeLists.txt (an INTERFACE library named after the plant).
    --target cmsis: <plant>_cmsis.h (the local controllers as
    arm_biquad_cascade_df2T_f32 coefficient arrays, a1 and a2 negated, with
    their state buffers) and <plant>_remote.h.  --target labview:
    <plant>.ini and tab-delimited .tsv matrices.
    Both write float_safety.json.  The gate is verify's default gate (the
    design as deployed): refuses (exit 1) without a passing certificate for
    this exact design that holds every check of the gate, a design that does
    not carry what the gate checks (a decay-rate design), when re-running the
    gate's checks on the design fails (whatever the certificate says), or
    when float32 rounding of the coefficients breaks stability, unless
    --uncertified.  --force only replaces files maglevctl did not write.
    """

    def body() -> None:
        from maglevctl.api import commands  # lazy: the whole library (numpy, scipy, control, h5py): 2.6 s

        summary = commands.codegen(design, target, output, certificate, force=force, uncertified=uncertified)
        if json_out:
            echo_json(summary)
        else:
            print_codegen(summary)

    run(body)


def print_codegen(s: dict[str, Any]) -> None:
    """The human-readable codegen summary (the same for ``codegen`` and ``pipeline``)."""
    if not s["certified"]:
        typer.echo(f"WARNING: {s['gate']}", err=True)
    fs = s["float_safety"]
    typer.echo(f"float32 rounding of the coefficients ({'stable' if fs['stable'] else 'BREAKS STABILITY'}):")
    for r in fs["local"]:
        typer.echo(f"  {r['actuator']}: pole shift {r['ss_pole_shift']:.3g} (state space), "
                   f"{r['sos_pole_shift']:.3g} (sections); largest pole modulus "
                   f"{r['max_pole_modulus_double']:.9f} -> {r['max_pole_modulus_float']:.9f}")
    lo = fs["local_loop_spectral_radius"]
    if lo["double"] is not None:
        typer.echo(f"  local-only platform loop spectral radius {lo['double']:.9f} -> {lo['float']:.9f}")
    for d, v in fs["lifted_spectral_radius"].items():
        typer.echo(f"  lifted closed loop, d = {d}: spectral radius {v['double']:.9f} -> {v['float']:.9f}")
    for p in fs["problems"]:
        typer.echo(f"  problem: {p}")
    typer.echo(f"wrote {len(s['files'])} files to {s['output']} ({s['prefix']}_*)")
