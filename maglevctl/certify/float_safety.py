"""What float32 rounding of the controller coefficients does to stability.

The local controllers are shipped in double and in float variants (codegen).
The float variant's coefficients are the float32-nearest values of the double
ones; this module measures how far that rounding moves each controller's
poles (state-space and second-order-section forms), the local-only platform
loop, and the lifted closed loop of every delay, and says whether rounding
breaks stability.

The local closed loop of docs/method.md §3 is affine in the controller matrices
(:func:`maglevctl.local.closed_loop.local_closed_loop`), so the plant at T0 is
recovered from the design's own ``A0, B0, C0`` and the double controllers
(:func:`plant_from_local_loop`) and closed again with the rounded ones; no
plant spec is needed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from dataclasses import replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from maglevctl.local.closed_loop import local_closed_loop, spectral_radius
from maglevctl.domain.design import Array, LocalController, RemoteController
from maglevctl.lifted.lifting import augment_integral, lift_dual_rate
from maglevctl.domain.errors import DesignError

__all__ = [
    "LOOP_REBUILD_RTOL",
    "LocalFloatReport",
    "FloatSafetyReport",
    "round_float32",
    "matched_pole_shift",
    "sos_poles",
    "plant_from_local_loop",
    "analyse_float_safety",
    "U32",
    "U64",
    "ARITHMETIC_SAFETY",
    "gamma",
    "lti_output_error_gain",
    "sos_cascade_maps",
    "local_arithmetic",
    "remote_step_depth",
    "remote_step_abs",
    "switched_output_error_bound",
]

#: Rebuilding the design's A0/B0 from the recovered plant and the double
#: controllers must agree to this relative (Frobenius) error: the recovery is
#: a handful of flops per entry on O(1..100) numbers, so a few hundred eps.
#: A larger mismatch means the design's closed loop was not built from its
#: own local controllers and the float analysis would be meaningless.
LOOP_REBUILD_RTOL = 1e-10

#: Unit roundoff of IEEE-754 binary32 and binary64 (round to nearest).
U32 = 2.0 ** -24
U64 = 2.0 ** -53

#: The arithmetic-error bounds below are first order in the unit roundoff:
#: they are evaluated on the exact trajectory instead of the computed one and
#: drop O(m u) relative terms (m u < 1e-5 for every depth here).  Doubling
#: them covers what is dropped with a wide margin.
ARITHMETIC_SAFETY = 2.0

#: A power series sum_i |A^i B| is summed until ||A^J|| <= this; the rest is
#: bounded by the geometric tail ||A^J|| / (1 - ||A^J||) (added, not dropped).
SERIES_TAIL = 1e-6

#: At most this many powers are summed (the doubling holds n x J numbers, so
#: this also caps memory at a few MB); a controller whose powers have not
#: decayed to SERIES_TAIL by then (a pole within ~5e-5 of the unit circle)
#: has no useful worst-case gain and is reported as null.
SERIES_MAX_TERMS = 2 ** 18


def round_float32(a: Array | float) -> Array:
    """Values rounded to the nearest float32, returned as float64 (exact)."""
    return np.asarray(np.asarray(a, dtype=np.float64).astype(np.float32), dtype=np.float64)


def matched_pole_shift(p: Array, q: Array) -> float:
    """Largest |p_i - q_pi(i)| under the pairing that minimises the total distance.

    Parameters
    ----------
    p, q : ndarray of complex, same length
        Two pole sets (e.g. double and float32-rounded).

    Returns
    -------
    float
        0.0 for empty sets.
    """
    p, q = np.asarray(p, dtype=complex), np.asarray(q, dtype=complex)
    if p.size == 0:
        return 0.0
    cost = np.abs(p[:, None] - q[None, :])
    rows, cols = linear_sum_assignment(cost)
    return float(np.max(cost[rows, cols]))


def sos_poles(sos: Array) -> Array:
    """Poles of second-order sections stored as rows ``[b0, b1, b2, a1, a2]`` (a0 = 1).

    A first-order section (a2 = 0) contributes one pole.
    """
    poles: list[complex] = []
    for row in np.atleast_2d(sos):
        a1, a2 = float(row[3]), float(row[4])
        if a2 != 0.0:
            poles.extend(np.roots([1.0, a1, a2]).tolist())
        elif a1 != 0.0:
            poles.append(complex(-a1))
    return np.array(poles, dtype=complex)


def plant_from_local_loop(
    A0: Array, B0: Array, C0: Array, controllers: Sequence[LocalController]
) -> tuple[Array, Array, Array]:
    """Recover the plant ``(Ad, Bd, C)`` at T0 from the local closed loop.

    Inverts the block structure of :func:`maglevctl.local.closed_loop.local_closed_loop`:
    ``B0[:n_x] = Bd Dk``, ``A0[:n_x, n_x:] = Bd Ck``, ``A0[:n_x, :n_x] = Ad - Bd Dk C``.
    Column i of Bd comes from ``D_i`` when it is non-zero, otherwise from the
    controller's output row ``C_i``.

    Raises
    ------
    DesignError
        If a controller has ``D = 0`` and ``C = 0`` (its actuator column cannot
        be recovered), or the rebuilt loop does not match ``A0, B0`` to
        :data:`LOOP_REBUILD_RTOL`.
    """
    A0, B0, C0 = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A0, B0, C0))
    orders = [c.order for c in controllers]
    n_x = A0.shape[0] - sum(orders)
    n = len(controllers)
    if n_x <= 0 or B0.shape != (A0.shape[0], n) or C0.shape != (n, A0.shape[0]):
        raise DesignError(f"local closed loop shapes A0 {A0.shape}, B0 {B0.shape}, C0 {C0.shape} do not fit "
                          f"{n} controllers of orders {orders}")
    C = C0[:, :n_x]
    Bd = np.zeros((n_x, n))
    offset = n_x
    for i, c in enumerate(controllers):
        D = float(c.D[0, 0])
        Cc = np.asarray(c.C, dtype=float).reshape(-1)
        if D != 0.0:
            Bd[:, i] = B0[:n_x, i] / D
        elif c.order and np.any(Cc != 0.0):
            Bd[:, i] = A0[:n_x, offset:offset + c.order] @ Cc / float(Cc @ Cc)
        else:
            raise DesignError(f"controller {c.name}: D = 0 and C = 0, its plant input cannot be recovered")
        offset += c.order
    Dk = np.diag([float(c.D[0, 0]) for c in controllers])
    Ad = A0[:n_x, :n_x] + Bd @ Dk @ C
    loop = local_closed_loop(Ad, Bd, C, [(c.A, c.B, c.C, c.D) for c in controllers])
    err = max(np.linalg.norm(loop.A0 - A0) / max(np.linalg.norm(A0), 1.0),
              np.linalg.norm(loop.B0 - B0) / max(np.linalg.norm(B0), 1.0))
    if err > LOOP_REBUILD_RTOL:
        raise DesignError(f"the design's local closed loop A0/B0 does not match its local controllers "
                          f"(relative error {err:.3g}); re-run design-local")
    return Ad, Bd, C


@dataclass(frozen=True)
class LocalFloatReport:
    """float32 rounding of one local controller.

    Attributes
    ----------
    name : str
    poles : ndarray of complex
        Poles of the double state-space controller.
    ss_pole_shift : float
        Largest matched pole move when A is rounded to float32.
    sos_pole_shift : float
        Largest matched pole move when the SOS denominators are rounded.
    max_pole_modulus_double, max_pole_modulus_float : float
        Largest controller pole modulus before and after rounding (both forms).
    crossed_unit_circle : bool
        A pole inside the unit circle in double is on or outside it in float.
    """

    name: str
    poles: Array
    ss_pole_shift: float
    sos_pole_shift: float
    max_pole_modulus_double: float
    max_pole_modulus_float: float
    crossed_unit_circle: bool


@dataclass(frozen=True)
class FloatSafetyReport:
    """Stability of the design with float32-rounded local controller coefficients.

    Attributes
    ----------
    local : tuple of LocalFloatReport
    local_loop_rho_double, local_loop_rho_float : float or None
        Spectral radius of the local-only platform loop A0 (None without A0).
    lifted_rho_double, lifted_rho_float : dict[int, float]
        Per delay d, spectral radius of the remote closed loop A*(d) - B*(d) F
        (on (Psi, s) with integral action) with the double and with the
        float32-rounded local controllers (F and the remote level in double).
        Empty without a remote design.
    problems : tuple of str
        Why rounding breaks stability; empty when it does not.
    arithmetic : dict
        Arithmetic-error bounds of the shipped step functions (JSON-ready):
        ``unit_roundoff``, ``safety_factor``, ``local`` (per controller,
        :func:`local_arithmetic`) and, with a remote design, ``remote``
        (precision, :func:`remote_step_depth`, gamma).
    """

    local: tuple[LocalFloatReport, ...]
    local_loop_rho_double: float | None
    local_loop_rho_float: float | None
    lifted_rho_double: dict[int, float]
    lifted_rho_float: dict[int, float]
    problems: tuple[str, ...]
    arithmetic: dict[str, object] = field(default_factory=dict)

    @property
    def stable(self) -> bool:
        """True when float32 rounding breaks no stability property."""
        return not self.problems

    def as_dict(self) -> dict[str, object]:
        """JSON-ready summary (sorted, no arrays of complex numbers)."""
        return {
            "stable": self.stable,
            "problems": list(self.problems),
            "local": [
                {
                    "actuator": r.name,
                    "ss_pole_shift": r.ss_pole_shift,
                    "sos_pole_shift": r.sos_pole_shift,
                    "max_pole_modulus_double": r.max_pole_modulus_double,
                    "max_pole_modulus_float": r.max_pole_modulus_float,
                    "crossed_unit_circle": r.crossed_unit_circle,
                }
                for r in self.local
            ],
            "local_loop_spectral_radius": {"double": self.local_loop_rho_double, "float": self.local_loop_rho_float},
            "lifted_spectral_radius": {
                str(d): {"double": self.lifted_rho_double[d], "float": self.lifted_rho_float[d]}
                for d in sorted(self.lifted_rho_double)
            },
            "arithmetic_error": self.arithmetic,
        }


def _rounded(c: LocalController) -> LocalController:
    return replace(c, A=round_float32(c.A), B=round_float32(c.B), C=round_float32(c.C), D=round_float32(c.D))


def _max_modulus(p: Array) -> float:
    return float(np.max(np.abs(p))) if p.size else 0.0


def _lifted_rhos(A0: Array, B0: Array, remote: RemoteController) -> dict[int, float]:
    out: dict[int, float] = {}
    for d in sorted(remote.delays):
        A_star, B_star = lift_dual_rate(A0, B0, remote.N, d)
        if remote.integral:
            A_star, B_star = augment_integral(A_star, B_star, remote.integrator_map @ remote.C_star)
        out[d] = spectral_radius(A_star - B_star @ remote.F)
    return out


def analyse_float_safety(
    local: Sequence[LocalController],
    sos: Mapping[str, Array],
    local_closed_loop_mats: Mapping[str, Array] | None,
    remote: RemoteController | None,
) -> FloatSafetyReport:
    """Measure what float32 rounding of the local controllers does.

    Parameters
    ----------
    local : sequence of LocalController
        The double controllers, in actuator order.
    sos : mapping name -> ndarray, shape (n_sections, 5)
        Each controller's second-order sections ``[b0, b1, b2, a1, a2]`` in double.
    local_closed_loop_mats : mapping with A0, B0, C0, or None
        The design's local closed loop; without it only the controller poles are analysed.
    remote : RemoteController or None
        With a remote design, the lifted closed loop is analysed per delay.

    Returns
    -------
    FloatSafetyReport
        Including the arithmetic-error bounds of the float local step
        functions and the depth of the double remote step.
    """
    problems: list[str] = []
    reports = []
    for c in local:
        p = np.linalg.eigvals(c.A) if c.order else np.zeros(0, dtype=complex)
        pf = np.linalg.eigvals(round_float32(c.A)) if c.order else np.zeros(0, dtype=complex)
        ps = sos_poles(sos[c.name])
        psf = sos_poles(round_float32(sos[c.name]))
        mod_d = max(_max_modulus(p), _max_modulus(ps))
        mod_f = max(_max_modulus(pf), _max_modulus(psf))
        crossed = bool(mod_d < 1.0 <= mod_f)
        if crossed:
            problems.append(f"actuator {c.name}: float32 rounding moves a controller pole from modulus "
                            f"{mod_d:.17g} to {mod_f:.17g} (on or outside the unit circle)")
        reports.append(LocalFloatReport(
            name=c.name, poles=p, ss_pole_shift=matched_pole_shift(p, pf),
            sos_pole_shift=matched_pole_shift(ps, psf) if ps.size == psf.size else float("inf"),
            max_pole_modulus_double=mod_d, max_pole_modulus_float=mod_f, crossed_unit_circle=crossed,
        ))
    rho_d = rho_f = None
    lifted_d: dict[int, float] = {}
    lifted_f: dict[int, float] = {}
    if local_closed_loop_mats is not None:
        A0, B0, C0 = (np.asarray(local_closed_loop_mats[k], dtype=float) for k in ("A0", "B0", "C0"))
        Ad, Bd, C = plant_from_local_loop(A0, B0, C0, local)
        rounded = [_rounded(c) for c in local]
        loop_f = local_closed_loop(Ad, Bd, C, [(c.A, c.B, c.C, c.D) for c in rounded])
        rho_d, rho_f = spectral_radius(A0), spectral_radius(loop_f.A0)
        if rho_d < 1.0 <= rho_f:
            problems.append(f"local-only platform loop: spectral radius {rho_d:.17g} in double, "
                            f"{rho_f:.17g} with float32 controllers")
        if remote is not None:
            lifted_d = _lifted_rhos(A0, B0, remote)
            lifted_f = _lifted_rhos(loop_f.A0, loop_f.B0, remote)
            for d in sorted(lifted_f):
                if lifted_f[d] >= 1.0:
                    problems.append(f"delay {d}: lifted closed-loop spectral radius {lifted_f[d]:.17g} with "
                                    f"float32 local controllers (double: {lifted_d[d]:.17g})")
    arithmetic: dict[str, object] = {
        "unit_roundoff": {"float": U32, "double": U64},
        "safety_factor": ARITHMETIC_SAFETY,
        "local": [local_arithmetic(c, sos[c.name]) for c in local],
    }
    if remote is not None:
        n_psi = next(iter(remote.A_star.values())).shape[0]
        n_s = remote.integrator_map.shape[0] if remote.integral else 0
        depth = remote_step_depth(n_psi, int(remote.C_star.shape[0]), n_s)
        arithmetic["remote"] = {"precision": "double", "depth": depth, "gamma": gamma(depth, U64)}
    return FloatSafetyReport(tuple(reports), rho_d, rho_f, lifted_d, lifted_f, tuple(problems), arithmetic)


# ---- arithmetic error of the shipped step functions -------------------------------------------------
#
# Higham, Accuracy and Stability of Numerical Algorithms (2002), 3.1: an
# expression of sums and products evaluated in floating point, with at most m
# roundings along any path from an input to the result, differs from its exact
# value by at most gamma_m = m u / (1 - m u) times the same expression evaluated
# on absolute values (every coefficient, input and sign made non-negative).  A
# step function's per-step error delta_k is bounded so; it then propagates
# through the controller's own (exact, linear) recursion:
#     eps_{k+1} = T_k eps_k + delta_k,   |output error_k| <= sum_j |G Phi(k, j)| |delta_j|.
# The absolute-value expressions below mirror the evaluation order of the
# templates' step functions (templates/c_local.h.j2, c_remote.h.j2).


def gamma(m: int, u: float) -> float:
    """``gamma_m = m u / (1 - m u)`` (Higham 3.1): the relative error bound of m roundings."""
    return m * u / (1.0 - m * u)


def _power_sums(A: Array, B: Array, norm_ord: float) -> tuple[Array, float] | None:
    """``sum_{i<J} |A^i B|`` (columns of B) with J a power of two such that ``||A^J|| <= SERIES_TAIL``.

    Doubling: the block [A^0 B .. A^(J-1) B] is extended by A^J times itself.
    Returns the partial sum and ``q = ||A^J||`` (in the given induced norm), or
    None if no J up to :data:`SERIES_MAX_TERMS` reaches the tail.
    """
    block = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    power = np.asarray(A, dtype=float)
    J = 1
    while True:
        q = float(np.linalg.norm(power, norm_ord))
        if q <= SERIES_TAIL:
            return np.abs(block).sum(axis=1), q
        if J >= SERIES_MAX_TERMS:
            return None
        block = np.concatenate([block, power @ block], axis=1)
        power = power @ power
        J *= 2


def lti_output_error_gain(
    A: Array, B: Array, C: Array, D: float, A_abs: Array, B_abs: Array, C_abs: Array, D_abs: float,
    depth: int, unit_roundoff: float,
) -> float | None:
    """Worst-case first-order output error of a SISO step function, per unit of ``max |e|``.

    The step is ``v = C x + D e; x <- A x + B e`` in exact arithmetic; its
    floating-point evaluation errs per step by at most ``gamma_depth`` times
    ``A_abs |x| + B_abs |e|`` (state) and ``C_abs |x| + D_abs |e|`` (output),
    the absolute-value expressions of the code.  With ``|e_k| <= E`` the state
    is bounded elementwise by ``X E``, ``X = sum_i |A^i B|``, so for every
    input sequence and every step

        |v_float - v_exact| <= gain * E,
        gain = gamma_depth (sum_j |C A^j| (A_abs X + B_abs) + C_abs X + D_abs).

    Infinite sums are truncated at ``||A^J|| <= SERIES_TAIL`` and their tails
    bounded geometrically and added.

    Returns
    -------
    float or None
        The gain; None when A has no useful bound (spectral radius >= 1 or a
        pole too close to the unit circle).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    if n == 0:
        return gamma(depth, unit_roundoff) * float(D_abs)
    if spectral_radius(A) >= 1.0:
        return None
    xs = _power_sums(A, np.asarray(B, dtype=float).reshape(n, 1), np.inf)
    cs = _power_sums(A.T, np.asarray(C, dtype=float).reshape(n, 1), np.inf)  # ||A^T||_inf = ||A||_1
    if xs is None or cs is None:
        return None
    (X, qx), (S, qc) = xs, cs
    X = X + qx / (1.0 - qx) * float(np.max(X))
    z = np.asarray(A_abs, dtype=float) @ X + np.asarray(B_abs, dtype=float).reshape(n)
    tail = qc / (1.0 - qc) * float(np.sum(S)) * float(np.max(z))
    total = float(S @ z) + tail + float(np.asarray(C_abs, dtype=float).reshape(n) @ X) + float(D_abs)
    return gamma(depth, unit_roundoff) * total


