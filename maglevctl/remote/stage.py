"""design-remote as a stage: common gain by gridded LMIs, per-delay limits, Kalman gains, trade-off table."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from maglevctl.domain.threads import small_dense_blas
from maglevctl.domain.design import Design
from maglevctl.domain.spec import LoadedSpec, PlantSpec
from maglevctl.local.closed_loop import spectral_radius
from maglevctl.local.design import local_loop_of
from maglevctl.remote.family import lift_design, per_delay_limits, symmetry_blocks
from maglevctl.domain.controllers import most_probable_delay
from maglevctl.domain.design import KalmanGains, RemoteController
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.limits import check_design_estimate, design_time_estimate
from maglevctl.domain.linalg import frequency_peak
from maglevctl.domain.parallel import default_workers, fork_map, spare_workers
from maglevctl.lifted.prediction import static_prediction
from maglevctl.lifted.stability import PRODUCT_LENGTHS, product_norm_bound, switching_stability
from maglevctl.network.grid import design_grid
from maglevctl.plant.model import discretise, platform_matrices, sensor_map, zoh_disturbance
from maglevctl.plant.uncertainty import axis_corners, sample_scenarios
from maglevctl.remote import policies
from maglevctl.remote import deployable as dp
from maglevctl.remote.deployable import DeployableResult, Requirements, design_deployable, state_scaling
from maglevctl.remote.kalman import design_kalman, error_decay, physical_process_noise
from maglevctl.remote.lmi import (
    CommonGainResult,
    DelayDecay,
    OpenLoopDecay,
    design_common_gain,
    margin_solves,
    open_loop_decay,
)
from maglevctl.remote.scenario_models import load_input_chi, scenario_model
from maglevctl.remote.symmetry import SymmetryBlocks


@dataclass(frozen=True)
class RemoteStage:
    """What design-remote produced: the design with /remote and /kalman, and how the search went."""

    design: Design
    result: CommonGainResult
    per_delay: dict[int, DelayDecay]
    open_loop: OpenLoopDecay
    #: The symmetric split of the LMI, when it was split.
    symmetry: SymmetryBlocks | None = None
    #: The deployable design, when it ran.
    deployable: DeployableResult | None = None
    #: d -> rho((I - L C) A*(d)) of the Kalman predictor.
    observer_decay: dict[int, float] | None = None
    #: The worst-case common design's theta_max [1/s] when the written gain is another objective's or
    #: certificate's (remote/policies.py); None otherwise.
    theta_worst_case: float | None = None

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


@small_dense_blas
def run_design_remote(
    spec: LoadedSpec | PlantSpec,
    design: Design,
    *,
    integral: bool | None = None,
    solver: str | None = None,
    per_delay: bool = True,
    on_step=None,
    policy: str | None = None,
    objective: str | None = None,
    certificate: str | None = None,
    on_estimate=None,
) -> RemoteStage:
    """design-remote: common gain by gridded LMIs, per-delay limits, Kalman gains (docs/method.md §4).

    The steps, whatever the choices: lift the local loop; take the plan's pairs
    (:func:`maglevctl.remote.policies.design_plan`: every delay, or d_max); run the common search;
    the plan's refinement of it (buffered: the single-pair bisection); the per-delay and open-loop
    limits; the written gain (the deployable search's, or the plan's objective's: common,
    mean-square or delay-dependent); the Kalman predictor; the RemoteController.

    Before any solve the problem's size and time are estimated
    (:func:`maglevctl.domain.limits.design_time_estimate`): above ``MAGLEVCTL_MAX_DESIGN_S`` it is
    refused (LimitError), else ``on_estimate(estimate)`` is called with it.

    ``policy``, ``objective``, ``certificate`` default to the spec's
    ``network.policy``, ``remote_design.objective`` and
    ``remote_design.certificate`` (docs/policies.md).

    ``spec`` is the loaded spec, as for :func:`maglevctl.local.stage.run_design_local` and
    :func:`maglevctl.certify.stage.verify_design` (the stages' one spec type); its validated
    model alone (a :class:`PlantSpec`) is accepted too, since the remote design reads nothing else.
    """
    spec = spec.spec if isinstance(spec, LoadedSpec) else spec
    opts = spec.remote_design
    use_integral = opts.integral if integral is None else integral
    use_solver = opts.solver if solver is None else solver
    T = spec.remote_period
    plan = policies.design_plan(spec, policy, objective, certificate)

    # The lifted family of the local loop, the pairs the plan designs on (every delay, or d_max) and
    # its dropout mode (buffered).
    loop = local_loop_of(spec, design)
    fam = lift_design(spec, loop)
    A, B = plan.delays.pairs(*fam.pairs(use_integral))
    late = plan.delays.late_modes(fam, use_integral, spec.sampling.N)
    kept = tuple(sorted(A))
    blocks = symmetry_blocks(spec, design, loop, fam, use_integral) if plan.symmetric_split else None
    deployable = plan.deployable
    # Size and time before the first solve (of the pairs the plan keeps, and the search it runs):
    # refused above the limit, else told to the caller.
    estimate = design_time_estimate(next(iter(A.values())).shape[0], len(A), deployable)
    check_design_estimate(estimate)
    if on_estimate is not None:
        on_estimate(estimate)

    # The common search, the plan's refinement of it, and the limits (per delay, and of the open loop).
    # Before the deployable search without the split, theta_max of the decay-rate LMI alone bounds
    # that search; its gain is not written, so not re-solved at the design rate.
    result = design_common_gain(A, B, T, split=blocks, theta_bounds=(opts.theta_search_min, opts.theta_search_max),
                                tol=opts.tolerance, solver=use_solver, on_step=on_step, backoff=opts.backoff,
                                theta_design=opts.theta_design, resolve=not (deployable and blocks is None))
    result = plan.delays.refine(A, B, T, result, opts)
    limits = (per_delay_limits(A, B, T, result, blocks, opts.tolerance, use_solver)
              if per_delay and plan.delays.per_delay else {})
    ol = open_loop_decay(A, T)

    # The written gain: the deployable search's (docs/remote-design.md), or the plan's objective's.
    grid = tuple(sorted(fam.A_star))
    probs = dict(zip(grid, _grid_probabilities(spec, grid)))
    dep = _deployable(spec, design, use_integral, result, ol.bound, kept) if deployable else None
    written = plan.written_gain(A, B, T, result, probs, spec, late, opts) if dep is None \
        else _deployable_gain(result, dep)

    # The Kalman predictor of Psi on the design's delays and the dropout mode.
    kal = _kalman(spec, loop, fam, kept, late)

    remote = RemoteController(
        F=written.F, X=written.X, theta=written.theta_used, theta_max=written.theta_max,
        backoff=written.theta_used / written.theta_max if written.theta_max > 0 else 1.0,
        lam=float(np.exp(-2 * written.theta_used * T)), N=spec.sampling.N, T0=spec.sampling.T0,
        delays=kept, probabilities=plan.delays.probabilities(probs, kept),
        A_star={d: fam.A_star[d] for d in kept}, B_star={d: fam.B_star[d] for d in kept}, C_star=fam.C_star,
        integral=use_integral,
        A_aug={d: fam.A_aug[d] for d in kept} if use_integral else {},
        B_aug={d: fam.B_aug[d] for d in kept} if use_integral else {},
        C_int=fam.C_int if use_integral else None,
        solver=written.solver or result.solver, n_solves=result.n_solves + written.n_solves,
        solve_time_s=result.solve_time_s + (0.0 if dep is None else dep.solve_time_s),
        theta_certified=written.theta_certified,
        theta_open_loop=ol.bound, theta_per_delay={d: v.theta_max for d, v in limits.items()},
        policy=plan.choice.policy, late_probability=plan.delays.late_probability(spec),
        objective=plan.choice.objective, certificate=plan.choice.certificate, X_delay=written.X_delay,
        A_late=late.A_late, B_late=late.B_late,
        **({} if dep is None else _deployable_fields(spec, dep)),
    )
    kalman = KalmanGains(V=kal.V, W=kal.W, C=kal.C, L=kal.L, P=kal.P)
    new = replace(design, remote=remote, kalman=kalman,
                  local_closed_loop={"A0": loop.A0, "B0": loop.B0, "C0": loop.C0})
    return RemoteStage(new, result, limits, ol, blocks, dep,
                       error_decay({d: fam.A_star[d] for d in kept}, kal.C, kal.L),
                       theta_worst_case=None if written.is_common else result.theta_max)


def _deployable_gain(result: CommonGainResult, dep: DeployableResult) -> policies.WrittenGain:
    """The deployable search's gain, written with the common search's theta_max (the rate it was bounded by)."""
    return policies.WrittenGain(dep.F, dep.X, result.theta_max, dep.theta, dep.theta_certified, dep.n_solves,
                                f"{result.solver}+BlockSDP", {}, True)


def _kalman(spec: PlantSpec, loop, fam, kept: tuple[int, ...], late: policies.LateModes):
    """The Kalman predictor gains (remote.kalman.design_kalman) on the kept delays and the dropout mode."""
    n_psi = next(iter(fam.A_star.values())).shape[0]
    if spec.kalman.process_noise == "paper":
        V = spec.kalman.V * np.eye(n_psi)
    else:
        V = _physical_noise(spec, loop)
    return design_kalman({**{d: fam.A_star[d] for d in kept}, **late.kalman_modes}, fam.C_star, V,
                         spec.kalman.W * np.eye(spec.n_actuators))


def requirements(spec: PlantSpec, nominal, integral: bool = False) -> Requirements:
    """The deployable design's requirements from the spec (docs/remote-design.md).

    gamma: ``attenuation_ratio`` times the local level's own static gap offset
    (2-norm over the maglevs) under the spec's load, on each scenario plant its own
    local level's (never below the nominal bound); r_max: ``reference_limit``;
    v_max: ``voltage_limit - voltage_noise_margin`` per actuator.
    """
    opts = spec.remote_design
    A0, E = nominal.A0, nominal.E_w

    E0 = load_input_chi(spec, A0.shape[0])
    chi = np.linalg.solve(np.eye(A0.shape[0]) - A0, E0)
    K3 = np.array([a.K3 for a in spec.actuators])
    local = float(np.linalg.norm((nominal.C0 @ chi)[:, 0] / K3))
    if not local > 0:  # no load in the spec: bound the gain to a unit force's offset instead
        local = 1.0
    vlim = np.array([a.voltage_limit for a in spec.actuators]) - opts.voltage_noise_margin
    if np.any(vlim <= 0):
        raise InputFileError("remote_design.voltage_noise_margin: leaves no coil-voltage headroom below "
                             "actuators[].voltage_limit")
    ratio = opts.attenuation_ratio_integral if integral else opts.attenuation_ratio
    return Requirements(gamma=ratio * local, gamma_ratio=ratio, r_max=np.full(spec.n_actuators, opts.reference_limit),
                        v_max=vlim, alpha=opts.ellipsoid_alpha)


#: The design's scenario check sweeps coarser than verify's attenuation check (a lower bound of
#: the peak either way; verify sweeps the design set finely and checks the certificate exactly).
SCENARIO_SWEEP_POINTS = 256
SCENARIO_SWEEP_REFINE = 30


def deployed_scenario_check(req, T: float, decay_min: float = 0.0):
    """What the gain must do on a scenario plant outside the design set (method section 4.4).

    Under arbitrary switching between the delays it must decay at
    ``decay_min`` or faster, certified by the design's own Lyapunov function
    ``X^-1``: spectral radius per delay and per delay pair, and the
    ``X^-1``-norm of every product of up to PRODUCT_LENGTHS closed loops
    contracting by ``exp(-decay_min T)`` per period (a stricter form of
    verify's ``robust``, which asks for stability with any Lyapunov function).
    And it must keep that plant's attenuation requirement on every delay
    (frequency sweep of ``C_z (zI - A_cl(d))^-1 E_w``).  The design's own
    certificates (one X for every block) are stronger than this and are
    counted separately (``common_x``).
    """
    rate = float(np.exp(-decay_min * T))

    def check(model, F, X):
        P = np.linalg.inv(X)
        P = 0.5 * (P + P.T)
        Acl = {d: model.closed_loop(d, F) for d in sorted(model.A)}
        st = switching_stability(Acl, P, rate=rate)
        if not st.passed:
            # worst first: the plant whose closed loops the design's P-norm contracts least (the norm of the
            # longest products, computed by the check when it got that far)
            longest = st.product_norms.get(PRODUCT_LENGTHS)
            if st.worst < 1.0 and longest is None:
                longest = product_norm_bound(Acl, P, PRODUCT_LENGTHS)
            severity = 1.0 + (longest if st.worst < 1.0 else 10.0 * st.worst)
            return False, severity, f"decay under switching not certified at {decay_min:g} 1/s by the design's X"
        bound = req.gamma_for(model)
        peak = max(frequency_peak(A, model.E_w, model.C_z, model.D_zw, T, points=SCENARIO_SWEEP_POINTS,
                                  refine=SCENARIO_SWEEP_REFINE)[0] for A in Acl.values())
        if not peak <= bound:
            return False, peak / bound, f"attenuation {peak * 1e3:.3g} mm > {bound * 1e3:.3g} mm"
        return True, peak / bound, ""

    return check


def _deployable(spec: PlantSpec, design: Design, integral: bool, result, theta_ol: float,
                delays: tuple[int, ...] | None = None):
    opts = spec.remote_design
    nominal = scenario_model(spec, design.local, integral, delays=delays)
    checks = []
    if opts.robust_rounds > 0:
        scen = list(axis_corners(spec)) + sample_scenarios(spec, opts.robust_samples, opts.robust_seed)

        checks = fork_map(lambda sc: scenario_model(spec, design.local, integral, sc, delays), scen,
                          default_workers())
    req = requirements(spec, nominal, integral)
    D = state_scaling(nominal, result.F)
    lo = max(opts.theta_search_min, min(theta_ol, result.theta_max) if np.isfinite(theta_ol) else 0.0)
    return design_deployable(nominal, checks, spec.remote_period, req, result.theta_max, theta_lo=lo,
                             theta_floor=opts.theta_search_min, tol=opts.deployable_tolerance,
                             rounds=opts.robust_rounds, D=D,
                             scenario_check=deployed_scenario_check(req, spec.remote_period,
                                                                    opts.robust_decay_min))


def _deployable_fields(spec: PlantSpec, dep) -> dict:
    nom = dep.models[0]
    return dict(
        gamma=dep.gamma, E_w=nom.E_w, C_z=nom.C_z, D_zw=nom.D_zw, w_names=("load",),
        z_names=tuple(f"gap_{a.name}" for a in spec.actuators), alpha=dep.requirements.alpha,
        r_max=dep.requirements.r_max, v_max=dep.requirements.v_max,
        scenarios=np.array([m.scenario.as_vector() for m in dep.models]),
        scenario_names=tuple(m.scenario.name for m in dep.models), robust_rounds=dep.rounds,
    )


def _physical_noise(spec: PlantSpec, loop) -> np.ndarray:
    """Process noise on Psi from the spec's named sources (remote.kalman.physical_process_noise)."""
    import control

    m = platform_matrices(spec)
    sysd = discretise(control.ss(m.A, m.B, m.C, 0), spec.sampling.T0)
    n_chi = loop.A0.shape[0]
    nx = sysd.A.shape[0]
    Bv = np.zeros((n_chi, spec.n_actuators))
    Bv[:nx] = sysd.B
    Ed = zoh_disturbance(m.A, m.E, spec.sampling.T0)
    if spec.platform.kind == "single":
        Jt = np.ones((1, 1))
    else:
        Jt = sensor_map(np.array([a.position for a in spec.actuators])).T
    Ef = np.zeros((n_chi, spec.n_actuators))
    Ef[:nx] = Ed @ Jt
    return physical_process_noise(loop.A0, loop.B0, Bv, Ef, spec.sampling.N, spec.kalman.amplifier_noise,
                                  spec.kalman.force_noise, spec.kalman.W)


#: The trade-off table stops this fraction short of theta_max (the feasible
#: set is thin at the optimum and the gain there is not a design candidate).
TRADEOFF_TOP_FRACTION = 0.98


@small_dense_blas
def rate_tradeoff(spec: LoadedSpec | PlantSpec, stage: RemoteStage, points: int,
                  solver: str | None = None) -> list[dict]:
    """Gain and static load offset of the certified gain at ``points`` rates, for choosing theta_design.

    Rates evenly spaced from just above the open-loop rate (or 0) to
    TRADEOFF_TOP_FRACTION of theta_max; at each one the margin LMI is solved
    once (block by block with the symmetry split), its gain checked like any
    other, and the linear model's static offset under the spec's load
    computed with the stage's Kalman gains.  Rates whose solve fails the
    check are left out.
    """
    spec = spec.spec if isinstance(spec, LoadedSpec) else spec
    if stage.deployable is not None:
        return deployable_tradeoff(spec, stage, points)
    design = stage.design
    r = design.remote
    A, B = (r.A_aug, r.B_aug) if r.integral else (r.A_star, r.B_star)
    use_solver = spec.remote_design.solver if solver is None else solver
    lo = max(0.0, r.theta_open_loop) if np.isfinite(r.theta_open_loop) else 0.0
    hi = TRADEOFF_TOP_FRACTION * r.theta_max
    if points < 1 or not hi > lo:
        return []
    thetas = np.linspace(lo + (hi - lo) / points, hi, points)
    solves = margin_solves(A, B, r.T, use_solver, split=stage.symmetry)
    rows = []
    for theta in thetas:
        got = solves.verdict(float(theta))
        if not got.passed or got.answer is None:
            continue
        F = got.answer[0]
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
    grid = design_grid(spec)
    lookup = dict(zip(grid.delays, grid.probabilities))
    return tuple(lookup[d] for d in delays)


#: The Pareto table relaxes the attenuation requirement by this factor, so
#: that the rates above the deployable one show what they would cost in gamma.
TRADEOFF_GAMMA_RELAX = 20.0


@small_dense_blas
def deployable_tradeoff(spec: PlantSpec, stage: RemoteStage, points: int) -> list[dict]:
    """Pareto table of the deployable design: theta, gamma, ||F||, offset, amplitude headroom, robust share.

    At ``points`` rates from the deployable one up to TRADEOFF_TOP_FRACTION
    of theta_max, the deployable LMIs are solved on the final design set with
    the attenuation bound relaxed (TRADEOFF_GAMMA_RELAX times the requirement)
    and the amplitude limits kept; each gain that passes the independent check
    is reported with its certified gamma [m], its gain norm, the linear
    observer-based loop's static offset at the most probable delay, the
    amplitude headroom on the design set and the share of the scenario check
    set it passes with the *unrelaxed* requirements.  Rates whose solve fails
    are reported with ``gamma_m = None``; so are the rates above the first
    one that fails, without a solve (``solved: False``): a gain that meets
    the blocks at a rate meets them at every lower rate (the decay block only
    loosens and no other block depends on theta), so a rate above a failed
    one fails too, the rule the deployable bisection itself uses.  A rate the
    bisection's own test settles as infeasible (the dual bound below zero)
    fails without being solved to optimality; every other rate is solved to
    the tolerances.
    """
    dep = stage.deployable
    design = stage.design
    r = design.remote
    T = r.T
    req = dep.requirements
    relaxed = replace(req, gamma=TRADEOFF_GAMMA_RELAX * req.gamma)
    D = dp.state_scaling(dep.models[0], r.F)
    hi = TRADEOFF_TOP_FRACTION * r.theta_max
    if points < 1 or not hi > dep.theta:
        return []
    opts = spec.remote_design
    scen = list(axis_corners(spec)) + sample_scenarios(spec, opts.robust_samples, opts.robust_seed)
    # The scenario plants: the deployable search's own check set (the same spec, local loop, variant
    # and delays), else built on the first rate that has a gain to check.
    checks = list(dep.check_models) if dep.check_models else None

    def gain_at(theta: float):
        # A rate the search's own test settles as infeasible (the dual bound t + gap < 0) fails here too,
        # without solving it to optimality (the rig's integral table: 21 iterations instead of 31); any
        # other rate is solved to the tolerances along the same iterates as before.
        got = dp.solve_at_rate(dep.models, D, theta, T, relaxed, stop_infeasible=True)
        ok = got is not None and got[2] > 0 and dp.passes(dp.check_design(dep.models, got[0], got[1], theta, T,
                                                                        relaxed, D))
        return (got[0], got[1]) if ok else None

    def guarded_gain_at(theta: float):
        try:
            return True, gain_at(theta)
        except Exception:  # noqa: BLE001
            return False, None

    thetas = [float(th) for th in np.linspace(dep.theta, hi, points)]
    gains: dict[float, tuple | None] = {}
    rows = []
    failed = False
    for i, theta in enumerate(thetas):
        row: dict = {"theta": theta, "gamma_m": None, "gain_norm": None, "static_load_offset_m": None,
                     "amplitude_margin": None, "robust_share": None, "solved": not failed}
        if failed:
            rows.append(row)
            continue
        if theta not in gains:
            # Each rate's solve is independent of the others': the next ones run side by side where a
            # core is free (the table is the same; a solve above the first failure is only thrown away,
            # and one that raises is solved again at its turn, raising there only if it is reached).
            w = spare_workers()
            batch = thetas[i:i + w]
            if len(batch) > 1:
                got_ = fork_map(lambda th: (True, gain_at(th)) if th == theta else guarded_gain_at(th), batch, w)
                gains.update((th, val) for th, (ok, val) in zip(batch, got_) if ok)
        got = gains.pop(theta) if theta in gains else gain_at(theta)
        failed = got is None
        if not failed:
            F, X = got[0], got[1]
            row["gamma_m"] = max(dp.brl_gamma(m, d, X, F) for m in dep.models for d in m.A)
            row["gain_norm"] = float(np.linalg.norm(F, 2))
            row["amplitude_margin"] = min(dp.amplitudes(m, F, X, req) for m in dep.models)
            if spec.disturbances.load is not None:
                pred = static_prediction(spec, design.local, replace(r, F=F), design.kalman)
                row["static_load_offset_m"] = pred.hierarchical_z.get(most_probable_delay(r))
            if checks is None:
                checks = fork_map(lambda sc: scenario_model(spec, design.local, r.integral, sc, tuple(r.delays)),
                                  scen, default_workers())
            scenario_check = deployed_scenario_check(req, T, opts.robust_decay_min)
            ok = fork_map(lambda c: scenario_check(c, F, X)[0], checks, default_workers())
            row["robust_share"] = float(np.mean(ok)) if ok else None
        rows.append(row)
    return rows
