"""The paper's experiments (docs/method.md §7) as simulation scenarios.

Each scenario is one or more closed-loop *variants* sharing the plant, load,
noise and delays; the first variant is the scenario's subject, the others are
shown beside it on shared axes:

* ``single``: one maglev, local controller with W1 = 1 (offset) and with the
  paper's integral W1 (offset removed);
* ``local-only``: the platform with the design's local controllers alone;
* ``local-only-integral``: the platform with integral-weight local
  controllers alone;
* ``hierarchical``: local + remote without integrator, beside local-only;
* ``hierarchical-integral``: local + remote with integrator, beside local-only.

Local controllers with the other weight than the design file's are designed
here by :func:`maglevctl.local.stage.design_local_controllers` on a copy of the
spec with W1 swapped (the notes say so).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from maglevctl.domain.threads import small_dense_blas
from maglevctl.domain.design import Array, Design, KalmanGains, LocalController, RemoteController
from maglevctl.lifted.prediction import StaticPrediction, linear_plant, static_prediction
from maglevctl.simulate.engine import BatchResult, Experiment, rk4_substeps, run_batch
from maglevctl.simulate.engine import DelaySampler, time_axis
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.spec.model import DiscreteTF, PlantSpec
from maglevctl.local.closed_loop import local_closed_loop, spectral_radius
from maglevctl.local.design import design_local_controllers, to_local_controller

SCENARIOS: tuple[str, ...] = ("single", "local-only", "local-only-integral", "hierarchical", "hierarchical-integral",
                              "remote-only")

#: The paper's own names of its experiments (Section VI), each with the scenario that simulates it.
#: ``--scenario`` takes either; the names in SCENARIOS stay as aliases for one release.
PAPER_NAMES: dict[str, str] = {
    "preliminary": "single",               # preliminary single-maglev experiment (Fig. 9)
    "experiment-1": "local-only",          # Fig. 10, local (31) only
    "experiment-2": "local-only-integral",  # Fig. 10, local (32) only
    "experiment-3": "hierarchical",        # Fig. 11, local (31) + remote (33)
    "experiment-4": "hierarchical-integral",  # Fig. 11, with the remote integrator (34)
}

#: Scenarios for either plant kind (the others are for a platform, or 'single' for one maglev).
ANY_KIND = ("remote-only",)


def scenario_of(name: str) -> str:
    """The scenario a name (the paper's experiment name or a scenario name) stands for."""
    return PAPER_NAMES.get(name, name)

#: The runtime-safety scenarios (docs/method.md, section 10; :func:`build_runtime_scenario`).
RUNTIME_SCENARIOS: tuple[str, ...] = ("switch", "saturation", "link-loss", "late-packets")

#: The paper's integral weight, Tustin-discretised at T0 = 5 ms (docs/method.md §3).
PAPER_INTEGRAL_W1 = DiscreteTF(num=[1.001, -0.9982], den=[1.0, -0.9997])

#: The paper's constant weight on S (docs/method.md §3).
CONSTANT_W1 = 1.0

#: What the paper reports for each experiment (docs/method.md §7): stays up?, offset removed?
PAPER_OUTCOME: dict[str, tuple[bool, bool | None, str]] = {
    "single": (True, True, "stable with an offset under W1 = 1; the integral design removes it"),
    "local-only": (False, None, "the rig fell about 3 s after the coin"),
    "local-only-integral": (False, None, "growing oscillation; the rig fell"),
    "hierarchical": (True, False, "stays up with an offset"),
    "hierarchical-integral": (True, True, "stays up, offset removed"),
}

#: The paper's rig, as far as the comparison with its experiments needs: the
#: per-maglev electrical and sensor constants (R [ohm], L [H], K3 [V/m]) of
#: its three maglevs (or of maglev 1 alone for 'single') and its platform
#: mass [kg].  Another plant has no published experiment to agree with.
PAPER_RIG_ACTUATORS = ((4.6, 0.052, 680.0), (5.0, 0.073, 700.0), (4.2, 0.032, 705.0))
PAPER_RIG_MASS_KG = 0.406

#: Relative tolerance when recognising the paper's numbers in a spec (they
#: are written with 2-4 digits).
PAPER_RIG_RTOL = 1e-6

#: The published experiments span the load and this long after it [s] (the
#: local-only rig fell about 3 s after the coin); a shorter run does not
#: cover them.
PAPER_SPAN_AFTER_LOAD_S = 4.0

#: An offset counts as "removed" when the final error is below this fraction
#: of the local-only linear static offset (noise leaves a few per cent).
OFFSET_REMOVED_FRACTION = 0.2


@dataclass(frozen=True)
class Variant:
    """One closed loop of a scenario."""

    label: str
    local: tuple[LocalController, ...]
    remote: RemoteController | None = None
    kalman: KalmanGains | None = None
    #: The spec this variant runs on when not the scenario's (remote-only: a copy with T0 = N T0).
    spec: PlantSpec | None = None
    #: Further Experiment fields (the runtime layer's: runtime, anti_windup, link_loss, switch_*, ...).
    settings: tuple[tuple[str, object], ...] = ()


@dataclass(frozen=True)
class Scenario:
    """Variants to simulate (subject first) and notes for the reader."""

    name: str
    variants: tuple[Variant, ...]
    notes: tuple[str, ...]
    #: The shortest run that shows the scenario [s] (None: the default duration).
    min_duration: float | None = None


def _is_integral(weight: float | DiscreteTF) -> bool:
    return isinstance(weight, DiscreteTF)


def local_with_weight(spec: PlantSpec, W1: float | DiscreteTF) -> tuple[LocalController, ...]:
    """Local controllers designed on a copy of ``spec`` whose W1 is ``W1``."""
    ld = spec.local_design
    given = ld.integral_controllers if _is_integral(W1) else ld.controllers if not _is_integral(ld.W1) else None
    # The spec's given controllers stand for the weight they were made with; another weight is designed.
    swapped = spec.model_copy(update={"local_design": ld.model_copy(
        update={"W1": W1, "controllers": given, "integral_controllers": None})})
    syn = design_local_controllers(swapped)
    return tuple(to_local_controller(a.name, d, swapped) for a, d in zip(swapped.actuators, syn))


def remote_only_controllers(spec: PlantSpec, notes: list[str]) -> tuple[PlantSpec, tuple[LocalController, ...]]:
    """The paper's remote-only option: every maglev's H-infinity controller designed and run at the remote
    period T = N T0, with no fast local loop (a copy of the spec sampled at T; constant weights, W1 = 1 when
    the spec's W1 is a discrete TF tied to its T0)."""
    T = spec.remote_period
    ld = spec.local_design
    update: dict[str, object] = {"controllers": None, "integral_controllers": None}
    if _is_integral(ld.W1):
        update["W1"] = CONSTANT_W1
    slow = spec.model_copy(update={"sampling": spec.sampling.model_copy(update={"T0": T, "N": 2}),
                                   "local_design": ld.model_copy(update=update)})
    syn = design_local_controllers(slow)
    notes.append(f"remote-only: H-infinity controllers designed by the simulator at T = {T * 1e3:g} ms "
                 f"(W1 = {slow.local_design.W1 if not _is_integral(slow.local_design.W1) else 'as the spec'}, "
                 f"W2 = {ld.W2}, W3 = {ld.W3}) and run at T with no local loop and no network delay")
    return slow, tuple(to_local_controller(a.name, d, slow) for a, d in zip(slow.actuators, syn))


def build_scenario(name: str, spec: PlantSpec, design: Design) -> Scenario:
    """The variants of scenario ``name`` for a spec and its design.

    Raises
    ------
    InputFileError
        Unknown scenario, a scenario for the other plant kind, or a design
        without the remote level the scenario needs.
    """
    name = scenario_of(name)
    if name in RUNTIME_SCENARIOS:
        return build_runtime_scenario(name, spec, design)
    if name not in SCENARIOS:
        # the paper's experiments; `simulate --help` lists the runtime scenarios too
        new = [*PAPER_NAMES, *(n for n in SCENARIOS if n not in PAPER_NAMES.values())]
        raise InputFileError(f"unknown scenario '{name}'; choose one of {', '.join(new)} (older names, aliases for "
                             f"one release: {', '.join(PAPER_NAMES.values())})")
    single = spec.platform.kind == "single"
    if name not in ANY_KIND and (name == "single") != single:
        need = "a single-maglev spec (platform.kind: single)" if name == "single" else "a platform spec (kind: rigid)"
        raise InputFileError(f"scenario '{name}' needs {need}; {spec.name} is kind '{spec.platform.kind}'")
    notes: list[str] = []
    own = design.local
    own_integral = _is_integral(spec.local_design.W1)
    if spec.platform.linear_model is not None:
        notes.append(f"the spec gives an explicit linear platform model ({spec.platform.linear_model.source or 'no source'}); "
                     "simulate it with --plant linear to see what that model predicts")

    def other(W1: float | DiscreteTF, what: str) -> tuple[LocalController, ...]:
        if _is_integral(W1) and spec.local_design.integral_controllers:
            notes.append(f"{what} local controllers: the spec's local_design.integral_controllers (given, not designed)")
        else:
            notes.append(f"{what} local controllers designed by the simulator on a copy of the spec with "
                         f"W1 = {W1 if not isinstance(W1, DiscreteTF) else f'({W1.num})/({W1.den})'}")
        return local_with_weight(spec, W1)

    if name == "single":
        const = own if not own_integral else other(CONSTANT_W1, "constant-weight")
        integ = own if own_integral else other(PAPER_INTEGRAL_W1, "integral-weight")
        variants = (Variant("integral W1", integ), Variant("W1 = 1", const))
    elif name == "local-only":
        variants = (Variant("local-only", own),)
    elif name == "remote-only":
        slow_spec, slow = remote_only_controllers(spec, notes)
        T = slow_spec.sampling.T0
        variants = (Variant(f"remote-only (T = {T * 1e3:g} ms)", slow, spec=slow_spec),
                    Variant(f"local (T0 = {spec.sampling.T0 * 1e3:g} ms)", own))
    elif name == "local-only-integral":
        integ = own if own_integral else other(PAPER_INTEGRAL_W1, "integral-weight")
        variants = (Variant("local-only integral", integ),)
    else:
        want_integral = name == "hierarchical-integral"
        if design.remote is None or design.kalman is None:
            raise InputFileError("the design file has no remote level (/remote, /kalman); run design-remote first")
        if design.remote.integral != want_integral:
            has = "with" if design.remote.integral else "without"
            raise InputFileError(
                f"scenario '{name}' needs a remote design {'with' if want_integral else 'without'} integral action; "
                f"this design's remote is {has} it (set remote_design.integral: {str(want_integral).lower()} "
                "in the spec and run design-remote)")
        variants = (Variant(name, own, design.remote, design.kalman), Variant("local-only", own))
    return Scenario(name=name, variants=variants, notes=tuple(notes))


@dataclass(frozen=True)
class VariantResult:
    """A simulated variant: its experiment, the run, and the linear static prediction."""

    variant: Variant
    experiment: Experiment
    result: BatchResult
    prediction: StaticPrediction

    @property
    def predicted_offset(self) -> float | None:
        """Linear static offset of z [m] (the most probable delay for the remote level)."""
        p = self.prediction
        if self.variant.remote is None:
            return p.local_only_z
        r = self.variant.remote
        d = r.delays[max(range(len(r.delays)), key=lambda i: r.probabilities[i])]
        return p.hierarchical_z.get(d)


@dataclass(frozen=True)
class ScenarioResult:
    """All variants of a scenario, with the verdict against the paper."""

    scenario: Scenario
    variants: tuple[VariantResult, ...]
    notes: tuple[str, ...]
    agrees_with_paper: bool | None


def covers_paper_experiment(name: str, spec: PlantSpec, duration: float) -> bool:
    """True when ``spec`` is the paper's rig (its maglevs and mass) and ``duration`` spans the published experiment.

    Only then is a scenario compared with the published outcome (and only a scenario the paper reports
    an outcome of on the rig: not remote-only, whose rig outcome the simulator cannot show).
    """
    if name not in PAPER_OUTCOME:
        return False
    def close(a: float, b: float) -> bool:
        return math.isclose(a, b, rel_tol=PAPER_RIG_RTOL)

    acts = [(a.R, a.L, a.K3) for a in spec.actuators]
    want = PAPER_RIG_ACTUATORS[:1] if name == "single" else PAPER_RIG_ACTUATORS
    if len(acts) != len(want) or not all(close(x, y) for a, b in zip(acts, want) for x, y in zip(a, b)):
        return False
    if name != "single" and not close(spec.platform.mass, PAPER_RIG_MASS_KG):
        return False
    load = spec.disturbances.load
    return load is not None and duration >= load.time + PAPER_SPAN_AFTER_LOAD_S - 1e-9


@small_dense_blas
def run_scenario(
    scenario: Scenario,
    spec: PlantSpec,
    duration: float,
    seed: int = 0,
    plant_model: str = "nonlinear",
    noise: bool = True,
    delay_trace: Sequence[int] | None = None,
    delay_sampler: DelaySampler | None = None,
) -> ScenarioResult:
    """Simulate every variant of a scenario (run 0 of ``seed``: same noise and delays for all).

    ``delay_sampler`` (e.g. the fieldbus event simulation) draws the delays of
    the variants with a remote level instead of the i.i.d. draws.
    The published outcome is compared (``agrees_with_paper``, and a note)
    only when :func:`covers_paper_experiment`; otherwise ``agrees_with_paper`` is None.
    """
    out = []
    for v in scenario.variants:
        vspec = v.spec if v.spec is not None else spec
        sub = rk4_substeps(vspec)
        exp = Experiment(spec=vspec, local=v.local, remote=v.remote, kalman=v.kalman, duration=duration,
                         plant_model=plant_model, noise=noise,
                         delay_trace=tuple(delay_trace) if delay_trace is not None and v.remote is not None else None,
                         delay_sampler=delay_sampler if v.remote is not None else None,
                         substeps=sub, label=v.label, **dict(v.settings))
        res = run_batch(exp, [0], seed, keep_traces=True)
        out.append(VariantResult(v, exp, res, static_prediction(vspec, v.local, v.remote, v.kalman)))
    notes = list(scenario.notes)
    if scenario.name in RUNTIME_SCENARIOS:
        notes.extend(runtime_notes(scenario.name, out))
    agrees = None if scenario.name in RUNTIME_SCENARIOS else _verdict(scenario.name, out, notes, plant_model) if covers_paper_experiment(
        scenario.name, spec, duration) else None
    return ScenarioResult(scenario=scenario, variants=tuple(out), notes=tuple(notes), agrees_with_paper=agrees)


def _verdict(name: str, out: list[VariantResult], notes: list[str], plant_model: str) -> bool:
    up, removed, text = PAPER_OUTCOME[name]
    subject = out[0]
    fell = not bool(subject.result.stays_up[0])
    model = "the nonlinear model" if plant_model == "nonlinear" else "the spec's linear model"
    # The offset to remove: the largest local-only linear static offset among
    # the variants (the W1 = 1 design for 'single', local-only otherwise).
    refs = [abs(o.prediction.local_only_z) for o in out
            if o.variant.remote is None and o.prediction.local_only_z is not None]
    ref = max(refs) if refs else None
    final = float(subject.result.final_error[0])
    got_removed = None
    if not fell and ref is not None and ref != 0 and math.isfinite(final):
        got_removed = abs(final) < OFFSET_REMOVED_FRACTION * abs(ref)
    agrees = (not fell) == up and (removed is None or got_removed is None or got_removed == removed)
    if fell:
        said = f"falls at t = {float(subject.result.fall_time[0]):.3f} s"
    else:
        said = f"stays up, final position error {final * 1e3:.4f} mm"
    verdict = "agrees with" if agrees else "DISAGREES with"
    notes.append(f"{subject.variant.label}: {model} {said}; this {verdict} the published experiment ({text})")
    if fell and subject.variant.remote is not None:
        notes.append(_saturation_note(subject))
    if not agrees and name.startswith("local-only") and not fell:
        A0 = _local_A0(subject)
        notes.append(f"the linear local-only loop of this spec is stable (spectral radius {spectral_radius(A0):.4f} "
                     "at T0), so the model keeps the platform up with an offset where the rig fell; the model is "
                     "not tuned to force the published outcome")
    return agrees


def _saturation_note(v: VariantResult) -> str:
    """Why a hierarchical variant fell, as far as the traces tell: the gain and the amplifier limits."""
    spec = v.experiment.spec
    lim = np.array([a.voltage_limit for a in spec.actuators])
    u = v.result.traces["controls"][0]
    ok = np.all(np.isfinite(u), axis=1)
    share = float(np.mean(np.any(np.abs(u[ok]) >= lim * (1 - 1e-12), axis=1))) if ok.any() else 0.0
    gain = float(np.linalg.norm(v.variant.remote.F, 2))
    return (f"{v.variant.label}: the remote gain has ||F||_2 = {gain:.3g} (designed at theta {v.variant.remote.theta:.3g} "
            f"1/s) and an amplifier sat at its limit in {share * 100:.1f} % of the T0 steps before the fall; a lower "
            "remote_design.theta_design gives a smaller gain (design-remote prints ||F||_2 and the static offset)")


def _local_A0(v: VariantResult) -> Array:
    lp = linear_plant(v.experiment.spec)
    return local_closed_loop(lp.Ad, lp.Bd, lp.C, [(c.A, c.B, c.C, c.D) for c in v.variant.local]).A0


# --------------------------------------------------------------------------- runtime safety
#
# The runtime-safety scenarios (docs/method.md, section 10): what the spec's ``runtime`` section does on a bench.
#
# * ``switch`` (one maglev): the constant-weight local controller, then the integral-weight one from
#   :data:`SWITCH_TIME_S` on, as in the paper's preliminary experiment ((31) then (32) at t = 10.5 s), with the
#   bumpless transfer; beside it the same switch from a zero controller state.  The notes give the time the
#   integral controller takes to remove the offset (the paper prints a "2-s transient").
# * ``saturation``: the design's hierarchical loop with remote integral action; the slaves' reference
#   clip is set to :data:`SATURATION_CLIP_FRACTION` of the peak |r| of the unclipped response to the spec's
#   load, so the reference saturates while the load sits; the load is lifted off after
#   :data:`SATURATION_LOAD_S`.  With anti-windup (the integrator conditioned on the clip, the local
#   controllers' modal gain) beside the same loop without it: the wound-up integrator overshoots after
#   the lift-off.
# * ``link-loss``: the hierarchical loop, the remote level silent for :data:`LINK_LOSS_S` from
#   :data:`LINK_LOSS_AFTER_LOAD_S` after the load (hold, ramp to zero, reconnection with the predictor
#   restarted and the references blended in); beside it the loop without the loss.
# * ``late-packets``: the hierarchical loop with a share of packets later than the period (the spec's
#   ``network.late_probability``, or :data:`LATE_PACKET_SHARE` if it is zero) handled as misses (held r);
#   beside it the loop without late packets.
#
# Every variant runs with the runtime layer on (``Experiment.runtime``) except where the notes say.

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