def _sos_step(sos: Array, w: Array, u: float, absolute: bool) -> tuple[Array, float]:
    """One DF2T cascade step as the template evaluates it; with ``absolute`` its absolute-value expression."""
    f = np.abs if absolute else (lambda z: z)
    sign = 1.0 if absolute else -1.0
    nxt = np.zeros_like(w)
    for s, row in enumerate(np.atleast_2d(sos)):
        b0, b1, b2, a1, a2 = (float(f(q)) for q in row)
        y = b0 * u + w[2 * s]
        nxt[2 * s] = b1 * u + sign * a1 * y + w[2 * s + 1]
        nxt[2 * s + 1] = b2 * u + sign * a2 * y
        u = y
    return nxt, u


def sos_cascade_maps(sos: Array) -> tuple[Array, Array, Array, float, Array, Array, Array, float]:
    """State space of a DF2T cascade (state w = (w1, w2) per section) and of its absolute-value expression.

    Returns ``(A, B, C, D, A_abs, B_abs, C_abs, D_abs)``: ``w+ = A w + B u``,
    ``y = C w + D u``, and the same for the step evaluated on absolute values
    (which is linear in ``(|w|, |u|)``).  Read off by unit vectors.
    """
    n = 2 * np.atleast_2d(sos).shape[0]
    maps = []
    for absolute in (False, True):
        A = np.zeros((n, n)); C = np.zeros(n)
        for i in range(n):
            unit = np.zeros(n); unit[i] = 1.0
            A[:, i], C[i] = _sos_step(sos, unit, 0.0, absolute)
        B, D = _sos_step(sos, np.zeros(n), 1.0, absolute)
        maps.append((A, B, C, D))
    (A, B, C, D), (Aa, Ba, Ca, Da) = maps
    return A, B, C, D, Aa, Ba, Ca, Da


