"""Destabilising margins of the local-only platform loop (docs/method.md §3, "What would make it fall").

The consistent model keeps the platform up under the local controllers alone
where the paper's rig fell (its Experiments 1 and 2).  This module computes,
for fixed local controllers, the smallest single change of the plant that
makes the linear local-only loop ``chi+ = A0 chi`` unstable (spectral radius
>= 1), with the coin's mass on the platform:

* each physical parameter alone, on every actuator at once (R, L, K1, K2,
  K3, Q) or of the platform (mass, roll/pitch inertia): the smallest
  relative change, up or down, found by bisection on the spectral radius;
* a computation delay in the loop: the smallest input delay tau (as a
  fraction of T0, up to one T0) with the exact ZOH discretisation of a
  delayed input;
* the bandwidth of a first-order sensor or amplifier lag: the largest
  corner frequency that destabilises (a slower element than that does);
* the printed model (14) instead of ours: the spectral radius itself.

Every margin is nominal, for the linear model and the given controllers: a
candidate reason, not a proof of what happened on the rig.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.linalg import expm

from maglevctl.domain.design import LocalController
from maglevctl.domain.linalg import spectral_radius
from maglevctl.domain.spec import PlantSpec
from maglevctl.local.closed_loop import local_closed_loop
from maglevctl.plant.model import platform_matrices

#: Parameters varied one at a time: (label, where, field).
PARAMETERS: tuple[tuple[str, str, str], ...] = (
    ("R (every coil)", "actuator", "R"),
    ("L (every coil)", "actuator", "L"),
    ("K1 (every maglev)", "actuator", "K1"),
    ("K2 (every maglev)", "actuator", "K2"),
    ("K3 (every sensor)", "actuator", "K3"),
    ("Q (every maglev)", "actuator", "Q"),
    ("platform mass", "platform", "mass"),
    ("roll/pitch inertia Jxx = Jyy", "inertia", "Jxx"),
)
#: Largest relative change searched (a factor of 10 either way).
MAX_FACTOR = 10.0
#: Bisection stops at this relative width of the bracket (three significant digits).
RTOL = 1e-3


@dataclass(frozen=True)
class Margin:
    """One candidate: the smallest change that destabilises, or None if none within the searched range."""

    candidate: str
    kind: str                    # "relative", "delay", "bandwidth", "model"
    value: float | None          # relative change (+0.3 = 30 % up), delay [T0], corner frequency [Hz], or rho
    direction: str = ""          # "up" / "down" for a parameter
    rho_nominal: float = float("nan")

    @property
    def text(self) -> str:
        if self.value is None:
            return "none within the searched range"
        if self.kind == "relative":
            return f"{self.value * 100:+.3g} %"
        if self.kind == "delay":
            return f"{self.value:.3g} T0"
        if self.kind == "bandwidth":
            return f"below {self.value:.3g} Hz"
        return f"spectral radius {self.value:.4g} ({'unstable' if self.value >= 1 else 'stable'})"


def _ctrls(controllers: Sequence[LocalController]) -> list[tuple[np.ndarray, ...]]:
    return [(c.A, c.B, c.C, c.D) for c in controllers]


def _zoh(A: np.ndarray, B: np.ndarray, T: float, delay: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation with an input delay 0 <= delay <= T: x+ = Ad x + B0 u_k + B1 u_{k-1}."""
    n, m = B.shape

    def phi(t: float) -> tuple[np.ndarray, np.ndarray]:
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = A * t, B * t
        E = expm(M)
        return E[:n, :n], E[:n, n:]

    Ad, _ = phi(T)
    Ph, G0 = phi(T - delay)       # the part of the period with the new input
    _, Gd = phi(delay)            # the part with the old one
    return Ad, G0, Ph @ Gd


