"""The spec's parameter uncertainty as scenario plants.

``uncertainty`` in a plant spec gives one relative standard deviation per
physical parameter (``R, L, K1, K2, Q`` of every actuator, the platform
mass, which scales the inertia with it, and optionally the sensor gain
``K3``, drawn after the mass only when it has a spread), an absolute one for
each coordinate of each actuator's position and a relative one for the fast
sampling period ``T0`` (both drawn after ``K3``, only when they have a
spread).  A *scenario* is one set of multiplicative factors ``1 + sigma * xi``
(position offsets ``sigma * xi`` [m]); applied to the spec it gives a plant
that the fixed local controllers must still hold.  A ``T0`` factor is the
embedded clock's error: the controllers keep their coefficients and run at
``T0 (1 + sigma xi)`` in real time, so the moved spec samples the continuous
plant at that period (the delays, in units of T0, scale with it).  The same factors
drive the nonlinear Monte Carlo (:mod:`maglevctl.simulate.engine`), the
robust remote design (constraint generation over scenarios) and verify's
robust check (its own seeded samples), so "robust over the spec's spreads"
means one thing everywhere.

Draws are clipped to :data:`FACTOR_CLIP_SIGMAS` standard deviations so that
no parameter changes sign.  :func:`one_at_a_time_points` moves one parameter
at a time to the clipped bound: those are the centres of the clipped box's
faces, not its 2^m vertices (not the extreme plants of the box).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from maglevctl.domain.spec.model import PlantSpec

Array = NDArray[np.float64]

#: Parameter factors 1 + sigma xi use xi clipped to this many standard
#: deviations, so no drawn parameter changes sign.
FACTOR_CLIP_SIGMAS = 3.0

#: Names of the uncertain actuator parameters, in the order their normal
#: draws are made (the Monte Carlo's seeded streams depend on this order).
UNCERTAIN_ACTUATOR_PARAMETERS = ("R", "L", "K1", "K2", "Q")

#: Actuator parameters drawn only when the spec gives them a spread, after the mass: a spec without
#: them draws exactly what it drew before they existed (same vector, same seeded streams).
OPTIONAL_ACTUATOR_PARAMETERS = ("K3",)


def optional_parameters(spec: PlantSpec) -> tuple[str, ...]:
    """The optional actuator parameters the spec gives a spread, in draw order (after the mass)."""
    return tuple(p for p in OPTIONAL_ACTUATOR_PARAMETERS if getattr(spec.uncertainty, p) > 0)


def moves_position(spec: PlantSpec) -> bool:
    """Whether the spec gives the actuators' positions a spread (``uncertainty.position``)."""
    return spec.uncertainty.position > 0


def moves_period(spec: PlantSpec) -> bool:
    """Whether the spec gives the fast sampling period a spread (``uncertainty.T0``)."""
    return spec.uncertainty.T0 > 0


def _optional_offsets(spec: PlantSpec) -> tuple[int, int]:
    """Offsets in the vector of the position block (``x`` of every actuator, then ``y``) and of ``T0``."""
    n = spec.n_actuators
    pos = (len(UNCERTAIN_ACTUATOR_PARAMETERS) + len(optional_parameters(spec))) * n + 1
    return pos, pos + (2 * n if moves_position(spec) else 0)


def position_index(spec: PlantSpec) -> int | None:
    """Where the position offsets start in the vector (every actuator's ``x``, then every ``y``); None when
    the positions have no spread."""
    return _optional_offsets(spec)[0] if moves_position(spec) else None


def period_index(spec: PlantSpec) -> int | None:
    """Where the ``T0`` factor is in the vector; None when the period has no spread."""
    return _optional_offsets(spec)[1] if moves_period(spec) else None


def vector_size(spec: PlantSpec) -> int:
    """Length of :meth:`Scenario.as_vector` (and of one run's normal draws) for this spec."""
    return _optional_offsets(spec)[1] + (1 if moves_period(spec) else 0)


