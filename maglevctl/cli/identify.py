"""``maglevctl identify``: fit an actuator's motional-EMF constant Q from a log.

parse -> :func:`maglevctl.api.commands.identify` (load the spec and the log, fit with
:func:`maglevctl.identify.fit.fit_motional_emf`, write the optional plot and the optional in-place
spec edit) -> print.  The log formats and the method are documented in ``docs/identify.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from maglevctl.cli._common import FORCE_HELP, echo_json, run
from maglevctl.domain.text import shown

if TYPE_CHECKING:
    from maglevctl.io.logs import QLogData
    from maglevctl.identify.fit import QFit


def _text(fit: QFit, log: QLogData, actuator: str) -> list[str]:
    lo, hi = fit.ci95
    offset = "" if fit.offset is None else f"   offset = {fit.offset * 1e3:.4g} mV (SE {fit.offset_stderr * 1e3:.2g} mV)"
    dw = "n/a" if fit.durbin_watson is None else f"{fit.durbin_watson:.3f}"
    return [
        f"{actuator}: Q = {fit.Q:.6g} V s/m   SE {fit.stderr:.3g}   95% CI [{lo:.6g}, {hi:.6g}]",
        f"fit: R^2 = {fit.r_squared:.6f}   residual RMS = {fit.residual_rms * 1e3:.4g} mV{offset}",
        f"samples: {fit.n_used} used of {fit.n_samples} (effective {fit.n_effective:.0f}), "
        f"{fit.sample_rate:.6g} Hz, position in {log.position_units}",
        f"derivative: Savitzky-Golay, window {fit.window} samples ({fit.window / fit.sample_rate * 1e3:.3g} ms), "
        f"polynomial order {fit.polyorder}; gain error on this motion {fit.filter_gain_error:.1e}",
        f"errors in variables: position noise {fit.position_noise * 1e6:.3g} um, "
        f"slope attenuation {fit.eiv_attenuation:.6f} (corrected)",
        f"residual checks: Durbin-Watson {dw} (residuals decimated by {fit.window}), "
        f"implied voltage lag {fit.lag * 1e3:.3g} ms (z = {fit.lag_z:.2f})",
    ]


def identify(
    log: Path = typer.Argument(..., help="Open-circuit log: HDF5 (.h5) or CSV (.csv); see docs/identify.md."),
    plant: Path = typer.Option(..., "--plant", help="Plant spec (YAML): K3 of the actuator, and the file --write edits."),
    actuator: str = typer.Option(..., "--actuator", help="Actuator name in the plant spec (e.g. maglev1)."),
    position_units: str | None = typer.Option(
        None, "--position-units", help="Position units if the log does not say: V (sensor volts) or m."
    ),
    offset: bool = typer.Option(False, "--offset", help="Also fit a constant voltage offset."),
    window: int | None = typer.Option(
        None, "--window", min=3, help="Savitzky-Golay window [samples, odd]; default 20 ms at the log's rate."
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the fit as JSON (sorted keys)."),
    plot: Path | None = typer.Option(None, "--plot", help="Write the fit and its residuals to this PNG."),
    write: bool = typer.Option(
        False, "--write", help="Set the actuator's Q in the plant spec (backup kept as .bak, .bak.1, ...)."
    ),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
) -> None:
    """Fit the motional-EMF constant Q of one actuator from an open-circuit log."""

    def body() -> None:
        from maglevctl.api import commands  # lazy: the whole library (numpy, scipy, control, h5py): 2.6 s

        done = commands.identify(log, plant, actuator, position_units=position_units, offset=offset, window=window,
                                 plot=plot, write=write, force=force)
        fit, data, written = done.found.fit, done.found.log, done.written
        if json_out:
            echo_json(done.summary)
        else:
            # Names and paths come from the input: non-printables escaped.
            for line in _text(fit, data, shown(actuator)):
                typer.echo(shown(line))
            if plot is not None:
                typer.echo(f"plot: {shown(plot)}")
            if written is not None:
                typer.echo(shown(f"wrote {written['path']}: {actuator}.Q {written['old']} -> {written['new']} "
                                 f"(backup {written['backup']})"))
        for w in fit.warnings:
            typer.echo(f"Warning: {' '.join(w.split())}", err=True)

    run(body)