def _rho(A: np.ndarray, B: np.ndarray, C: np.ndarray, T0: float, ctrls: list, delay: float = 0.0) -> float:
    Ad, B0, B1 = _zoh(A, B, T0, delay)
    if delay == 0.0:
        return spectral_radius(local_closed_loop(Ad, B0, C, ctrls).A0)
    # Augment the previous input as a state: x+ = Ad x + B0 u + B1 w, w+ = u.
    n, m = B.shape
    Aa = np.block([[Ad, B1], [np.zeros((m, n + m))]])
    Ba = np.vstack([B0, np.eye(m)])
    Ca = np.hstack([C, np.zeros((C.shape[0], m))])
    return spectral_radius(local_closed_loop(Aa, Ba, Ca, ctrls).A0)


def _loaded(spec: PlantSpec) -> PlantSpec:
    """The spec with the coin's mass on the platform (the load the experiments place)."""
    load = spec.disturbances.load
    if load is None:
        return spec
    return spec.model_copy(update={"platform": spec.platform.model_copy(update={"mass": spec.platform.mass + load.mass})})


def _scaled(spec: PlantSpec, where: str, field: str, factor: float) -> PlantSpec:
    if where == "actuator":
        acts = [a.model_copy(update={field: getattr(a, field) * factor}) for a in spec.actuators]
        return spec.model_copy(update={"actuators": acts})
    if where == "platform":
        return spec.model_copy(update={"platform": spec.platform.model_copy(update={field: spec.platform.mass * factor})})
    inertia = spec.platform.inertia
    new = inertia.model_copy(update={"Jxx": inertia.Jxx * factor, "Jyy": inertia.Jyy * factor})
    return spec.model_copy(update={"platform": spec.platform.model_copy(update={"inertia": new})})


def _bisect(unstable: Callable[[float], bool], lo: float, hi: float) -> float | None:
    """The boundary in [lo, hi] (stable at lo) where ``unstable`` turns true, or None if stable at hi too."""
    if not unstable(hi):
        return None
    for _ in range(200):
        if abs(hi - lo) <= RTOL * max(abs(lo), abs(hi), 1e-12):
            break
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return hi


def parameter_margins(spec: PlantSpec, controllers: Sequence[LocalController]) -> list[Margin]:
    """Smallest relative change of each parameter alone (up and down) that destabilises the loaded loop."""
    base = _loaded(spec)
    T0 = spec.sampling.T0
    ctrls = _ctrls(controllers)

    def rho_of(s: PlantSpec) -> float:
        m = platform_matrices(s)
        return _rho(m.A, m.B, m.C, T0, ctrls)

    nominal = rho_of(base)
    out = []
    if spec.platform.kind != "rigid" or spec.platform.linear_model is not None:
        return out
    for label, where, field in PARAMETERS:
        for direction in ("up", "down"):
            # log-factor search: factor = MAX_FACTOR ** t, t in [0, 1] (up) or [0, -1] (down)
            sign = 1.0 if direction == "up" else -1.0

            def unstable(t: float) -> bool:
                return rho_of(_scaled(base, where, field, MAX_FACTOR ** (sign * t))) >= 1.0

            t = _bisect(unstable, 0.0, 1.0) if nominal < 1.0 else 0.0
            out.append(Margin(label, "relative", None if t is None else MAX_FACTOR ** (sign * t) - 1.0, direction,
                              nominal))
    return out


def delay_margin(spec: PlantSpec, controllers: Sequence[LocalController]) -> Margin:
    """The smallest input delay (fraction of T0, up to 1) that destabilises the loaded loop."""
    m = platform_matrices(_loaded(spec))
    T0 = spec.sampling.T0
    ctrls = _ctrls(controllers)
    nominal = _rho(m.A, m.B, m.C, T0, ctrls)
    f = _bisect(lambda x: _rho(m.A, m.B, m.C, T0, ctrls, delay=x * T0) >= 1.0, 0.0, 1.0) if nominal < 1 else 0.0
    return Margin("computation delay in the local loop", "delay", f, rho_nominal=nominal)


