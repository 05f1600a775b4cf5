"""The lifted family of a design (per delay), its symmetry blocks and the per-delay limits."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from maglevctl.domain.design import Array, Design
from maglevctl.domain.spec import PlantSpec
from maglevctl.local.closed_loop import LocalClosedLoop
from maglevctl.lifted.lifting import augment_integral, integrator_map, lift_dual_rate, output_map
from maglevctl.network.grid import design_grid
from maglevctl.remote.lmi import THETA_CAP_CONTRACTION, best_decay_per_delay
from maglevctl.remote.symmetry import cyclic_blocks, lifted_rotation


@dataclass(frozen=True)
class LiftedFamily:
    """The lifted models of a design's local loop, per delay, and what the gain acts on."""

    A_star: dict[int, Array]
    B_star: dict[int, Array]
    C_star: Array
    A_aug: dict[int, Array]
    B_aug: dict[int, Array]
    #: Integrated output combinations (None: every output); lifting.integrator_map.
    C_int: Array | None = None

    def pairs(self, integral: bool) -> tuple[dict[int, Array], dict[int, Array]]:
        return (self.A_aug, self.B_aug) if integral else (self.A_star, self.B_star)

    @property
    def integrator_map(self) -> Array:
        """C_int, (n_s, n_y): the identity when every output is integrated."""
        return np.eye(self.C_star.shape[0]) if self.C_int is None else self.C_int


def lift_design(spec: PlantSpec, loop: LocalClosedLoop) -> LiftedFamily:
    """A*(d), B*(d) for every delay of the spec (docs/method.md §4.1) and the integral augmentation."""
    N = spec.sampling.N
    n = spec.n_actuators
    C_star = output_map(loop.C0, n)
    C_int = integrator_map(C_star)
    C_s = C_star if C_int is None else C_int @ C_star
    A_star, B_star, A_aug, B_aug = {}, {}, {}, {}

    for d in design_grid(spec).delays:
        A_star[d], B_star[d] = lift_dual_rate(loop.A0, loop.B0, N, d)
        A_aug[d], B_aug[d] = augment_integral(A_star[d], B_star[d], C_s)
    return LiftedFamily(A_star, B_star, C_star, A_aug, B_aug, C_int)


def symmetry_blocks(spec: PlantSpec, design: Design, loop: LocalClosedLoop, fam: LiftedFamily, integral: bool):
    """The cyclic-symmetry blocks of the lifted pairs (core/symmetry.py), or None without that symmetry."""
    n = spec.n_actuators
    orders = {c.A.shape[0] for c in design.local}
    if n < 3 or len(orders) != 1:
        return None
    nc = orders.pop()
    n_x = n + 6
    if loop.A0.shape[0] != n_x + n * nc:
        return None
    gp = lifted_rotation(n, loop.C0[:, [n, n + 2, n + 4]], nc, fam.integrator_map if integral else None)
    if gp is None:
        return None
    return cyclic_blocks(*fam.pairs(integral), *gp)


#: Bisection tolerance [1/s] of the per-delay limits: they are reported to
#: show whether the delay set or the plant limits theta, not used for a gain,
#: so a coarser search (a third of the solves) is enough.
PER_DELAY_TOLERANCE = 1.0

#: ... and at least this fraction of the common theta_max: the report says
#: whether a delay alone allows much more, which 5 % resolves.
PER_DELAY_REL_TOLERANCE = 0.05

#: The per-delay searches stop at this multiple of the common theta_max: they
#: answer "does a delay alone allow much more than the common gain?", and
#: above twice the common rate the answer is yes whatever the exact value
#: (at 36 states each extra doubling of the bracket costs ~10 s).
PER_DELAY_CAP_FACTOR = 2.0

#: From this many lifted states the per-delay searches of the full LMI run in
#: one process per core (each solve takes seconds there; below, the process
#: start-up is not worth it).
PER_DELAY_PARALLEL_STATES = 30


#: From this many lifted states the per-delay searches resolve only
#: PER_DELAY_COARSE_REL_TOLERANCE of the common rate: each solve there costs
#: seconds to tens of seconds and the three searches had cost more than the
#: common design itself; a quarter of the common rate still answers the
#: report's question (does a delay alone allow much more?).
PER_DELAY_COARSE_STATES = 40
PER_DELAY_COARSE_REL_TOLERANCE = 0.25


def per_delay_rel_tolerance(n_states: int) -> float:
    """Relative tolerance of the per-delay searches for a lifted model of ``n_states`` states."""
    return PER_DELAY_COARSE_REL_TOLERANCE if n_states >= PER_DELAY_COARSE_STATES else PER_DELAY_REL_TOLERANCE


def per_delay_cap(theta_common: float, T: float) -> float:
    """Upper end of the per-delay searches [1/s] (see PER_DELAY_CAP_FACTOR)."""
    full = float(np.log(1.0 / THETA_CAP_CONTRACTION) / T)
    return min(full, PER_DELAY_CAP_FACTOR * theta_common) if theta_common > 0 else full


def per_delay_limits(A: dict[int, Array], B: dict[int, Array], T: float, result, blocks, tol: float,
                     solver: str) -> dict:
    """What each delay alone allows, from the common rate up to PER_DELAY_CAP_FACTOR times it."""
    n_states = next(iter(A.values())).shape[0]
    rel = per_delay_rel_tolerance(n_states) if blocks is None else PER_DELAY_REL_TOLERANCE
    kw = dict(tol=max(tol, PER_DELAY_TOLERANCE, rel * result.theta_max), solver=solver,
              theta_cap=per_delay_cap(result.theta_max, T), theta_floor=result.theta_max)
    workers = (os.cpu_count() or 1) if n_states >= PER_DELAY_PARALLEL_STATES and blocks is None else 1
    return best_decay_per_delay(A, B, T, floor_gain=result.F, workers=workers, split=blocks, **kw)


