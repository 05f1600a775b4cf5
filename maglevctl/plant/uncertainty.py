"""The spec's parameter uncertainty as scenario plants.

``uncertainty`` in a plant spec gives one relative standard deviation per
physical parameter (``R, L, K1, K2, Q`` of every actuator, and the platform
mass, which scales the inertia with it).  A *scenario* is one set of
multiplicative factors ``1 + sigma * xi``; applied to the spec it gives a
plant that the fixed local controllers must still hold.  The same factors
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


@dataclass(frozen=True)
class Scenario:
    """One plant inside the spec's spreads, as multiplicative factors.

    Attributes
    ----------
    name : str
        ``"nominal"``, ``"sample-<seed>-<k>"`` or a corner label.
    factors : dict[str, numpy.ndarray]
        ``R, L, K1, K2, Q``: shape (n_actuators,), each ``1 + sigma xi``.
    mass : float
        Factor on the platform mass and inertia.
    """

    name: str
    factors: dict[str, Array]
    mass: float

    def as_vector(self) -> Array:
        """Factors flattened in draw order (parameter-major, then actuator), mass last."""
        return np.concatenate([self.factors[p] for p in UNCERTAIN_ACTUATOR_PARAMETERS] + [np.array([self.mass])])


def spreads(spec: PlantSpec) -> Array:
    """Per-draw relative standard deviations, in :meth:`Scenario.as_vector` order."""
    n = spec.n_actuators
    unc = spec.uncertainty
    return np.concatenate([np.full(n, getattr(unc, p)) for p in UNCERTAIN_ACTUATOR_PARAMETERS] + [np.array([unc.mass])])


def scenario_from_xi(spec: PlantSpec, xi: Array, name: str) -> Scenario:
    """The scenario of standard-normal draws ``xi`` (clipped), in :meth:`Scenario.as_vector` order."""
    n = spec.n_actuators
    xi = np.clip(np.asarray(xi, dtype=float), -FACTOR_CLIP_SIGMAS, FACTOR_CLIP_SIGMAS)
    f = 1.0 + spreads(spec) * xi
    factors = {p: f[k * n:(k + 1) * n].copy() for k, p in enumerate(UNCERTAIN_ACTUATOR_PARAMETERS)}
    return Scenario(name, factors, float(f[-1]))


def nominal_scenario(spec: PlantSpec) -> Scenario:
    """All factors 1."""
    return scenario_from_xi(spec, np.zeros(len(UNCERTAIN_ACTUATOR_PARAMETERS) * spec.n_actuators + 1), "nominal")


def sample_scenarios(spec: PlantSpec, count: int, seed: int) -> list[Scenario]:
    """``count`` seeded draws of the clipped normal spread (independent of any Monte Carlo stream)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CE7]))
    size = len(UNCERTAIN_ACTUATOR_PARAMETERS) * spec.n_actuators + 1
    return [scenario_from_xi(spec, rng.standard_normal(size), f"sample-{seed}-{k}") for k in range(count)]


def one_at_a_time_points(spec: PlantSpec, sigmas: float = FACTOR_CLIP_SIGMAS) -> Iterator[Scenario]:
    """One parameter at a time at +/- ``sigmas`` standard deviations (2 per uncertain parameter).

    These are the centres of the faces of the box ``|xi| <= sigmas``, not its
    vertices.  Parameters with no spread give no points.
    """
    n = spec.n_actuators
    s = spreads(spec)
    labels = [f"{p}[{spec.actuators[i].name}]" for p in UNCERTAIN_ACTUATOR_PARAMETERS for i in range(n)] + ["mass"]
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
    """The spec with the scenario's factors applied (mass scales the inertia too).

    An explicit ``platform.linear_model`` is not rebuilt from parameters, so
    only the geometric model responds to a scenario.
    """
    actuators = [
        a.model_copy(update={p: getattr(a, p) * float(scenario.factors[p][i]) for p in UNCERTAIN_ACTUATOR_PARAMETERS})
        for i, a in enumerate(spec.actuators)
    ]
    platform = spec.platform
    update: dict[str, object] = {"mass": platform.mass * scenario.mass}
    if platform.inertia is not None:
        inr = platform.inertia
        update["inertia"] = inr.model_copy(update={k: getattr(inr, k) * scenario.mass for k in ("Jxx", "Jyy", "Jzz")
                                                   if getattr(inr, k) is not None})
    return spec.model_copy(update={"actuators": actuators, "platform": platform.model_copy(update=update)})
