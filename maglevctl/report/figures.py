"""The review's figures, as inline SVG (matplotlib's SVG backend).

Text is drawn as paths (``svg.fonttype = 'path'``), so a figure needs no
font on the reader's machine and fetches nothing; ids are salted and
prefixed per figure, so several figures share one HTML page without id
clashes and the same inputs give the same bytes.

The curves are drawn from the matrices stored in the artefacts (controllers,
lifted models, gains, traces); numbers printed in the page's text come from
the artefacts themselves, never from these drawings.
"""

from __future__ import annotations

import io
import re
from collections.abc import Sequence

import numpy as np
from cycler import cycler

#: Colours of the review (print-friendly, distinguishable in grey).
PALETTE = ("#1f4e79", "#c55a11", "#548235", "#7030a0", "#bf9000", "#2e75b6", "#843c0c")


def _pyplot():
    # lazy: the backend is chosen when a figure is drawn, not when maglevctl is imported, and pyplot after it
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


_STYLE = {
    "svg.fonttype": "path",
    # Salted ids: reproducible bytes (matplotlib otherwise uses a random salt).
    "svg.hashsalt": "maglevctl-report",
    "font.size": 8.5,
    "axes.titlesize": 9,
    "axes.labelsize": 8.5,
    "legend.fontsize": 7.5,
    "axes.prop_cycle": None,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.1,
    "path.simplify": True,
}


def figure(nrows: int = 1, ncols: int = 1, size: tuple[float, float] = (7.0, 3.2), **kw):
    """A figure in the review's style."""
    plt = _pyplot()
    style = dict(_STYLE)
    style["axes.prop_cycle"] = cycler(color=list(PALETTE))
    with plt.rc_context(style):
        fig, axes = plt.subplots(nrows, ncols, figsize=size, **kw)
    return fig, axes


_COUNTER = {"n": 0}


def to_svg(fig, label: str) -> str:
    """The figure as an ``<svg>`` element for inlining (ids prefixed by ``label``), figure closed."""
    plt = _pyplot()
    buf = io.StringIO()
    with plt.rc_context(_STYLE | {"axes.prop_cycle": plt.rcParams["axes.prop_cycle"]}):
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": "maglevctl report", "Format": None,
                                                 "Type": None})
    plt.close(fig)
    text = buf.getvalue()
    text = text[text.index("<svg"):]
    prefix = re.sub(r"[^A-Za-z0-9_-]", "-", label) + "-"
    text = re.sub(r'id="([^"]+)"', lambda m: f'id="{prefix}{m.group(1)}"', text)
    text = re.sub(r'xlink:href="#([^"]+)"', lambda m: f'xlink:href="#{prefix}{m.group(1)}"', text)
    text = re.sub(r"url\(#([^)]+)\)", lambda m: f"url(#{prefix}{m.group(1)})", text)
    # Shrink with the page (phone width) but never grow past the drawn size,
    # so the text keeps the size it was drawn at: keep the viewBox, let CSS
    # scale it, cap it at the natural width (pt -> CSS px).
    m = re.search(r'<svg[^>]*? width="([0-9.]+)pt"', text)
    natural_px = float(m.group(1)) * 4.0 / 3.0 if m else 700.0
    text = re.sub(r'<svg([^>]*?) width="[^"]+" height="[^"]+"', r'<svg\1', text, count=1)
    text = text.replace("<svg", f'<svg role="img" aria-label="{label}" class="plot" '
                                f'style="max-width: {natural_px:.0f}px"', 1)
    return text.strip()


def freq_response(A, B, C, D, dt: float, w: np.ndarray) -> np.ndarray:
    """Complex response of a discrete SISO state-space model at frequencies ``w`` [rad/s]."""
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C, D))
    n = A.shape[0]
    out = np.empty(len(w), dtype=complex)
    for k, zk in enumerate(np.exp(1j * w * dt)):
        out[k] = (C @ np.linalg.solve(zk * np.eye(n) - A, B) + D)[0, 0] if n else D[0, 0]
    return out


