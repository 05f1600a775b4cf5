"""Open-loop analysis of a plant spec for ``maglevctl check``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# No python-control here: `check` only needs eigenvalues, and importing control
# (with scipy.signal) is most of its start-up time.
from maglevctl.plant.model import (
    Array,
    local_design_mass,
    platform_matrices,
    single_maglev_matrices,
)
from maglevctl.domain.spec.model import PlantSpec

#: Relative singular-value threshold for the rank of the controllability and
#: observability matrices.  They mix amperes, metres and radians, so they are
#: built on a diagonally scaled model (see :func:`_pbh_rank_deficient`) where
#: this threshold is meaningful.
RANK_TOLERANCE = 1e-9


@dataclass(frozen=True)
class PlantSummary:
    """What ``check`` reports about a spec."""

    name: str
    n_actuators: int
    n_states: int
    model_source: str
    single_poles: dict[str, Array]
    platform_poles: Array
    platform_discrete_poles: Array
    controllable: bool
    observable: bool
    uncontrollable_modes: Array
    unobservable_modes: Array
    T0: float
    N: int

    @property
    def unstable_poles(self) -> Array:
        return self.platform_poles[self.platform_poles.real > 0]


def summarise(spec: PlantSpec) -> PlantSummary:
    """Poles, controllability and observability of a spec's models."""
    mass = local_design_mass(spec)
    single = {a.name: _sorted(np.linalg.eigvals(single_maglev_matrices(a.R, a.L, a.K1, a.K2, a.K3, a.Q, mass)[0]))
              for a in spec.actuators}
    m = platform_matrices(spec)
    poles = _sorted(np.linalg.eigvals(m.A))
    # The ZOH discretisation's state matrix is e^{A T0}, whose eigenvalues are
    # e^{lam T0} (no scipy import: check's start-up time).
    unc = _pbh_rank_deficient(m.A, m.B)
    uno = _pbh_rank_deficient(m.A.T, m.C.T)
    lm = spec.platform.linear_model
    return PlantSummary(
        name=spec.name,
        n_actuators=spec.n_actuators,
        n_states=m.A.shape[0],
        model_source=("explicit: " + (lm.source or "given in spec")) if lm is not None else "geometric (docs/method.md §2.2)",
        single_poles=single,
        platform_poles=poles,
        platform_discrete_poles=_sorted(np.exp(np.linalg.eigvals(m.A) * spec.sampling.T0)),
        controllable=unc.size == 0,
        observable=uno.size == 0,
        uncontrollable_modes=unc,
        unobservable_modes=uno,
        T0=spec.sampling.T0,
        N=spec.sampling.N,
    )


def _pbh_rank_deficient(A: Array, B: Array) -> Array:
    """Eigenvalues lam of A where [A - lam I, B] loses rank (PBH test).

    The PBH test per eigenvalue is far better conditioned than the rank of
    the Kalman controllability matrix on a model whose states span amperes
    to radians.
    """
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        M = np.hstack([A - lam * np.eye(n), B])
        s = np.linalg.svd(M, compute_uv=False)
        if s[-1] <= RANK_TOLERANCE * max(s[0], 1.0):
            bad.append(lam)
    return _sorted(np.array(bad, dtype=complex))


def _sorted(values: Array) -> Array:
    values = np.asarray(values, dtype=complex)
    order = np.lexsort((values.imag, -values.real))
    out = values[order]
    return out.real if np.all(out.imag == 0) else out
