"""A proven robust stability margin of the deployed loop over the spec's uncertainty box.

The loop is the output-feedback loop as it runs: the plant with its local
controllers at T0, lifted over the slow period with the delayed reference
switch, the remote gain acting on the runtime Kalman predictor's estimate (its
update with the previous period's known delay), under arbitrary switching of
the delay within the design's delays.  Its joint state ``z = (Psi, q)`` (the
true lifted state and the runtime controller's memory) moves by
``z+ = M(d; p) z``, where the parameters ``p`` enter only the plant.

**The box.**  ``p_i = p_i^nom (1 + sigma_i u_i)`` with ``sigma_i`` the spec's
relative standard deviation of parameter ``i`` and ``|u_i| <= k`` for every
``i`` at once (``k`` in standard deviations); an actuator's position
coordinate moves additively, ``p_i^nom + sigma u_i`` (``uncertainty.position``
[m]: the sensor rows ``J_i`` of ``A`` and ``C``), and the fast period is a
factor (``uncertainty.T0``: the plant is sampled at ``T0 (1 + sigma u)``, the
ZOH's exponent a ball, the controllers' coefficients fixed).  Parameters with
no spread stay at nominal and are listed (``fixed_at_nominal``).

**k_proven.**  One common quadratic Lyapunov function ``V(z) = |W z|^2`` (``W``
computed in floating point from the nominal loop, any way: it is only a
candidate) decreasing on ``M(d; p)`` for every delay ``d`` and every ``p`` in the
box proves stability under arbitrary delay switching for every plant of the
box.  The decrease ``W'W - M'W'W M > 0`` is proved with outward-rounded ball
arithmetic (python-flint's arb): on each sub-box the continuous plant matrices
are enclosed from the parameter balls, discretised by an enclosure of the
matrix exponential (``arb_mat.exp``), lifted over the period and closed with
the observer, all in ball arithmetic; the congruence ``Z'(.)Z`` with a float
``Z`` (which makes the matrix nearly diagonal; positive definiteness of ``Z'SZ``
for any ``Z`` implies that of ``S``) is then shown positive definite by
Gershgorin's theorem on the enclosure (or, when Gershgorin fails, by the scaled diagonal dominance of
``D S D`` for a positive diagonal ``D``: :func:`_scaled_dominance`).  When that *direct* enclosure fails,
the *mean-value* one is tried: ``K(p) = K(c) + sum_i (u_i - c_i) G_i`` with
every entry of ``G_i`` in a ball enclosure of ``dK/du_i`` over the sub-box
(forward-mode derivatives in balls, :mod:`maglevctl.certify.dual_balls`, and
the ZOH's derivative as a block of the exponential of
``[[T0 G, T0 dG], [0, T0 G]]``), expanded so that the first-order term is
formed before it is scaled by the ball ``u_i - c_i``.  A sub-box that fails
both is bisected along the parameter that widens the direct enclosure most,
up to a budget.  ``k`` is tried at the gate's value, then at the candidate's
first-order forecast, lowered by halves until a box is proved, then bisected
geometrically; a ``k`` at which ``V`` does not decrease in floating point at
the search's destabilising vertex (either sign) is skipped without a proof
attempt (no proof could succeed there).  The candidate is the one with the
largest forecast ``(1 - c) / max_d sum_i ||W dM/du_i W^-1||`` (``c`` the
nominal contraction; central differences: a choice, never a proof).

**k_proven by a parameter-dependent function.**  The parameters are constant in time, so the Lyapunov matrix
may depend on them: ``P(u) > 0`` and ``P(u) - M(d; u)' P(u) M(d; u) > 0`` for every delay and every ``u`` of
the box prove stability under arbitrary delay switching for every plant of the box.  When the common
function falls short of the gate, ``P(u) = W'Q(u)W`` is tried, ``Q(u) = I + sum_i u_i Q_i`` (affine) or with
``sum_{i<=j} u_i u_j Q_ij`` added (quadratic; when the spreads move only ``A`` and ``B``), the float ``Q_i``,
``Q_ij`` cancelling the first- and second-order terms at nominal by least squares over the delays; the
proof expands ``Y'Q(u)Y - K(u)'Q(u)K(u)`` about a box's centre with the slopes (affine: their own
mean-value form) or the second-order Taylor form of ``K`` (quadratic), ball second derivatives
(:class:`~maglevctl.certify.dual_balls.Dual2Ball`, the ZOH's by a four-block exponential), each coefficient
formed before its ball ``t_i`` or ``t_i t_j`` scales it (see :func:`_affine_S`, :func:`_quadratic_S`).

**k_unstable.**  The smallest ``k`` at which a search (directions of steepest
increase of the worst spectral radius over constant and periodic delay
sequences of length up to :data:`SEARCH_SEQUENCE_LENGTH`, bisected along each
direction) found a parameter vector whose loop is unstable under a periodic
delay sequence: a counterexample, reported with the vector and the sequence.

The model is built here from the spec (the platform's physics, the ZOH, the
lifting by its closed form), not by design-remote's code; the observer's
equations are read from the runtime controller
(:class:`maglevctl.domain.controllers.RemoteControllerState`) by probing it
with unit states (its maps ``q+ = Phi(d) q + Gamma(d) y``, as the doubles it
computes them in; the proof is for the loop with those matrices, every other
product is formed in balls).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from flint import arb, arb_mat, ctx
from scipy.linalg import expm

from scipy.linalg import block_diag, solve_discrete_lyapunov

from maglevctl.certify.dual_balls import Dual2Ball, DualBall, dual2_inputs, dual_inputs
from maglevctl.certify.estimator import estimator_coordinates
from maglevctl.domain.controllers import RemoteControllerState
from maglevctl.plant.model import platform_matrices
from maglevctl.plant.uncertainty import (
    OPTIONAL_ACTUATOR_PARAMETERS,
    optional_parameters,
    period_index,
    position_index,
    spreads,
    vector_base,
    vector_labels,
)
from maglevctl.domain.checks import CheckResult
from maglevctl.domain.design import Array, Design
from maglevctl.domain.spec import PlantSpec
from maglevctl.domain.spec.model import position_move_limit

__all__ = ["RobustMargin", "robust_margin", "robust_proof_check", "deployed_loops", "fast_loop", "build_loop",
           "measurement_maps", "vacuous_reason", "fixed_at_nominal", "ROBUST_REQUIRED_K", "affine_work"]

#: The default gate's requirement on ``k_proven`` (standard deviations of the spec's spreads).
ROBUST_REQUIRED_K = 1.0

#: Sub-boxes one proof attempt at one ``k`` may examine before giving up.
BOX_BUDGET = 2

#: The bisection's upper end is at most this multiple of the candidate's first-order forecast.
FORECAST_REACH = 1.6

#: Proof attempts of the (geometric) bisection on ``k`` once a box is proved.
K_BISECTIONS = 2

#: Factor by which ``k`` is lowered while no box is proved, and the smallest ``k`` tried.
K_DESCENT = 2.0
K_FLOOR = 1e-5

#: The bisection on ``k`` stops when ``k_unstable / k_proven`` is below this.
BRACKET_RATIO_TARGET = 1.25

#: Longest periodic delay sequence the instability search evaluates.
SEARCH_SEQUENCE_LENGTH = 3

#: Refinements of a search direction (sign of the gradient at the crossing point).
SEARCH_REFINEMENTS = 2

#: Seeded random vertex directions the search starts from besides the gradient's sign at nominal.
SEARCH_RANDOM_STARTS = 0
SEARCH_SEED = 0x0B5EA2C4

#: First k the search tries along a direction (then doubled up to k_max).
SEARCH_FIRST_K = 1.0 / 16

#: Relative accuracy of the bisection along a direction (k_unstable is its upper end).
SEARCH_TOLERANCE = 1e-2

#: Step in u of the central differences that forecast each candidate's reach (floating point, a choice only).
SLOPE_STEP = 1e-6

#: Rates at which the estimation error's Lyapunov equation is solved for the composed candidates (those
#: above the error's own spectral radius; relative ones are added, see RATE_FRACTIONS).
ERROR_RATES = (0.6,)

#: The mean-value form's work per sub-box grows as (moving parameters) x (joint dimension)^3 (two ball
#: products of the joint size per parameter and delay); above this (about 10 s per sub-box on the 2-core
#: machine) only the direct enclosure is used and the check says so.  The rig is 1.5e6, a jittered
#: hexagon 1.5e7, a 12-maglev polygon 1.7e8.
MEAN_VALUE_WORK_LIMIT = 3e7

#: Rates relative to a loop's own spectral radius rho also tried: rho + f (1 - rho) (candidates for any platform).
RATE_FRACTIONS = (0.25, 0.5)

#: Rates of the joint loop's Lyapunov equations in the estimator coordinates (candidates).
JOINT_RATES = (0.65, 0.7, 0.75, 0.8)

#: Candidates (best nominal contraction first) whose contraction is evaluated on the probe plants.
CANDIDATES_PROBED = 64

#: The affine parameter-dependent certificate (tried when the common function falls short of the gate): float
#: screen points per ``k`` (seeded random vertices, besides the search's direction of either sign), the
#: geometric bisections once a box is proved and the ratio at which they stop, the sub-boxes per bisection
#: step, the largest step of the descent's quadratic model (below 1: each failure lowers ``k``) and the cap on
#: steps.  Each whole-box attempt costs about 2 s on the rig (136 parameter pairs).
AFFINE_SCREEN_VERTICES = 8
AFFINE_SCREEN_SEED = 0x0AFF14
AFFINE_BISECTIONS = 2
AFFINE_RATIO_TARGET = 1.1
AFFINE_BOX_BUDGET = 2
AFFINE_MODEL_CAP = 0.9
AFFINE_STEPS = 24

#: Above this affine_work (pairs of moving parameters x dimension^3: the rig is 1.2e7, about 2 s per box on the
#: 2-core machine; a jittered hexagon 2.4e8) the affine certificate is not tried and the check says so.
AFFINE_WORK_LIMIT = 3e7

#: Candidates (besides the common one's W) on which an affine certificate is built and probed, by largest
#: first-order forecast, and the probe's k as a multiple of the common function's proved k (the k to beat).
AFFINE_CANDIDATES = 3
AFFINE_PROBE = 2.0

#: Conjugate-gradient stop (relative residual) and iteration cap of the affine function's least squares (floating
#: point: the terms are a candidate, so their accuracy is a choice; the normal equations are well conditioned,
#: ``1 - |lambda_i lambda_j|`` bounded away from 0 by the loops' spectral radii, and converge in tens of steps).
AFFINE_CG_TOLERANCE = 1e-10

#: Step in u of the central differences that give the quadratic certificate's second derivatives of M
#: (floating point: only the candidate Q_ij depend on it).
QUADRATIC_STEP = 1e-3

#: The quadratic function's search starts at this multiple of the affine probe's model root (the second-order
#: terms cancel what limits the affine function: on the rig it proves 2.3 and 6 times the affine root).
QUADRATIC_START = 2.0
AFFINE_CG_ITERATIONS = 500

#: Working precision of the ball arithmetic [bits].
ARB_PREC = 64

#: Largest ``k`` the search looks at: no factor may reach zero (``1 - sigma k > 0``).
MAX_FACTOR_SHRINK = 0.9

PARAMETERS = ("R", "L", "K1", "K2", "Q")


# --------------------------------------------------------------------------
# the parameterised plant


@dataclasses.dataclass(frozen=True)
class _Box:
    labels: list[str]
    nominal: Array  # nominal values, as_vector order of maglevctl.plant.uncertainty
    sigma: Array
    #: each entry's value at nominal: 1 for a factor, 0 for a position offset (the entry is base + sigma u)
    base: Array
    #: what never moves in the proof although the schema could move it (no spread): labels
    fixed_extra: list[str]


def _parameter_box(spec: PlantSpec) -> _Box:
    acts = spec.actuators
    extra = optional_parameters(spec)
    labels = vector_labels(spec)
    nominal = np.array([getattr(a, p) for p in PARAMETERS for a in acts] + [spec.platform.mass]
                       + [getattr(a, p) for p in extra for a in acts]
                       + ([a.position[c] for c in (0, 1) for a in acts] if position_index(spec) is not None
                          else [])
                       + ([spec.sampling.T0] if period_index(spec) is not None else []), dtype=float)
    names = [a.name for a in acts]
    absent = [f"{p}[{a}]" for p in OPTIONAL_ACTUATOR_PARAMETERS if p not in extra for a in names]
    if spec.platform.kind == "rigid" and position_index(spec) is None:
        absent += [f"{c}[{a}]" for c in ("x", "y") for a in names]
    if period_index(spec) is None:
        absent.append("T0")
    return _Box(labels, nominal, np.asarray(spreads(spec), dtype=float), vector_base(spec), absent)


def _period(spec: PlantSpec, T0: float, f: Sequence[Any], one: Any) -> Any:
    """The fast period the plant is sampled at: ``T0`` times the ``T0`` factor when it has a spread."""
    t = period_index(spec)
    return one * T0 if t is None else one * T0 * f[t]


def _sensor_rows(spec: PlantSpec, f: Sequence[Any], one: Any) -> list[list[Any]]:
    """The sensor map's rows ``J_i = [1, y_i, -x_i]`` (floats when the positions have no spread, else numbers
    of ``one``'s type with the offsets of ``f`` added)."""
    acts = spec.actuators
    p = position_index(spec)
    if p is None:
        return [[1.0, float(a.position[1]), -float(a.position[0])] for a in acts]
    n = len(acts)
    return [[1.0, one * float(a.position[1]) + f[p + n + i], -(one * float(a.position[0]) + f[p + i])]
            for i, a in enumerate(acts)]


def _output_entries(spec: PlantSpec, f: Sequence[Any], one: Any) -> list[list[Any]]:
    """The platform's output map ``C`` (rows ``K3_i J_i`` at z, alpha, beta) as numbers of ``one``'s type, with
    the factors and offsets of ``f`` (used when the geometry moves)."""
    acts = spec.actuators
    n = len(acts)
    k3 = _sensor_factors(spec, f, one)
    J = _sensor_rows(spec, f, one)
    zero = one * 0
    C = [[zero] * (n + 6) for _ in range(n)]
    for i in range(n):
        for c, col in enumerate((n, n + 2, n + 4)):
            C[i][col] = k3[i] * float(acts[i].K3) * J[i][c]
    return C


def _geometry_moves(spec: PlantSpec) -> bool:
    return position_index(spec) is not None


def _sensor_factors(spec: PlantSpec, f: Sequence[Any], one: Any) -> list[Any]:
    """The factors on each sensor gain K3 (1 where K3 has no spread), as numbers of ``one``'s type."""
    n = len(spec.actuators)
    if "K3" not in optional_parameters(spec):
        return [one] * n
    base = len(PARAMETERS) * n + 1
    return [one * f[base + i] for i in range(n)]


