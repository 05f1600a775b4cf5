"""The local period swept: where the model says the usable local period ends (docs/method.md §3).

For each period T0 the spec's mixed-sensitivity problem is solved for every
maglev at that period (constant weights; a weight given as a discrete TF is
tied to the spec's own T0 and is refused), and the design is judged by

* nominal stability of the local-only platform loop at that period;
* its additive-uncertainty margin, min over the maglevs of
  1 / max_w |K / (1 + K G)| (the smallest additive error of one maglev's
  model that can destabilise it; the paper's Fig. 8 plots |K/(1+KG)|);
* the share of ``runs`` Monte Carlo draws of the spec's parameter
  uncertainty (:func:`maglevctl.plant.uncertainty.sample_scenarios`) whose
  linear local-only platform loop is stable (sampled, not proven).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from maglevctl.domain.errors import DesignError, InfeasibleError, SpecError
from maglevctl.domain.linalg import spectral_radius
from maglevctl.domain.spec import PlantSpec
from maglevctl.domain.spec.model import DiscreteTF
from maglevctl.local.closed_loop import local_closed_loop
from maglevctl.local.design import actuator_discrete_model
from maglevctl.local.hinf import mixsyn_discrete
from maglevctl.plant.model import discretise, platform_matrices
from maglevctl.plant.uncertainty import perturbed_spec, sample_scenarios

#: Frequency points of the |K/(1+KG)| sweep per design (log-spaced up to Nyquist).
KS_POINTS = 800


@dataclass(frozen=True)
class PeriodRow:
    T0: float
    designed: bool
    nominal_stable: bool
    spectral_radius: float
    additive_margin: float
    mc_share: float | None
    note: str = ""


def _ks_peak(G: control.StateSpace, K: control.StateSpace) -> float:
    w = np.logspace(-1, math.log10(math.pi / G.dt), KS_POINTS)
    w[-1] = math.pi / G.dt * (1 - 1e-9)
    z = np.exp(1j * w * G.dt)
    k = np.asarray(K(z)).reshape(-1)
    g = np.asarray(G(z)).reshape(-1)
    return float(np.max(np.abs(k / (1 + k * g))))


def _platform_rho(spec: PlantSpec, T: float, ctrls: list) -> float:
    m = platform_matrices(spec)
    sysd = discretise(control.ss(m.A, m.B, m.C, 0), T)
    return spectral_radius(local_closed_loop(sysd.A, sysd.B, sysd.C, ctrls).A0)


def period_sweep(spec: PlantSpec, periods: Sequence[float], runs: int, seed: int) -> list[PeriodRow]:
    """One row per period (module docstring)."""
    ld = spec.local_design
    if any(isinstance(w, DiscreteTF) for w in (ld.W1, ld.W2, ld.W3)):
        raise SpecError("the period sweep needs constant weights (a discrete-TF weight is tied to the spec's T0)",
                        path="local_design")
    scenarios = sample_scenarios(spec, runs, seed) if runs > 0 and spec.platform.kind == "rigid" else []
    plants = [perturbed_spec(spec, s) for s in scenarios]
    rows = []
    for T in periods:
        ctrls, margin = [], math.inf
        try:
            for i in range(spec.n_actuators):
                G = actuator_discrete_model(spec, i, T)
                d = mixsyn_discrete(G, ld.W1, ld.W2, ld.W3, backoff=ld.gamma_backoff)
                c = d.local
                ctrls.append((c.A, c.B, c.C, c.D))
                margin = min(margin, 1.0 / _ks_peak(G, control.ss(c.A, c.B, c.C, c.D, T)))
        except (DesignError, InfeasibleError) as exc:
            rows.append(PeriodRow(T, False, False, math.nan, math.nan, None, str(exc)))
            continue
        if spec.platform.kind == "rigid":
            rho = _platform_rho(spec, T, ctrls)
            # a scenario's T0 factor (the clock's error) moves the period the plant is sampled at
            share = (sum(1 for p in plants if _platform_rho(p, T * p.sampling.T0 / spec.sampling.T0, ctrls) < 1.0)
                     / len(plants)) if plants else None
        else:
            G = actuator_discrete_model(spec, 0, T)
            rho = spectral_radius(local_closed_loop(G.A, G.B, G.C, ctrls).A0)
            share = None
        rows.append(PeriodRow(T, True, rho < 1.0, rho, margin, share))
    return rows
