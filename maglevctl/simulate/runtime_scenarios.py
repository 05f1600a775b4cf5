"""The runtime-safety scenarios (docs/method.md, section 9): what the spec's ``runtime`` section does on a bench.

* ``switch`` (one maglev): the constant-weight local controller, then the integral-weight one from
  :data:`SWITCH_TIME_S` on, as in the paper's preliminary experiment ((31) then (32) at t = 10.5 s), with the
  bumpless transfer; beside it the same switch from a zero controller state.  The notes give the time the
  integral controller takes to remove the offset (the paper prints a "2-s transient").
* ``saturation``: the design's hierarchical loop with remote integral action; the slaves' reference
  clip is set to :data:`SATURATION_CLIP_FRACTION` of the peak |r| of the unclipped response to the spec's
  load, so the reference saturates while the load sits; the load is lifted off after
  :data:`SATURATION_LOAD_S`.  With anti-windup (the integrator conditioned on the clip, the local
  controllers' modal gain) beside the same loop without it: the wound-up integrator overshoots after
  the lift-off.
* ``link-loss``: the hierarchical loop, the remote level silent for :data:`LINK_LOSS_S` from
  :data:`LINK_LOSS_AFTER_LOAD_S` after the load (hold, ramp to zero, reconnection with the predictor
  restarted and the references blended in); beside it the loop without the loss.
* ``late-packets``: the hierarchical loop with a share of packets later than the period (the spec's
  ``network.late_probability``, or :data:`LATE_PACKET_SHARE` if it is zero) handled as misses (held r);
  beside it the loop without late packets.

Every variant runs with the runtime layer on (``Experiment.runtime``) except where the notes say.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from maglevctl.domain.design import Design
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.spec.model import PlantSpec

if TYPE_CHECKING:
    from maglevctl.simulate.scenarios import Scenario, VariantResult

#: The paper's preliminary experiment switches from (31) to (32) at this time [s].
SWITCH_TIME_S = 10.5

#: What the paper prints for the integral controller's removal of the offset after the switch [s].
PAPER_SWITCH_TRANSIENT_S = 2.0

#: The offset counts as removed when |z| stays below this fraction of its value at the switch.
SWITCH_REMOVED_FRACTION = 0.1

#: Saturation scenario: the reference clip as a fraction of the unclipped response's peak |r|.
SATURATION_CLIP_FRACTION = 0.5

#: Saturation scenario: the load sits this long, then is lifted off [s].
SATURATION_LOAD_S = 2.0

#: Link-loss scenario: the remote level is silent this long [s] ...
LINK_LOSS_S = 1.0

#: ... starting this long after the load is placed [s].
LINK_LOSS_AFTER_LOAD_S = 1.0

#: Late-packets scenario: the share of late packets when the spec's network.late_probability is zero.
LATE_PACKET_SHARE = 0.1

#: Every scenario runs at least this long after its last event [s] ...
SETTLE_S = 3.0

#: ... the switch scenario this long after the switch (the integral controller removes the offset slowly).
SWITCH_SETTLE_S = 6.0


def _load_time(spec: PlantSpec) -> float:
    load = spec.disturbances.load
    return load.time if load is not None else 0.0


def _need_remote(name: str, design: Design) -> None:
    if design.remote is None or design.kalman is None:
        raise InputFileError(f"scenario '{name}' needs the remote level (/remote, /kalman); run design-remote first")
    if design.remote.policy != "gridded":
        raise InputFileError(f"scenario '{name}' simulates the runtime layer under the gridded policy; this design "
                             f"is '{design.remote.policy}'")


def build_runtime_scenario(name: str, spec: PlantSpec, design: Design) -> Scenario:
    """The variants of runtime scenario ``name`` (see the module docstring)."""
    from maglevctl.simulate.scenarios import (
        CONSTANT_W1,
        PAPER_INTEGRAL_W1,
        Scenario,
        Variant,
        _is_integral,
        local_with_weight,
    )

    notes: list[str] = []
    rt = (("runtime", True),)
    if name == "switch":
        if spec.platform.kind != "single":
            raise InputFileError(f"scenario 'switch' needs a single-maglev spec (platform.kind: single); "
                                 f"{spec.name} is kind '{spec.platform.kind}'")
        own_integral = _is_integral(spec.local_design.W1)
        const = design.local if not own_integral else local_with_weight(spec, CONSTANT_W1)
        integ = design.local if own_integral else local_with_weight(spec, PAPER_INTEGRAL_W1)
        notes.append("constant-weight (W1 = 1) local controller, switched to the integral-weight one at "
                     f"t = {SWITCH_TIME_S:g} s ({'designed by the simulator' if own_integral else 'the design file'}"
                     "'s W1 = 1 controller; the other designed on a copy of the spec)")
        sw = (("switch_time", SWITCH_TIME_S), ("switch_local", integ))
        variants = (Variant("bumpless switch", const, settings=rt + sw),
                    Variant("switch from zero state", const, settings=sw))
        return Scenario(name, variants, tuple(notes), SWITCH_TIME_S + SWITCH_SETTLE_S)
    _need_remote(name, design)
    remote, kalman = design.remote, design.kalman
    t_load = _load_time(spec)
    if name == "saturation":
        if not remote.integral:
            raise InputFileError("scenario 'saturation' needs a remote design with integral action (set "
                                 "remote_design.integral: true in the spec and run design-remote)")
        if spec.disturbances.load is None:
            raise InputFileError("scenario 'saturation' needs a load (disturbances.load in the spec)")
        peak = _peak_reference(spec, design)
        clip = SATURATION_CLIP_FRACTION * peak
        clipped = spec.model_copy(update={"runtime": spec.runtime.model_copy(update={"reference_limit": clip})})
        notes.append(f"reference clip |r| <= {clip:.4g} V ({SATURATION_CLIP_FRACTION:g} of the unclipped response's "
                     f"peak {peak:.4g} V); the load is lifted off {SATURATION_LOAD_S:g} s after it was placed")
        lift = (("load_duration", SATURATION_LOAD_S),)
        variants = (Variant("anti-windup", design.local, remote, kalman, clipped, rt + lift + (("anti_windup", True),)),
                    Variant("no anti-windup", design.local, remote, kalman, clipped,
                            rt + lift + (("anti_windup", False),)))
        return Scenario(name, variants, tuple(notes), t_load + SATURATION_LOAD_S + SETTLE_S)
    if name == "link-loss":
        start = t_load + LINK_LOSS_AFTER_LOAD_S
        notes.append(f"the remote level is silent from t = {start:g} s for {LINK_LOSS_S:g} s (hold "
                     f"{spec.runtime.hold_periods} periods, ramp {spec.runtime.ramp_periods})")
        variants = (Variant("link loss", design.local, remote, kalman, settings=rt + (("link_loss", (start, LINK_LOSS_S)),)),
                    Variant("no loss", design.local, remote, kalman, settings=rt))
        return Scenario(name, variants, tuple(notes), start + LINK_LOSS_S + SETTLE_S)
    if name == "late-packets":
        share = spec.network.late_probability or LATE_PACKET_SHARE
        notes.append(f"{share * 100:g} % of the packets arrive later than the period: each is a miss (r held)")
        variants = (Variant("late packets", design.local, remote, kalman, settings=rt + (("late_probability", share),)),
                    Variant("none late", design.local, remote, kalman, settings=rt + (("late_probability", 0.0),)))
        return Scenario(name, variants, tuple(notes), None)
    raise InputFileError(f"unknown runtime scenario '{name}'")


def _peak_reference(spec: PlantSpec, design: Design) -> float:
    """Peak |r| of the hierarchical loop's noise-free response to the spec's load (linear plant, no clip)."""
    from maglevctl.simulate.engine import Experiment, run_batch

    exp = Experiment(spec=spec, local=design.local, remote=design.remote, kalman=design.kalman,
                     duration=_load_time(spec) + SATURATION_LOAD_S, plant_model="linear", noise=False)
    r = run_batch(exp, [0], 0, keep_traces=True).traces["references"][0]
    peak = float(np.nanmax(np.abs(r)))
    if not peak > 0:
        raise InputFileError("scenario 'saturation': the loop's reference never moves under the spec's load")
    return peak


def _settle_time(t: np.ndarray, z: np.ndarray, t0: float, fraction: float) -> float | None:
    """Time after t0 from which |z| stays below ``fraction`` of |z(t0)| (None: never, or z(t0) = 0)."""
    i0 = int(np.searchsorted(t, t0))
    if i0 >= z.size or not math.isfinite(z[i0]) or z[i0] == 0:
        return None
    above = np.flatnonzero(~(np.abs(z[i0:]) < fraction * abs(z[i0])))
    if above.size == 0:
        return 0.0
    last = int(above[-1]) + i0
    return None if last + 1 >= z.size else float(t[last + 1] - t0)


def windup_error(t: np.ndarray, z: np.ndarray, t_off: float) -> float:
    """Mean |z| over the :data:`SATURATION_LOAD_S` after the lift-off at ``t_off`` [m]."""
    window = (t >= t_off) & (t < t_off + SATURATION_LOAD_S)
    return float(np.mean(np.abs(z[window])))


def runtime_notes(name: str, out: list[VariantResult]) -> list[str]:
    """What the runtime scenarios show, from the traces."""
    from maglevctl.simulate.engine import time_axis

    notes = []
    for vr in out:
        exp, res = vr.experiment, vr.result
        zc = exp.spec.n_actuators
        t = time_axis(exp)
        z = res.traces["states"][0][:, zc]
        label = vr.variant.label
        if not bool(res.stays_up[0]):
            notes.append(f"{label}: falls at t = {float(res.fall_time[0]):.3f} s")
            continue
        if name == "switch":
            js = exp.switch_step
            v = res.traces["controls"][0][:, 0]
            jump = abs(float(v[js] - v[js - 1])) if js is not None and 0 < js < v.size else float("nan")
            said = []
            for frac in (0.5, SWITCH_REMOVED_FRACTION):
                settle = _settle_time(t, z, SWITCH_TIME_S, frac)
                said.append(f"below {frac:g} of it after " + ("more than the run" if settle is None else f"{settle:.2f} s"))
            tol = exp.spec.runtime.switch_tolerance
            notes.append(f"{label}: v jumps by {jump:.3g} V at the switch (tolerance {tol:g} V: "
                         f"{'within' if jump <= tol else 'BEYOND'}); the offset at the switch "
                         f"({abs(float(z[int(np.searchsorted(t, SWITCH_TIME_S))])) * 1e3:.3g} mm) falls "
                         + ", ".join(said) + f" (the paper prints a {PAPER_SWITCH_TRANSIENT_S:g}-s transient)")
        elif name == "saturation":
            t_off = _load_time(exp.spec) + SATURATION_LOAD_S
            notes.append(f"{label}: mean |z| over the {SATURATION_LOAD_S:g} s after the lift-off "
                         f"{windup_error(t, z, t_off) * 1e3:.4g} mm (a wound-up integrator holds the platform "
                         "off after the load is gone)")
        else:
            notes.append(f"{label}: peak |z| {float(res.peak_error[0]) * 1e3:.4g} mm, final error "
                         f"{float(res.final_error[0]) * 1e3:.4g} mm")
    return notes