def local_arithmetic(c: LocalController, sos: Array) -> dict[str, object]:
    """float32 arithmetic-error gains of one controller's float step functions (JSON-ready).

    ``ss_f`` and ``sos_f``: ``depth`` (roundings along the longest path of one
    step: order + 1 for the state space, 2 n_sections + 3 for the cascade)
    and ``gain`` (:func:`lti_output_error_gain` on the float32-rounded
    coefficients, times :data:`ARITHMETIC_SAFETY`): the float step function's
    output differs from the exact evaluation of the same float32 coefficients
    by at most ``gain * max_k |e_k|``.  ``gain`` is null without a bound.
    """
    out: dict[str, object] = {"actuator": c.name}
    rc = _rounded(c)
    depth = c.order + 1
    g = lti_output_error_gain(rc.A, rc.B, rc.C, float(rc.D[0, 0]), np.abs(rc.A), np.abs(rc.B), np.abs(rc.C),
                              abs(float(rc.D[0, 0])), depth, U32)
    out["ss_f"] = {"depth": depth, "gain": None if g is None else ARITHMETIC_SAFETY * g}
    sf = round_float32(sos)
    depth = 2 * np.atleast_2d(sf).shape[0] + 3
    g = lti_output_error_gain(*sos_cascade_maps(sf), depth, U32)
    out["sos_f"] = {"depth": depth, "gain": None if g is None else ARITHMETIC_SAFETY * g}
    return out