def crossovers(w: np.ndarray, L: np.ndarray) -> dict[str, float | None]:
    """Gain crossover (|L| = 1) and phase crossover (phase -180 deg) read off a sampled loop response.

    Only for marking the plots: linear interpolation between samples.
    """
    mag = np.abs(L)
    phase = np.degrees(np.unwrap(np.angle(L)))
    out: dict[str, float | None] = {"gain": None, "phase": None}
    s = np.nonzero(np.diff(np.sign(mag - 1.0)))[0]
    if s.size:
        i = s[0]
        out["gain"] = float(np.interp(0.0, [mag[i] - 1.0, mag[i + 1] - 1.0][:: 1 if mag[i] < mag[i + 1] else -1],
                                      [w[i], w[i + 1]][:: 1 if mag[i] < mag[i + 1] else -1]))
    # phase crossings of -180 + k 360
    for k in range(-3, 3):
        target = -180.0 + 360.0 * k
        c = np.nonzero(np.diff(np.sign(phase - target)))[0]
        if c.size:
            i = c[0]
            out["phase"] = float(w[i] + (target - phase[i]) * (w[i + 1] - w[i]) / (phase[i + 1] - phase[i]))
            break
    return out


def local_loop_figure(name: str, K, G, weights: dict, gamma: float, label: str,
                      margins: tuple[float | None, float | None] = (None, None)) -> str:
    """Loop-gain Bode plot with crossovers marked, and |S|, |T|, |KS| against their bounds gamma/|W|.

    ``K``, ``G``: (A, B, C, D, dt) of the stored controller and the actuator's
    discrete model.  ``weights``: the stored W1, W2, W3 (constants or
    ``{"num": [...], "den": [...]}`` discrete transfer functions).  ``margins``:
    (gain margin, phase margin [deg]) as design-local reported them, written
    beside the crossover they belong to.
    """
    dt = K[4]
    w = np.logspace(-1, np.log10(np.pi / dt * 0.999), 700)
    k = freq_response(*K[:4], dt, w)
    g = freq_response(*G[:4], dt, w)
    L = k * g
    S = 1.0 / (1.0 + L)
    T = L * S
    cross = crossovers(w, L)
    fig, axes = figure(2, 2, size=(7.2, 4.6), sharex="col")
    (a_mag, a_s), (a_ph, a_t) = axes
    a_mag.semilogx(w, 20 * np.log10(np.abs(L)), color=PALETTE[0])
    a_mag.axhline(0, color="k", lw=0.6)
    a_mag.set_ylabel("|G K| [dB]")
    a_mag.set_title(f"{name}: loop gain L = G K at T0")
    a_ph.semilogx(w, np.degrees(np.unwrap(np.angle(L))), color=PALETTE[0])
    a_ph.set_ylabel("phase L [deg]")
    a_ph.set_xlabel("frequency [rad/s]")
    gm, pm = margins
    for key, ax, text in (("gain", a_mag, "gain crossover"), ("phase", a_ph, "phase crossover")):
        if key == "gain" and pm is not None:
            text += f", PM {pm:.3g} deg"
        if key == "phase" and gm is not None and gm > 0:
            text += f", GM {20 * np.log10(gm):+.3g} dB"
        if cross[key] is not None:
            for a in (a_mag, a_ph):
                a.axvline(cross[key], color=PALETTE[1] if key == "gain" else PALETTE[3], lw=0.8, ls="--")
            ax.annotate(f"{text}\n{cross[key]:.3g} rad/s", (cross[key], 0.05), xycoords=("data", "axes fraction"),
                        xytext=(4, 4), textcoords="offset points", fontsize=7)
    for key in range(-3, 3):
        a_ph.axhline(-180 + 360 * key, color="k", lw=0.4, ls=":") if -540 < -180 + 360 * key < 360 else None

    def weight_resp(wt) -> np.ndarray:
        if isinstance(wt, dict):
            z = np.exp(1j * w * dt)
            return np.polyval(wt["num"], z) / np.polyval(wt["den"], z)
        return np.full(len(w), float(wt), dtype=complex)

    for ax, resp, wname, title in ((a_s, S, "W1", "|S| and gamma/|W1|"), (a_t, T, "W3", "|T|, |K S| and bounds")):
        ax.loglog(w, np.abs(resp), color=PALETTE[0], label="|S|" if wname == "W1" else "|T|")
        wt = weights.get(wname)
        if wt is not None:
            ax.loglog(w, gamma / np.abs(weight_resp(wt)), color=PALETTE[0], ls="--", lw=0.8,
                      label=f"gamma/|{wname}|")
        ax.set_title(title)
    a_t.loglog(w, np.abs(k * S), color=PALETTE[2], label="|K S|")
    if weights.get("W2") is not None:
        a_t.loglog(w, gamma / np.abs(weight_resp(weights["W2"])), color=PALETTE[2], ls="--", lw=0.8,
                   label="gamma/|W2|")
    a_t.set_xlabel("frequency [rad/s]")
    for ax in (a_s, a_t):
        ax.legend(loc="best")
    fig.tight_layout()
    return to_svg(fig, label)


