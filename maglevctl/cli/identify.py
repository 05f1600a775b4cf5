"""``maglevctl identify``: fit an actuator's motional-EMF constant Q from a log.

parse -> load (plant spec, log) -> core (:func:`maglevctl.identify.fit.fit_motional_emf`)
-> write (optional plot, optional in-place spec edit).  The log formats and
the method are documented in ``docs/identify.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from maglevctl.cli._common import FORCE_HELP, echo_json, run

if TYPE_CHECKING:
    from maglevctl.io.logs import QLogData
    from maglevctl.identify.fit import QFit


def _payload(fit: QFit, log: QLogData, actuator: str, K3: float, written: dict[str, str] | None) -> dict[str, Any]:
    """The ``--json`` document (SI units; key names carry them where ambiguous)."""
    return {
        "actuator": actuator,
        "log": str(log.path),
        "position_units": log.position_units,
        "K3": K3,
        "Q": fit.Q,
        "Q_stderr": fit.stderr,
        "Q_ci95": list(fit.ci95),
        "offset_V": fit.offset,
        "offset_stderr_V": fit.offset_stderr,
        "r_squared": fit.r_squared,
        "residual_rms_V": fit.residual_rms,
        "n_samples": fit.n_samples,
        "n_used": fit.n_used,
        "n_effective": fit.n_effective,
        "sample_rate_Hz": fit.sample_rate,
        "savgol_window": fit.window,
        "savgol_window_s": fit.window / fit.sample_rate,
        "savgol_polyorder": fit.polyorder,
        "position_noise_m": fit.position_noise,
        "eiv_attenuation": fit.eiv_attenuation,
        "filter_gain_error": fit.filter_gain_error,
        "durbin_watson_decimated": fit.durbin_watson,
        "lag_s": fit.lag,
        "lag_z": fit.lag_z,
        "warnings": list(fit.warnings),
        "written": written,
    }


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


def _plot(path: Path, fit: QFit, actuator: str) -> None:
    """Write the fit and its residuals as a PNG (matplotlib Agg), atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from maglevctl.io.atomic import atomic_path
    from maglevctl.io.output import PNG_METADATA

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.0, 7.0), layout="constrained")
    ax1.plot(fit.velocity * 1e3, fit.voltage * 1e3, ".", ms=1.5, alpha=0.4, label="samples", rasterized=True)
    vx = np.linspace(fit.velocity.min(), fit.velocity.max(), 2)
    ax1.plot(vx * 1e3, (fit.Q * vx + (fit.offset or 0.0)) * 1e3, "r-", label=f"Q = {fit.Q:.5g} V s/m")
    ax1.set_xlabel("dz/dt (Savitzky-Golay) [mm/s]")
    ax1.set_ylabel("open-circuit voltage [mV]")
    ax1.set_title(f"{actuator}: motional EMF fit, 95% CI [{fit.ci95[0]:.5g}, {fit.ci95[1]:.5g}]")
    ax1.legend(loc="upper left")
    ax2.plot(fit.time, fit.residuals * 1e3, lw=0.5)
    ax2.axhline(0.0, color="k", lw=0.5)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("residual [mV]")
    ax2.set_title(f"residuals: RMS {fit.residual_rms * 1e3:.3g} mV" + ("  (warnings: see report)" if fit.warnings else ""))
    with atomic_path(path, suffix=".png") as tmp:
        # The maglevctl marker instead of matplotlib's version: reproducible, and recognised as ours.
        fig.savefig(tmp, format="png", dpi=100, metadata=PNG_METADATA)
    plt.close(fig)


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
        from maglevctl import api
        from maglevctl.domain.errors import DesignError, SpecError
        from maglevctl.domain.spec import load_spec

        if plot is not None:
            from maglevctl.io.output import guard_not_inputs, guard_output

            guard_not_inputs([plot], [("log", log), ("plant spec", plant)])
            guard_output(plot, force=force, what="plot")
        found = api.identify(log, plant, actuator, position_units=position_units, offset=offset, window=window)
        fit, data, act = found.fit, found.log, found.actuator
        if plot is not None:
            _plot(plot, fit, actuator)
        written: dict[str, str] | None = None
        if write:
            from maglevctl.io.spec_edit import set_actuator_q

            if fit.Q < 0:
                raise DesignError(
                    f"fitted Q is negative ({fit.Q:.6g} V s/m): check the signs of K3 and of the "
                    "voltage channel; plant spec not written"
                )

            def validate(edited: Path) -> None:
                try:
                    load_spec(edited)
                except SpecError as exc:
                    raise SpecError(f"{plant}: the edited spec would not validate ({exc}); not written") from exc

            edit = set_actuator_q(plant, actuator, fit.Q, fit.stderr, validate=validate)
            written = {"path": str(edit.path), "backup": str(edit.backup), "old": edit.old_text, "new": edit.new_text}
        if json_out:
            echo_json(_payload(fit, data, actuator, act.K3, written))
        else:
            from maglevctl.domain.text import shown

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
