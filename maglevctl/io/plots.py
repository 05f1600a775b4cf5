"""PNG plots (matplotlib, Agg backend, deterministic metadata)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from maglevctl.io.atomic import atomic_path

#: PNG metadata: the maglevctl marker (maglevctl.io.output) instead of the
#: matplotlib version, and no date, so plots are reproducible byte for byte.
from maglevctl.io.output import PNG_METADATA as _PNG_METADATA  # noqa: E402


def pyplot():
    """matplotlib.pyplot on the Agg backend.

    Lazy: Agg is selected when a plot is drawn, not as a side effect of importing maglevctl, and pyplot
    is imported after it.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path) -> None:
    """Save ``fig`` as PNG atomically and close it."""
    plt = pyplot()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=110, metadata=_PNG_METADATA)
    plt.close(fig)


def _freq_response(A, B, C, D, dt, w):
    """Complex response of a discrete SISO state-space at frequencies w [rad/s]."""
    z = np.exp(1j * w * dt)
    n = A.shape[0]
    out = np.empty(len(w), dtype=complex)
    for k, zk in enumerate(z):
        out[k] = (C @ np.linalg.solve(zk * np.eye(n) - A, B) + D)[0, 0] if n else D[0, 0]
    return out


def plot_additive_sensitivity(name: str, designs: list[tuple[str, object, object]], path: str | Path) -> None:
    """|K/(1+KG)| for designs at several periods on one figure.

    ``designs``: (label, controller StateSpace, plant StateSpace) at the same dt each.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for label, K, G in designs:
        nyq = np.pi / K.dt
        w = np.logspace(-1, np.log10(nyq * 0.999), 600)
        k = _freq_response(K.A, K.B, K.C, K.D, K.dt, w)
        g = _freq_response(G.A, G.B, G.C, G.D, G.dt, w)
        ax.loglog(w, np.abs(k / (1 + k * g)), label=label)
    ax.set_xlabel("frequency [rad/s]")
    ax.set_ylabel("|K / (1 + K G)|")
    ax.set_title(f"{name}: sensitivity to additive uncertainty")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path)


def plot_loop_bode(name: str, K, G, path: str | Path) -> None:
    """Bode plot of the loop gain L = G K (discrete)."""
    plt = pyplot()
    nyq = np.pi / K.dt
    w = np.logspace(-1, np.log10(nyq * 0.999), 800)
    L = _freq_response(K.A, K.B, K.C, K.D, K.dt, w) * _freq_response(G.A, G.B, G.C, G.D, G.dt, w)
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    a1.semilogx(w, 20 * np.log10(np.abs(L)))
    a1.axhline(0, color="k", lw=0.6)
    a1.set_ylabel("|L| [dB]")
    a2.semilogx(w, np.degrees(np.unwrap(np.angle(L))))
    a2.set_ylabel("phase L [deg]")
    a2.set_xlabel("frequency [rad/s]")
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    a1.set_title(f"{name}: loop gain G K at T0")
    fig.tight_layout()
    save_figure(fig, path)