def eigenvalue_figure(eigs: dict[int, np.ndarray], radius: float, title: str, label: str) -> str:
    """Closed-loop eigenvalues per delay in the unit disc, with the circle of radius exp(-theta T)."""
    fig, ax = figure(1, 1, size=(4.4, 4.2))
    t = np.linspace(0, 2 * np.pi, 721)
    ax.plot(np.cos(t), np.sin(t), color="k", lw=0.8, label="unit circle")
    ax.plot(radius * np.cos(t), radius * np.sin(t), color=PALETTE[1], lw=0.9, ls="--",
            label=f"exp(-theta T) = {radius:.4g}")
    markers = "o^sDvP*"
    for i, (d, lam) in enumerate(sorted(eigs.items())):
        ax.scatter(lam.real, lam.imag, s=14, marker=markers[i % len(markers)], facecolors="none",
                   edgecolors=PALETTE[(i + 2) % len(PALETTE)], linewidths=0.9, label=f"d = {d}")
    ax.set_aspect("equal")
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ax.set_title(title, fontsize=8.5)
    ax.legend(loc="lower left", fontsize=6.5)
    fig.tight_layout()
    return to_svg(fig, label)


def theta_figure(common: float, per_delay: dict[str, float | None], used: float, open_loop: float | None,
                 label: str) -> str:
    """Bar chart: each delay's own limit beside the common theta_max, the design rate and the open loop."""
    fig, ax = figure(1, 1, size=(4.6, 2.8))
    names = [f"d = {d} alone" for d in per_delay] + ["common"]
    vals = [np.nan if v is None else v for v in per_delay.values()] + [common]
    ax.barh(names, vals, color=[PALETTE[5]] * len(per_delay) + [PALETTE[0]])
    ax.axvline(used, color=PALETTE[1], ls="--", lw=0.9, label=f"design {used:.3g} 1/s")
    if open_loop is not None and np.isfinite(open_loop):
        ax.axvline(open_loop, color=PALETTE[2], ls=":", lw=0.9, label=f"open loop {open_loop:.3g} 1/s")
    ax.set_xlabel("certified decay rate theta [1/s]")
    ax.invert_yaxis()
    ax.legend(loc="lower right")
    fig.tight_layout()
    return to_svg(fig, label)


def tradeoff_figure(rows: Sequence[dict], used: float, label: str) -> str:
    """||F||_2 and the static load offset against the certified rate theta."""
    fig, ax = figure(1, 1, size=(5.0, 2.9))
    rows = [r for r in rows if r.get("gain_norm") is not None]  # rates whose solve failed have no gain
    th = [r["theta"] for r in rows]
    ax.semilogy(th, [r["gain_norm"] for r in rows], "o-", color=PALETTE[0], ms=3.5, label="||F||_2")
    ax.set_xlabel("design rate theta [1/s]")
    ax.set_ylabel("||F||_2", color=PALETTE[0])
    ax.axvline(used, color="k", lw=0.6, ls="--")
    offs = [r.get("static_load_offset_m") for r in rows]
    if any(o is not None for o in offs):
        ax2 = ax.twinx()
        ax2.plot(th, [np.nan if o is None else o * 1e3 for o in offs], "s--", color=PALETTE[1], ms=3.5)
        ax2.set_ylabel("static offset [mm]", color=PALETTE[1])
        ax2.grid(False)
        ax2.spines["right"].set_visible(True)
    ax.set_title("rate against gain and offset (certified gains)")
    fig.tight_layout()
    return to_svg(fig, label)


