"""Calibrating the one term the bus configuration does not fix (docs/bus.md, "The rig").

The bus cycle follows from the baud rate, the bus parameters and the slaves'
data; the time between the bus cycle that delivers the frozen inputs and the
write of the outputs (the model's "master application cycle", uniform on
cycle +- spread) does not.  Given measured delay shares, :func:`calibrate_master`
picks the (cycle, spread) on a grid that minimises the total variation
distance between the model's closed-form distribution and the measurement:
a calibration, and the docs and the reproduction page call it one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from maglevctl.domain.spec.model import Profibus, ProfibusMaster
from maglevctl.network.delays import delay_model


@dataclass(frozen=True)
class Calibration:
    cycle: float
    spread: float
    tv: float                   # total variation distance at the optimum
    grid_step: float


def total_variation(p: Mapping[int, float], q: Mapping[int, float]) -> float:
    """1/2 sum_d |p(d) - q(d)| over the union of the supports."""
    keys = set(p) | set(q)
    return 0.5 * math.fsum(abs(p.get(k, 0.0) - q.get(k, 0.0)) for k in keys)


def calibrate_master(profibus: Profibus, T0: float, shares: Mapping[int, float], *, step: float = 1e-4,
                     cycle_max: float | None = None) -> Calibration:
    """The grid point (cycle, spread), spread <= cycle <= cycle_max (default 3 T0), minimising the total
    variation to ``shares``; ties go to the smaller cycle, then the smaller spread."""
    top = 3 * T0 if cycle_max is None else cycle_max
    best: Calibration | None = None
    for cycle in np.arange(0.0, top + step / 2, step):
        for spread in np.arange(0.0, cycle + step / 2, step):
            master = ProfibusMaster(cycle=float(round(cycle, 12)), spread=float(round(min(spread, cycle), 12)))
            model = delay_model(profibus.model_copy(update={"master": master}), T0)
            tv = total_variation(shares, model.distribution)
            if best is None or tv < best.tv - 1e-15:
                best = Calibration(master.cycle, master.spread, tv, step)
    assert best is not None
    return best
