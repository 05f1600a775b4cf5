"""Local level numerics: one H-infinity controller per actuator, the local closed loop, the local-only analysis."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import control
import numpy as np
import scipy.signal

from maglevctl.domain.design import Array, Design, LocalController
from maglevctl.domain.errors import DesignError, InputFileError
from maglevctl.domain.spec import PlantSpec
from maglevctl.domain.spec.model import DiscreteTF, GivenController
from maglevctl.local.closed_loop import (
    LocalClosedLoop,
    decay_rate,
    local_closed_loop,
    spectral_radius,
    static_offset,
)
from maglevctl.local.hinf import MixsynDesign, assess_given, mixsyn_discrete
from maglevctl.plant.model import (
    actuator_model,
    discretise,
    load_generalised_force,
    local_design_mass,
    platform_matrices,
    zoh_disturbance,
)


def spec_weight(weight: float | DiscreteTF, T0: float) -> float | control.TransferFunction:
    """A spec weight as the H-infinity code takes it: a constant or a discrete TF at T0."""
    if isinstance(weight, DiscreteTF):
        return control.tf(weight.num, weight.den, T0)
    return float(weight)


def _weight_record(weight: float | DiscreteTF) -> object:
    return weight.model_dump() if isinstance(weight, DiscreteTF) else float(weight)


def actuator_discrete_model(spec: PlantSpec, index: int, T0: float | None = None) -> control.StateSpace:
    """ZOH model (at T0, or another period) of actuator ``index`` alone, as the local design sees it."""
    act = spec.actuators[index]
    return discretise(actuator_model(act, local_design_mass(spec)), T0 if T0 is not None else spec.sampling.T0)


def given_matrices(c: GivenController) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of a spec's given controller, e = r - y -> v (a ``y-r`` controller's sign flipped)."""
    if c.ss is not None:
        A, B, C, D = (np.array(M, dtype=float) for M in (c.ss.A, c.ss.B, c.ss.C, c.ss.D))
        n = A.shape[0] if A.size else 0
        A, B, C = A.reshape(n, n), B.reshape(n, 1), C.reshape(1, n)
    else:
        if c.zpk is not None:
            def roots(rs: list) -> np.ndarray:
                return np.array([complex(r[0], r[1]) if isinstance(r, list) else complex(r) for r in rs])

            num = c.zpk.gain * np.real(np.poly(roots(c.zpk.zeros)))
            den = np.real(np.poly(roots(c.zpk.poles)))
        else:
            num, den = np.asarray(c.tf.num, dtype=float), np.asarray(c.tf.den, dtype=float)
        if len(den) == 1:
            A, B, C, D = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[-1] / den[0]]])
        else:
            A, B, C, D = scipy.signal.tf2ss(num, den)
    if c.error == "y-r":
        C, D = -C, -D
    return A, B, C, np.asarray(D, dtype=float).reshape(1, 1)


def design_local_controllers(spec: PlantSpec, T0: float | None = None) -> list[MixsynDesign]:
    """Mixed-sensitivity H-infinity controller per actuator (docs/method.md §3), at T0 by default.

    With ``local_design.controllers`` in the spec, those are used at the spec's T0 instead of designing
    (:func:`maglevctl.local.hinf.assess_given` measures their weighted norm); at another period the
    weights are designed for.
    """
    period = T0 if T0 is not None else spec.sampling.T0
    ld = spec.local_design
    weights = [spec_weight(w, period) for w in (ld.W1, ld.W2, ld.W3)]
    given = {c.actuator: c for c in ld.controllers} if ld.controllers and period == spec.sampling.T0 else None
    out = []
    for i, act in enumerate(spec.actuators):
        try:
            G = actuator_discrete_model(spec, i, period)
            if given is not None:
                out.append(assess_given(G, given_matrices(given[act.name]), *weights, backoff=ld.gamma_backoff))
            else:
                out.append(mixsyn_discrete(G, *weights, backoff=ld.gamma_backoff))
        except DesignError as exc:
            raise DesignError(f"actuator {act.name}: {exc}") from None
    return out


@dataclass(frozen=True)
class LocalOnlyAnalysis:
    """What the local level alone does on the whole platform (docs/method.md §3, 7)."""

    loop: LocalClosedLoop
    spectral_radius: float
    decay_rate: float
    stable: bool
    load_offset_y: Array | None  # steady sensor deviation under the spec's load [V]
    load_offset_gap: Array | None  # the same as air-gap displacement per actuator [m]


def local_loop(spec: PlantSpec, controllers: Sequence[LocalController]) -> LocalClosedLoop:
    """Couple the local controllers with the platform model at T0: chi+ = A0 chi + B0 r."""
    m = platform_matrices(spec)
    sysd = discretise(control.ss(m.A, m.B, m.C, 0), spec.sampling.T0)
    return local_closed_loop(sysd.A, sysd.B, sysd.C, [(c.A, c.B, c.C, c.D) for c in controllers])


def local_only_analysis(spec: PlantSpec, controllers: Sequence[LocalController]) -> LocalOnlyAnalysis:
    """Analyse the local-only platform loop: stability, decay and the load's static offset."""
    T0 = spec.sampling.T0
    m = platform_matrices(spec)
    loop = local_loop(spec, controllers)
    rho = spectral_radius(loop.A0)
    stable = rho < 1.0
    offset_y = offset_gap = None
    if stable and spec.disturbances.load is not None:
        Ed = zoh_disturbance(m.A, m.E, T0)
        offset_y = static_offset(loop, Ed, load_generalised_force(spec))
        offset_gap = offset_y / np.array([a.K3 for a in spec.actuators])
    return LocalOnlyAnalysis(loop, rho, decay_rate(rho, T0), stable, offset_y, offset_gap)


def to_local_controller(name: str, d: MixsynDesign, spec: PlantSpec) -> LocalController:
    """The synthesis's controller named after its actuator, with the spec's weights recorded
    (writable copies of the synthesis's read-only arrays)."""
    ld = spec.local_design
    c = d.local
    return replace(
        c, name=name, A=np.array(c.A), B=np.array(c.B), C=np.array(c.C), D=np.array(c.D),
        weights={"W1": _weight_record(ld.W1), "W2": _weight_record(ld.W2), "W3": _weight_record(ld.W3)},
    )


def local_loop_of(spec: PlantSpec, design: Design) -> LocalClosedLoop:
    """Rebuild chi+ = A0 chi + B0 r from the spec's platform model and the design's /local."""
    if not design.local:
        raise InputFileError("design file has no /local controllers; run design-local first")
    names = [a.name for a in spec.actuators]
    have = [c.name for c in design.local]
    if have != names:
        raise InputFileError(f"design's local controllers {have} do not match the spec's actuators {names}")
    return local_loop(spec, design.local)