def kalman_figure(decay: dict[int, np.ndarray], T: float, label: str) -> str:
    """Predictor error decay per delay: ||((I - L C) A*(d))^k||_2 against time kT."""
    fig, ax = figure(1, 1, size=(5.0, 2.9))
    for i, (d, norms) in enumerate(sorted(decay.items())):
        k = np.arange(len(norms))
        ax.semilogy(k * T, norms, color=PALETTE[i % len(PALETTE)], label=f"d = {d}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("error gain ||Phi^k||_2")
    ax.set_title("Kalman predictor: error decay with the stored gains")
    ax.legend(loc="best")
    fig.tight_layout()
    return to_svg(fig, label)


def trace_figure(title: str, variants: Sequence[dict], events: Sequence[tuple[float, str]], actuators: Sequence[str],
                 voltage_limits: Sequence[float | None], label: str) -> str:
    """Centre-of-mass position error of every variant, every actuator's voltage, r and the delays.

    ``variants``: dicts with ``label``, ``time``, ``z`` [m], ``controls`` (n_steps, n),
    ``references``, ``delays``, ``T`` (remote period or None), ``fall`` (time or None).
    """
    n = len(actuators)
    subject = variants[0]
    has_remote = subject.get("T") is not None and np.any(np.asarray(subject["delays"]) > 0)
    rows = 1 + n + (2 if has_remote else 0)
    fig, axes = figure(rows, 1, size=(7.2, 1.35 * rows + 0.7), sharex=True)
    axes = np.atleast_1d(axes)
    for i, v in enumerate(variants):
        lab = v["label"] + (f" (falls at {v['fall']:.2f} s)" if v.get("fall") is not None else "")
        axes[0].plot(v["time"], np.asarray(v["z"]) * 1e3, color=PALETTE[i % len(PALETTE)], lw=0.9, label=lab)
    axes[0].set_ylabel("z error [mm]")
    axes[0].set_title(title)
    axes[0].legend(loc="best")
    for j, name in enumerate(actuators):
        ax = axes[1 + j]
        for i, v in enumerate(variants):
            t = np.asarray(v["time"])[:-1]
            ax.step(t, np.asarray(v["controls"])[:, j], where="post", color=PALETTE[i % len(PALETTE)], lw=0.7)
        lim = voltage_limits[j] if j < len(voltage_limits) else None
        if lim is not None:
            for s in (-1, 1):
                ax.axhline(s * lim, color="k", lw=0.5, ls="--")
        ax.set_ylabel(f"v {name} [V]")
    if has_remote:
        ax = axes[1 + n]
        t = np.asarray(subject["time"])[:-1]
        for j, name in enumerate(actuators):
            ax.step(t, np.asarray(subject["references"])[:, j], where="post", lw=0.7, label=f"r {name}")
        ax.set_ylabel("remote r [V]")
        ax.legend(loc="best", ncol=min(n, 4))
        ax = axes[2 + n]
        d = np.asarray(subject["delays"])
        ax.step(np.arange(len(d)) * subject["T"], d, where="post", lw=0.7, color=PALETTE[3])
        ax.set_ylabel("delay [T0]")
    for time, name in events:
        for ax in axes:
            ax.axvline(time, color=PALETTE[1] if name != "fall" else "#c00000", lw=0.8, ls=":")
        axes[0].annotate(f"{name} ({time:g} s)", (time, 0.97), xycoords=("data", "axes fraction"), xytext=(3, -10),
                         textcoords="offset points", fontsize=7, color=PALETTE[1] if name != "fall" else "#c00000")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout(h_pad=0.4)
    return to_svg(fig, label)


def histogram_figure(series: dict[str, np.ndarray], title: str, label: str) -> str:
    """Monte Carlo histograms, one panel per outcome (values in mm)."""
    fig, axes = figure(1, len(series), size=(7.2, 2.6))
    axes = np.atleast_1d(axes)
    for ax, (name, data) in zip(axes, series.items()):
        v = np.asarray(data, dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=min(40, max(5, v.size // 5)), color=PALETTE[0])
        ax.set_xlabel(name)
    axes[0].set_ylabel("runs")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return to_svg(fig, label)
