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
from maglevctl.simulate.engine import DelaySampler
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.spec.model import DiscreteTF, PlantSpec
from maglevctl.local.closed_loop import local_closed_loop, spectral_radius
from maglevctl.local.design import design_local_controllers, to_local_controller

SCENARIOS: tuple[str, ...] = ("single", "local-only", "local-only-integral", "hierarchical", "hierarchical-integral")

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


@dataclass(frozen=True)
class Scenario:
    """Variants to simulate (subject first) and notes for the reader."""

    name: str
    variants: tuple[Variant, ...]
    notes: tuple[str, ...]


def _is_integral(weight: float | DiscreteTF) -> bool:
    return isinstance(weight, DiscreteTF)


def local_with_weight(spec: PlantSpec, W1: float | DiscreteTF) -> tuple[LocalController, ...]:
    """Local controllers designed on a copy of ``spec`` whose W1 is ``W1``."""
    swapped = spec.model_copy(update={"local_design": spec.local_design.model_copy(update={"W1": W1})})
    syn = design_local_controllers(swapped)
    return tuple(to_local_controller(a.name, d, swapped) for a, d in zip(swapped.actuators, syn))


def build_scenario(name: str, spec: PlantSpec, design: Design) -> Scenario:
    """The variants of scenario ``name`` for a spec and its design.

    Raises
    ------
    InputFileError
        Unknown scenario, a scenario for the other plant kind, or a design
        without the remote level the scenario needs.
    """
    if name not in SCENARIOS:
        raise InputFileError(f"unknown scenario '{name}'; choose one of {', '.join(SCENARIOS)}")
    single = spec.platform.kind == "single"
    if (name == "single") != single:
        need = "a single-maglev spec (platform.kind: single)" if name == "single" else "a platform spec (kind: rigid)"
        raise InputFileError(f"scenario '{name}' needs {need}; {spec.name} is kind '{spec.platform.kind}'")
    notes: list[str] = []
    own = design.local
    own_integral = _is_integral(spec.local_design.W1)
    if spec.platform.linear_model is not None:
        notes.append(f"the spec gives an explicit linear platform model ({spec.platform.linear_model.source or 'no source'}); "
                     "simulate it with --plant linear to see what that model predicts")

    def other(W1: float | DiscreteTF, what: str) -> tuple[LocalController, ...]:
        notes.append(f"{what} local controllers designed by the simulator on a copy of the spec with "
                     f"W1 = {W1 if not isinstance(W1, DiscreteTF) else f'({W1.num})/({W1.den})'}")
        return local_with_weight(spec, W1)

    if name == "single":
        const = own if not own_integral else other(CONSTANT_W1, "constant-weight")
        integ = own if own_integral else other(PAPER_INTEGRAL_W1, "integral-weight")
        variants = (Variant("integral W1", integ), Variant("W1 = 1", const))
    elif name == "local-only":
        variants = (Variant("local-only", own),)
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

    Only then is a scenario compared with the published outcome.
    """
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
    sub = rk4_substeps(spec)
    out = []
    for v in scenario.variants:
        exp = Experiment(spec=spec, local=v.local, remote=v.remote, kalman=v.kalman, duration=duration,
                         plant_model=plant_model, noise=noise,
                         delay_trace=tuple(delay_trace) if delay_trace is not None and v.remote is not None else None,
                         delay_sampler=delay_sampler if v.remote is not None else None,
                         substeps=sub, label=v.label)
        res = run_batch(exp, [0], seed, keep_traces=True)
        out.append(VariantResult(v, exp, res, static_prediction(spec, v.local, v.remote, v.kalman)))
    notes = list(scenario.notes)
    agrees = _verdict(scenario.name, out, notes, plant_model) if covers_paper_experiment(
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
