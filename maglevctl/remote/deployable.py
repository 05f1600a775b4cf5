"""The deployable remote gain: decay rate, attenuation, amplitude and robustness in one LMI family.

For every scenario plant s of the design set and every delay d, with one
common X = X' > 0 and M (F = M X^-1, r_k = -F xi_k) and
``Acl X = A(d) X - B(d) M`` (docs/remote-design.md):

* decay:       [[lam X, (Acl X)'], [Acl X, X]] >= 0,     lam = exp(-2 theta T);
* attenuation: [[X, Acl X, E_w, 0], [., X, 0, X C_z'/gamma], [., ., I, D_zw'/gamma], [., ., ., I]] >= 0
  (the discrete bounded-real lemma: ||T_zw(d)||_inf <= gamma, also under switching);
* ellipsoid:   [[(1 - alpha) X, 0, (Acl X)'], [0, alpha I, E_w'], [Acl X, E_w, X]] >= 0
  (E_P = {xi' X^-1 xi <= 1} is invariant under every w'w <= 1);
* amplitude:   [[1, b/c], [b'/c, X]] >= 0 for every row b = g' X - h' M with limit c: the
  reference rows (g = 0, h = e_i, c = r_max,i) and every coil-voltage row of every fast
  step (g = G_j row, h = H_j row, c = v_max,i - |J_j w|), i.e. |v| <= c on E_P.

Every block also carries a common margin t (maximised by :class:`maglevctl.remote.lmi_ipm.BlockSDP`);
the problem is feasible iff t* > 0.  Nothing the solver returns is trusted:
:func:`check_design` re-evaluates every block's smallest eigenvalue in
floating point, and the certified numbers (theta, gamma, amplitudes) are
recomputed from (X, F) alone.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from maglevctl.domain.design import Array
from maglevctl.domain.errors import InfeasibleError
from maglevctl.domain.lattice import LatticeSearch, RateLattice, Verdict
from maglevctl.domain.parallel import default_workers, fork_map, spare_workers
from maglevctl.remote.lmi_ipm import BlockSDP, LMIBlock
from maglevctl.remote.scenario_models import ScenarioModel
from maglevctl.remote.lmi import certified_decay

__all__ = ["Requirements", "DeployableGain", "check_design", "state_scaling",
           "brl_gamma", "block_matrices"]

#: The deployable search's rates are multiples of deployable_tolerance / 16
#: (a power of two: the bisection's mids of lattice rates stay on it).
DEPLOYABLE_LATTICE_DIVISIONS = 16

#: Weight of the references' Gramian in :func:`state_scaling`, relative to the
#: load's (both normalised to their largest entry): enough to give every mode
#: the references move a scale of its own, small enough that the load-driven
#: magnitudes still set the scale wherever the load moves a state.
REFERENCE_SCALING_SHARE = 1e-2

#: The performance output is solved in millimetres: the gaps' offsets under
#: the rig's load are ~1e-3 m, so metres would put ~1e-6 entries in the BRL.
Z_SCALE = 1e3

#: X <= X_CAP I in scaled coordinates keeps the margin problem bounded (the
#: directions of X no block sees could otherwise grow without limit).
X_CAP = 1e4

#: A block counts as satisfied by the independent check if its smallest
#: eigenvalue exceeds -CHECK_EIG_TOL times its largest magnitude entry
#: (rounding of a ~50 x 50 symmetric eigenproblem is ~1e-14 relative); the
#: solver's own margin is ~1e-3 or more for accepted designs.
CHECK_EIG_TOL = 1e-9

#: The deployable search needs a strictly feasible interior point, not the
#: optimal margin: a solve stops once the duality gap is below this fraction
#: of |t| (the sign of t* is then settled: the primal point is feasible by
#: construction and the gap bounds how far t* can lie above it).
SEARCH_RELTOL = 1e-3

#: ... or below this absolute gap.
SEARCH_ABSTOL = 1e-9


@dataclass(frozen=True)
class Requirements:
    """What a deployable gain must satisfy.

    Attributes
    ----------
    gamma : float
        Bound on ||T_zw(d)||_inf [m per unit w] (w = 1: the spec's load) on the nominal plant.
    gamma_ratio : float, optional
        If given, each scenario plant s gets the bound ``gamma_ratio * s.local_offset``
        instead (its offset no worse than its own local level's); nominal: ``gamma``.
    r_max, v_max : ndarray, shape (n,)
        Reference and coil-voltage deviation limits [V] on the invariant ellipsoid.
    alpha : float
        Invariant-ellipsoid parameter in (0, 1).
    """

    gamma: float
    r_max: Array
    v_max: Array
    alpha: float
    gamma_ratio: float | None = None

    def gamma_for(self, model: ScenarioModel) -> float:
        """The attenuation bound [m] on one scenario plant."""
        if self.gamma_ratio is None or not np.isfinite(model.local_offset) or model.scenario.name == "nominal":
            return self.gamma
        return max(self.gamma, self.gamma_ratio * model.local_offset)


@dataclass(frozen=True)
class DeployableGain:
    """A gain that passed :func:`check_design` on its design set."""

    F: Array
    X: Array
    theta: float
    theta_certified: float
    gamma: float
    margin: float
    amplitude_margin: float


def state_scaling(model: ScenarioModel, F0: Array | None) -> Array:
    """Diagonal state scaling (powers of two): the state magnitudes that the load and the references drive.

    ``sqrt(diag W)`` with W the Gramian of (A(d) - B(d) F0, E_w) at the most
    central delay, plus REFERENCE_SCALING_SHARE of the references' Gramian
    (of (A(d) - B(d) F0, B(d)), scaled to the load's largest entry), floored
    at 1e-4 of its largest entry.  Powers of two make the change of
    coordinates exact in floating point.

    The references' share matters where the load leaves modes unexcited: a
    load at the centre of a regular polygon moves only the heave, so the
    tilts and the antisymmetric currents had the floor as their scale, 1e4
    below their real size, and the hexagon's margin solve ended infeasible
    even at theta = 0 (t* = -0.19 on the nominal plant alone, where F = 0
    meets every requirement but the strict attenuation bound).  With the
    references' share it is feasible (t* = +0.09) and 5x faster.
    """
    ds = sorted(model.A)
    d = ds[len(ds) // 2]
    Acl = model.A[d] if F0 is None else model.A[d] - model.B[d] @ F0
    W_load = np.maximum(np.diag(solve_discrete_lyapunov(Acl, model.E_w @ model.E_w.T)), 0.0)
    W_ref = np.maximum(np.diag(solve_discrete_lyapunov(Acl, model.B[d] @ model.B[d].T)), 0.0)
    W = W_load.copy()
    if W_ref.max() > 0:
        W += REFERENCE_SCALING_SHARE * max(float(W_load.max()), 1e-300) / float(W_ref.max()) * W_ref
    sd = np.sqrt(W)
    sd = np.maximum(sd, 1e-4 * max(float(sd.max()), 1e-300))
    return 2.0 ** np.round(np.log2(sd))


def _row_limits(model: ScenarioModel, req: Requirements) -> Array:
    """Per voltage row (j n + i): v_max,i - |J_j w| for |w| <= 1 (the load's direct effect)."""
    n = len(req.v_max)
    N = model.J.shape[0] // n
    lim = np.tile(req.v_max, N) - np.abs(model.J).sum(axis=1)
    return lim


def block_matrices(model: ScenarioModel, d: int, X: Array, M: Array, theta: float, T: float,
                   req: Requirements) -> dict[str, Array]:
    """The LMI matrices of one (scenario, delay) in original coordinates, for the independent check."""
    lam = float(np.exp(-2.0 * theta * T))
    A, B, E = model.A[d], model.B[d], model.E_w
    Cz = model.C_z / req.gamma_for(model)
    Dz = model.D_zw / req.gamma_for(model)
    n, nw, nz = X.shape[0], E.shape[1], Cz.shape[0]
    AX = A @ X - B @ M
    Z = np.zeros
    out = {
        "decay": np.block([[lam * X, AX.T], [AX, X]]),
        "attenuation": np.block([[X, AX, E, Z((n, nz))], [AX.T, X, Z((n, nw)), X @ Cz.T],
                                 [E.T, Z((nw, n)), np.eye(nw), Dz.T], [Z((nz, n)), Cz @ X, Dz, np.eye(nz)]]),
        "ellipsoid": np.block([[(1 - req.alpha) * X, Z((n, nw)), AX.T], [Z((nw, n)), req.alpha * np.eye(nw), E.T],
                               [AX, E, X]]),
    }
    return out


def amplitude_rows(model: ScenarioModel, d: int, req: Requirements) -> tuple[Array, Array, Array]:
    """(g, h, c): rows b = g X - h M of the amplitude constraints and their limits (voltages, then references)."""
    m = model.B[d].shape[1]
    n_xi = model.n_xi
    g = np.vstack([model.G[d], np.zeros((m, n_xi))])
    h = np.vstack([model.H[d], -np.eye(m)])  # r_k = -F xi: the row of r is -M
    c = np.concatenate([_row_limits(model, req), req.r_max])
    return g, h, c


def amplitudes(model: ScenarioModel, F: Array, X: Array, req: Requirements) -> float:
    """Smallest relative headroom 1 - sqrt(a X a')/c over every amplitude row and delay (> 0: within limits)."""
    worst = np.inf
    for d in sorted(model.A):
        g, h, c = amplitude_rows(model, d, req)
        a = g - h @ F  # row of xi -> signal, with r_k = -F xi
        peak = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", a, X, a), 0.0))
        worst = min(worst, float(np.min(1.0 - peak / np.maximum(c, 1e-300))))
    return worst


#: Relative margin of the stored attenuation bound over the smallest one the written (X, F)
#: certify: the bounded-real block is then strictly positive definite on every design scenario
#: (larger gamma only adds to its last diagonal block), by far more than rounding.
GAMMA_STORE_MARGIN = 1e-6


def brl_gamma(model: ScenarioModel, d: int, X: Array, F: Array) -> float:
    """Smallest gamma for which the bounded-real block holds with this X and F [m] (inf if none).

    With gamma scaled out of the last block row, the block is
    ``[[K, U], [U', gamma^2 I]]`` with K the first three block rows; it holds
    iff K > 0 and gamma^2 >= lambda_max(U' K^-1 U).
    """
    A, B, E = model.A[d], model.B[d], model.E_w
    n, nw = X.shape[0], E.shape[1]
    AX = (A - B @ F) @ X
    K = np.block([[X, AX, E], [AX.T, X, np.zeros((n, nw))], [E.T, np.zeros((nw, n)), np.eye(nw)]])
    U = np.vstack([np.zeros((n, model.C_z.shape[0])), X @ model.C_z.T, model.D_zw.T])
    try:
        L = np.linalg.cholesky(0.5 * (K + K.T))
    except np.linalg.LinAlgError:
        return float("inf")
    Y = np.linalg.solve(L, U)
    return float(np.sqrt(max(np.linalg.eigvalsh(Y.T @ Y)[-1], 0.0)))


def _min_eig_rel(S: Array) -> float:
    S = 0.5 * (S + S.T)
    return float(np.linalg.eigvalsh(S)[0] / max(np.max(np.abs(S)), 1e-300))


def check_design(models: Sequence[ScenarioModel], F: Array, X: Array, theta: float, T: float, req: Requirements,
                 D: Array | None = None) -> dict[str, float]:
    """Independent float check of every block on every model: the worst relative smallest eigenvalue per kind.

    The blocks are evaluated in the scaled coordinates ``xi = D xi_s`` (a
    congruence by powers of two, exact), where their entries are of order 1.
    Returns ``{"decay", "attenuation", "ellipsoid", "amplitude"}``; a design
    passes when every value is > -CHECK_EIG_TOL (amplitude: > 0).
    """
    D = np.ones(X.shape[0]) if D is None else D
    Xs = X / np.outer(D, D)
    worst = {"decay": np.inf, "attenuation": np.inf, "ellipsoid": np.inf, "amplitude": np.inf}
    M = F @ X
    for sm in models:
        scaled = _scaled_model(sm, D)
        Ms = M / D[None, :]
        for d in sorted(sm.A):
            for key, S in block_matrices(scaled, d, Xs, Ms, theta, T, req).items():
                worst[key] = min(worst[key], _min_eig_rel(S))
        worst["amplitude"] = min(worst["amplitude"], amplitudes(sm, F, X, req))
    return worst


def passes(worst: dict[str, float]) -> bool:
    return all(v > -CHECK_EIG_TOL for k, v in worst.items() if k != "amplitude") and worst["amplitude"] > 0


def _scaled_model(sm: ScenarioModel, D: Array) -> ScenarioModel:
    """The model in coordinates xi = D xi_s (D powers of two: exact)."""
    Di = 1.0 / D
    return replace(sm, A={d: Di[:, None] * a * D[None, :] for d, a in sm.A.items()},
                   B={d: Di[:, None] * b for d, b in sm.B.items()}, E_w=Di[:, None] * sm.E_w,
                   C_z=sm.C_z * D[None, :], G={d: g * D[None, :] for d, g in sm.G.items()})


def _blocks(models: Sequence[ScenarioModel], D: Array, theta: float, T: float, req: Requirements) -> list[LMIBlock]:
    lam = float(np.exp(-2.0 * theta * T))
    blocks: list[LMIBlock] = []
    first = models[0]
    n = first.n_xi
    m = next(iter(first.B.values())).shape[1]
    I_n = np.eye(n)
    for sm0 in models:
        sm = _scaled_model(sm0, D)
        E = sm.E_w
        nw = E.shape[1]
        Cz = sm.C_z / req.gamma_for(sm0)
        nz = Cz.shape[0]
        rows: dict[tuple, int] = {}  # one plant's distinct amplitude rows -> their count
        amplitude: list[tuple[tuple, LMIBlock]] = []
        for d in sorted(sm.A):
            A, B = sm.A[d], sm.B[d]
            # decay
            E1 = np.vstack([I_n, np.zeros((n, n))])
            E2 = np.vstack([np.zeros((n, n)), I_n])
            blocks.append(LMIBlock(np.zeros((2 * n, 2 * n)),
                                   ((0.5 * lam * E1, E1), (0.5 * E2, E2), (E2 @ A, E1)), ((-E2 @ B, E1),)))
            # attenuation (bounded-real lemma, gamma scaled into C_z)
            k = 2 * n + nw + nz
            R1 = np.zeros((k, n)); R1[:n] = I_n
            R2 = np.zeros((k, n)); R2[n:2 * n] = I_n
            C = np.zeros((k, k))
            C[:n, 2 * n:2 * n + nw] = E
            C[2 * n:2 * n + nw, :n] = E.T
            C[2 * n:, 2 * n:] += np.eye(nw + nz)
            R4Cz = np.zeros((k, n)); R4Cz[2 * n + nw:] = Cz
            blocks.append(LMIBlock(C, ((0.5 * R1, R1), (0.5 * R2, R2), (R1 @ A, R2), (R4Cz, R2)), ((-R1 @ B, R2),)))
            # invariant ellipsoid
            k = 2 * n + nw
            P1 = np.zeros((k, n)); P1[:n] = I_n
            P3 = np.zeros((k, n)); P3[n + nw:] = I_n
            C = np.zeros((k, k))
            C[n:n + nw, n:n + nw] = req.alpha * np.eye(nw)
            C[n + nw:, n:n + nw] = E
            C[n:n + nw, n + nw:] = E.T
            blocks.append(LMIBlock(C, ((0.5 * (1 - req.alpha) * P1, P1), (0.5 * P3, P3), (P3 @ A, P1)),
                                   ((-P3 @ B, P1),)))
            # amplitude rows: [[1, b/c], [b'/c, X]], b = g X - h M
            g, h, c = amplitude_rows(sm, d, req)
            if sm0 is not models[0]:
                g, h, c = g[:-m], h[:-m], c[:-m]  # the reference rows do not depend on the plant
            elif d != min(sm.A):
                g, h, c = g[:-m], h[:-m], c[:-m]
            for gi, hi, ci in zip(g, h, c):
                key = (gi.tobytes(), hi.tobytes(), float(ci))
                if key in rows:
                    rows[key] += 1
                    continue
                rows[key] = 1
                Q = np.zeros((n + 1, n)); Q[1:] = I_n
                Pg = np.zeros((n + 1, n)); Pg[0] = gi / ci
                Ph = np.zeros((n + 1, m)); Ph[0] = -hi / ci
                C = np.zeros((n + 1, n + 1)); C[0, 0] = 1.0
                xt = ((Pg, Q), (0.5 * Q, Q)) if np.any(gi) else ((0.5 * Q, Q),)
                mt = ((Ph, Q),) if np.any(hi) else ()
                amplitude.append((key, LMIBlock(C, xt, mt)))
        # A voltage row of the fast steps before the delay's switch (j < d) reads only the held r_{k-1}:
        # it is the same row, bit for bit, for every delay above j (9 of the rig's 36 per plant).  Each
        # distinct row is one block counted with its multiplicity (the same problem and, in exact
        # arithmetic, the same interior-point steps as with every copy: LMIBlock.multiplicity).
        blocks.extend(replace(b, multiplicity=rows[key]) for key, b in amplitude)
    # normalisation X <= X_CAP I (no margin)
    blocks.append(LMIBlock(X_CAP * I_n, ((-0.5 * I_n, I_n),), (), margin=False))
    return blocks


def solve_at_rate(models: Sequence[ScenarioModel], D: Array, theta: float, T: float, req: Requirements,
                  decide: bool = False, stop_infeasible: bool = False) -> tuple[Array, Array, float, str] | None:
    """One margin solve: (F, X, t*, status) in original coordinates, or None if the solver failed outright.

    ``decide``: stop once feasibility is settled (:meth:`BlockSDP.solve`), as the search does;
    ``stop_infeasible``: stop only on the search's "infeasible" verdict (t* < 0 by the dual bound),
    and solve any other problem to the tolerances.
    """
    n = models[0].n_xi
    m = next(iter(models[0].B.values())).shape[1]
    sdp = BlockSDP(n, m, _blocks(models, D, theta, T, req), x_start=1.0)
    res = sdp.solve(abstol=SEARCH_ABSTOL, reltol=SEARCH_RELTOL, decide=decide, stop_infeasible=stop_infeasible)
    Xs, Ms = res.X, res.M
    X = Xs * np.outer(D, D)
    M = Ms * D[None, :]
    try:
        F = np.linalg.solve(X.T, M.T).T
    except np.linalg.LinAlgError:
        return None
    return F, 0.5 * (X + X.T), res.t, res.status


@dataclass(frozen=True)
class DeployableResult:
    """The deployable gain and how it was found.

    Attributes
    ----------
    F, X : ndarray
        Gain and the common X of every certificate.
    theta : float
        Rate the accepted solve was asked for [1/s]; ``theta_certified`` the
        rate (F, X) certify by :func:`maglevctl.remote.lmi.certified_decay` on
        every design scenario.
    gamma : float
        Certified attenuation bound [m] (max over design scenarios and delays of
        :func:`brl_gamma`, at most the requirement).
    requirements : Requirements
    models : list of ScenarioModel
        The design set (nominal first).
    rounds : int
        Constraint-generation rounds run (1: the nominal set sufficed).
    checked : int
        Scenario plants the final gain was checked on outside the design set.
    failures : list of str
        Names of checked scenarios that still fail (empty when robust).
    common_x : int
        Check scenarios on which every design block also holds with the design's X.
    steps : list of (theta, feasible)
    n_solves : int
    solve_time_s : float
    check_models : list of ScenarioModel
        The scenario plants the gain was checked on (``checked`` of them), kept for the
        Pareto table's robust share (:func:`maglevctl.remote.stage.deployable_tradeoff`).
    """

    F: Array
    X: Array
    theta: float
    theta_certified: float
    gamma: float
    amplitude_margin: float
    requirements: Requirements
    models: list
    rounds: int
    checked: int
    failures: list
    common_x: int = 0
    steps: list = field(default_factory=list)
    n_solves: int = 0
    solve_time_s: float = 0.0
    check_models: list = field(default_factory=list, repr=False, compare=False)


def _attempt(models, D, theta, T, req) -> tuple[Array, Array] | None:
    """One search probe: the solve at ``theta`` and its independent check; (F, X) if both pass."""
    got = solve_at_rate(models, D, theta, T, req, decide=True)
    ok = False
    if got is not None:
        F, X, t, _status = got
        ok = t > 0 and passes(check_design(models, F, X, theta, T, req, D))
    return (got[0], got[1]) if ok else None


def _try(models, D, theta, T, req, steps) -> tuple[Array, Array] | None:
    got = _attempt(models, D, theta, T, req)
    steps.append((float(theta), got is not None))
    return got


class _Probes:
    """The search's probes on one design set, some solved ahead in parallel.

    A probe is a pure function of (design set, scaling, rate, requirements), so a
    probe solved ahead of its turn in a forked worker
    (:func:`maglevctl.domain.parallel.fork_map`) gives what the serial search would
    get at its turn, bit for bit.  :meth:`ahead` solves the rates the search asks
    next and a guess of the one after it side by side; :meth:`__call__` takes a
    rate's answer (solving it if it was not solved ahead) and records it in
    ``steps`` in the search's own order, so ``steps`` and ``n_solves`` count the
    probes the search used, as without the look-ahead.  A guess that was not
    asked for costs CPU only, and none is made while the machine has no core to
    spare (:func:`maglevctl.domain.parallel.spare_workers`).
    """

    def __init__(self, models, D, T, req, steps: list, workers: int):
        self.models, self.D, self.T, self.req, self.steps = models, D, T, req, steps
        self.workers = workers
        self.known: dict[float, tuple[Array, Array] | None] = {}

    def ahead(self, *thetas: float | None) -> None:
        want = []
        for th in thetas:
            if th is not None and th not in self.known and th not in want:
                want.append(th)
        w = spare_workers(self.workers) if self.workers > 1 else 1
        want = want[:w]
        if len(want) < 2:
            return  # nothing to run side by side (or no core to spare): the serial probe at its turn
        def guarded(th):  # a probe the serial search might never ask must not raise where it would not
            try:
                return True, _attempt(self.models, self.D, th, self.T, self.req)
            except Exception:  # noqa: BLE001 - solved again at its turn, raising there if it is asked
                return False, None

        for th, (ok, got) in zip(want, fork_map(guarded, want, w)):
            if ok:
                self.known[th] = got

    def __call__(self, theta: float) -> tuple[Array, Array] | None:
        got = self.known.pop(theta) if theta in self.known else _attempt(self.models, self.D, theta, self.T,
                                                                         self.req)
        self.steps.append((float(theta), got is not None))
        return got


#: A check of the designed gain on one scenario plant outside the design set:
#: ``(passed, severity, reason)``; the failing scenario of largest severity
#: joins the design set.
ScenarioCheck = Callable[[ScenarioModel, Array, Array], tuple[bool, float, str]]


#: Factors by which binding_requirement relaxes the attenuation bound to say how far it is missed.
ATTENUATION_RELAX_FACTORS = (1.25, 1.5, 2.0, 4.0)

#: A requirement "removed" for the diagnosis: its bound times this.
REMOVED = 1e6


def binding_requirement(models: Sequence[ScenarioModel], D: Array, theta: float, T: float, req: Requirements,
                        steps: list) -> str:
    """Which requirement makes the design set infeasible at ``theta``, in physical units (one clause).

    Re-solves with one requirement removed at a time (the attenuation bound; the reference and
    voltage bounds), each answer checked like any other (:func:`_try`); if the attenuation bound
    binds, the smallest of ATTENUATION_RELAX_FACTORS that makes it feasible says by how much.
    Only run on the way to an InfeasibleError.
    """
    def feasible(r: Requirements) -> bool:
        return _try(models, D, theta, T, r, steps) is not None

    no_att = replace(req, gamma=req.gamma * REMOVED, gamma_ratio=None)
    no_amp = replace(req, r_max=req.r_max * REMOVED, v_max=req.v_max * REMOVED)
    att_ok, amp_ok = feasible(no_att), feasible(no_amp)
    if not att_ok and not amp_ok:
        if feasible(replace(no_att, r_max=no_amp.r_max, v_max=no_amp.v_max)):
            return ("the attenuation and amplitude requirements together are unattainable (each alone is not): "
                    "relax remote_design.attenuation_ratio or reference_limit / voltage_noise_margin")
        return ("the decay under delay switching itself fails on these scenario plants with one common "
                "Lyapunov function: the method, not a requirement, is what fails here")
    if att_ok and amp_ok:
        return ("the attenuation bound and the amplitude bounds each bind (without either a gain exists)"
                + _by_how_much(models, D, theta, T, req, steps) + ": relax remote_design.attenuation_ratio, "
                "or reference_limit / voltage_noise_margin")
    if not amp_ok:
        return ("the attenuation bound binds (without it a gain exists)"
                + _by_how_much(models, D, theta, T, req, steps) + ": relax remote_design.attenuation_ratio "
                "(attenuation_ratio_integral with the remote integrator)")
    return (f"the amplitude bounds |r| <= {np.max(req.r_max):.3g} V, |v| <= {np.min(req.v_max):.3g} V bind "
            "(without them a gain exists): relax remote_design.reference_limit or voltage_noise_margin")


def _by_how_much(models, D, theta, T, req: Requirements, steps: list) -> str:
    for k in ATTENUATION_RELAX_FACTORS:
        ratio = None if req.gamma_ratio is None else req.gamma_ratio * k
        if _try(models, D, theta, T, replace(req, gamma=req.gamma * k, gamma_ratio=ratio), steps) is not None:
            suggest = "" if ratio is None else f" (attenuation ratio {ratio:.3g})"
            return f", {k:g} x it ({req.gamma * k * 1e3:.3g} mm{suggest}) is attainable"
    return f", and not even {ATTENUATION_RELAX_FACTORS[-1]:g} x it is attainable"


def common_x_check(theta: float, T: float, req: Requirements, D: Array) -> ScenarioCheck:
    """The strictest scenario check: every design block holds on the plant with the design's own X."""

    def check(model: ScenarioModel, F: Array, X: Array) -> tuple[bool, float, str]:
        w = check_design([model], F, X, theta, T, req, D)
        bad = [k for k, v in w.items() if (v <= 0 if k == "amplitude" else v < -CHECK_EIG_TOL)]
        return not bad, -min(w.values()), ", ".join(bad)

    return check


def design_deployable(nominal: ScenarioModel, check_models: Sequence[ScenarioModel], T: float, req: Requirements,
                      theta_hi: float, *, theta_lo: float = 0.0, theta_floor: float | None = None,
                      tol: float = 2.0, rounds: int = 3,
                      D: Array | None = None, scenario_check: ScenarioCheck | None = None,
                      workers: int | None = None, lookahead: bool = True) -> DeployableResult:
    """Largest theta in [theta_floor, theta_hi] whose gain meets ``req`` on a scenario set found by constraint generation.

    Each round's search starts at the previous round's rate, else at
    ``theta_lo`` (the local loop's own rate, where the decay block is slack),
    else at ``theta_floor``.

    Round r: bisect theta on the current design set (each accepted solve passes
    :func:`check_design` there); then check the gain on ``check_models`` (the
    same independent check); if some fail, the worst joins the design set and
    the search repeats below the previous rate (a larger set only shrinks the
    feasible set).  ``scenario_check`` decides what "fails" means on a check
    plant; by default :func:`common_x_check` (every block with the design's X).
    ``common_x`` of the result counts the check plants on which the design's
    own certificates hold as well.  The check plants are split over ``workers``
    processes (default: the machine's cores; :func:`maglevctl.domain.parallel.fork_map`).
    With ``lookahead`` (and more than one worker) the search solves the rate it asks
    next side by side with its guess of the one after (:class:`_Probes`): the same
    probes, answers and result as without it, in less wall time where a core is free.

    Raises
    ------
    InfeasibleError
        If no rate meets the requirements even at theta_lo on the design set.
    """
    t_start = time.perf_counter()
    workers = default_workers() if workers is None else workers
    theta_floor = theta_lo if theta_floor is None else min(theta_floor, theta_lo)
    # Every probed rate is a lattice point (docs/method.md §4.2): the same rates on every machine.
    L = RateLattice(tol / DEPLOYABLE_LATTICE_DIVISIONS)
    theta_lo, theta_floor = L.floor(theta_lo), L.floor(theta_floor)
    D = state_scaling(nominal, None) if D is None else D
    models = [nominal]
    steps: list = []
    hi = L.floor(float(theta_hi))
    best = None
    r = 0
    failures: list[str] = []
    def after(base_: float, h_: float, failed_: float) -> float | None:
        """The bisection's next probe on (base_, h_), or None if it ends or the rate fails unsolved."""
        if not h_ - base_ > tol:
            return None
        m_ = L.mid(base_, h_)
        return m_ if m_ < failed_ else None

    for r in range(1, rounds + 2):
        lo, lo_sol = None, None
        h = hi
        failed = np.inf  # the lowest rate known to fail on this round's set
        probe = _Probes(models, D, T, req, steps, workers if lookahead else 1)
        # most solves are spent near the previous answer: probe it first
        start = best[0] if best is not None else None
        if start is not None:
            # side by side with the start: the first mid of the search from theta_lo, asked next if the start fails
            probe.ahead(start, after(theta_lo, h, start))
            got = probe(start)
            if got is not None:
                lo, lo_sol = start, got
            else:
                failed = start
        # Bisect on (base, h) before confirming base itself (the one lattice search, its floor taken as
        # passing): the mids are the same as after confirming it first, so the answer is too, and base
        # costs a solve only if no rate above it passes.  A mid at or above a rate that failed fails
        # without a solve (a rate that fails at theta fails above).

        def verdict(theta: float) -> Verdict:
            got = probe(theta) if theta < failed else None
            return Verdict(got is not None, answer=got)

        def ahead(mid: float, if_passes: float | None, if_fails: float | None) -> None:
            # side by side with mid: the probe after it if mid passes, else (at the last level above) the
            # one after it if mid fails; a wrong guess costs CPU only
            if mid < failed:
                nxt = if_passes if if_passes is not None and if_passes < failed else None
                probe.ahead(mid, nxt if nxt is not None else
                            (if_fails if if_fails is not None and if_fails < failed else None))

        base = lo if lo is not None else theta_lo
        while True:
            found = LatticeSearch(verdict, L).bracket(floor=base, floor_known=True, hi=h, cap=h, width=tol,
                                                      ahead=ahead)
            if found.at_lo is not None:
                lo, lo_sol = found.lo, found.at_lo
            if lo is not None:
                break
            got = probe(base)
            if got is not None:
                lo, lo_sol = base, got
                theta_lo = min(theta_lo, base)
                break
            if base <= theta_floor:
                names = ", ".join(m.scenario.name for m in models)
                raise InfeasibleError(
                    f"no remote gain meets remote_design's requirements (attenuation gamma <= {req.gamma * 1e3:.3g} mm, "
                    f"|r| <= {np.max(req.r_max):.3g} V, |v| <= {np.min(req.v_max):.3g} V) even at theta = {theta_floor:g} 1/s "
                    f"on the scenarios {names}: {binding_requirement(models, D, theta_floor, T, req, steps)}; "
                    "or set remote_design.deployable: false for the decay-rate design")
            h, base = base, theta_floor  # not even the local loop's rate: search down to the floor
        best = (lo, lo_sol)
        hi = L.floor(lo + tol)  # a larger scenario set cannot allow more
        F, X = lo_sol
        check = scenario_check if scenario_check is not None else common_x_check(lo, T, req, D)
        verdicts = fork_map(lambda cm: check(cm, F, X), check_models, workers)
        bad = [(severity, cm, reason) for cm, (ok, severity, reason) in zip(check_models, verdicts) if not ok]
        failures = [f"{cm.scenario.name} ({reason})" for _, cm, reason in bad]
        if not bad or r > rounds:
            break
        bad.sort(key=lambda b: -b[0])
        models = models + [bad[0][1]]
        # The next round's coordinates: the load-driven state magnitudes under the gain just found
        # (the first round's come from the caller's gain, often the far more aggressive decay-rate one).
        D = state_scaling(nominal, F)
    theta, (F, X) = best

    theta_cert = min(certified_decay(m.A, m.B, F, X, T) for m in models)
    # The smallest gamma of the binding scenario makes its bounded-real block singular; verify's
    # check needs it strictly definite, so the stored bound sits GAMMA_STORE_MARGIN above it.
    gamma = max(brl_gamma(m, d, X, F) for m in models for d in m.A) * (1.0 + GAMMA_STORE_MARGIN)
    amp = min(amplitudes(m, F, X, req) for m in models)
    common = sum(fork_map(lambda cm: passes(check_design([cm], F, X, theta, T, req, D)), check_models, workers))
    return DeployableResult(F=F, X=X, theta=float(theta), theta_certified=float(theta_cert), gamma=float(gamma),
                            amplitude_margin=float(amp), requirements=req, models=models, rounds=r,
                            checked=len(check_models), failures=failures, common_x=int(common), steps=steps, n_solves=len(steps),
                            solve_time_s=time.perf_counter() - t_start, check_models=list(check_models))