def _platform_entries(spec: PlantSpec, f: Sequence[Any], one: Any) -> tuple[list[list[Any]], list[list[Any]]]:
    """A and B of the platform (docs/method.md §2.2) as nested lists of numbers (float or arb).

    ``f`` are the parameter *factors* in as_vector order (mass after ``R, L, K1, K2, Q``; the position
    entries are offsets [m]); the nominal values are the spec's.  Same physics as
    :func:`maglevctl.plant.model.geometric_platform`, written for any number type.
    """
    acts = spec.actuators
    n = len(acts)
    zero = one * 0

    def par(p: str, i: int) -> Any:
        return one * getattr(acts[i], p) * f[PARAMETERS.index(p) * n + i]

    mf = f[len(PARAMETERS) * n]
    if spec.platform.kind == "single":
        R, L, K1, K2, Q = (par(p, 0) for p in PARAMETERS)
        m = one * spec.platform.mass * mf
        A = [[-R / L, zero, -Q / L], [zero, zero, one], [K1 / m, K2 / m, zero]]
        return A, [[one / L], [zero], [zero]]
    inr = spec.platform.inertia
    assert inr is not None
    J = _sensor_rows(spec, f, one)
    minv = [one / (one * spec.platform.mass * mf), one / (one * inr.Jxx * mf), one / (one * inr.Jyy * mf)]
    nx = n + 6
    A = [[zero] * nx for _ in range(nx)]
    B = [[zero] * n for _ in range(nx)]
    pos, vel = [n, n + 2, n + 4], [n + 1, n + 3, n + 5]
    for i in range(n):
        R, L, Q = par("R", i), par("L", i), par("Q", i)
        A[i][i] = -R / L
        for c, v in enumerate(vel):
            A[i][v] = -(Q / L) * J[i][c]
        B[i][i] = one / L
    for p, v in zip(pos, vel):
        A[p][v] = one
    for r in range(3):
        for i in range(n):
            A[vel[r]][i] = minv[r] * J[i][r] * par("K1", i)
        for c in range(3):
            s = zero
            for i in range(n):
                s = s + J[i][r] * par("K2", i) * J[i][c]
            A[vel[r]][pos[c]] = minv[r] * s
    return A, B


# --------------------------------------------------------------------------
# the deployed loop's fixed parts


@dataclasses.dataclass
class _Loop:
    """Everything of the deployed loop that does not move with the parameters (float)."""

    spec: PlantSpec
    box: _Box
    N: int
    T0: float
    delays: list[int]
    n_x: int
    n: int
    Ac: Array
    Bc: Array
    Cc: Array
    Dc: Array
    C: Array  # nominal plant output map (rows scaled by the K3 factors when K3 has a spread; rebuilt from the
    # moved geometry when the positions have one)
    # joint loop on the kept coordinates: M(d) = H Y(d) + K0(d), Y(d) = A*(d) Jp + B*(d) Er Jq
    H: dict[int, Array]
    K0: dict[int, Array]
    Jp: Array
    ErJq: Array
    fields: list[str]
    dim: int
    # H = Jp' + Gq C* with Gq the embedded Gamma (exact); the proof forms the product in balls
    Gq: dict[int, Array]
    C_star: Array

    @property
    def n_chi(self) -> int:
        return self.n_x + self.Ac.shape[0]


def _local_blocks(design: Design) -> tuple[Array, Array, Array, Array]:

    ctl = design.local
    n = len(ctl)
    n_c = sum(c.order for c in ctl)
    Ac = block_diag(*[c.A for c in ctl]).reshape(n_c, n_c)
    Bc = block_diag(*[c.B for c in ctl]).reshape(n_c, n)
    Cc = block_diag(*[c.C for c in ctl]).reshape(n, n_c)
    Dc = np.diag([float(c.D[0, 0]) for c in ctl])
    return Ac, Bc, Cc, Dc


def _runtime_maps(design: Design, delays: Sequence[int], n_psi: int, n_y: int
                  ) -> tuple[dict[int, Array], dict[int, Array], list[str], list[int]]:
    """``q+ = Phi(d) q + Gamma(d) y`` of the runtime controller's memory (probed with unit states)."""

    r, k = design.remote, design.kalman
    probe = RemoteControllerState(r, k)
    fields = [f.name for f in dataclasses.fields(probe) if isinstance(getattr(probe, f.name), np.ndarray)]
    sizes = [int(getattr(probe, f).size) for f in fields]
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    nq = int(offs[-1])
    Phi, Gam = {}, {}
    for d in delays:
        P_, G_ = np.zeros((nq, nq)), np.zeros((nq, n_y))
        for col in range(nq + n_y):
            z = np.zeros(nq)
            y = np.zeros(n_y)
            if col < nq:
                z[col] = 1.0
            else:
                y[col - nq] = 1.0
            st = RemoteControllerState(r, k, **{f: z[offs[i]:offs[i + 1]].copy() for i, f in enumerate(fields)})
            st.step(y, d)
            out = np.concatenate([np.asarray(getattr(st, f), dtype=float).ravel() for f in fields])
            if col < nq:
                P_[:, col] = out
            else:
                G_[:, col - nq] = out
        Phi[d], Gam[d] = P_, G_
    return Phi, Gam, fields, sizes


def build_loop(spec: PlantSpec, design: Design, delays: Sequence[int]) -> _Loop:
    """The deployed loop's fixed parts (everything that does not move with the parameters)."""
    box = _parameter_box(spec)
    Ac, Bc, Cc, Dc = _local_blocks(design)
    C = np.asarray(platform_matrices(spec).C, dtype=float)
    n, n_x = C.shape
    n_chi = n_x + Ac.shape[0]
    n_psi = n_chi + n
    delays = sorted(int(d) for d in delays)
    Phi, Gam, fields, sizes = _runtime_maps(design, delays, n_psi, n)
    C_star = np.hstack([C, np.zeros((n, n_psi - n_x))])
    nq = sum(sizes)
    # Runtime fields nothing depends on (the integrator without integral action) are outputs, not
    # states of the loop: dropped (their columns are zero outside their own rows).
    r_idx = fields.index("r_prev")
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    keep_q: list[int] = []
    kept: list[str] = []
    for i, f in enumerate(fields):
        cols = list(range(offs[i], offs[i + 1]))
        others = [j for j in range(nq) if j not in cols]
        feeds = f == "r_prev" or any(np.any(Phi[d][np.ix_(others, cols)]) for d in delays)
        if feeds:
            keep_q += cols
            kept.append(f)
    kq = np.array(keep_q, dtype=int)
    nk = len(kq)
    dim = n_psi + nk
    Jp = np.hstack([np.eye(n_psi), np.zeros((n_psi, nk))])
    Jq = np.hstack([np.zeros((nk, n_psi)), np.eye(nk)])
    Er = np.zeros((n, nk))
    r_cols = list(range(offs[r_idx], offs[r_idx + 1]))
    for a, c in enumerate(r_cols):
        Er[a, keep_q.index(c)] = 1.0
    H, K0, Gq = {}, {}, {}
    for d in delays:
        Phk = Phi[d][np.ix_(kq, kq)]
        Gk = Gam[d][kq, :]
        H[d] = Jp.T + Jq.T @ Gk @ C_star
        K0[d] = Jq.T @ Phk @ Jq  # an embedding of the probed matrix: exact
        Gq[d] = Jq.T @ Gk  # an embedding: exact
    return _Loop(spec, box, spec.sampling.N, float(spec.sampling.T0), delays, n_x, n, Ac, Bc, Cc, Dc, C, H, K0,
                 Jp, Er @ Jq, kept, dim, Gq, C_star)


# --------------------------------------------------------------------------
# the loop at a parameter point (floating point)


def fast_loop(loop: _Loop, factors: Array) -> tuple[Array, Array, Array]:
    """``(A, A0, B0)`` at one parameter vector: the continuous plant matrix and the fast-rate closed loop
    of plant and local controllers (``chi+ = A0 chi + B0 r``), in floating point."""
    A_l, B_l = _platform_entries(loop.spec, list(factors), 1.0)
    A, B = np.array(A_l, dtype=float), np.array(B_l, dtype=float)
    n_x, n = loop.n_x, loop.n
    T0 = _period(loop.spec, loop.T0, list(factors), 1.0)
    big = np.zeros((n_x + n, n_x + n))
    big[:n_x, :n_x], big[:n_x, n_x:] = A * T0, B * T0
    E = expm(big)
    Ad, Bd = E[:n_x, :n_x], E[:n_x, n_x:]
    C = _float_output_map(loop, factors)
    A0 = np.block([[Ad - Bd @ loop.Dc @ C, Bd @ loop.Cc], [-loop.Bc @ C, loop.Ac]])
    B0 = np.vstack([Bd @ loop.Dc, loop.Bc])
    return A, A0, B0


def _float_output_map(loop: _Loop, factors: Array) -> Array:
    """The plant's output map at one parameter vector (floating point): the nominal one with its rows scaled
    by the K3 factors, or rebuilt from the moved geometry when the positions have a spread."""
    if _geometry_moves(loop.spec):
        return np.array(_output_entries(loop.spec, list(factors), 1.0), dtype=float)
    return np.array(_sensor_factors(loop.spec, list(factors), 1.0), dtype=float)[:, None] * loop.C


def _star(loop: _Loop, C: Array) -> Array:
    """``C* = [C, 0]`` on the lifted state Psi."""
    return np.hstack([C, np.zeros((loop.n, loop.C_star.shape[1] - loop.n_x))])


def measurement_maps(loop: _Loop, factors: Array) -> dict[int, Array]:
    """``H(d) = Jp' + Gq(d) C*(p)``: the joint state after a period from the true lifted state (the runtime
    controller reads ``y = C*(p) Psi``, with the true sensor gains and the true geometry)."""
    if _geometry_moves(loop.spec):
        C_star = _star(loop, _float_output_map(loop, factors))
        return {d: loop.Jp.T + loop.Gq[d] @ C_star for d in loop.delays}
    k3 = np.array(_sensor_factors(loop.spec, list(factors), 1.0), dtype=float)
    if np.all(k3 == 1.0):
        return dict(loop.H)
    return {d: loop.Jp.T + loop.Gq[d] @ (k3[:, None] * loop.C_star) for d in loop.delays}


def _lifted_float(loop: _Loop, factors: Array, fast: tuple[Array, Array, Array] | None = None
                  ) -> tuple[dict[int, Array], dict[int, Array]]:
    _, A0, B0 = fast_loop(loop, factors) if fast is None else fast
    n = loop.n
    N = loop.N
    pw = [np.eye(A0.shape[0])]
    for _ in range(N):
        pw.append(A0 @ pw[-1])
    n_chi = A0.shape[0]
    As, Bs = {}, {}
    for d in loop.delays:
        prev = sum((pw[N - 1 - j] @ B0 for j in range(d)), np.zeros_like(B0))
        new = sum((pw[N - 1 - j] @ B0 for j in range(d, N)), np.zeros_like(B0))
        As[d] = np.block([[pw[N], prev], [np.zeros((n, n_chi + n))]])
        Bs[d] = np.vstack([new, np.eye(n)])
    return As, Bs


def deployed_loops(loop: _Loop, factors: Array, fast: tuple[Array, Array, Array] | None = None,
                   H: dict[int, Array] | None = None) -> dict[int, Array]:
    """The joint matrices ``M(d)`` of the deployed loop at one parameter vector (factors); ``fast`` and ``H``
    are :func:`fast_loop`'s and :func:`measurement_maps`' results at those factors, if the caller has them."""
    As, Bs = _lifted_float(loop, factors, fast)
    H = measurement_maps(loop, factors) if H is None else H
    return {d: H[d] @ (As[d] @ loop.Jp + Bs[d] @ loop.ErJq) + loop.K0[d] for d in loop.delays}