def _lag(A: np.ndarray, B: np.ndarray, C: np.ndarray, w: float, where: str) -> tuple[np.ndarray, ...]:
    """The platform with a first-order lag w / (s + w) on every sensor or every amplifier."""
    n, m = B.shape
    p = C.shape[0]
    if where == "sensor":   # y_f' = w (C x - y_f); the controller reads y_f
        Aa = np.block([[A, np.zeros((n, p))], [w * C, -w * np.eye(p)]])
        return Aa, np.vstack([B, np.zeros((p, m))]), np.hstack([np.zeros((p, n)), np.eye(p)])
    # amplifier: v_a' = w (v - v_a); the coil sees v_a
    Aa = np.block([[A, B], [np.zeros((m, n)), -w * np.eye(m)]])
    return Aa, np.vstack([np.zeros((n, m)), w * np.eye(m)]), np.hstack([C, np.zeros((p, m))])


def bandwidth_margin(spec: PlantSpec, controllers: Sequence[LocalController], where: str) -> Margin:
    """The largest corner frequency [Hz] of a first-order sensor or amplifier lag that destabilises
    (searched from the Nyquist frequency down to 1 Hz)."""
    m = platform_matrices(_loaded(spec))
    T0 = spec.sampling.T0
    ctrls = _ctrls(controllers)
    nominal = _rho(m.A, m.B, m.C, T0, ctrls)
    f_hi, f_lo = 1.0 / (2 * T0), 1.0

    def rho_at(f: float) -> float:
        return _rho(*_lag(m.A, m.B, m.C, 2 * math.pi * f, where), T0, ctrls)

    # t in [0, 1]: f = f_hi (f_lo / f_hi)^t; stable at t = 0 is not guaranteed: say so by returning f_hi
    if rho_at(f_hi) >= 1.0:
        return Margin(f"{where} bandwidth (first-order lag)", "bandwidth", f_hi, rho_nominal=nominal)
    t = _bisect(lambda t: rho_at(f_hi * (f_lo / f_hi) ** t) >= 1.0, 0.0, 1.0)
    return Margin(f"{where} bandwidth (first-order lag)", "bandwidth",
                  None if t is None else f_hi * (f_lo / f_hi) ** t, rho_nominal=nominal)


def printed_model_margin(spec: PlantSpec, controllers: Sequence[LocalController], reference: Path) -> Margin:
    """The spectral radius of the local-only loop on the paper's printed model (14) (CSV files)."""
    A = np.loadtxt(reference / "paper_printed_14_A.csv", delimiter=",", ndmin=2)
    B = np.loadtxt(reference / "paper_printed_14_B.csv", delimiter=",", ndmin=2)
    C = np.loadtxt(reference / "paper_printed_14_C.csv", delimiter=",", ndmin=2)
    rho = _rho(A, B, C, spec.sampling.T0, _ctrls(controllers))
    return Margin("the printed model (14) instead of ours", "model", rho)


@dataclass(frozen=True)
class MarginTable:
    """Every candidate for one set of local controllers."""

    controllers: str
    rho_nominal: float
    margins: tuple[Margin, ...]

    @property
    def smallest_parameter(self) -> Margin | None:
        ps = [m for m in self.margins if m.kind == "relative" and m.value is not None]
        return min(ps, key=lambda m: abs(math.log1p(m.value)), default=None)


def margin_table(spec: PlantSpec, controllers: Sequence[LocalController], label: str,
                 reference: Path | None = None) -> MarginTable:
    """Every candidate of the module docstring for one set of controllers."""
    params = parameter_margins(spec, controllers)
    ms: list[Margin] = list(params)
    ms.append(delay_margin(spec, controllers))
    ms.append(bandwidth_margin(spec, controllers, "sensor"))
    ms.append(bandwidth_margin(spec, controllers, "amplifier"))
    if reference is not None and spec.n_actuators == 3 and (reference / "paper_printed_14_A.csv").is_file():
        ms.append(printed_model_margin(spec, controllers, reference))
    m = platform_matrices(_loaded(spec))
    nominal = _rho(m.A, m.B, m.C, spec.sampling.T0, _ctrls(controllers))
    return MarginTable(label, nominal, tuple(ms))