def vector_labels(spec: PlantSpec) -> list[str]:
    """``parameter[actuator]`` for every entry of :meth:`Scenario.as_vector` (``mass`` for the mass, ``x[a]``,
    ``y[a]`` for the position offsets, ``T0`` for the period)."""
    names = [a.name for a in spec.actuators]
    return ([f"{p}[{a}]" for p in UNCERTAIN_ACTUATOR_PARAMETERS for a in names] + ["mass"]
            + [f"{p}[{a}]" for p in optional_parameters(spec) for a in names]
            + ([f"{c}[{a}]" for c in ("x", "y") for a in names] if moves_position(spec) else [])
            + (["T0"] if moves_period(spec) else []))


def vector_base(spec: PlantSpec) -> Array:
    """Each entry's nominal value in :meth:`Scenario.as_vector`: 1 for a factor, 0 for a position offset (so
    that every entry is ``base + sigma xi`` with ``sigma`` from :func:`spreads`)."""
    base = np.ones(vector_size(spec))
    if moves_position(spec):
        pos = _optional_offsets(spec)[0]
        base[pos:pos + 2 * spec.n_actuators] = 0.0
    return base


@dataclass(frozen=True)
class Scenario:
    """One plant inside the spec's spreads, as multiplicative factors.

    Attributes
    ----------
    name : str
        ``"nominal"``, ``"sample-<seed>-<k>"`` or a corner label.
    factors : dict[str, numpy.ndarray]
        ``R, L, K1, K2, Q`` (and ``K3`` when the spec gives it a spread): shape (n_actuators,),
        each ``1 + sigma xi``.
    mass : float
        Factor on the platform mass and inertia.
    position : numpy.ndarray or None
        Offsets (dx_i, dy_i) [m] of the actuators' positions, shape (n_actuators, 2), when the spec gives
        the positions a spread (else None: nominal).
    T0 : float or None
        Factor on the fast sampling period when the spec gives it a spread (else None: nominal).
    """

    name: str
    factors: dict[str, Array]
    mass: float
    position: Array | None = None
    T0: float | None = None

    def as_vector(self) -> Array:
        """Factors flattened in draw order (parameter-major, then actuator), the mass after ``R, L, K1,
        K2, Q``, the optional parameters (``K3``) after the mass, then the position offsets (every
        actuator's ``x``, then every ``y``) and the ``T0`` factor when they move."""
        extra = [self.factors[p] for p in OPTIONAL_ACTUATOR_PARAMETERS if p in self.factors]
        if self.position is not None:
            extra += [self.position[:, 0], self.position[:, 1]]
        if self.T0 is not None:
            extra.append(np.array([self.T0]))
        return np.concatenate([self.factors[p] for p in UNCERTAIN_ACTUATOR_PARAMETERS] + [np.array([self.mass])]
                              + extra)


def spreads(spec: PlantSpec) -> Array:
    """Per-draw relative standard deviations, in :meth:`Scenario.as_vector` order."""
    n = spec.n_actuators
    unc = spec.uncertainty
    return np.concatenate([np.full(n, getattr(unc, p)) for p in UNCERTAIN_ACTUATOR_PARAMETERS] + [np.array([unc.mass])]
                          + [np.full(n, getattr(unc, p)) for p in optional_parameters(spec)]
                          + ([np.full(2 * n, unc.position)] if moves_position(spec) else [])
                          + ([np.array([unc.T0])] if moves_period(spec) else []))


def scenario_from_xi(spec: PlantSpec, xi: Array, name: str) -> Scenario:
    """The scenario of standard-normal draws ``xi`` (clipped), in :meth:`Scenario.as_vector` order."""
    xi = np.clip(np.asarray(xi, dtype=float), -FACTOR_CLIP_SIGMAS, FACTOR_CLIP_SIGMAS)
    return scenario_from_vector(spec, vector_base(spec) + spreads(spec) * xi, name)