def _sequences(delays: Sequence[int], length: int) -> list[tuple[int, ...]]:
    """Periodic delay sequences up to ``length``, one per rotation class (primitive words only)."""
    out: list[tuple[int, ...]] = []
    for k in range(1, length + 1):
        for w in itertools.product(delays, repeat=k):
            if any(w[i:] + w[:i] < w for i in range(1, k)):
                continue
            if k > 1 and any(k % p == 0 and w == w[:p] * (k // p) for p in range(1, k)):
                continue
            out.append(w)
    return out


def _worst_growth(M: dict[int, Array], seqs: Sequence[tuple[int, ...]]) -> tuple[float, tuple[int, ...]]:
    """Largest ``rho(M(w_k) ... M(w_1))^(1/k)`` over the sequences, and its sequence."""
    best, arg = -1.0, seqs[0]
    for w in seqs:
        prod = M[w[0]]
        for d in w[1:]:
            prod = M[d] @ prod
        g = float(np.max(np.abs(np.linalg.eigvals(prod)))) ** (1.0 / len(w))
        if g > best:
            best, arg = g, w
    return best, arg


# --------------------------------------------------------------------------
# k_unstable: the search


def _factors(loop: _Loop, u: Array) -> Array:
    return loop.box.base + loop.box.sigma * u


def _search_unstable(loop: _Loop, k_max: float) -> dict[str, Any] | None:
    """The smallest ``k`` found at which some parameter vector with ``|u|_inf = k`` is unstable."""
    moving = np.flatnonzero(loop.box.sigma > 0)
    seqs = _sequences(loop.delays, 2)
    m = len(loop.box.sigma)
    evals = [0]

    def growth(u: Array) -> tuple[float, tuple[int, ...]]:
        evals[0] += 1
        return _worst_growth(deployed_loops(loop, _factors(loop, u)), seqs)

    def gradient(u: Array, h: float) -> Array:
        g0 = growth(u)[0]
        g = np.zeros(m)
        for i in moving:
            e = u.copy()
            e[i] += h
            g[i] = (growth(e)[0] - g0) / h
        return g

    def crossing(s: Array) -> float | None:
        """Smallest t in (0, k_max] with growth(t s) >= 1 found by doubling from SEARCH_FIRST_K, then
        bisection; None if none."""
        lo, hi = 0.0, None
        t = min(SEARCH_FIRST_K, k_max)
        while True:
            if growth(t * s)[0] >= 1.0:
                hi = t
                break
            if t >= k_max:
                return None
            lo, t = t, min(2.0 * t, k_max)
        while hi - lo > SEARCH_TOLERANCE * hi:
            mid = 0.5 * (lo + hi)
            if growth(mid * s)[0] >= 1.0:
                hi = mid
            else:
                lo = mid
        return hi

    best: dict[str, Any] | None = None
    g = gradient(np.zeros(m), 1e-3)
    rng = np.random.default_rng(np.random.SeedSequence([SEARCH_SEED, m]))
    starts = [np.sign(g)] + [np.sign(rng.standard_normal(m)) for _ in range(SEARCH_RANDOM_STARTS)]
    tried: set[tuple[float, ...]] = set()
    for s0 in starts:
        s = s0.copy()
        s[loop.box.sigma == 0] = 0.0
        s[s == 0] = 1.0 * (loop.box.sigma[s == 0] > 0)
        for _ in range(SEARCH_REFINEMENTS + 1):
            key = tuple(s)
            if key in tried:
                break
            tried.add(key)
            t = crossing(s)
            if t is None:
                break
            if best is None or t < best["k"]:
                best = {"k": t, "u": t * s, "direction": s.copy()}
            gs = gradient(t * s, 1e-3 * max(t, 1e-3))
            s = np.where(np.abs(gs) > 0, np.sign(gs), s)
            s[loop.box.sigma == 0] = 0.0
    if best is not None:
        gval, seq = _worst_growth(deployed_loops(loop, _factors(loop, best["u"])),
                                  _sequences(loop.delays, SEARCH_SEQUENCE_LENGTH))
        best.update(growth=gval, sequence=list(seq), evaluations=evals[0])
    return best


# --------------------------------------------------------------------------
# k_proven: the ball-arithmetic proof


def _arb_mat(A: Array) -> arb_mat:
    return arb_mat([[float(x) for x in row] for row in np.asarray(A, dtype=float)])


@dataclasses.dataclass
class _Certificate:
    """The Lyapunov candidate and the fixed parts of the proof, in ball arithmetic."""

    W: Array
    Z: dict[int, Array]
    # K(d) = Lw(d) X(d) + C0(d); X(d) = A0^N Ga(d) + S_prev(d) Gb(d) + S_new(d) Gc(d)
    Lw: dict[int, arb_mat]
    C0: dict[int, arb_mat]
    Ga: dict[int, arb_mat]
    Gb: dict[int, arb_mat]
    Gc: dict[int, arb_mat]
    D0: dict[int, arb_mat]
    contraction: float
    how: str
    #: W and the congruences Z(d) in balls, for the parts that move with the sensor gains (K3 with a spread)
    Wa: arb_mat
    Za: dict[int, arb_mat]


def _max_norm(W: Array, mats: Sequence[Array]) -> float:
    Wi = np.linalg.inv(W)
    return max(float(np.linalg.norm(W @ A @ Wi, 2)) for A in mats)


def _radius(A: Array) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _rates(fixed: Sequence[float], radius: float) -> list[float]:
    """The rates of a family of Lyapunov equations for a loop of spectral radius ``radius``: the fixed ones
    above it, and ``radius + f (1 - radius)`` for ``f`` in :data:`RATE_FRACTIONS` (so that a loop slower
    than the fixed rates still gets candidates)."""
    out = [r for r in fixed if r > radius]
    for f in RATE_FRACTIONS:
        r = radius + f * (1.0 - radius)
        if r < 1.0 and all(abs(r - q) > 0.01 for q in out):
            out.append(float(r))
    return out


def _composed_candidates(loop: _Loop, design: Design, M: dict[int, Array]) -> list[tuple[Array, str]]:
    """``W = chol(diag(X^-1, kappa P_e, mu I)) T`` in the estimator coordinates ``T`` = (xi, e, delta)
    (:func:`maglevctl.certify.estimator.estimator_coordinates`), weights from a scan on powers of 2."""


    r = design.remote
    assert r is not None
    n_psi = loop.n_chi + loop.n
    sizes = {"psi_hat": n_psi, "r_prev": loop.n, "s": r.integrator_map.shape[0]}
    C_star = np.hstack([loop.C, np.zeros((loop.n, n_psi - loop.n_x))])
    coords = estimator_coordinates(r, C_star, loop.fields, [sizes[f] for f in loop.fields])
    if coords is None:
        return []
    T, n_e = coords
    Ti = np.linalg.inv(T)
    Mt = [T @ A @ Ti for A in M.values()]
    n_xi = r.X.shape[0]
    n_d = loop.dim - n_xi - n_e
    P1 = np.linalg.inv(np.asarray(r.X, dtype=float))
    P1 = 0.5 * (P1 + P1.T)
    P1 = P1 / np.linalg.norm(P1, 2)
    L1 = np.linalg.cholesky(P1).T
    E = [A[n_xi:n_xi + n_e, n_xi:n_xi + n_e] for A in Mt]
    out = []
    for rho in _rates(ERROR_RATES, max(_radius(A) for A in E)):
        try:
            P2 = sum(solve_discrete_lyapunov((A / rho).T, np.eye(n_e)) for A in E)
            L2 = np.linalg.cholesky(0.5 * (P2 + P2.T) / np.linalg.norm(P2, 2)).T
        except (np.linalg.LinAlgError, ValueError):
            continue

        def W_of(lk: int, lm: int) -> Array:
            Wt = np.zeros((loop.dim, loop.dim))
            Wt[:n_xi, :n_xi] = L1
            Wt[n_xi:n_xi + n_e, n_xi:n_xi + n_e] = 2.0 ** (lk / 2) * L2
            Wt[n_xi + n_e:, n_xi + n_e:] = 2.0 ** (lm / 2) * np.eye(n_d)
            return Wt

        def val(lk: int, lm: int) -> float:
            return _max_norm(W_of(lk, lm), Mt)

        for a in range(-12, 73, 4):
            for b in (a, a + 8):
                W = W_of(a, b)
                out.append((W @ T, f"chol(diag(X^-1, 2^{a} P_e({rho:.3g}), 2^{b} I)) in the estimator coordinates "
                                   f"(xi, e, delta)"))
        # Lyapunov equations of the joint loop in those coordinates at unit weights: they couple xi and e,
        # which the block-diagonal ones cannot, and so lose less of their decrease when the plant moves
        W1 = W_of(0, 0) @ T
        W1i = np.linalg.inv(W1)
        Mw = [W1 @ A @ W1i for A in M.values()]
        for rate in _rates(JOINT_RATES, max(_radius(A) for A in M.values())):
            try:
                P = sum(solve_discrete_lyapunov((A / rate).T, np.eye(loop.dim)) for A in Mw)
                L = np.linalg.cholesky(0.5 * (P + P.T)).T
            except (np.linalg.LinAlgError, ValueError):
                continue
            out.append((L @ W1, f"sum of discrete Lyapunov equations at {rate:.3g} in the estimator coordinates "
                                f"(xi, e, delta) scaled by chol(diag(X^-1, P_e({rho:.3g}), I))"))
    return out


def _slopes_float(loop: _Loop) -> list[dict[int, Array]]:
    """``dM(d)/du_i`` at nominal for every moving parameter, by central differences (floating point: only
    for choosing the candidate and the first ``k`` to try)."""
    m = len(loop.box.sigma)
    out = []
    for i in np.flatnonzero(loop.box.sigma > 0):
        e = np.zeros(m)
        e[i] = SLOPE_STEP
        Mp, Mm = deployed_loops(loop, _factors(loop, e)), deployed_loops(loop, _factors(loop, -e))
        out.append({d: (Mp[d] - Mm[d]) / (2 * SLOPE_STEP) for d in loop.delays})
    return out


def _first_order_k(W: Array, M: dict[int, Array], slopes: Sequence[dict[int, Array]], beat: float = -np.inf
                   ) -> tuple[float, float]:
    """``(c, k1)``: the contraction ``c = max_d ||W M(d) W^-1||`` and the first-order estimate
    ``k1 = (1 - c) / max_d sum_i ||W dM(d)/du_i W^-1||`` of the ``k`` the mean-value form can reach with W
    (floating point: a forecast, not a proof).

    ``beat``: the caller only needs ``k1`` if it is above this; the sums stop as soon as a partial sum shows
    it is not (``k1`` is then returned as ``-inf``).  The sums run in the same order either way, so a ``k1``
    that is returned has the same bits as without ``beat`` (a float sum of non-negative terms never
    decreases, so ``(1 - c) / partial <= beat`` implies ``k1 <= beat``)."""
    Wi = np.linalg.inv(W)
    c = max(float(np.linalg.norm(W @ A @ Wi, 2)) for A in M.values())
    if c >= 1.0:
        return c, 0.0
    sens = 0.0
    for d in M:
        total = 0.0
        for s in slopes:
            total += float(np.linalg.norm(W @ s[d] @ Wi, 2))
            if total > 0 and (1.0 - c) / total <= beat:
                return c, -np.inf
        sens = max(sens, total)
    return c, (1.0 - c) / sens if sens > 0 else np.inf


def _candidate_list(loop: _Loop, design: Design, M: dict[int, Array]) -> list[tuple[Array, str]]:
    """Every float candidate ``W`` of the families (composed, joint-loop and plain Lyapunov equations)."""
    mats = list(M.values())
    dim = mats[0].shape[0]
    cands = _composed_candidates(loop, design, M)
    for rho in (0.97, 0.8, 0.6):
        try:
            P = sum(solve_discrete_lyapunov((B / rho).T, np.eye(dim)) for B in mats)
            cands.append((np.linalg.cholesky(0.5 * (P + P.T)).T, f"sum of discrete Lyapunov equations at {rho}"))
        except (np.linalg.LinAlgError, ValueError):
            continue
    return cands


def _lyapunov_candidate(loop: _Loop, design: Design, M: dict[int, Array], slopes: Sequence[dict[int, Array]]
                        ) -> tuple[Array, str, float]:
    """A float W (V = |W z|^2) and its forecast ``k1``: among a few families of candidates, the one whose
    first-order forecast :func:`_first_order_k` is largest (the nominal contraction alone when nothing
    moves)."""

    mats = list(M.values())
    dim = mats[0].shape[0]
    cands = _candidate_list(loop, design, M)
    if not cands:
        # no candidate exists when some delay's loop is not Schur stable on its own (a mean-square or
        # delay-dependent design may have one): the identity, whose contraction then proves nothing
        return np.eye(dim), "the identity (no Lyapunov candidate: some delay's loop is not stable on its own)", 0.0
    nominal = [_max_norm(W, mats) for W, _ in cands]
    # the forecast only for the candidates that contract best at nominal
    short = sorted(range(len(cands)), key=lambda i: nominal[i])[:CANDIDATES_PROBED]
    if not slopes:
        return cands[short[0]][0], cands[short[0]][1], 0.0
    best, score = short[0], -1.0
    for i in short:
        if nominal[i] >= 1.0:
            continue
        k1 = _first_order_k(cands[i][0], M, slopes, beat=score)[1]
        if k1 > score:
            best, score = i, k1
    return cands[best][0], cands[best][1], max(score, 0.0)


def _certificate(loop: _Loop, W: Array, how: str) -> _Certificate:
    M = deployed_loops(loop, loop.box.base)
    Wi = np.linalg.inv(W)
    n_chi, n = loop.n_chi, loop.n
    Pchi = np.hstack([np.eye(n_chi), np.zeros((n_chi, n))])  # chi from Psi
    Pr = np.hstack([np.zeros((n, n_chi)), np.eye(n)])  # r_{k-1} from Psi
    Wa = _arb_mat(W)
    Z, Lw, C0, Ga, Gb, Gc, D0 = {}, {}, {}, {}, {}, {}, {}
    worst = 0.0
    for d in loop.delays:
        G = W @ M[d] @ Wi
        worst = max(worst, float(np.linalg.norm(G, 2)))
        S = np.eye(loop.dim) - G.T @ G
        _, U = np.linalg.eigh(0.5 * (S + S.T))
        Z[d] = Wi @ U
        Za = _arb_mat(Z[d])
        # Y(d) = A*(d) Jp + B*(d) Er Jq with A* = Pchi' (A0^N Pchi + S_prev Pr), B* = Pchi' S_new + Pr'
        # H = Jp' + Gq C*, products in balls (Jp' Pchi', C* Pchi', Pr' Er Jq are selections: exact)
        Lw[d], C0[d] = _measured_parts(loop, d, Wa, Za, _arb_mat(loop.C_star))
        Ga[d] = _arb_mat(Pchi @ loop.Jp) * Za
        Gb[d] = _arb_mat(Pr @ loop.Jp) * Za
        Gc[d] = _arb_mat(loop.ErJq) * Za
        WZ = Wa * Za
        D0[d] = WZ.transpose() * WZ
    return _Certificate(W, Z, Lw, C0, Ga, Gb, Gc, D0, worst, how, Wa,
                        {d: _arb_mat(Z[d]) for d in loop.delays})


def _measured_parts(loop: _Loop, d: int, Wa: arb_mat, Za: arb_mat, C_star: arb_mat, constant: bool = True
                    ) -> tuple[arb_mat, arb_mat]:
    """``Lw(d) = W H Pchi'`` and ``C0(d) = W (H Pr' Er Jq + K0(d)) Z(d)`` with ``H = Jp' + Gq(d) C*`` (balls;
    ``C*`` the true measurement map: the nominal one, or enclosed over a sub-box when K3 moves).  With
    ``constant=False`` the parts without ``Jp'`` and ``K0`` (their derivative along a slope ``C*``)."""
    n_chi, n = loop.n_chi, loop.n
    Pchi = np.hstack([np.eye(n_chi), np.zeros((n_chi, n))])
    Pr = np.hstack([np.zeros((n, n_chi)), np.eye(n)])
    Ha = _arb_mat(loop.Gq[d]) * C_star
    if constant:
        Ha = _arb_mat(loop.Jp.T) + Ha
    C0 = Ha * _arb_mat(Pr.T @ loop.ErJq)
    if constant:
        C0 = C0 + _arb_mat(loop.K0[d])
    return Wa * (Ha * _arb_mat(Pchi.T)), Wa * C0 * Za


def _scaled_rows(M: Array, k: Sequence[Any]) -> arb_mat:
    """``diag(k) M`` with ``k`` balls (exact float ``M``)."""
    return arb_mat([[k[i] * arb(float(M[i, j])) for j in range(M.shape[1])] for i in range(M.shape[0])])


def _ball(lo: float, hi: float) -> arb:
    return arb(lo).union(arb(hi))


def _box_factors(loop: _Loop, lo: Array, hi: Array) -> list[arb]:
    return [arb(float(c)) + arb(float(s)) * _ball(float(a), float(b))
            for c, s, a, b in zip(loop.box.base, loop.box.sigma, lo, hi)]


def _ball_output_map(loop: _Loop, f: Sequence[Any]) -> arb_mat:
    """The measured output map ``C`` over the parameter balls ``f`` (arb)."""
    if _geometry_moves(loop.spec):
        return arb_mat(_output_entries(loop.spec, f, arb(1)))
    return _scaled_rows(loop.C, _sensor_factors(loop.spec, f, arb(1)))


def _ball_star(loop: _Loop, C: arb_mat) -> arb_mat:
    """``[C, 0]`` in balls (the zero columns exact)."""
    z = arb(0)
    width = loop.C_star.shape[1]
    return arb_mat([[C[i, j] if j < loop.n_x else z for j in range(width)] for i in range(loop.n)])


@dataclasses.dataclass
class _Fast:
    """The fast loop over a box (balls): the ZOH pair, the measured C, ``A0``, ``B0`` and ``T0 [A B; 0 0]``."""

    Ad: arb_mat
    Bd: arb_mat
    Cm: arb_mat
    A0: arb_mat
    B0: arb_mat
    big: list[list[arb]]


def _fast_blocks(loop: _Loop, TL: arb_mat, TR: arb_mat, BL: arb_mat, top: arb_mat, constant: bool
                 ) -> tuple[arb_mat, arb_mat]:
    """``A0 = [[TL, TR], [BL, Ac]]`` and ``B0 = [[top], [Bc]]`` (``Ac``, ``Bc`` replaced by zeros for a
    derivative: ``constant=False``)."""
    n_x, nc, n = loop.n_x, loop.Ac.shape[0], loop.n
    z = arb(0)
    A0 = arb_mat([[TL[i, j] for j in range(n_x)] + [TR[i, j] for j in range(nc)] for i in range(n_x)]
                 + [[BL[i, j] for j in range(n_x)]
                    + [arb(float(loop.Ac[i, j])) if constant else z for j in range(nc)] for i in range(nc)])
    B0 = arb_mat([[top[i, j] for j in range(n)] for i in range(n_x)]
                 + [[arb(float(loop.Bc[i, j])) if constant else z for j in range(n)] for i in range(nc)])
    return A0, B0


def _block(E: arb_mat, r0: int, r1: int, c0: int, c1: int) -> arb_mat:
    return arb_mat([[E[i, j] for j in range(c0, c1)] for i in range(r0, r1)])


def _enclosed_fast(loop: _Loop, f: Sequence[Any]) -> _Fast:
    """The fast loop of plant and local controllers enclosed over the parameter balls ``f`` (factors:
    arb, or :class:`DualBall` whose values are used)."""
    vals = [x.v if isinstance(x, DualBall) else x for x in f]
    A_l, B_l = _platform_entries(loop.spec, vals, arb(1))
    n_x, n = loop.n_x, loop.n
    T0 = arb(loop.T0) if period_index(loop.spec) is None else _period(loop.spec, loop.T0, vals, arb(1))
    big = [[arb(0)] * (n_x + n) for _ in range(n_x + n)]
    for i in range(n_x):
        for j in range(n_x):
            big[i][j] = A_l[i][j] * T0
        for j in range(n):
            big[i][n_x + j] = B_l[i][j] * T0
    E = arb_mat(big).exp()
    Ad, Bd = _block(E, 0, n_x, 0, n_x), _block(E, 0, n_x, n_x, n_x + n)
    Cm, Dc = _ball_output_map(loop, vals), _arb_mat(loop.Dc)
    A0, B0 = _fast_blocks(loop, Ad - Bd * Dc * Cm, Bd * _arb_mat(loop.Cc), _arb_mat(-loop.Bc) * Cm, Bd * Dc, True)
    return _Fast(Ad, Bd, Cm, A0, B0, big)


def _lift(loop: _Loop, A0: arb_mat, B0: arb_mat) -> tuple[arb_mat, dict[int, arb_mat], dict[int, arb_mat],
                                                          list[arb_mat], list[arb_mat]]:
    """``A0^N``, ``S_prev(d)``, ``S_new(d)`` (sums of ``A0^(N-1-j) B0``), and the powers ``A0^k`` (k = 1..N,
    index k) and terms ``A0^j B0`` (j = 0..N-1) they are made of."""
    N = loop.N
    pw = [A0, A0]  # pw[k] = A0^k for k >= 1 (pw[0] unused)
    for _ in range(N - 1):
        pw.append(A0 * pw[-1])
    terms = [B0]
    for _ in range(N - 1):
        terms.append(A0 * terms[-1])
    return (pw[N], *_delay_sums(loop, terms, arb_mat(A0.nrows(), loop.n)), pw, terms)


def _delay_sums(loop: _Loop, terms: Sequence[arb_mat], zero: arb_mat
                ) -> tuple[dict[int, arb_mat], dict[int, arb_mat]]:
    """``S_prev(d) = sum_{j<d} terms[N-1-j]`` and ``S_new(d) = sum_{j>=d} terms[N-1-j]``."""
    N = loop.N
    S_prev, S_new = {}, {}
    for d in loop.delays:
        sp, sn = zero, zero
        for j in range(N):
            if j < d:
                sp = sp + terms[N - 1 - j]
            else:
                sn = sn + terms[N - 1 - j]
        S_prev[d], S_new[d] = sp, sn
    return S_prev, S_new


def _enclosed_lifting(loop: _Loop, lo: Array, hi: Array, f: list[arb] | None = None
                      ) -> tuple[arb_mat, dict[int, arb_mat], dict[int, arb_mat]]:
    """Enclosures of A0^N and of S_prev(d), S_new(d) (sums of A0^(N-1-j) B0) over the sub-box of u
    (``f``: the sub-box's factor balls, if the caller has them already)."""
    f = _box_factors(loop, lo, hi) if f is None else f
    fast = _enclosed_fast(loop, f)
    AN, S_prev, S_new, _, _ = _lift(loop, fast.A0, fast.B0)
    return AN, S_prev, S_new


@dataclasses.dataclass
class _Slope:
    """Enclosures over a box of the derivatives with respect to one ``u_i`` (the mean-value form's slopes)."""

    AN: arb_mat
    S_prev: dict[int, arb_mat]
    S_new: dict[int, arb_mat]
    C_star: arb_mat | None  # d C*/d u_i (exact rows) when u_i is a sensor gain, else None
    #: what they are made of (for the second derivatives): dA0, dB0, d(A0^k) (index k = 1..N; index 0 unused)
    #: and d(A0^j B0) (j = 0..N-1)
    dA0: arb_mat | None = None
    dB0: arb_mat | None = None
    dpw: list[arb_mat] | None = None
    dterms: list[arb_mat] | None = None


def _lifting_slopes(loop: _Loop, f: Sequence[DualBall], moving: Sequence[int], fast: _Fast,
                    pw: Sequence[arb_mat], terms: Sequence[arb_mat]) -> dict[int, _Slope]:
    """For every moving parameter, the derivatives of ``A0^N``, ``S_prev(d)``, ``S_new(d)`` enclosed over the
    box: the ZOH's by the exponential of ``[[T0 G, T0 dG], [0, T0 G]]`` (its upper right block is the
    derivative of ``exp(T0 G)``, ``G = [A B; 0 0]``), the rest by the product rule, all in balls with the
    parameters' balls (``f``: factors with their slopes ``sigma_i``) and the box's own enclosures."""
    n_x, n = loop.n_x, loop.n
    s = n_x + n
    N = loop.N
    A_l, B_l = _platform_entries(loop.spec, f, DualBall(arb(1)))
    k3 = _sensor_factors(loop.spec, f, DualBall(arb(1)))
    k3_moves = "K3" in optional_parameters(loop.spec)
    geometry = _geometry_moves(loop.spec)
    C_dual = _output_entries(loop.spec, f, DualBall(arb(1))) if geometry else None
    T0 = arb(loop.T0)
    # with a T0 spread the exponent T0 (1 + sigma u) G moves with u too: its slope is d(T0 G)/du_i
    T0_dual = None if period_index(loop.spec) is None else _period(loop.spec, loop.T0, f, DualBall(arb(1)))
    Dc = _arb_mat(loop.Dc)
    out = {}
    for q, i in enumerate(moving):
        big = [[arb(0)] * (2 * s) for _ in range(2 * s)]
        for a in range(s):
            for b in range(s):
                big[a][b] = big[s + a][s + b] = fast.big[a][b]
        for a in range(n_x):
            for b in range(n_x):
                big[a][s + b] = A_l[a][b].grad(q) * T0 if T0_dual is None else (A_l[a][b] * T0_dual).grad(q)
            for b in range(n):
                big[a][s + n_x + b] = (B_l[a][b].grad(q) * T0 if T0_dual is None
                                       else (B_l[a][b] * T0_dual).grad(q))
        E = arb_mat(big).exp()
        dAd, dBd = _block(E, 0, n_x, s, s + n_x), _block(E, 0, n_x, s + n_x, 2 * s)
        dk3 = [x.grad(q) for x in k3]
        if C_dual is not None:
            dCm = arb_mat([[x.grad(q) for x in row] for row in C_dual])
        else:
            dCm = _scaled_rows(loop.C, dk3)
        dA0, dB0 = _fast_blocks(loop, dAd - dBd * Dc * fast.Cm - fast.Bd * Dc * dCm, dBd * _arb_mat(loop.Cc),
                                _arb_mat(-loop.Bc) * dCm, dBd * Dc, False)
        dAN = dA0  # d(A0^k) = dA0 A0^(k-1) + A0 d(A0^(k-1))
        dpw = [dA0, dA0]
        for k in range(2, N + 1):
            dAN = dA0 * pw[k - 1] + fast.A0 * dAN
            dpw.append(dAN)
        dterms = [dB0]  # d(A0^j B0) = dA0 A0^(j-1) B0 + A0 d(A0^(j-1) B0)
        for j in range(1, N):
            dterms.append(dA0 * terms[j - 1] + fast.A0 * dterms[j - 1])
        dS_prev, dS_new = _delay_sums(loop, dterms, arb_mat(fast.A0.nrows(), n))
        if C_dual is not None:
            moves_C = any(bool(x.grad(q) != 0) for row in C_dual for x in row)
            dC = _ball_star(loop, dCm) if moves_C else None
        else:
            dC = _scaled_rows(loop.C_star, dk3) if k3_moves and any(bool(x != 0) for x in dk3) else None
        out[i] = _Slope(dAN, dS_prev, dS_new, dC, dA0, dB0, dpw, dterms)
    return out


def _gershgorin_margin(S: arb_mat) -> tuple[bool, float]:
    """Whether every row has ``S_ii - sum_j!=i |S_ij| > 0`` (rigorously: then S is positive definite),
    and the smallest of those bounds' lower ends (for reading)."""
    n = S.nrows()
    proved, worst = True, np.inf
    for i in range(n):
        off = arb(0)
        for j in range(n):
            if j != i:
                off += S[i, j].abs_upper()
        v = S[i, i] - off
        proved = proved and bool(v > 0)
        worst = min(worst, float(v.lower()))
    return proved, worst


def _box_margin(loop: _Loop, cert: _Certificate, lo: Array, hi: Array, mean_value: bool = True
                ) -> tuple[bool, float]:
    """The proof on one sub-box: (proved for every delay, smallest Gershgorin lower bound).

    Two enclosures of ``S(d; p) = D0(d) - K(d; p)' K(d; p)``, ``K = W M(d; p) Z(d)``, over the box, each
    sound on its own: the *direct* one (the lifting evaluated with the parameters' balls) and, when that
    fails on a box of positive width, the *mean-value* one (:func:`_mean_value_S`), whose width is
    first order in the box with the derivatives' own size where the direct one's carries the lifting's
    overestimation.  The box is proved when either proves it."""
    box = _BoxParts.of(loop, cert, lo, hi)
    ok, v = _margin_of(loop, {d: cert.D0[d] - K.transpose() * K for d, K in box.K.items()})
    if ok or not mean_value or not np.any(hi > lo):
        return ok, v
    ok2, v2 = _margin_of(loop, _mean_value_S(loop, cert, lo, hi, box))
    return ok2, max(v, v2)


@dataclasses.dataclass
class _BoxParts:
    """The direct enclosures over a box: factors, fast loop, lifting powers, X(d), (Lw, C0)(d) and K(d)."""

    f: list[arb]
    fast: _Fast
    pw: list[arb_mat]
    terms: list[arb_mat]
    X: dict[int, arb_mat]
    parts: dict[int, tuple[arb_mat, arb_mat]]
    K: dict[int, arb_mat]

    @classmethod
    def of(cls, loop: _Loop, cert: _Certificate, lo: Array, hi: Array) -> _BoxParts:
        f = _box_factors(loop, lo, hi)
        fast = _enclosed_fast(loop, f)
        AN, S_prev, S_new, pw, terms = _lift(loop, fast.A0, fast.B0)
        k3_moves = "K3" in optional_parameters(loop.spec)
        if _geometry_moves(loop.spec):
            C_star = _ball_star(loop, fast.Cm)
        else:
            C_star = _scaled_rows(loop.C_star, _sensor_factors(loop.spec, f, arb(1))) if k3_moves else None
        X = {d: AN * cert.Ga[d] + S_prev[d] * cert.Gb[d] + S_new[d] * cert.Gc[d] for d in loop.delays}
        parts = {d: _measured_parts(loop, d, cert.Wa, cert.Za[d], C_star) if C_star is not None
                 else (cert.Lw[d], cert.C0[d]) for d in loop.delays}
        return cls(f, fast, pw, terms, X, parts, {d: parts[d][0] * X[d] + parts[d][1] for d in loop.delays})


def _mean_value_S(loop: _Loop, cert: _Certificate, lo: Array, hi: Array, box: _BoxParts | None = None
                  ) -> dict[int, arb_mat]:
    """The mean-value enclosure of ``S(d; p) = D0 - K'K`` over the box, for every delay.

    ``K(p) = K(c) + sum_i t_i G_i`` with ``c`` the box's centre, ``t_i = u_i - c_i`` in ``[-h_i, h_i]`` and
    each entry of ``G_i`` in the enclosure of ``dK/du_i`` over the box (the mean-value theorem, entry by
    entry; the slopes from :func:`_lifting_slopes`).  Then
    ``K'K = K(c)'K(c) + sum_i t_i (K(c)' G_i + G_i' K(c)) + dK' dK``, ``dK = sum_i t_i G_i``, each product
    formed before the scaling by the ball ``t_i`` so that the balls keep the products' cancellations."""
    centre, G = _K_slopes(loop, cert, lo, hi, box)
    out = {}
    for d in loop.delays:
        Kc = centre.K[d]
        S = cert.D0[d] - Kc.transpose() * Kc
        dK = arb_mat(Kc.nrows(), Kc.ncols())
        for i, Gi in G[d].items():
            t = arb(0, float(0.5 * (hi[i] - lo[i])))
            cross = Kc.transpose() * Gi
            S = S - (cross + cross.transpose()) * t
            dK = dK + Gi * t
        out[d] = S - dK.transpose() * dK
    return out


def _K_slopes(loop: _Loop, cert: _Certificate, lo: Array, hi: Array, box: _BoxParts | None = None
              ) -> tuple[_BoxParts, dict[int, dict[int, arb_mat]]]:
    """The centre's parts and, per delay and moving parameter ``i``, a ball matrix enclosing ``dK(d)/du_i`` at
    every point of the box (``K = W M(d) Z(d)``; the lifting's slopes from :func:`_lifting_slopes`, the
    measured parts' when the sensor gains or the geometry move)."""
    box = _BoxParts.of(loop, cert, lo, hi) if box is None else box
    moving = [int(i) for i in np.flatnonzero(hi > lo)]
    slopes = _lifting_slopes(loop, dual_inputs(box.f, loop.box.sigma, moving), moving, box.fast, box.pw,
                             box.terms)
    c = 0.5 * (lo + hi)
    centre = _BoxParts.of(loop, cert, c, c)
    out: dict[int, dict[int, arb_mat]] = {}
    for d in loop.delays:
        out[d] = {}
        for i in moving:
            sl = slopes[i]
            G = box.parts[d][0] * (sl.AN * cert.Ga[d] + sl.S_prev[d] * cert.Gb[d] + sl.S_new[d] * cert.Gc[d])
            if sl.C_star is not None:
                # Lw and C0 are affine in C*: their slopes are the parts without the constants
                dLw, dC0 = _measured_parts(loop, d, cert.Wa, cert.Za[d], sl.C_star, constant=False)
                G = G + dLw * box.X[d] + dC0
            out[d][i] = G
    return centre, out


def _curvature_supported(spec: PlantSpec) -> bool:
    """Whether :func:`_second_order_K_slopes` covers the spec: the parameters move only the continuous ``A``
    and ``B`` (no spread on the sensor gains, the geometry or the period, which move ``C`` or the ZOH's
    step and are left to the direct slopes)."""
    return ("K3" not in optional_parameters(spec) and not _geometry_moves(spec) and period_index(spec) is None)


def _K_taylor(loop: _Loop, cert: _Certificate, lo: Array, hi: Array, box: _BoxParts | None = None
              ) -> tuple[_BoxParts, dict[int, dict[int, arb_mat]], dict[int, dict[tuple[int, int], arb_mat]]]:
    """The second-order Taylor form of ``K = W M Z`` over the box: the centre's parts, the slopes at the centre
    ``dK(d)/du_i (c)`` (point balls) and, for every pair ``i <= j`` of moving parameters, a ball matrix enclosing
    ``d2K(d)/du_i du_j`` at every point of the box.  The continuous entries' second derivatives by second-order
    forward mode in balls (:class:`~maglevctl.certify.dual_balls.Dual2Ball`), the ZOH's as the upper right
    block of the exponential of ``[[X, X_i, X_j, X_ij], [0, X, 0, X_j], [0, 0, X, X_i], [0, 0, 0, X]]``
    (``X = T0 [A B; 0 0]``: the exponential in the algebra of two nilpotent directions), the lifting's by the
    product rule.  Only for :func:`_curvature_supported` specs (``C`` and ``T0`` fixed)."""
    box = _BoxParts.of(loop, cert, lo, hi) if box is None else box
    moving = [int(i) for i in np.flatnonzero(hi > lo)]
    c = 0.5 * (lo + hi)
    centre = _BoxParts.of(loop, cert, c, c)
    sigma = loop.box.sigma
    at_c = _lifting_slopes(loop, dual_inputs(centre.f, sigma, moving), moving, centre.fast, centre.pw,
                           centre.terms)
    over = _lifting_slopes(loop, dual_inputs(box.f, sigma, moving), moving, box.fast, box.pw, box.terms)
    n_x, n, N = loop.n_x, loop.n, loop.N
    s = n_x + n
    A2, B2 = _platform_entries(loop.spec, dual2_inputs(box.f, sigma, moving), Dual2Ball(arb(1)))
    T0 = arb(loop.T0)

    def entry(a: int, b: int) -> Dual2Ball | None:
        return A2[a][b] if b < n_x else B2[a][b - n_x]

    first = {q: [[arb(0)] * s for _ in range(s)] for q in range(len(moving))}
    for a in range(n_x):
        for b in range(s):
            e = entry(a, b)
            if isinstance(e, Dual2Ball):
                for q, x in e.g.items():
                    first[q][a][b] = x * T0
    Dc, Cc = _arb_mat(loop.Dc), _arb_mat(loop.Cc)
    zero_bl = arb_mat(loop.Ac.shape[0], n_x)
    zero_b = arb_mat(box.fast.A0.nrows(), n)
    out: dict[int, dict[int, arb_mat]] = {d: {} for d in loop.delays}
    hess: dict[int, dict[tuple[int, int], arb_mat]] = {d: {} for d in loop.delays}
    for d in loop.delays:
        for q, i in enumerate(moving):
            sl = at_c[i]
            out[d][i] = cert.Lw[d] * (sl.AN * cert.Ga[d] + sl.S_prev[d] * cert.Gb[d] + sl.S_new[d] * cert.Gc[d])
    for q, i in enumerate(moving):
        for r in range(q, len(moving)):
            j = moving[r]
            big = [[arb(0)] * (4 * s) for _ in range(4 * s)]
            for a in range(s):
                for b in range(s):
                    x = box.fast.big[a][b]
                    for blk in range(4):
                        big[blk * s + a][blk * s + b] = x
                    big[a][s + b] = big[2 * s + a][3 * s + b] = first[q][a][b]
                    big[a][2 * s + b] = big[s + a][3 * s + b] = first[r][a][b]
            for a in range(n_x):
                for b in range(s):
                    e = entry(a, b)
                    if isinstance(e, Dual2Ball):
                        big[a][3 * s + b] = e.hess(q, r) * T0
            E = arb_mat(big).exp()
            d2Ad, d2Bd = _block(E, 0, n_x, 3 * s, 3 * s + n_x), _block(E, 0, n_x, 3 * s + n_x, 4 * s)
            Cm = box.fast.Cm
            d2A0, d2B0 = _fast_blocks(loop, d2Ad - d2Bd * Dc * Cm, d2Bd * Cc, zero_bl, d2Bd * Dc, False)
            si, sj = over[i], over[j]
            assert si.dA0 is not None and sj.dA0 is not None and si.dpw and sj.dpw and si.dterms and sj.dterms
            # d2(A0^k) = d2A0 A0^(k-1) + dA0_i d_j(A0^(k-1)) + dA0_j d_i(A0^(k-1)) + A0 d2(A0^(k-1))
            d2P = d2A0
            for k in range(2, N + 1):
                d2P = (d2A0 * box.pw[k - 1] + si.dA0 * sj.dpw[k - 1] + sj.dA0 * si.dpw[k - 1]
                       + box.fast.A0 * d2P)
            d2T = [d2B0]
            for m in range(1, N):
                d2T.append(d2A0 * box.terms[m - 1] + si.dA0 * sj.dterms[m - 1] + sj.dA0 * si.dterms[m - 1]
                           + box.fast.A0 * d2T[m - 1])
            d2S_prev, d2S_new = _delay_sums(loop, d2T, zero_b)
            for d in loop.delays:
                hess[d][(i, j)] = cert.Lw[d] * (d2P * cert.Ga[d] + d2S_prev[d] * cert.Gb[d]
                                                + d2S_new[d] * cert.Gc[d])
    return centre, out, hess


def _second_order_K_slopes(loop: _Loop, cert: _Certificate, lo: Array, hi: Array, box: _BoxParts | None = None
                           ) -> tuple[_BoxParts, dict[int, dict[int, arb_mat]]]:
    """As :func:`_K_slopes`, with the slopes enclosed by their own mean-value form: ``dK/du_i`` at a point of
    the box lies in ``dK/du_i(c) + sum_j t_j d2K/du_i du_j (box)`` (the mean-value theorem for each entry
    of the slope, ``t_j = u_j - c_j`` in ``[-h_j, h_j]``), from :func:`_K_taylor`.  The direct slopes carry
    the box's overestimation at first order in the box's width; these carry it at second order."""
    h = 0.5 * (hi - lo)
    centre, G, hess = _K_taylor(loop, cert, lo, hi, box)
    out = {d: dict(G[d]) for d in loop.delays}
    for d in loop.delays:
        for (i, j), H in hess[d].items():
            out[d][i] = out[d][i] + H * arb(0, float(h[j]))
            if j != i:
                out[d][j] = out[d][j] + H * arb(0, float(h[i]))
    return centre, out


# --------------------------------------------------------------------------
# k_proven by a parameter-dependent (affine) Lyapunov function


@dataclasses.dataclass
class _AffineCertificate:
    """``P(u) = W' Q(u) W`` with ``Q(u) = I + sum_i u_i Q_i`` (``Q_i`` symmetric floats, one per moving
    parameter ``i``; ``W`` and the congruences ``Z(d)`` the common certificate's), and its fixed parts in
    balls: ``Q_i`` and ``Y(d)' Q_i Y(d)``, ``Y(d) = W Z(d)``."""

    base: _Certificate
    Q: dict[int, Array]
    Qa: dict[int, arb_mat]
    YQY: dict[tuple[int, int], arb_mat]
    residual: float
    how: str
    #: the second-order terms ``Q_ij`` (``i <= j``) of a quadratic ``Q(u)`` (empty: affine), in balls, and
    #: ``Y(d)' Q_ij Y(d)`` keyed ``(i, j, d)``
    Q2: dict[tuple[int, int], Array] = dataclasses.field(default_factory=dict)
    Q2a: dict[tuple[int, int], arb_mat] = dataclasses.field(default_factory=dict)
    YQ2Y: dict[tuple[int, int, int], arb_mat] = dataclasses.field(default_factory=dict)
    #: the quadratic form's parts that depend on a box's centre alone, for the last centre (a cache: the same
    #: balls whether or not it is used)
    centres: dict[Any, Any] = dataclasses.field(default_factory=dict)

    @property
    def kind(self) -> str:
        return "quadratic" if self.Q2 else "affine"

    def Q_at(self, u: Array) -> Array:
        """``Q(u)`` in floating point (for the screen and the tests)."""
        out = np.eye(self.base.W.shape[0])
        for i, q in self.Q.items():
            out = out + float(u[i]) * q
        for (i, j), q in self.Q2.items():
            out = out + float(u[i]) * float(u[j]) * q
        return 0.5 * (out + out.T)


def _stein_least_squares(Mt: Sequence[Array], R: Sequence[Array]) -> Array:
    """The symmetric ``X`` minimising ``sum_d ||X - Mt_d' X Mt_d - R_d||_F^2`` (conjugate gradients on the
    normal equations ``sum_d L_d*(L_d(X) - R_d) = 0``, ``L_d(X) = X - Mt_d' X Mt_d``, ``L_d*(Y) = Y - Mt_d Y
    Mt_d'``; positive definite on the symmetric matrices when every ``Mt_d`` is Schur stable).  Floating
    point: a candidate only, its accuracy is never relied on."""

    def L(X: Array, A: Array) -> Array:
        return X - A.T @ X @ A

    def Lt(Y: Array, A: Array) -> Array:
        return Y - A @ Y @ A.T

    def normal(X: Array) -> Array:
        return sum(Lt(L(X, A), A) for A in Mt)

    b = sum(Lt(Rd, A) for A, Rd in zip(Mt, R))
    X = np.zeros_like(b)
    r = b.copy()
    p = r.copy()
    rr = float(np.sum(r * r))
    stop = (AFFINE_CG_TOLERANCE ** 2) * rr
    for _ in range(AFFINE_CG_ITERATIONS):
        if rr <= stop:
            break
        Ap = normal(p)
        a = rr / float(np.sum(p * Ap))
        X = X + a * p
        r = r - a * Ap
        rr_new = float(np.sum(r * r))
        p = r + (rr_new / rr) * p
        rr = rr_new
    return 0.5 * (X + X.T)


def _affine_certificate(loop: _Loop, cert: _Certificate, M: dict[int, Array],
                        slopes: Sequence[dict[int, Array]]) -> _AffineCertificate:
    """The affine function's terms: in ``P0 = W'W = I`` coordinates (``Mt = W M W^-1``, ``Gt = W dM/du_i W^-1``,
    the slopes by central differences), ``Q_i`` cancels the first-order term of
    ``S(d; u) = Q(u) - Mt(u)' Q(u) Mt(u)`` at nominal, ``Q_i - Mt' Q_i Mt - (Gt' Mt + Mt' Gt)``, in the
    least-squares sense over the delays (one ``Q_i`` for every delay: the residual is reported).  Only the
    choice is floating point; the proof (:func:`_affine_margin`) holds for whatever ``Q_i`` it gets."""
    W = cert.W
    Wi = np.linalg.inv(W)
    Mt = [W @ M[d] @ Wi for d in loop.delays]
    moving = [int(i) for i in np.flatnonzero(loop.box.sigma > 0)]
    Q, Qa, YQY = {}, {}, {}
    residual = 0.0
    Ya = {d: cert.Wa * cert.Za[d] for d in loop.delays}
    for i, sl in zip(moving, slopes):
        Gt = [W @ sl[d] @ Wi for d in loop.delays]
        R = [g.T @ m + m.T @ g for g, m in zip(Gt, Mt)]
        X = _stein_least_squares(Mt, R)
        residual += max(float(np.linalg.norm(X - m.T @ X @ m - r, 2)) for m, r in zip(Mt, R))
        Q[i], Qa[i] = X, _arb_mat(X)
        for d in loop.delays:
            YQY[(i, d)] = Ya[d].transpose() * Qa[i] * Ya[d]
    how = (f"parameter-dependent affine P(u) = W'(I + sum_i u_i Q_i)W (Q_i: first-order cancellation by least "
           f"squares over the delays), W: {cert.how}")
    return _AffineCertificate(cert, Q, Qa, YQY, residual, how)


def _affine_positive(aff: _AffineCertificate, lo: Array, hi: Array) -> bool:
    """``Q(u) > 0`` on the box, proved in balls: Gershgorin on ``Q(c) + sum_i t_i Q_i`` (``t_i`` the balls
    ``[-h_i, h_i]``), or Weyl's inequality ``lambda_min(Q(c) + E) >= lambda_min(Q(c)) - ||E||_2`` with
    ``lambda_min(Q(c))`` bounded below by Gershgorin on ``Q(c)`` and ``||E||_2 <= sum_i h_i ||Q_i||_F``."""
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    n = aff.base.W.shape[0]
    Qc = _arb_mat(np.eye(n))
    for i, q in aff.Qa.items():
        if c[i] != 0:
            Qc = Qc + q * arb(float(c[i]))
    E = arb_mat(n, n)
    spread = arb(0)
    for i, q in aff.Qa.items():
        if h[i] > 0:
            E = E + q * arb(0, float(h[i]))
            fro = arb(0)
            for a in range(n):
                for b in range(n):
                    fro += q[a, b] * q[a, b]
            spread += arb(float(h[i])) * fro.sqrt()
    if _positive_margin(Qc + E)[0]:
        return True
    # every Gershgorin disc of Q(c) lies to the right of the spread: lambda_min(Q(c)) > sum_i h_i ||Q_i||_F
    for a in range(n):
        off = arb(0)
        for b in range(n):
            if b != a:
                off += Qc[a, b].abs_upper()
        if not bool(Qc[a, a] - off - spread > 0):
            return False
    return True


def _affine_S(loop: _Loop, aff: _AffineCertificate, lo: Array, hi: Array) -> dict[int, arb_mat]:
    """Ball enclosures, for every delay, of ``Z' S(d; u) Z`` with ``S = P(u) - M(d; u)' P(u) M(d; u)`` over the
    box: ``Y' Q(u) Y - K(u)' Q(u) K(u)`` (``Y = W Z``, ``K = W M Z``).  With ``c`` the box's centre,
    ``t_i = u_i - c_i`` in ``[-h_i, h_i]``, ``Q(u) = Q(c) + dQ``, ``dQ = sum_i t_i Q_i`` (exactly: ``Q`` is affine)
    and ``K(u) = K(c) + dK``, ``dK = sum_i t_i G_i`` with every entry of ``G_i`` in the enclosure of ``dK/du_i``
    over the box (the mean-value theorem, entrywise: :func:`_K_slopes`),

        Y'QY - K'QK = [Y'Q(c)Y - K(c)'Q(c)K(c)]
                      + sum_i t_i [Y'Q_iY - K(c)'Q_i K(c) - K(c)'Q(c) G_i - G_i'Q(c) K(c)]
                      - [K(c)' dQ dK + dK' dQ K(c) + dK' Q(u) dK],

    an identity for every ``u`` of the box.  Each first-order coefficient is formed as a ball matrix before
    it is scaled by the ball ``t_i``: where ``Q_i`` cancels the first-order term it is small, and what is
    left is the slopes' spread over the box and the second-order terms."""
    cert = aff.base
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    centre, G = (_second_order_K_slopes if _curvature_supported(loop.spec) else _K_slopes)(loop, cert, lo, hi)
    n = cert.W.shape[0]
    Qc = _arb_mat(np.eye(n))
    for i, q in aff.Qa.items():
        if c[i] != 0:
            Qc = Qc + q * arb(float(c[i]))
    out = {}
    for d in loop.delays:
        Kc = centre.K[d]
        KcT = Kc.transpose()
        YQcY = cert.D0[d]
        for i in aff.Qa:
            if c[i] != 0:
                YQcY = YQcY + aff.YQY[(i, d)] * arb(float(c[i]))
        KQc = KcT * Qc
        S = YQcY - KQc * Kc
        dK = arb_mat(Kc.nrows(), Kc.ncols())
        dQ = arb_mat(n, n)
        for i, Gi in G[d].items():
            t = arb(0, float(h[i]))
            cross = KQc * Gi
            first = aff.YQY[(i, d)] - KcT * aff.Qa[i] * Kc - (cross + cross.transpose())
            S = S + first * t
            dK = dK + Gi * t
            dQ = dQ + aff.Qa[i] * t
        second = KcT * dQ * dK
        out[d] = S - (second + second.transpose() + dK.transpose() * (Qc + dQ) * dK)
    return out


def _quadratic_certificate(loop: _Loop, aff: _AffineCertificate) -> _AffineCertificate:
    """The affine certificate with second-order terms: ``Q(u) = I + sum_i u_i Q_i + sum_{i<=j} u_i u_j Q_ij``,
    each ``Q_ij`` cancelling the second-order term of ``S(d; u) = Q(u) - Mt(u)' Q(u) Mt(u)`` at nominal in the
    least-squares sense over the delays: ``Q_ij - Mt' Q_ij Mt = R_ij`` with, for ``i < j``,
    ``R_ij = Gt_i'Gt_j + Gt_j'Gt_i + Mt'Ht_ij + Ht_ij'Mt + Gt_i'Q_j Mt + Mt'Q_j Gt_i + Gt_j'Q_i Mt + Mt'Q_i Gt_j``
    and for ``i = j`` ``R_ii = Gt_i'Gt_i + (Mt'Ht_ii + Ht_ii'Mt) / 2 + Gt_i'Q_i Mt + Mt'Q_i Gt_i`` (``Gt``, ``Ht``
    the first and second derivatives of ``Mt = W M W^-1`` by central differences with step
    :data:`QUADRATIC_STEP`).  Floating point: a candidate; the proof (:func:`_quadratic_S`) holds for any
    ``Q_ij``."""
    cert = aff.base
    W = cert.W
    Wi = np.linalg.inv(W)
    moving = sorted(aff.Q)
    m = len(loop.box.sigma)
    step = QUADRATIC_STEP

    def Mt_at(u: Array) -> list[Array]:
        Mu = deployed_loops(loop, _factors(loop, u))
        return [W @ Mu[d] @ Wi for d in loop.delays]

    def unit(i: int) -> Array:
        e = np.zeros(m)
        e[i] = step
        return e

    M0 = Mt_at(np.zeros(m))
    G = {}
    for i in moving:
        p, q = Mt_at(unit(i)), Mt_at(-unit(i))
        G[i] = [(a - b) / (2 * step) for a, b in zip(p, q)]
    Q2, Q2a, YQ2Y = {}, {}, {}
    Ya = {d: cert.Wa * cert.Za[d] for d in loop.delays}
    for a, i in enumerate(moving):
        Qi = aff.Q[i]
        for j in moving[a:]:
            Qj = aff.Q[j]
            if i == j:
                p, q = Mt_at(unit(i)), Mt_at(-unit(i))
                H = [(x - 2 * y + z) / step ** 2 for x, y, z in zip(p, M0, q)]
                R = [g.T @ g + 0.5 * (mt.T @ hh + hh.T @ mt) + g.T @ Qi @ mt + mt.T @ Qi @ g
                     for mt, g, hh in zip(M0, G[i], H)]
            else:
                e = [Mt_at(si * unit(i) + sj * unit(j)) for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
                H = [(w - x - y + z) / (4 * step ** 2) for w, x, y, z in zip(*e)]
                R = [gi.T @ gj + gj.T @ gi + mt.T @ hh + hh.T @ mt + gi.T @ Qj @ mt + mt.T @ Qj @ gi
                     + gj.T @ Qi @ mt + mt.T @ Qi @ gj for mt, gi, gj, hh in zip(M0, G[i], G[j], H)]
            X = _stein_least_squares(M0, R)
            Q2[(i, j)], Q2a[(i, j)] = X, _arb_mat(X)
            for d in loop.delays:
                YQ2Y[(i, j, d)] = Ya[d].transpose() * Q2a[(i, j)] * Ya[d]
    how = aff.how.replace("parameter-dependent affine P(u) = W'(I + sum_i u_i Q_i)W (Q_i: first-order "
                          "cancellation by least squares over the delays)",
                          "parameter-dependent quadratic P(u) = W'(I + sum_i u_i Q_i + sum_{i<=j} u_i u_j Q_ij)W "
                          "(Q_i, Q_ij: first- and second-order cancellation by least squares over the delays)")
    return dataclasses.replace(aff, Q2=Q2, Q2a=Q2a, YQ2Y=YQ2Y, how=how, centres={})


def _recentred(aff: _AffineCertificate, c: Array, moving: Sequence[int], YY: dict[int, arb_mat] | None = None
               ) -> tuple[arb_mat, dict[int, arb_mat], dict[int, arb_mat], dict[int, dict[int, arb_mat]]]:
    """``Q(c + t) = Q(c) + sum_i t_i Q'_i + sum_{i<=j} t_i t_j Q_ij``: ``Q(c)`` and the ``Q'_i`` (moving ``i``) in
    balls, and the same for ``Y(d)' Q Y(d)`` (``YY[d] = Y'Y = D0``): ``Y'Q(c)Y`` and ``Y'Q'_iY`` per delay."""
    n = aff.base.W.shape[0]
    ball = {i: arb(float(c[i])) for i in aff.Q}

    def recentre(value: arb_mat, linear: dict[int, arb_mat], quadratic: dict[tuple[int, int], arb_mat]
                 ) -> tuple[arb_mat, dict[int, arb_mat]]:
        """``f(c)`` and the slopes ``f'_i(c)`` (moving ``i``) of ``f(u) = value + sum_i u_i linear[i] +
        sum_{i<=j} u_i u_j quadratic[(i, j)]``, in balls."""
        for i, q in linear.items():
            if c[i] != 0:
                value = value + q * ball[i]
        slopes = {i: linear[i] for i in moving}
        for (i, j), q in quadratic.items():
            if c[i] != 0 and c[j] != 0:
                value = value + q * (ball[i] * ball[j])
            if i == j and i in slopes and c[i] != 0:
                slopes[i] = slopes[i] + q * (2 * ball[i])
            elif i != j:
                if i in slopes and c[j] != 0:
                    slopes[i] = slopes[i] + q * ball[j]
                if j in slopes and c[i] != 0:
                    slopes[j] = slopes[j] + q * ball[i]
        return value, slopes

    Qc, Qp = recentre(_arb_mat(np.eye(n)), aff.Qa, aff.Q2a)
    YQc: dict[int, arb_mat] = {}
    YQp: dict[int, dict[int, arb_mat]] = {}
    for d in (YY or {}):
        YQc[d], YQp[d] = recentre(YY[d], {i: aff.YQY[(i, d)] for i in aff.Q},
                                  {ij: aff.YQ2Y[(ij[0], ij[1], d)] for ij in aff.Q2a})
    return Qc, Qp, YQc, YQp


def _pair_ball(h: Array, i: int, j: int) -> arb:
    """The ball of ``t_i t_j`` over ``|t| <= h``: ``[-h_i h_j, h_i h_j]``, and ``[0, h_i^2]`` for ``i = j``."""
    if i == j:
        half = 0.5 * float(h[i]) ** 2
        return arb(half, half)
    return arb(0, float(h[i]) * float(h[j]))


def _quadratic_S(loop: _Loop, aff: _AffineCertificate, lo: Array, hi: Array) -> dict[int, arb_mat]:
    """Ball enclosures, for every delay, of ``Z' S(d; u) Z = Y'Q(u)Y - K(u)'Q(u)K(u)`` over the box for the
    quadratic ``Q(u)``, from the second-order Taylor form of ``K`` (:func:`_K_taylor`):
    ``K(c + t) = K(c) + L + R``, ``L = sum_i t_i G_i(c)`` exactly, ``R = 1/2 sum_ij t_i t_j H_ij`` with every
    entry of ``H_ij`` in the enclosure of ``d2K/du_i du_j`` over the box (Taylor's theorem with the Lagrange
    remainder, entrywise), and ``Q(c + t) = Q(c) + dQ1 + dQ2`` (:func:`_recentred`).  Then, an identity for
    every ``u`` of the box,

        Y'QY - K'QK = [Y'Q(c)Y - K(c)'Q(c)K(c)] + sum_i t_i F_i + sum_{i<=j} t_i t_j (Y'Q_ijY - C_ij) - T3,

    ``F_i = Y'Q'_iY - K(c)'Q'_iK(c) - K(c)'Q(c)G_i - G_i'Q(c)K(c)``, ``C_ij`` the second-order coefficient of
    ``K'QK`` (``K(c)'Q_ijK(c)``, ``K(c)'Q'_iG_j + G_j'Q'_iK(c)`` and the same with ``i, j`` swapped,
    ``G_i'Q(c)G_j + G_j'Q(c)G_i`` and ``K(c)'Q(c)H_ij + H_ij'Q(c)K(c)``; for ``i = j`` each once and the
    ``H`` term halved) and ``T3`` the rest (third order and up:
    ``K(c)'dQ2 L + L'dQ2 K(c) + L'(dQ1 + dQ2)L + K(c)'(dQ1 + dQ2)R + R'(dQ1 + dQ2)K(c) + L'QR + R'QL + R'QR``).
    Every coefficient is formed as a ball matrix before it is scaled by its ball ``t_i`` or ``t_i t_j``."""
    cert = aff.base
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    centre, Gc, H = _K_taylor(loop, cert, lo, hi)
    moving = [int(i) for i in np.flatnonzero(hi > lo)]
    Qc, Qp, YQc, YQp = _recentred(aff, c, moving, cert.D0)
    n = cert.W.shape[0]
    t = {i: arb(0, float(h[i])) for i in moving}
    pairs = [(i, j) for a, i in enumerate(moving) for j in moving[a:]]
    tt = {(i, j): _pair_ball(h, i, j) for i, j in pairs}
    dQ1, dQ2 = arb_mat(n, n), arb_mat(n, n)
    for i in moving:
        dQ1 = dQ1 + Qp[i] * t[i]
    for (i, j) in pairs:
        if (i, j) in aff.Q2a:
            dQ2 = dQ2 + aff.Q2a[(i, j)] * tt[(i, j)]
    dQ = dQ1 + dQ2
    Qu = Qc + dQ
    key = (c.tobytes(), tuple(moving))
    fixed = aff.centres.get(key)
    if fixed is None:
        # what depends on the centre alone (not on the box's width): the centre's value and the coefficients
        # without the second derivatives, kept for the next box with this centre (the search's whole boxes)
        fixed = {}
        for d in loop.delays:
            Kc = centre.K[d]
            KcT = Kc.transpose()
            KQc = KcT * Qc
            A = {i: KcT * Qp[i] for i in moving}
            QcG = {i: Qc * Gc[d][i] for i in moving}
            F = {}
            for i in moving:
                cross = KQc * Gc[d][i]
                F[i] = YQp[d][i] - A[i] * Kc - (cross + cross.transpose())
            C0 = {}
            for (i, j) in pairs:
                Gi, Gj = Gc[d][i], Gc[d][j]
                X = A[i] * Gi if i == j else A[i] * Gj + A[j] * Gi + Gi.transpose() * QcG[j]
                C = X + X.transpose() + (Gi.transpose() * QcG[i] if i == j else arb_mat(n, n))
                if (i, j) in aff.Q2a:
                    C0[(i, j)] = aff.YQ2Y[(i, j, d)] - KcT * aff.Q2a[(i, j)] * Kc - C
                else:
                    C0[(i, j)] = -C
            fixed[d] = (YQc[d] - KQc * Kc, KQc, F, C0)
        aff.centres.clear()
        aff.centres[key] = fixed
    out = {}
    for d in loop.delays:
        S, KQc, F, C0 = fixed[d]
        Kc = centre.K[d]
        KcT = Kc.transpose()
        L = arb_mat(n, n)
        for i in moving:
            S = S + F[i] * t[i]
            L = L + Gc[d][i] * t[i]
        R = arb_mat(n, n)
        for (i, j) in pairs:
            Hij = H[d][(i, j)]
            KQH = KQc * Hij
            if i == j:
                S = S + (C0[(i, j)] - (KQH + KQH.transpose()) * arb(0.5)) * tt[(i, j)]
                R = R + Hij * (tt[(i, j)] * arb(0.5))
            else:
                S = S + (C0[(i, j)] - (KQH + KQH.transpose())) * tt[(i, j)]
                R = R + Hij * tt[(i, j)]
        LT, RT = L.transpose(), R.transpose()
        T3 = KcT * dQ2 * L
        T3 = T3 + T3.transpose() + LT * dQ * L
        KdR = KcT * dQ * R
        LQR = LT * Qu * R
        T3 = T3 + KdR + KdR.transpose() + LQR + LQR.transpose() + RT * Qu * R
        out[d] = S - T3
    return out


def _quadratic_positive(aff: _AffineCertificate, lo: Array, hi: Array) -> bool:
    """``Q(u) > 0`` on the box for the quadratic ``Q``: :func:`_positive_margin` on ``Q(c) + dQ1 + dQ2`` in balls
    (the ``t_i t_j`` balls of :func:`_pair_ball`)."""
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    moving = [int(i) for i in np.flatnonzero(hi > lo)]
    Qc, Qp, _, _ = _recentred(aff, c, moving)
    E = arb_mat(Qc.nrows(), Qc.ncols())
    for i in moving:
        E = E + Qp[i] * arb(0, float(h[i]))
    for (i, j), q in aff.Q2a.items():
        if h[i] > 0 and h[j] > 0:
            E = E + q * _pair_ball(h, i, j)
    return _positive_margin(Qc + E)[0]


def _affine_margin(loop: _Loop, aff: _AffineCertificate, lo: Array, hi: Array) -> tuple[bool, float]:
    """The affine function on one sub-box: (proved, smallest Gershgorin lower bound).  Proved when ``Q(u) > 0``
    on the box (:func:`_affine_positive`) and Gershgorin shows every ``Z' S(d; u) Z`` of
    :func:`_affine_S` positive definite: then ``V_u(z) = z' P(u) z`` is positive and decreases on every
    ``M(d; u)``, for every ``u`` of the box."""
    if aff.Q2:
        ok, v = _margin_of(loop, _quadratic_S(loop, aff, lo, hi))
        return (ok and _quadratic_positive(aff, lo, hi)), v
    ok, v = _margin_of(loop, _affine_S(loop, aff, lo, hi))
    if not ok:
        return False, v
    return _affine_positive(aff, lo, hi), v


def _affine_screen(loop: _Loop, aff: _AffineCertificate, points: Sequence[Array]) -> bool:
    """Floating point: some point where ``Q(u)`` is not positive definite or ``V_u`` does not decrease on some
    delay (no proof on a box containing it can succeed)."""
    W = aff.base.W
    Wi = np.linalg.inv(W)
    for u in points:
        Qu = aff.Q_at(u)
        try:
            L = np.linalg.cholesky(Qu).T
        except np.linalg.LinAlgError:
            return True
        Li = np.linalg.inv(L)
        Mu = deployed_loops(loop, _factors(loop, u))
        if any(float(np.linalg.norm(L @ W @ A @ Wi @ Li, 2)) >= 1.0 for A in Mu.values()):
            return True
    return False


def affine_work(loop: _Loop) -> float:
    """The affine certificate's work measure: pairs of moving parameters x joint dimension^3 (the second
    derivatives of the slopes, :func:`_second_order_K_slopes`, are the bulk)."""
    m = float(np.count_nonzero(loop.box.sigma > 0))
    return 0.5 * m * (m + 1) * float(loop.dim) ** 3


def _affine_choice(loop: _Loop, design: Design, M: dict[int, Array], slopes: Sequence[dict[int, Array]],
                   common: _Certificate, k_probe: float
                   ) -> tuple[_AffineCertificate, float, float, bool, list[dict[str, Any]]]:
    """The affine certificate to search with: built on the common candidate's ``W`` and on the
    :data:`AFFINE_CANDIDATES` candidates with the largest first-order forecast among all that contract at
    nominal (not only the best-contracting ones the common function chooses among: the affine function
    cancels most of the first-order term, so a slower nominal contraction with a smaller sensitivity can
    reach further), each proved once on the whole box ``|u| <= k_probe``.  The one whose quadratic model
    ``k_root = k_probe sqrt(m0 / (m0 - v))`` (``m0`` the centre's Gershgorin value, ``v`` the box's) is largest
    is chosen: (certificate, m0, k_root, whether it proved ``k_probe``, the probes as attempts)."""
    moving = loop.box.sigma > 0
    zero = np.zeros(len(loop.box.sigma))
    lo, hi = np.where(moving, -k_probe, 0.0), np.where(moving, k_probe, 0.0)
    scored = []
    for W, how in _candidate_list(loop, design, M):
        c, k1 = _first_order_k(W, M, slopes)
        if c < 1.0 and not np.array_equal(W, common.W):
            scored.append((k1, W, how))
    scored.sort(key=lambda x: -x[0])
    picks: list[tuple[Array, str, _Certificate | None]] = [(common.W, common.how, common)]
    picks += [(W, how, None) for _, W, how in scored[:AFFINE_CANDIDATES]]
    best: tuple[_AffineCertificate, float, float, bool] | None = None
    attempts = []
    for W, how, cert in picks:
        aff = _affine_certificate(loop, cert if cert is not None else _certificate(loop, W, how), M, slopes)
        m0 = _affine_margin(loop, aff, zero, zero)[1]
        ok, v = _affine_margin(loop, aff, lo, hi)
        root = k_probe * float(np.sqrt(m0 / (m0 - v))) if m0 > 0 and v < m0 else (np.inf if m0 > 0 else 0.0)
        attempts.append({"k": k_probe, "proved": ok, "sub_boxes": 1, "screened": False, "certificate": "affine",
                         "probe": how})
        if best is None or root > best[2]:
            best = (aff, m0, root, ok)
    assert best is not None
    return (*best, attempts)


def _affine_search(loop: _Loop, aff: _AffineCertificate, order: Array, k_start: float, k_gate: float,
                   k_floor: float, m0: float, proved: float, direction: Array | None
                   ) -> tuple[float, list[dict[str, Any]], int]:
    """The largest ``k`` (above ``k_floor``, at most ``k_gate``) at which :func:`_affine_margin` proves the box
    ``|u| <= k``: (k, attempts, sub-boxes examined).  ``proved``: a ``k`` already proved (0: none).  From
    ``k_start``, a ``k`` whose box holds a float point where the affine function does not decrease
    (:func:`_affine_screen` at the destabilising direction of either sign and seeded random vertices) is
    skipped without a proof; after a whole-box proof with Gershgorin value ``v`` the next ``k`` is the root of
    the quadratic model ``m0 (1 - (k / k_root)^2)`` through ``v`` (``m0`` the centre's value), within
    ``[1 / K_DESCENT, AFFINE_MODEL_CAP]`` of ``k`` going down and ``[1 / AFFINE_MODEL_CAP, K_DESCENT]`` going
    up; once a proved and a failed ``k`` bracket the reach, geometric bisection with up to
    :data:`AFFINE_BOX_BUDGET` sub-boxes.  Stops at ``k_floor`` (the common function's ``k``: nothing to gain
    below it)."""
    m = len(loop.box.sigma)
    moving = loop.box.sigma > 0
    rng = np.random.default_rng(np.random.SeedSequence([AFFINE_SCREEN_SEED, m]))
    dirs = [np.where(moving, np.sign(rng.standard_normal(m)), 0.0) for _ in range(AFFINE_SCREEN_VERTICES)]
    if direction is not None and np.any(direction):
        dirs = [direction, -direction] + dirs
    attempts: list[dict[str, Any]] = []
    boxes, lo_k, hi_k = 0, proved, None
    k = min(k_start, k_gate)
    floor = max(k_floor, K_FLOOR)
    bisections = 0

    def margin(lo: Array, hi: Array) -> tuple[bool, float]:
        return _affine_margin(loop, aff, lo, hi)

    for _ in range(AFFINE_STEPS):
        bracketed = lo_k > 0.0 and hi_k is not None
        if bracketed and (bisections >= AFFINE_BISECTIONS or hi_k / lo_k < AFFINE_RATIO_TARGET):
            break
        if lo_k == 0.0 and k <= floor:
            break
        skip = _affine_screen(loop, aff, [k * s for s in dirs])
        v = None
        if skip:
            ok, used = False, 0
        elif not bracketed:
            ok, v = margin(np.where(moving, -k, 0.0), np.where(moving, k, 0.0))
            used = 1
        else:
            ok, used = _prove_box(loop, aff.base, k, order, AFFINE_BOX_BUDGET, margin=margin)
        bisections += 1 if bracketed and not skip else 0
        boxes += used
        attempts.append({"k": k, "proved": ok, "sub_boxes": used, "screened": skip, "certificate": "affine"})
        if ok:
            lo_k = max(lo_k, k)
        else:
            hi_k = k if hi_k is None else min(hi_k, k)
        if lo_k > 0.0 and hi_k is not None:
            k = float(np.sqrt(lo_k * hi_k))
            continue
        root = k * float(np.sqrt(m0 / (m0 - v))) if v is not None and m0 > 0 and v < m0 else None
        if ok:
            if k >= k_gate:
                break
            k = min(k_gate, k * (float(np.clip(root / k, 1.0 / AFFINE_MODEL_CAP, K_DESCENT)) if root
                                 else K_DESCENT))
        else:
            k *= float(np.clip(root / k, 1.0 / K_DESCENT, AFFINE_MODEL_CAP)) if root else 1.0 / K_DESCENT
    return lo_k, attempts, boxes

def mean_value_work(loop: _Loop) -> float:
    """The mean-value form's work measure: moving parameters x joint dimension^3."""
    return float(np.count_nonzero(loop.box.sigma > 0)) * float(loop.dim) ** 3


def _scaled_dominance(S: arb_mat) -> tuple[bool, float]:
    """Whether ``D S D`` is strictly diagonally dominant with a positive diagonal for the positive diagonal
    ``D = diag(x)``, ``x`` the float solution of ``B x = 1`` with ``B`` the comparison matrix (``B_ii`` the
    lower end of ``S_ii``, ``B_ij = -|S_ij|`` upper ends): checked in balls row by row,
    ``S_ii x_i - sum_j!=i |S_ij| x_j > 0`` (then every symmetric member of ``S`` is positive definite: Gershgorin
    on ``D S D``, a congruence); and the smallest ``(row) / x_i`` (for reading).  ``x`` is only a choice
    (exists with ``x > 0`` exactly when ``B`` is a nonsingular M-matrix); plain Gershgorin is ``x = 1``."""
    n = S.nrows()
    B = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            B[i, j] = float(S[i, i].lower()) if i == j else -float(S[i, j].abs_upper())
    try:
        x = np.linalg.solve(B, np.ones(n))
    except np.linalg.LinAlgError:
        return False, -np.inf
    if not np.all(np.isfinite(x)) or np.any(x <= 0):
        return False, -np.inf
    proved, worst = True, np.inf
    for i in range(n):
        v = S[i, i] * arb(float(x[i]))
        for j in range(n):
            if j != i:
                v -= S[i, j].abs_upper() * arb(float(x[j]))
        proved = proved and bool(v > 0)
        worst = min(worst, float(v.lower()) / float(x[i]))
    return proved, worst


def _positive_margin(S: arb_mat) -> tuple[bool, float]:
    """Every symmetric member of ``S`` positive definite: Gershgorin, or when it fails the scaled diagonal
    dominance of :func:`_scaled_dominance`; (proved, value for reading: the test that proved it, else
    Gershgorin's)."""
    ok, v = _gershgorin_margin(S)
    if ok:
        return ok, v
    ok2, v2 = _scaled_dominance(S)
    return (True, v2) if ok2 else (False, v)


def _margin_of(loop: _Loop, S: dict[int, arb_mat]) -> tuple[bool, float]:
    """:func:`_positive_margin` on the enclosures ``S(d)`` for every delay (stops at the first delay not
    proved)."""
    proved, out = True, np.inf
    for d in loop.delays:
        ok, v = _positive_margin(S[d])
        proved, out = proved and ok, min(out, v)
        if not proved:
            break
    return proved, out


def _prove_box(loop: _Loop, cert: _Certificate, k: float, order: Array, budget: int, mean_value: bool = True,
               margin: Callable[[Array, Array], tuple[bool, float]] | None = None) -> tuple[bool, int]:
    """Prove the decrease on the box |u| <= k by adaptive bisection; (proved, sub-boxes examined).  ``margin``
    proves one sub-box (default: the common function's :func:`_box_margin`)."""
    if margin is None:
        def margin(lo: Array, hi: Array) -> tuple[bool, float]:
            return _box_margin(loop, cert, lo, hi, mean_value)
    moving = loop.box.sigma > 0
    lo0 = np.where(moving, -k, 0.0)
    hi0 = np.where(moving, k, 0.0)
    stack = [(lo0, hi0)]
    examined = 0
    while stack:
        lo, hi = stack.pop()
        examined += 1
        if examined > budget:
            return False, examined - 1
        if margin(lo, hi)[0]:
            continue
        w = (hi - lo) * order
        i = int(np.argmax(w))
        if w[i] <= 0:
            return False, examined
        mid = 0.5 * (lo[i] + hi[i])
        a_hi, b_lo = hi.copy(), lo.copy()
        a_hi[i], b_lo[i] = mid, mid
        stack += [(lo, a_hi), (b_lo, hi)]
    return True, examined


def _split_order(loop: _Loop, cert: _Certificate, k: float) -> Array:
    """How much each parameter widens the enclosure (one-at-a-time sub-boxes of width 2k): the split order."""
    m = len(loop.box.sigma)
    base = _box_margin(loop, cert, np.zeros(m), np.zeros(m), mean_value=False)[1]
    out = np.zeros(m)
    for i in np.flatnonzero(loop.box.sigma > 0):
        lo, hi = np.zeros(m), np.zeros(m)
        lo[i], hi[i] = -k, k
        out[i] = max(base - _box_margin(loop, cert, lo, hi, mean_value=False)[1], 1e-300) / (2 * k)
    return out


# --------------------------------------------------------------------------
# the margin


@dataclasses.dataclass(frozen=True)
class RobustMargin:
    """The bracket ``[k_proven, k_unstable]`` and how it was found (see the module docstring)."""

    k_proven: float
    k_unstable: float | None
    unstable_factors: dict[str, float] | None
    unstable_sequence: list[int] | None
    unstable_growth: float | None
    moving: list[str]
    fixed: list[str]
    vacuous: str | None
    sub_boxes: int
    attempts: list[dict[str, Any]]
    nominal_contraction: float
    candidate: str
    seconds: float
    dimension: int
    state_fields: list[str]
    stage_seconds: dict[str, float]
    search_evaluations: int
    mean_value: bool = True
    #: which certificate proves k_proven: "common" (one quadratic function for the whole box), "affine" or
    #: "quadratic" (a Lyapunov matrix affine or quadratic in the parameters); the k the common and the
    #: parameter-dependent one proved (k_proven_affine, whichever its degree), and what became of the latter
    certificate: str = "common"
    k_proven_common: float = 0.0
    k_proven_affine: float | None = None
    affine: str = "not tried"
    #: the common function's candidate (``candidate`` names the certificate that proves k_proven)
    common_candidate: str = ""

    @property
    def ratio(self) -> float | None:
        if self.k_unstable is None or self.k_proven <= 0:
            return None
        return self.k_unstable / self.k_proven


def fixed_at_nominal(spec: PlantSpec) -> list[str]:
    """Labels of what the robust checks leave at nominal: the parameters with no spread (those of the vector
    with sigma 0, then the optional ones the spec gives none: ``K3[a]``, ``x[a]``, ``y[a]`` on a rigid
    platform, ``T0``)."""
    box = _parameter_box(spec)
    return [lab for lab, s in zip(box.labels, box.sigma) if s == 0] + box.fixed_extra


def vacuous_reason(spec: PlantSpec) -> str | None:
    """Why no parameter of the spec moves the model (None: some parameter does)."""
    box = _parameter_box(spec)
    if not np.any(box.sigma > 0):
        return "every spread of the spec's uncertainty is 0: the box is the nominal plant alone"
    if spec.platform.linear_model is not None:
        if period_index(spec) is not None:
            return ("the spec gives an explicit platform.linear_model, whose A, B, C do not move with the "
                    "parameters; its T0 spread moves the sampled plant (robust_sampled checks it), which this "
                    "proof does not cover: nothing is proven over the box")
        return ("the spec gives an explicit platform.linear_model, whose A, B, C do not move with the "
                "parameters: the box is the nominal plant alone")
    return None


_CACHE: dict[str, RobustMargin] = {}


def _cache_key(spec: PlantSpec, design: Design, delays: Sequence[int], k_max: float) -> str:
    h = hashlib.sha256()
    h.update(spec.model_dump_json().encode())
    r, k = design.remote, design.kalman
    for a in [r.F, *(k.L[d] for d in sorted(k.L)), *(r.A_star[d] for d in sorted(r.A_star))]:
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    for c in design.local:
        for a in (c.A, c.B, c.C, c.D):
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    h.update(repr((list(delays), k_max, BOX_BUDGET, K_BISECTIONS, AFFINE_BISECTIONS, AFFINE_BOX_BUDGET,
                   AFFINE_CANDIDATES, AFFINE_PROBE)).encode())
    return h.hexdigest()


def _largest_k(spec: PlantSpec, box: _Box) -> float:
    """Largest ``k`` the search looks at: no factor may reach zero (``1 - sigma k > 0``, by
    :data:`MAX_FACTOR_SHRINK`) and no position move may leave the geometry the schema proves sound
    (:func:`maglevctl.domain.spec.model.position_move_limit`, by the same margin)."""
    relative = box.sigma[box.base == 1.0]
    smax = float(np.max(relative)) if relative.size and np.any(relative > 0) else 0.0
    out = MAX_FACTOR_SHRINK / smax if smax > 0 else 0.0
    if position_index(spec) is not None:
        limit, _ = position_move_limit(list(spec.actuators), spec.platform.linear_model is None)
        reach = MAX_FACTOR_SHRINK * limit / spec.uncertainty.position
        out = reach if smax == 0 else min(out, reach)
    return out


def robust_margin(spec: PlantSpec, design: Design, delays: Sequence[int] | None = None,
                  k_max: float | None = None, parameter_dependent: bool = True) -> RobustMargin:
    """``[k_proven, k_unstable]`` of the deployed loop (cached per spec, design and delays).

    ``parameter_dependent``: also try the parameter-dependent certificates (affine or quadratic P(u))
    when the common function falls short of the gate; False: the common function's k alone (the
    parameter-dependent search costs about 30-40 s on the rig's designs against about 3 s)."""
    r = design.remote
    assert r is not None and design.kalman is not None
    delays = sorted(r.A_star) if delays is None else sorted(delays)
    box = _parameter_box(spec)
    if k_max is None:
        k_max = _largest_k(spec, box)
    key = _cache_key(spec, design, delays, k_max) + ("" if parameter_dependent else ":common")
    if key in _CACHE:
        return _CACHE[key]
    t0 = time.perf_counter()
    moving = [lab for lab, s in zip(box.labels, box.sigma) if s > 0]
    fixed = fixed_at_nominal(spec)
    old = ctx.prec
    ctx.prec = ARB_PREC
    try:
        loop = build_loop(spec, design, delays)
        M = deployed_loops(loop, box.base)
        vacuous = vacuous_reason(spec)
        nominal_stable = _worst_growth(M, _sequences(loop.delays, 2))[0] < 1.0
        t_search = time.perf_counter()
        found = None if vacuous or not nominal_stable else _search_unstable(loop, k_max)
        if not nominal_stable:
            g, seq = _worst_growth(M, _sequences(loop.delays, SEARCH_SEQUENCE_LENGTH))
            u0 = np.zeros(len(box.sigma))
            found = {"k": 0.0, "u": u0, "direction": u0, "growth": g, "sequence": list(seq), "evaluations": 1}
        t_search = time.perf_counter() - t_search
        t_cand = time.perf_counter()
        slopes = _slopes_float(loop) if vacuous is None and nominal_stable else []
        W, how, k_forecast = _lyapunov_candidate(loop, design, M, slopes)
        cert = _certificate(loop, W, how)
        t_cand = time.perf_counter() - t_cand
        t_proof = time.perf_counter()
        attempts: list[dict[str, Any]] = []
        boxes = 0
        k_proven = 0.0
        k_common, k_affine, kind, how, affine_note, t_affine = 0.0, None, "common", cert.how, "not tried", 0.0
        mean_value = mean_value_work(loop) <= MEAN_VALUE_WORK_LIMIT
        if vacuous is None and nominal_stable and cert.contraction < 1.0:
            k_hi = found["k"] if found is not None else k_max
            order = _split_order(loop, cert, min(ROBUST_REQUIRED_K, k_hi))

            def screened(k: float) -> bool:
                """A point of the box (along the search's destabilising direction, both signs) where V does
                not decrease in floating point: no proof on that box can succeed, so none is attempted."""
                if found is None or not np.any(found["direction"]):
                    return False
                return any(_max_norm(W, list(deployed_loops(loop, _factors(loop, sg * k * found["direction"])
                                                           ).values())) >= 1.0 for sg in (1.0, -1.0))

            # The gate's own k first, then the candidate's first-order forecast, then down by factors of
            # K_DESCENT until a box is proved (or K_FLOOR), then bisection between the proved and the failed
            # k.  A k that the float screen rejects costs no proof attempt and no bisection step.
            k_gate = min(ROBUST_REQUIRED_K, 0.5 * k_hi)
            k_try, lo_k, hi_k = k_gate, 0.0, k_hi
            # the bisection's upper end: the failed k, and no more than FORECAST_REACH times the forecast
            # (the mean-value form's reach is first order: far beyond the forecast a proof cannot succeed)
            k_reach = FORECAST_REACH * k_forecast if k_forecast > 0 else k_hi
            bisections = 0
            while bisections <= K_BISECTIONS:
                skip = screened(k_try)
                # while descending, the whole box alone: subdivision is for the bisection's finer steps
                ok, used = (False, 0) if skip else _prove_box(loop, cert, k_try, order,
                                                              BOX_BUDGET if lo_k > 0 else 1, mean_value)
                boxes += used
                attempts.append({"k": k_try, "proved": ok, "sub_boxes": used, "screened": skip,
                                 "certificate": "common"})
                if ok:
                    lo_k = k_proven = k_try
                else:
                    hi_k = min(hi_k, k_try)
                if lo_k > 0:
                    bisections += 0 if skip else 1
                    if hi_k / lo_k < BRACKET_RATIO_TARGET:
                        break
                    k_try = float(np.sqrt(lo_k * min(hi_k, max(k_reach, BRACKET_RATIO_TARGET * lo_k))))
                    continue
                nxt = k_try / K_DESCENT
                if k_try == k_gate and 0.0 < k_forecast < k_gate:
                    nxt = k_forecast
                if nxt < K_FLOOR:
                    break
                k_try = nxt
            k_common = k_proven
            # The parameters are constant in time (only the delay switches), so the Lyapunov matrix may
            # depend on them: the affine P(u), tried when the common function falls short of the gate.
            if k_proven >= ROBUST_REQUIRED_K:
                affine_note = "not tried: the common function reaches the gate"
            elif not parameter_dependent:
                affine_note = NOT_REQUIRED_NOTE
            elif not mean_value or affine_work(loop) > AFFINE_WORK_LIMIT:
                affine_note = f"not tried: work {affine_work(loop):.3g} above {AFFINE_WORK_LIMIT:.3g}"
            elif not slopes:
                affine_note = "not tried: no slopes"
            else:
                t_aff = time.perf_counter()
                # the candidates are probed at a k above the common one (it is the k to beat) and scored by
                # their quadratic models; the search starts at the chosen one's model root
                k_probe = AFFINE_PROBE * max(k_common, k_forecast, K_FLOOR)
                aff, m0, root, probe_ok, att = _affine_choice(loop, design, M, slopes, cert, min(k_probe, k_gate))
                attempts += att
                boxes += len(att)
                probed = min(k_probe, k_gate) if probe_ok else 0.0
                start = root if np.isfinite(root) else k_gate
                if _curvature_supported(spec):
                    # the second-order terms on the chosen W: the search is the quadratic function's (its
                    # proved k is a proved k of the same kind of certificate, a parameter-dependent P(u))
                    aff = _quadratic_certificate(loop, aff)
                    k_affine, att, used = _affine_search(
                        loop, aff, order, QUADRATIC_START * start, k_gate, max(k_common, probed), m0, 0.0,
                        None if found is None else found["direction"])
                    for a in att:
                        a["certificate"] = "quadratic"
                    if probed > k_affine:
                        k_affine, aff = probed, dataclasses.replace(aff, Q2={}, Q2a={}, YQ2Y={}, centres={})
                else:
                    k_affine, att, used = _affine_search(
                        loop, aff, order, start, k_gate, k_common, m0, probed,
                        None if found is None else found["direction"])
                attempts += att
                boxes += used
                affine_note = (f"{aff.kind}: proved k {k_affine:.4g}" if k_affine > 0
                               else "nothing above the common k proved")
                if k_affine > k_proven:
                    k_proven, kind, how = k_affine, aff.kind, aff.how
                t_affine = time.perf_counter() - t_aff
        elif vacuous is not None:
            # Nothing moves: the nominal decrease alone (a point box).
            m = len(box.sigma)
            boxes = 1
            attempts.append({"k": 0.0, "proved": _box_margin(loop, cert, np.zeros(m), np.zeros(m))[0],
                             "sub_boxes": 1})
        t_proof = time.perf_counter() - t_proof - t_affine
    finally:
        ctx.prec = old
    fac = None
    if found is not None:
        fac = {lab: float(v) for lab, v in zip(box.labels, box.base + box.sigma * found["u"])}
    out = RobustMargin(
        k_proven=float(k_proven), k_unstable=None if found is None else float(found["k"]),
        unstable_factors=fac, unstable_sequence=None if found is None else found["sequence"],
        unstable_growth=None if found is None else float(found["growth"]),
        moving=moving, fixed=fixed, vacuous=vacuous, sub_boxes=boxes, attempts=attempts,
        nominal_contraction=cert.contraction, candidate=how, seconds=time.perf_counter() - t0,
        dimension=loop.dim, state_fields=loop.fields,
        stage_seconds={"search": t_search, "candidate": t_cand, "proof": t_proof, "affine": t_affine},
        search_evaluations=0 if found is None else int(found["evaluations"]), mean_value=bool(mean_value),
        certificate=kind, k_proven_common=float(k_common), k_proven_affine=None if k_affine is None
        else float(k_affine), affine=affine_note, common_candidate=cert.how)
    _CACHE[key] = out
    return out


#: What the check says of the parameter-dependent certificates when it was not asked to try them.
NOT_REQUIRED_NOTE = ("not tried: robust is informational here (not in the gate); verify --require ...,robust "
                     "also tries the parameter-dependent certificates")


def robust_proof_check(spec: PlantSpec, design: Design, delays: Sequence[int] | None = None,
                       required_k: float = ROBUST_REQUIRED_K, parameter_dependent: bool = True) -> CheckResult:
    """The ``robust`` check: passes when ``k_proven >= required_k`` on a box that moves (not vacuous).

    ``parameter_dependent``: :func:`robust_margin`'s (verify passes True when the gate requires ``robust``)."""
    m = robust_margin(spec, design, delays, parameter_dependent=parameter_dependent)
    problems = []
    if m.vacuous:
        problems.append(f"vacuous: {m.vacuous}; nothing is proven about robustness")
    elif m.k_proven < required_k:
        problems.append(f"k_proven {m.k_proven:.3g} < the required {required_k:g} standard deviations")
    return CheckResult(
        passed=not problems,
        method=("PROVEN, output feedback, over the set: the deployed loop (plant, local controllers, lifted remote "
                "gain on the runtime Kalman predictor with its known-delay update, arbitrary delay switching "
                "within the design's delays) on the box p_i = p_i_nom (1 + sigma_i u_i) (a position coordinate "
                "p_i_nom + sigma u_i [m]; T0 a factor on the period the plant is sampled at), |u_i| <= k for every "
                "parameter with a spread at once, the others at nominal (fixed_at_nominal); one common quadratic Lyapunov function (float candidate) whose "
                "decrease is proved on an adaptive subdivision of the box in outward-rounded ball arithmetic "
                "(python-flint arb: parameter balls, arb_mat.exp for the ZOH, lifting and observer in balls, "
                "Gershgorin on a congruence; the direct enclosure, and a mean-value one from ball slopes when "
                "mean_value_form is true); when that falls short of required_k, also a parameter-dependent "
                "quadratic function V_u(z) = z'P(u)z with P(u) quadratic in u (certificate_kind 'quadratic', "
                "when the spreads move only the continuous A and B: a second-order Taylor form of the loop in "
                "balls) or affine in u ('affine': the slopes' mean-value form), P(u) > 0 and "
                "P(u) - M(d; u)'P(u)M(d; u) > 0 proved in balls for every delay and every u of the box (Gershgorin "
                "or scaled diagonal dominance): for parameters constant in time this is still a proof of "
                "stability under arbitrary delay switching for every plant of the box (not for parameters that "
                "vary in time); k_proven is the larger of the proved k (k_proven_common, k_proven_affine); "
                "k_unstable from a search for a destabilising parameter vector and "
                "periodic delay sequence (a counterexample, in floating point)"),
        tolerances={"required_k": required_k, "box_budget": BOX_BUDGET, "arb_prec_bits": ARB_PREC},
        numbers={"k_proven": m.k_proven, "k_unstable": m.k_unstable, "bracket_ratio": m.ratio,
                 "unstable_factors": m.unstable_factors, "unstable_delay_sequence": m.unstable_sequence,
                 "unstable_growth_per_period": m.unstable_growth, "moving_parameters": m.moving,
                 "fixed_at_nominal": m.fixed, "vacuous": m.vacuous, "sub_boxes": m.sub_boxes,
                 "attempt_k": [a["k"] for a in m.attempts], "attempt_proved": [a["proved"] for a in m.attempts],
                 "attempt_sub_boxes": [a["sub_boxes"] for a in m.attempts],
                 "nominal_contraction": m.nominal_contraction,
                 "lyapunov_candidate": m.candidate, "dimension": m.dimension, "state_fields": m.state_fields,
                 "mean_value_form": m.mean_value, "certificate_kind": m.certificate,
                 "k_proven_common": m.k_proven_common, "k_proven_affine": m.k_proven_affine,
                 "affine_certificate": m.affine, "common_candidate": m.common_candidate,
                 "attempt_certificate": [a.get("certificate", "common") for a in m.attempts],
                 "problems": problems},
    )
