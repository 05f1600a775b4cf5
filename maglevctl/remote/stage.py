"""design-remote as a stage: common gain by gridded LMIs, per-delay limits, Kalman gains, trade-off table."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maglevctl.domain.design import Design
from maglevctl.domain.spec import PlantSpec
from maglevctl.local.closed_loop import spectral_radius
from maglevctl.local.design import local_loop_of
from maglevctl.remote.family import _per_delay_limits, lift_design, symmetry_blocks


@dataclass(frozen=True)
class RemoteStage:
    """What design-remote produced: the design with /remote and /kalman, and how the search went."""

    design: Design
    result: object  # maglevctl.remote.lmi.CommonGainResult
    per_delay: dict[int, object]  # d -> DelayDecay
    open_loop: object  # OpenLoopDecay
    symmetry: object = None  # maglevctl.remote.symmetry.SymmetryBlocks, when the LMI was split

    @property
    def F(self) -> np.ndarray:
        """The common remote gain, r_k = -F Psi_k (on (Psi, s) with integral action)."""
        return self.design.remote.F

    @property
    def theta_max(self) -> float:
        """Largest decay rate [1/s] the common gain was certified at by the search."""
        return self.design.remote.theta_max

    @property
    def lifted(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Delay d (units of T0) -> (A*(d), B*(d)), the lifted pair on Psi = (chi, r_{k-1})."""
        r = self.design.remote
        return {d: (r.A_star[d], r.B_star[d]) for d in r.delays}


def run_design_remote(
    spec: PlantSpec,
    design: Design,
    *,
    integral: bool | None = None,
    solver: str | None = None,
    per_delay: bool = True,
    on_step=None,
) -> RemoteStage:
    """design-remote: common gain by gridded LMIs, per-delay limits, Kalman gains (docs/method.md §4)."""
    from maglevctl.remote.kalman import design_kalman
    from maglevctl.remote.lmi import design_common_gain, open_loop_decay

    opts = spec.remote_design
    use_integral = opts.integral if integral is None else integral
    use_solver = opts.solver if solver is None else solver
    loop = local_loop_of(spec, design)
    fam = lift_design(spec, loop)
    A, B = fam.pairs(use_integral)
    T = spec.remote_period
    blocks = symmetry_blocks(spec, design, loop, fam, use_integral) if opts.symmetry else None
    common_kw = dict(theta_bounds=(opts.theta_search_min, opts.theta_search_max), tol=opts.tolerance, solver=use_solver,
                     on_step=on_step, backoff=opts.backoff, theta_design=opts.theta_design)
    if blocks is None:
        result = design_common_gain(A, B, T, **common_kw)
    else:
        from maglevctl.remote.symmetry import design_common_gain_blocks

        result = design_common_gain_blocks(blocks, A, B, T, **common_kw)
    limits = _per_delay_limits(A, B, T, result, blocks, opts.tolerance, use_solver) if per_delay else {}
    ol = open_loop_decay(A, T)
    n_psi = next(iter(fam.A_star.values())).shape[0]
    kal = design_kalman(fam.A_star, fam.C_star, spec.kalman.V * np.eye(n_psi), spec.kalman.W * np.eye(spec.n_actuators))
    from maglevctl.domain.design import KalmanGains, RemoteController

    remote = RemoteController(
        F=result.F, X=result.X, theta=result.theta_used, theta_max=result.theta_max, backoff=result.backoff,
        lam=result.lam, N=spec.sampling.N, T0=spec.sampling.T0, delays=tuple(sorted(fam.A_star)),
        probabilities=_grid_probabilities(spec, tuple(sorted(fam.A_star))),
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

    from maglevctl.domain.controllers import most_probable_delay
    from maglevctl.remote.lmi import solve_at
    from maglevctl.remote.symmetry import solve_blocks_at
    from maglevctl.simulate.engine import static_prediction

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


def _grid_probabilities(spec: PlantSpec, delays: tuple[int, ...]) -> tuple[float, ...]:
    """The design grid's probabilities (measured, or the bus model's) in the order of ``delays``."""
    from maglevctl.network.grid import design_grid

    grid = design_grid(spec)
    lookup = dict(zip(grid.delays, grid.probabilities))
    return tuple(lookup[d] for d in delays)