def scenario_from_vector(spec: PlantSpec, v: Array, name: str) -> Scenario:
    """The scenario whose :meth:`Scenario.as_vector` is ``v`` (factors, not draws): its inverse."""
    n = spec.n_actuators
    v = np.asarray(v, dtype=float)
    if v.shape != (vector_size(spec),):
        raise ValueError(f"scenario vector of length {v.size} for a spec whose vectors have {vector_size(spec)}")
    base = len(UNCERTAIN_ACTUATOR_PARAMETERS) * n
    factors = {p: v[k * n:(k + 1) * n].copy() for k, p in enumerate(UNCERTAIN_ACTUATOR_PARAMETERS)}
    for k, p in enumerate(optional_parameters(spec)):
        factors[p] = v[base + 1 + k * n:base + 1 + (k + 1) * n].copy()
    pos, t0 = _optional_offsets(spec)
    position = np.column_stack([v[pos:pos + n], v[pos + n:pos + 2 * n]]) if moves_position(spec) else None
    period = float(v[t0]) if moves_period(spec) else None
    return Scenario(name, factors, float(v[base]), position, period)


def nominal_scenario(spec: PlantSpec) -> Scenario:
    """All factors 1."""
    return scenario_from_xi(spec, np.zeros(vector_size(spec)), "nominal")


def sample_scenarios(spec: PlantSpec, count: int, seed: int) -> list[Scenario]:
    """``count`` seeded draws of the clipped normal spread (independent of any Monte Carlo stream)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CE7]))
    size = vector_size(spec)
    return [scenario_from_xi(spec, rng.standard_normal(size), f"sample-{seed}-{k}") for k in range(count)]


def one_at_a_time_points(spec: PlantSpec, sigmas: float = FACTOR_CLIP_SIGMAS) -> Iterator[Scenario]:
    """One parameter at a time at +/- ``sigmas`` standard deviations (2 per uncertain parameter).

    These are the centres of the faces of the box ``|xi| <= sigmas``, not its
    vertices.  Parameters with no spread give no points.
    """
    s = spreads(spec)
    labels = vector_labels(spec)
    for k, label in enumerate(labels):
        if s[k] == 0.0:
            continue
        for sign, tag in ((1.0, "+"), (-1.0, "-")):
            xi = np.zeros(len(labels))
            xi[k] = sign * sigmas
            yield scenario_from_xi(spec, xi, f"{label}{tag}{sigmas:g}sigma")


#: Former name of :func:`one_at_a_time_points` (the points are face centres, not corners).
axis_corners = one_at_a_time_points


def perturbed_spec(spec: PlantSpec, scenario: Scenario) -> PlantSpec:
    """The spec with the scenario's factors applied (mass scales the inertia too; position offsets are added
    to the actuators' positions; the ``T0`` factor scales ``sampling.T0``, the period at which the
    continuous plant is sampled, while the design's controllers keep their coefficients).

    An explicit ``platform.linear_model`` is not rebuilt from parameters, so
    only the geometric model responds to a scenario (a ``T0`` factor moves both).
    """
    moved = list(UNCERTAIN_ACTUATOR_PARAMETERS) + [p for p in OPTIONAL_ACTUATOR_PARAMETERS if p in scenario.factors]

    def moved_fields(i: int, a: Any) -> dict[str, Any]:
        out: dict[str, Any] = {p: getattr(a, p) * float(scenario.factors[p][i]) for p in moved}
        if scenario.position is not None:
            out["position"] = (float(a.position[0] + scenario.position[i, 0]),
                               float(a.position[1] + scenario.position[i, 1]))
        return out

    actuators = [a.model_copy(update=moved_fields(i, a)) for i, a in enumerate(spec.actuators)]
    platform = spec.platform
    update: dict[str, object] = {"mass": platform.mass * scenario.mass}
    if platform.inertia is not None:
        inr = platform.inertia
        update["inertia"] = inr.model_copy(update={k: getattr(inr, k) * scenario.mass for k in ("Jxx", "Jyy", "Jzz")
                                                   if getattr(inr, k) is not None})
    changes: dict[str, Any] = {"actuators": actuators, "platform": platform.model_copy(update=update)}
    if scenario.T0 is not None:
        changes["sampling"] = spec.sampling.model_copy(update={"T0": spec.sampling.T0 * scenario.T0})
    return spec.model_copy(update=changes)