def remote_step_depth(n_psi: int, n_y: int, n_s: int) -> int:
    """Roundings along the longest path of one remote step (templates/c_remote.h.j2).

    Prediction ``A Psi + B r``: n_psi + 2; innovation ``y - C pred``:
    n_psi + 2 more; correction ``pred + L innov``: n_y + 2 more; feedback
    ``F [Psi; s]``: n_psi + n_s + 1 more (the sign flip is exact).  The
    integrator update (1, or n_y + 2 with combined outputs) is shorter.
    """
    return (n_psi + 2) + (n_psi + 2) + (n_y + 2) + (n_psi + n_s + 1)


def remote_step_abs(
    remote: RemoteController, L: Array, C: Array, d: int, psi: Array, r_prev: Array, s: Array, y: Array
) -> Array:
    """Absolute-value expression of one remote step, per component of (Psi_hat, r, s) after it.

    Mirrors the evaluation of templates/c_remote.h.j2: prediction, innovation,
    correction, feedback, integrator update, each on absolute values.
    """
    A, B = np.abs(remote.A_star[d]), np.abs(remote.B_star[d])
    P = A @ np.abs(psi) + B @ np.abs(r_prev)
    I = np.abs(y) + np.abs(C) @ P
    H = P + np.abs(L) @ I
    n_psi = H.size
    F = np.abs(remote.F)
    R = F[:, :n_psi] @ H
    S = np.zeros(0)
    if remote.integral:
        R = R + F[:, n_psi:] @ np.abs(s)
        S = np.abs(s) + np.abs(remote.integrator_map) @ np.abs(y)
    return np.concatenate([H, R, S])


def switched_output_error_bound(T: Sequence[Array], delta: Sequence[Array], rows: Array | slice) -> Array:
    """First-order bound on the output error of a linear recursion with per-step errors.

    ``eps_{k+1} = T_k eps_k + delta_k`` (``eps_0 = 0``, ``|delta_k| <=
    delta[k]``); returns, per step k, ``sum_{j<=k} |R T_k .. T_{j+1}| delta_j``
    for the output rows R of ``eps_{k+1}``: each entry bounds the error of
    those components after step k.  Exact products, O(K^2) small products.
    """
    K = len(T)
    n = np.asarray(T[0]).shape[0]
    R0 = np.eye(n)[rows]
    out = np.zeros((K, R0.shape[0]))
    for k in range(K):
        W = R0
        acc = np.zeros(R0.shape[0])
        for j in range(k, -1, -1):
            acc += np.abs(W) @ np.asarray(delta[j])
            if j > 0:
                W = W @ T[j]
        out[k] = acc
    return out
