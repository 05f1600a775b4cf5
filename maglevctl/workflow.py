"""The stages of the pipeline, from a loaded spec to design objects.

Each function here is what one command does between loading its inputs and
writing its outputs; the CLI commands and ``maglevctl pipeline`` both call
them, so there is one way to run each stage.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from maglevctl.core.closed_loop import LocalClosedLoop, decay_rate, local_closed_loop, spectral_radius, static_offset
from maglevctl.core.design import Array, Design, LocalController
from maglevctl.core.hinf import MixsynDesign, mixsyn_discrete
from maglevctl.core.model import (
    actuator_model,
    discretise,
    load_generalised_force,
    local_design_mass,
    platform_matrices,
    zoh_disturbance,
)
from maglevctl.errors import DesignError, InputFileError
from maglevctl.spec import LoadedSpec, PlantSpec, sha256_text, validate_spec
from maglevctl.spec.model import DiscreteTF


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


def design_local_controllers(spec: PlantSpec, T0: float | None = None) -> list[MixsynDesign]:
    """Mixed-sensitivity H-infinity controller per actuator (DESIGN.md 3), at T0 by default."""
    period = T0 if T0 is not None else spec.sampling.T0
    ld = spec.local_design
    weights = [spec_weight(w, period) for w in (ld.W1, ld.W2, ld.W3)]
    out = []
    for i, act in enumerate(spec.actuators):
        try:
            out.append(mixsyn_discrete(actuator_discrete_model(spec, i, period), *weights, backoff=ld.gamma_backoff))
        except DesignError as exc:
            raise DesignError(f"actuator {act.name}: {exc}") from None
    return out


@dataclass(frozen=True)
class LocalOnlyAnalysis:
    """What the local level alone does on the whole platform (DESIGN.md 3, 7)."""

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
    ld = spec.local_design
    return LocalController(
        name=name, A=np.array(d.A), B=np.array(d.B), C=np.array(d.C), D=np.array(d.D), T0=d.T0,
        gamma_opt=d.gamma_opt, gamma=d.gamma, gamma_achieved=d.gamma_achieved, backoff=d.backoff,
        method=d.method,
        weights={"W1": _weight_record(ld.W1), "W2": _weight_record(ld.W2), "W3": _weight_record(ld.W3)},
    )


@dataclass(frozen=True)
class LocalStage:
    design: Design
    syntheses: list[MixsynDesign]
    analysis: LocalOnlyAnalysis


def run_design_local(loaded: LoadedSpec) -> LocalStage:
    """design-local: controllers, local-only analysis, and the /local part of a design."""
    spec = loaded.spec
    syntheses = design_local_controllers(spec)
    local = tuple(to_local_controller(a.name, d, spec) for a, d in zip(spec.actuators, syntheses))
    analysis = local_only_analysis(spec, local)
    loop = analysis.loop
    design = Design(
        plant_name=spec.name, plant_sha256=loaded.sha256, plant_text=loaded.text,
        plant_json=spec.model_dump_json(), local=local,
        local_closed_loop={"A0": loop.A0, "B0": loop.B0, "C0": loop.C0},
    )
    return LocalStage(design, syntheses, analysis)


def spec_of_design(design: Design, plant: LoadedSpec | None = None) -> PlantSpec:
    """The plant spec a design came from: the embedded copy, or ``plant`` if its hash matches."""
    if plant is not None:
        if plant.sha256 != design.plant_sha256:
            raise InputFileError(
                f"{plant.path}: plant spec sha256 {plant.sha256[:12]}... does not match the one the design was "
                f"made from ({design.plant_sha256[:12]}...); re-run design-local with this spec"
            )
        return plant.spec
    if sha256_text(design.plant_text) != design.plant_sha256:
        raise InputFileError("design file's embedded plant spec does not match its recorded sha256")
    import json

    return validate_spec(json.loads(design.plant_json))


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


def local_loop_of(spec: PlantSpec, design: Design) -> LocalClosedLoop:
    """Rebuild chi+ = A0 chi + B0 r from the spec's platform model and the design's /local."""
    if not design.local:
        raise InputFileError("design file has no /local controllers; run design-local first")
    names = [a.name for a in spec.actuators]
    have = [c.name for c in design.local]
    if have != names:
        raise InputFileError(f"design's local controllers {have} do not match the spec's actuators {names}")
    return local_loop(spec, design.local)


def lift_design(spec: PlantSpec, loop: LocalClosedLoop) -> LiftedFamily:
    """A*(d), B*(d) for every delay of the spec (DESIGN.md 4.1) and the integral augmentation."""
    from maglevctl.core.lifting import augment_integral, integrator_map, lift_dual_rate, output_map

    N = spec.sampling.N
    n = spec.n_actuators
    C_star = output_map(loop.C0, n)
    C_int = integrator_map(C_star)
    C_s = C_star if C_int is None else C_int @ C_star
    A_star, B_star, A_aug, B_aug = {}, {}, {}, {}
    for d in spec.network.delays:
        A_star[d], B_star[d] = lift_dual_rate(loop.A0, loop.B0, N, d)
        A_aug[d], B_aug[d] = augment_integral(A_star[d], B_star[d], C_s)
    return LiftedFamily(A_star, B_star, C_star, A_aug, B_aug, C_int)


def symmetry_blocks(spec: PlantSpec, design: Design, loop: LocalClosedLoop, fam: LiftedFamily, integral: bool):
    """The cyclic-symmetry blocks of the lifted pairs (core/symmetry.py), or None without that symmetry."""
    from maglevctl.core.symmetry import cyclic_blocks, lifted_rotation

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


def per_delay_cap(theta_common: float, T: float) -> float:
    """Upper end of the per-delay searches [1/s] (see PER_DELAY_CAP_FACTOR)."""
    from maglevctl.core.lmi import THETA_CAP_CONTRACTION

    full = float(np.log(1.0 / THETA_CAP_CONTRACTION) / T)
    return min(full, PER_DELAY_CAP_FACTOR * theta_common) if theta_common > 0 else full


def _per_delay_limits(A: dict[int, Array], B: dict[int, Array], T: float, result, blocks, tol: float,
                      solver: str) -> dict:
    """What each delay alone allows, from the common rate up to PER_DELAY_CAP_FACTOR times it."""
    from maglevctl.core.lmi import best_decay_per_delay

    kw = dict(tol=max(tol, PER_DELAY_TOLERANCE, PER_DELAY_REL_TOLERANCE * result.theta_max), solver=solver,
              theta_cap=per_delay_cap(result.theta_max, T), theta_floor=result.theta_max)
    if blocks is not None:
        from maglevctl.core.symmetry import best_decay_per_delay_blocks

        return best_decay_per_delay_blocks(blocks, A, B, T, **kw)
    n_states = next(iter(A.values())).shape[0]
    workers = (os.cpu_count() or 1) if n_states >= PER_DELAY_PARALLEL_STATES else 1
    return best_decay_per_delay(A, B, T, floor_gain=result.F, workers=workers, **kw)


@dataclass(frozen=True)
class RemoteStage:
    design: Design
    result: object  # maglevctl.core.lmi.CommonGainResult
    per_delay: dict[int, object]  # d -> DelayDecay
    open_loop: object  # OpenLoopDecay
    symmetry: object = None  # maglevctl.core.symmetry.SymmetryBlocks, when the LMI was split


def run_design_remote(
    spec: PlantSpec,
    design: Design,
    *,
    integral: bool | None = None,
    solver: str | None = None,
    per_delay: bool = True,
    on_step=None,
) -> RemoteStage:
    """design-remote: common gain by gridded LMIs, per-delay limits, Kalman gains (DESIGN.md 4)."""
    from maglevctl.core.kalman import design_kalman
    from maglevctl.core.lmi import design_common_gain, open_loop_decay

    opts = spec.remote_design
    use_integral = opts.integral if integral is None else integral
    use_solver = opts.solver if solver is None else solver
    loop = local_loop_of(spec, design)
    fam = lift_design(spec, loop)
    A, B = fam.pairs(use_integral)
    T = spec.remote_period
    blocks = symmetry_blocks(spec, design, loop, fam, use_integral) if opts.symmetry else None
    common_kw = dict(theta_bounds=(opts.theta_min, opts.theta_max), tol=opts.tolerance, solver=use_solver,
                     on_step=on_step, backoff=opts.backoff, theta_design=opts.theta_design)
    if blocks is None:
        result = design_common_gain(A, B, T, **common_kw)
    else:
        from maglevctl.core.symmetry import design_common_gain_blocks

        result = design_common_gain_blocks(blocks, A, B, T, **common_kw)
    limits = _per_delay_limits(A, B, T, result, blocks, opts.tolerance, use_solver) if per_delay else {}
    ol = open_loop_decay(A, T)
    n_psi = next(iter(fam.A_star.values())).shape[0]
    kal = design_kalman(fam.A_star, fam.C_star, spec.kalman.V * np.eye(n_psi), spec.kalman.W * np.eye(spec.n_actuators))
    from maglevctl.core.design import KalmanGains, RemoteController

    remote = RemoteController(
        F=result.F, X=result.X, theta=result.theta_used, theta_max=result.theta_max, backoff=result.backoff,
        lam=result.lam, N=spec.sampling.N, T0=spec.sampling.T0, delays=tuple(sorted(fam.A_star)),
        probabilities=tuple(p for _, p in sorted(zip(spec.network.delays, spec.network.delay_probabilities))),
        A_star=fam.A_star, B_star=fam.B_star, C_star=fam.C_star, integral=use_integral,
        A_aug=fam.A_aug if use_integral else {}, B_aug=fam.B_aug if use_integral else {},
        C_int=fam.C_int if use_integral else None,
        solver=result.solver, n_solves=result.n_solves, solve_time_s=result.solve_time_s,
        theta_certified=result.theta_certified,
        theta_open_loop=ol.bound, theta_per_delay={d: v.theta_max for d, v in limits.items()},
    )
    kalman = KalmanGains(V=kal.V, W=kal.W, C=kal.C, L=kal.L, P=kal.P)
    from dataclasses import replace

    new = replace(design, remote=remote, kalman=kalman,
                  local_closed_loop={"A0": loop.A0, "B0": loop.B0, "C0": loop.C0})
    return RemoteStage(new, result, limits, ol, blocks)


#: The trade-off table stops this fraction short of theta_max (the feasible
#: set is thin at the optimum and the gain there is not a design candidate).
TRADEOFF_TOP_FRACTION = 0.98


def rate_tradeoff(spec: PlantSpec, stage: RemoteStage, points: int, solver: str | None = None) -> list[dict]:
    """Gain and static load offset of the certified gain at ``points`` rates, for choosing theta_design.

    Rates evenly spaced from just above the open-loop rate (or 0) to
    TRADEOFF_TOP_FRACTION of theta_max; at each one the margin LMI is solved
    once (block by block with the symmetry split), its gain checked like any
    other, and the linear model's static offset under the spec's load
    computed with the stage's Kalman gains.  Rates whose solve fails the
    check are left out.
    """
    from dataclasses import replace

    from maglevctl.core.controllers import most_probable_delay
    from maglevctl.core.lmi import solve_at
    from maglevctl.core.simulate import static_prediction
    from maglevctl.core.symmetry import solve_blocks_at

    design = stage.design
    r = design.remote
    A, B = (r.A_aug, r.B_aug) if r.integral else (r.A_star, r.B_star)
    use_solver = spec.remote_design.solver if solver is None else solver
    lo = max(0.0, r.theta_open_loop) if np.isfinite(r.theta_open_loop) else 0.0
    hi = TRADEOFF_TOP_FRACTION * r.theta_max
    if points < 1 or not hi > lo:
        return []
    thetas = np.linspace(lo + (hi - lo) / points, hi, points)
    blocks = stage.symmetry
    parts = None if blocks is None else blocks.split(A, B)
    rows = []
    for theta in thetas:
        if blocks is None:
            got = solve_at(A, B, r.T, float(theta), use_solver)
            F = None if got is None else got[0]
        else:
            got = solve_blocks_at(parts, r.T, float(theta), use_solver)
            F = None if any(g is None for g in got) else blocks.join_gain([g[0] for g in got])
        if F is None:
            continue
        rho = max(spectral_radius(A[d] - B[d] @ F) for d in sorted(A))
        offset = None
        if spec.disturbances.load is not None:
            pred = static_prediction(spec, design.local, replace(r, F=F), design.kalman)
            offset = pred.hierarchical_z.get(most_probable_delay(r))
        rows.append({"theta": float(theta), "gain_norm": float(np.linalg.norm(F, 2)), "max_spectral_radius": rho,
                     "static_load_offset_m": offset})
    return rows
