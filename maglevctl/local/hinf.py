"""Discrete mixed-sensitivity H-infinity synthesis for the local level.

One SISO controller per maglev (docs/method.md §3).  The problem is

.. math::

    \\min_K \\left\\| \\begin{bmatrix} W_1 S \\\\ W_2 K S \\\\ W_3 T
    \\end{bmatrix} \\right\\|_\\infty,
    \\qquad S = (1 + G K)^{-1},\\; T = G K S,

with the loop convention ``e = r - y`` and ``v = K e`` (negative feedback).
On the paper's rig ``K1 < 0``, so the stabilising controller has a
*negative* gain; nothing here flips signs behind the caller's back.

Two routes to the same optimum are provided:

``method="bilinear"``
    The discrete plant and weights are mapped to continuous time by the
    normalised bilinear map ``z = (1 + s)/(1 - s)``, the continuous problem is
    solved by SLICOT ``SB10AD`` (gamma-iteration, then the central controller
    at the chosen gamma), and the controller is mapped back.  The H-infinity
    norm is invariant under the map (it only re-parametrises the boundary of
    the stability region: ``z = e^{j theta}`` <-> ``s = j tan(theta/2)``), so
    ``gamma_opt`` is the discrete optimum.  The *normalised* map is used, not
    the ``2/T0``-scaled Tustin map ``s = (2/T0)(z - 1)/(z + 1)``.  The two
    differ only by a frequency scaling ``s -> (2/T0) s``, which leaves gamma
    unchanged (checked: identical gamma_opt and Riccati condition estimates
    on the paper's maglevs), but the normalised map does not depend on
    ``T0`` and keeps the continuous state matrix at the scale of the
    discrete one (||A_c|| = 1.7 for maglev 1 with constant weights, against
    700 with the 2/T0 scaling; 34 vs 13600 with the integral weight).  That
    matters for what SB10AD does not scale for us: the absolute closed-loop
    stability test of its gamma-iteration and the bilinear map's own
    ``(I +- A)`` solves, whose conditioning is then the same for every
    sampling period.  The map also explains the controller zero near
    ``z = -1`` such designs show: a continuous controller that is (nearly)
    strictly proper maps to one with a factor (nearly) ``(z + 1)``.

``method="discrete"``
    SLICOT's discrete routine ``SB10DD`` is called directly; since it only
    answers "is this gamma admissible", ``gamma_opt`` is found by bisection
    on its feasibility (with a closed-loop stability check of every
    candidate).

The central controller *at* ``gamma_opt`` is degenerate: one of its poles
runs off to ``s = infinity`` in the bilinear domain, i.e. to ``z = -1``, and
(nearly) cancels a zero there; the realisation becomes ill conditioned.
Practical designs therefore sit a stated relative margin above the optimum,
``gamma = gamma_opt * (1 + backoff)``; :data:`DEFAULT_BACKOFF` is 1 %, the
relative tolerance at which MATLAB's ``hinfsyn`` gamma-iteration stops by
default.

Every returned design is checked for closed-loop stability of the discrete
loop of ``G`` and ``K``, and its weighted closed-loop norm is re-measured by
:func:`hinf_norm_discrete`, a frequency sweep that does not use SLICOT.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Callable, Literal, Union

import control
import numpy as np
from numpy.typing import NDArray

from maglevctl.domain.design import LocalController
from maglevctl.domain.errors import DesignError, InfeasibleError

__all__ = [
    "DEFAULT_BACKOFF",
    "GAMMA_MAX",
    "HINF_NORM_RTOL",
    "MixsynDesign",
    "Weight",
    "bilinear_c2d",
    "bilinear_d2c",
    "hinf_norm_discrete",
    "mixsyn_discrete",
    "weighted_closed_loop",
]

Weight = Union[float, int, control.TransferFunction, control.StateSpace]
"""A discrete SISO weight: a constant, or a system at the plant's ``dt``."""

Method = Literal["bilinear", "discrete"]

# --- tolerances ---------------------------------------------------------------

DEFAULT_BACKOFF: float = 0.01
"""Relative margin above gamma_opt for the central controller (1 %, as the
default stopping tolerance of MATLAB's hinfsyn gamma-iteration).  At zero
backoff the central controller is degenerate (pole at z = -1)."""

GAMMA_MAX: float = 1e6
"""Largest gamma searched.  A weighted closed-loop norm this large means no
useful design exists for these weights; reported as InfeasibleError."""

GAMMA_REL_TOL: float = 1e-6
"""Relative accuracy of gamma_opt.  Far finer than DEFAULT_BACKOFF so that
the backed-off gamma is set by the backoff, not by search noise."""

UNIT_CIRCLE_TOL: float = 1e-10
"""A pole with |p| >= 1 - UNIT_CIRCLE_TOL counts as "on or outside" the unit
circle.  Double-precision eigenvalues of small, well-scaled matrices are
accurate to ~1e-13; the paper's integral weight has |p| = 1 - 3e-4."""

PBH_RTOL: float = 1e-9
"""Relative singular-value threshold for the PBH rank tests of
stabilisability and detectability (relative to the pencil's norm)."""

BILINEAR_RCOND_MIN: float = 1e-12
"""Smallest reciprocal condition number of (I +- A) accepted by the bilinear
map; below it the system has a pole too close to z = -1 (or s = +1) for the
map to be computed reliably."""

HINF_NORM_RTOL: float = 1e-6
"""Relative accuracy claimed for :func:`hinf_norm_discrete` on peaks whose
-3 dB width exceeds the base-grid spacing: the golden-section refinement
converges to well below this; the bound is what the tests check."""

ACHIEVED_GAMMA_RTOL: float = 1e-4
"""The swept norm of a returned design may exceed the gamma it was designed
for by at most this relative amount (float round-off through the bilinear map
and the realisation of the closed loop) before the design is rejected."""

_GAMMA_FLOOR = 1e-8  # lower end of the gamma bracket when gamma = 1 is admissible
_GAMMA_LADDER = tuple(10.0 ** k for k in range(0, 7))  # 1 .. GAMMA_MAX
# SLICOT info codes meaning "gamma too small" (not admissible / Riccati has
# no stabilising solution / no stabilising controller), as opposed to a
# structurally irregular problem (rank defects, info 1-4).
_SB10AD_NOT_ADMISSIBLE = frozenset({6, 7, 8, 12})
_SB10DD_NOT_ADMISSIBLE = frozenset({5, 6, 7, 8})

_N_GRID_DEFAULT = 4000
_SWEEP_CHUNK = 2048  # frequencies per batched solve
_THETA_MIN = 1e-7  # rad/sample: lowest log-grid point; theta = 0 is added exactly
_N_PEAKS_REFINED = 5  # local maxima of the base grid refined by golden section
_GOLDEN_ITERS = 60  # bracket shrinks by 0.618**60 ~ 3e-13 of the grid spacing


# --- public result -------------------------------------------------------------


@dataclass(frozen=True)
class MixsynDesign:
    """A discrete mixed-sensitivity H-infinity controller and its certificates.

    The controller maps the tracking error ``e = r - y`` [V] to the coil
    voltage ``v`` [V]::

        X_C+ = A X_C + B e,   v = C X_C + D e      (sample period T0)

    Attributes
    ----------
    local : LocalController
        The controller itself (realisation, T0, gamma_opt, gamma,
        gamma_achieved, backoff, method); ``name`` is empty until the stage
        assigns the actuator's (:func:`maglevctl.local.design.to_local_controller`).
        ``gamma_opt`` is accurate to :data:`GAMMA_REL_TOL`; ``gamma_achieved``
        is measured by :func:`hinf_norm_discrete`, independently of SLICOT.
    closed_loop_poles : ndarray
        Poles (z-plane) of the discrete loop of plant and controller
        (plant states first, then controller states; weights excluded).
    closed_loop_spectral_radius : float
        ``max |closed_loop_poles|``; always < 1 for a returned design.
    gain_margin_low, gain_margin_high : float
        Gain margins of the loop ``L = G K`` as absolute ratios (not dB):
        the loop stays stable for loop gains ``k`` in
        ``(gain_margin_low, gain_margin_high)`` around the nominal 1.  The
        plant is open-loop unstable, so there is a gain-*reduction* margin
        (< 1; 0 if none) as well as the usual increase margin (> 1; ``inf``
        if none).  From :func:`control.stability_margins` (``returnall``).
    phase_margin_deg : float
        Smallest phase margin of ``L`` [deg]; ``inf`` if no gain crossover.
    crossover_frequency_rad_s : float
        Gain-crossover frequency of that phase margin [rad/s] (``nan`` if
        none).
    """

    local: LocalController
    closed_loop_poles: NDArray[np.complex128]
    closed_loop_spectral_radius: float
    gain_margin_low: float
    gain_margin_high: float
    phase_margin_deg: float
    crossover_frequency_rad_s: float

    @property
    def gain_margin(self) -> float:
        """The tighter of the two gain margins (closest to 1 in dB), as
        :func:`control.stability_margins` reports it without ``returnall``:
        a value < 1 is a gain-reduction margin."""
        lo, hi = self.gain_margin_low, self.gain_margin_high
        if lo <= 0.0:
            return hi
        if math.isinf(hi):
            return lo
        return lo if abs(math.log(lo)) <= abs(math.log(hi)) else hi

    @property
    def controller(self) -> control.StateSpace:
        """The controller ``e -> v`` as a discrete StateSpace at ``dt = T0``."""
        return self.local.ss


# --- input checking -------------------------------------------------------------


def _check_discrete_siso(sys: control.StateSpace | control.TransferFunction,
                         name: str) -> float:
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise DesignError(f"{name} must be SISO, got {sys.noutputs} outputs x "
                          f"{sys.ninputs} inputs")
    dt = sys.dt
    if dt is None or dt is True or isinstance(dt, bool) or not float(dt) > 0:
        raise DesignError(f"{name} must be discrete-time with a numeric sample "
                          f"period, got dt={dt!r}")
    return float(dt)


def _weight_ss(W: Weight | None, name: str, dt: float) -> control.StateSpace | None:
    """Check a weight (proper, stable, SISO, same dt) and return it as ss."""
    if W is None:
        return None
    if isinstance(W, (int, float, np.floating, np.integer)) and not isinstance(W, bool):
        w = float(W)
        if not math.isfinite(w):
            raise DesignError(f"weight {name} is not finite ({w})")
        return control.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)),
                          [[w]], dt)
    if not isinstance(W, (control.TransferFunction, control.StateSpace)):
        raise DesignError(f"weight {name} must be a number, TransferFunction or "
                          f"StateSpace, got {type(W).__name__}")
    if W.ninputs != 1 or W.noutputs != 1:
        raise DesignError(f"weight {name} must be SISO, got {W.noutputs} outputs x "
                          f"{W.ninputs} inputs")
    wdt = W.dt
    if wdt is None or isinstance(wdt, bool) or not float(wdt) > 0:
        raise DesignError(f"weight {name} must be discrete-time at dt={dt} s, "
                          f"got dt={wdt!r}")
    if not math.isclose(float(wdt), dt, rel_tol=1e-12):
        raise DesignError(f"weight {name} has dt={wdt} s but the plant has dt={dt} s")
    if isinstance(W, control.TransferFunction):
        num = np.trim_zeros(np.atleast_1d(np.asarray(W.num[0][0], float)), "f")
        den = np.trim_zeros(np.atleast_1d(np.asarray(W.den[0][0], float)), "f")
        if den.size == 0:
            raise DesignError(f"weight {name} has a zero denominator")
        if num.size > den.size:
            raise DesignError(f"weight {name} is improper (numerator degree "
                              f"{num.size - 1} > denominator degree {den.size - 1})")
        Wss = control.ss(control.minreal(W, verbose=False)) if num.size else \
            control.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[0.0]], dt)
    else:
        Wss = W
    poles = np.linalg.eigvals(Wss.A) if Wss.nstates else np.zeros(0)
    bad = poles[np.abs(poles) >= 1 - UNIT_CIRCLE_TOL]
    if bad.size:
        p = bad[np.argmax(np.abs(bad))]
        raise DesignError(f"weight {name} is unstable (pole at z={_fmt_z(p)}, |z|="
                          f"{abs(p):.6g}); weights must have all poles strictly "
                          f"inside the unit circle")
    return control.ss(Wss.A, Wss.B, Wss.C, Wss.D, dt)


def _fmt_z(z: complex) -> str:
    """A z-plane point for a message: real if it is real, else a+bj."""
    z = complex(z)
    return f"{z.real:.6g}" if z.imag == 0 else f"{z.real:.6g}{z.imag:+.6g}j"


def _pbh_defect(A: NDArray, M: NDArray, *, columns: bool) -> complex | None:
    """Return an eigenvalue with |lambda| >= 1 at which the PBH test fails."""
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if abs(lam) < 1 - UNIT_CIRCLE_TOL:
            continue
        pencil = (np.hstack([A - lam * np.eye(n), M]) if columns
                  else np.vstack([A - lam * np.eye(n), M]))
        s = np.linalg.svd(pencil, compute_uv=False)
        # rank n needed; the pencil has min(shape) = n singular values
        if s[n - 1] <= PBH_RTOL * max(s[0], 1.0):
            return complex(lam)
    return None


def _check_plant(G: control.StateSpace | control.TransferFunction) -> control.StateSpace:
    dt = _check_discrete_siso(G, "plant G")
    Gss = control.ss(G) if isinstance(G, control.TransferFunction) else G
    if Gss.nstates == 0:
        raise DesignError("plant G has no states")
    lam = _pbh_defect(Gss.A, Gss.B, columns=True)
    if lam is not None:
        raise DesignError(f"plant G is not stabilisable: mode at z={_fmt_z(lam)} is "
                          f"uncontrollable from v")
    lam = _pbh_defect(Gss.A, Gss.C, columns=False)
    if lam is not None:
        raise DesignError(f"plant G is not detectable: mode at z={_fmt_z(lam)} is "
                          f"unobservable from y")
    return control.ss(Gss.A, Gss.B, Gss.C, Gss.D, dt)


# --- bilinear map ----------------------------------------------------------------


def bilinear_d2c(A: NDArray, B: NDArray, C: NDArray, D: NDArray
                 ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Map a discrete realisation to continuous time by ``z = (1 + s)/(1 - s)``.

    ``Gc(s) = Gd((1 + s)/(1 - s))``; the unit circle ``e^{j theta}`` maps to
    ``s = j tan(theta/2)``, so H-infinity norms and stability are preserved.

    Raises
    ------
    DesignError
        If ``A`` has an eigenvalue at (or numerically near) ``z = -1``.
    """
    n = A.shape[0]
    if n == 0:
        return A.copy(), B.copy(), C.copy(), D.copy()
    M = np.eye(n) + A
    if 1 / np.linalg.cond(M) < BILINEAR_RCOND_MIN:
        raise DesignError("bilinear map: system has a pole at z = -1")
    Minv_A = np.linalg.solve(M, A - np.eye(n))
    Minv_B = np.linalg.solve(M, B)
    C_Minv = np.linalg.solve(M.T, C.T).T
    r2 = math.sqrt(2.0)
    return Minv_A, r2 * Minv_B, r2 * C_Minv, D - C @ Minv_B


def bilinear_c2d(A: NDArray, B: NDArray, C: NDArray, D: NDArray
                 ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Inverse of :func:`bilinear_d2c`: ``s = (z - 1)/(z + 1)``.

    Raises
    ------
    DesignError
        If ``A`` has an eigenvalue at (or numerically near) ``s = +1``.
    """
    n = A.shape[0]
    if n == 0:
        return A.copy(), B.copy(), C.copy(), D.copy()
    M = np.eye(n) - A
    if 1 / np.linalg.cond(M) < BILINEAR_RCOND_MIN:
        raise DesignError("bilinear map: continuous controller has a pole at s = 1")
    Minv_A = np.linalg.solve(M, np.eye(n) + A)
    Minv_B = np.linalg.solve(M, B)
    C_Minv = np.linalg.solve(M.T, C.T).T
    r2 = math.sqrt(2.0)
    return Minv_A, r2 * Minv_B, r2 * C_Minv, D + C @ Minv_B


# --- generalised plant -------------------------------------------------------------


def _augmented_plant(G: control.StateSpace, Ws: list[control.StateSpace | None]
                     ) -> tuple[NDArray, NDArray, NDArray, NDArray, int]:
    """Generalised plant P: inputs (r, v), outputs (z_1.., e), e = r - y.

    States are (x_G, x_W1, x_W2, x_W3) for the weights that are present.
    Returns A, B, C, D and the number of performance outputs.
    """
    AG, BG, CG, DG = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    nG = AG.shape[0]
    # Each weight's input, as rows over [x_G | r v]: W1 <- e, W2 <- v, W3 <- y.
    inputs = [
        (-CG, np.hstack([np.ones((1, 1)), -DG])),       # e = r - y
        (np.zeros((1, nG)), np.array([[0.0, 1.0]])),     # v
        (CG, np.hstack([np.zeros((1, 1)), DG])),         # y
    ]
    present = [(W, inp) for W, inp in zip(Ws, inputs) if W is not None]
    nw = [W.nstates for W, _ in present]
    n = nG + sum(nw)
    nz = len(present)
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    C = np.zeros((nz + 1, n))
    D = np.zeros((nz + 1, 2))
    A[:nG, :nG] = AG
    B[:nG, 1:] = BG
    k = nG
    for i, (W, (cx, du)) in enumerate(present):
        AW, BW, CW, DW = (np.asarray(M, float) for M in (W.A, W.B, W.C, W.D))
        ni = AW.shape[0]
        sl = slice(k, k + ni)
        A[sl, sl] = AW
        A[sl, :nG] = BW @ cx
        B[sl, :] = BW @ du
        C[i, :nG] = (DW @ cx)[0]
        C[i, sl] = CW[0]
        D[i, :] = (DW @ du)[0]
        k += ni
    C[nz, :nG] = -CG[0]
    D[nz, :] = [1.0, -DG[0, 0]]
    return A, B, C, D, nz


def _lft_closed_loop_A(A: NDArray, B: NDArray, C: NDArray, D: NDArray,
                       K: tuple[NDArray, NDArray, NDArray, NDArray]) -> NDArray:
    """State matrix of P with u = K(y_meas) closed (last input/output pair)."""
    AK, BK, CK, DK = K
    B2, C2, D22 = B[:, -1:], C[-1:, :], D[-1:, -1:]
    # u = CK xK + DK y2, y2 = C2 x + D22 u  ->  u = (1 - DK D22)^-1 (CK xK + DK C2 x)
    F = 1.0 / (1.0 - (DK @ D22)[0, 0])
    Acl = np.block([
        [A + F * B2 @ DK @ C2, F * B2 @ CK],
        [BK @ (C2 + F * D22 @ DK @ C2), AK + F * BK @ D22 @ CK],
    ])
    return Acl


# --- the two synthesis routes -------------------------------------------------------


def _slycot():
    # lazy: the one place a missing slycot becomes a DesignError (python-control imports without it)
    try:
        import slycot
    except ImportError as exc:  # pragma: no cover - slycot is a hard dependency
        raise DesignError("H-infinity synthesis needs slycot, which is not "
                          "installed") from exc
    return slycot


def _sb10ad(P: tuple[NDArray, NDArray, NDArray, NDArray], gamma: float, job: int):
    sl = _slycot()
    A, B, C, D = P
    n, m, np_ = A.shape[0], B.shape[1], C.shape[0]
    return sl.sb10ad(n, m, np_, 1, 1, gamma, A, B, C, D, job=job,
                     gtol=GAMMA_REL_TOL)


def _slycot_error_message(exc: Exception, gamma: float) -> str:
    info = getattr(exc, "info", None)
    causes = {
        1: "a performance channel has an invariant zero on the stability "
           "boundary (check W2/W3 and plant zeros on the unit circle)",
        2: "the plant has a pole or the r->e channel a zero on the stability "
           "boundary (plant poles on the unit circle?)",
        3: "D12 is rank deficient: W2 (or W3*G) must be nonzero at z = -1",
        4: "D21 is rank deficient",
    }
    return causes.get(info, f"SLICOT reported info={info} at gamma={gamma:.6g}: {exc}")


def _first_admissible(admissible: Callable[[float], bool]) -> tuple[float, float]:
    """Bracket ``(lo, hi)``: ``hi`` the first admissible gamma on the ladder
    :data:`_GAMMA_LADDER`, ``lo`` the previous rung (or a tiny positive value).

    The search climbs from small gamma rather than starting at GAMMA_MAX
    because the Riccati equations of both SLICOT routines lose accuracy at
    very large gamma (SB10DD fails with "X-Riccati not solved" at 1e6 on the
    Skogestad-Postlethwaite example sampled at 1 ms, though it is feasible).
    """
    lo = _GAMMA_FLOOR
    for g in _GAMMA_LADDER:
        if admissible(g):
            return lo, g
        lo = g
    raise InfeasibleError(f"no stabilising controller with gamma below {GAMMA_MAX:g}")


def _bilinear_design(P_d, backoff: float) -> tuple[float, tuple, float]:
    sl = _slycot()
    Pc = bilinear_d2c(*P_d)

    def admissible(g: float) -> bool:
        try:
            _sb10ad(Pc, g, job=4)
        except sl.exceptions.SlycotArithmeticError as exc:
            if getattr(exc, "info", None) in _SB10AD_NOT_ADMISSIBLE:
                return False
            raise DesignError(f"H-infinity synthesis failed: "
                              f"{_slycot_error_message(exc, g)}") from exc
        return True

    _lo, hi = _first_admissible(admissible)
    try:
        # job=3: SB10AD's own gamma-iteration (bisection, then a scan) from
        # the admissible start ``hi`` down to relative accuracy GAMMA_REL_TOL.
        gopt = float(_sb10ad(Pc, hi, job=3)[0])
    except sl.exceptions.SlycotArithmeticError as exc:
        raise DesignError(f"SB10AD gamma-iteration failed: "
                          f"{_slycot_error_message(exc, hi)}") from exc
    gamma = gopt * (1.0 + backoff)
    try:
        out = _sb10ad(Pc, gamma, job=4)
    except sl.exceptions.SlycotArithmeticError as exc:
        raise DesignError(f"central controller at gamma={gamma:.6g} (gamma_opt="
                          f"{gopt:.6g}, backoff={backoff:g}) failed: "
                          f"{_slycot_error_message(exc, gamma)}") from exc
    Kc = tuple(np.asarray(M, float) for M in out[1:5])
    return gopt, bilinear_c2d(*Kc), gamma


def _sb10dd_try(P_d, gamma: float):
    """Controller from SB10DD at ``gamma`` if admissible and stabilising, else None."""
    sl = _slycot()
    A, B, C, D = P_d
    n, m, np_ = A.shape[0], B.shape[1], C.shape[0]
    try:
        out = sl.sb10dd(n, m, np_, 1, 1, gamma, A, B, C, D)
    except sl.exceptions.SlycotArithmeticError as exc:
        if getattr(exc, "info", None) in _SB10DD_NOT_ADMISSIBLE:
            return None
        raise DesignError(f"H-infinity synthesis failed: "
                          f"{_slycot_error_message(exc, gamma)}") from exc
    K = tuple(np.asarray(M, float) for M in out[1:5])
    # SB10DD certifies the Riccati conditions; stability of the closed loop
    # is re-checked because near gamma_opt round-off can break it.
    Acl = _lft_closed_loop_A(A, B, C, D, K)
    if np.max(np.abs(np.linalg.eigvals(Acl))) >= 1 - UNIT_CIRCLE_TOL:
        return None
    return K


def _discrete_design(P_d, backoff: float) -> tuple[float, tuple, float]:
    lo, hi = _first_admissible(lambda g: _sb10dd_try(P_d, g) is not None)
    # Log-space bisection on admissibility down to relative width GAMMA_REL_TOL.
    while hi / lo - 1.0 > GAMMA_REL_TOL:
        mid = math.sqrt(lo * hi)
        if _sb10dd_try(P_d, mid) is None:
            lo = mid
        else:
            hi = mid
    gopt = hi
    gamma = gopt * (1.0 + backoff)
    K = _sb10dd_try(P_d, gamma)
    if K is None:
        raise DesignError(f"SB10DD: no stabilising central controller at "
                          f"gamma={gamma:.6g} although gamma_opt={gopt:.6g}")
    return gopt, K, gamma


# --- closed loops and norms ----------------------------------------------------------


def _loop_matrices(G: control.StateSpace, K: control.StateSpace
                   ) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray]:
    """Closed loop of G and K with e = r - y, v = K e.

    Returns ``Acl, Br, Ce, De, Cv, Dv`` such that with chi = (x_G, x_K),
    ``chi+ = Acl chi + Br r``, ``e = Ce chi + De r`` and ``v = Cv chi + Dv r``.
    """
    AG, BG, CG, DG = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    AK, BK, CK, DK = (np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))
    # e = r - CG xG - DG (CK xK + DK e)  ->  e = s0 (r - CG xG - DG CK xK)
    den = 1.0 + (DG @ DK)[0, 0]
    if abs(den) < np.finfo(float).eps:
        raise DesignError("closed loop is ill-posed: 1 + G(inf) K(inf) = 0")
    s0 = 1.0 / den
    Ce = s0 * np.hstack([-CG, -DG @ CK])
    De = np.array([[s0]])
    # v = CK xK + DK e
    Cv = np.hstack([np.zeros((1, AG.shape[0])), CK]) + DK @ Ce
    Dv = DK @ De
    Acl = np.block([[AG, np.zeros((AG.shape[0], AK.shape[0]))],
                    [np.zeros((AK.shape[0], AG.shape[0])), AK]])
    Acl = Acl + np.vstack([BG @ Cv, BK @ Ce])
    Br = np.vstack([BG @ Dv, BK @ De])
    return Acl, Br, Ce, De, Cv, Dv


def weighted_closed_loop(G: control.StateSpace | control.TransferFunction,
                         K: control.StateSpace | control.TransferFunction,
                         W1: Weight | None, W2: Weight | None,
                         W3: Weight | None) -> control.StateSpace:
    """The weighted closed loop ``r -> [W1 S; W2 K S; W3 T]`` (discrete).

    Loop convention ``e = r - y``, ``v = K e``; ``S r = e``, ``K S r = v``,
    ``T r = y``.  Weights given as ``None`` are left out (their row is
    omitted).  Built by closing the loop directly in state space (not through
    the generalised plant used for synthesis), so its norm is an independent
    check of the synthesis.

    Parameters
    ----------
    G : StateSpace or TransferFunction
        Discrete SISO plant ``v [V] -> y [V]``.
    K : StateSpace or TransferFunction
        Discrete SISO controller ``e [V] -> v [V]`` at the same ``dt``.
    W1, W2, W3 : float, TransferFunction, StateSpace or None
        Discrete weights (dimensionless).

    Returns
    -------
    StateSpace
        States (x_G, x_K, x_W1, x_W2, x_W3); one input; one output per weight.
    """
    Gss = control.ss(G)
    dt = _check_discrete_siso(Gss, "plant G")
    Kss = control.ss(K)
    kdt = _check_discrete_siso(Kss, "controller K")
    if not math.isclose(kdt, dt, rel_tol=1e-12):
        raise DesignError(f"controller K has dt={kdt} s but the plant has dt={dt} s")
    Ws = [_weight_ss(W, nm, dt) for W, nm in zip((W1, W2, W3), ("W1", "W2", "W3"))]
    Acl, Br, Ce, De, Cv, Dv = _loop_matrices(Gss, Kss)
    CG, DG = np.asarray(Gss.C, float), np.asarray(Gss.D, float)
    Cy = np.hstack([CG, np.zeros((1, Kss.nstates))]) + DG @ Cv
    Dy = DG @ Dv
    signals = [(Ce, De), (Cv, Dv), (Cy, Dy)]
    n0 = Acl.shape[0]
    present = [(W, sig) for W, sig in zip(Ws, signals) if W is not None]
    n = n0 + sum(W.nstates for W, _ in present)
    A = np.zeros((n, n))
    A[:n0, :n0] = Acl
    B = np.zeros((n, 1))
    B[:n0] = Br
    C = np.zeros((len(present), n))
    D = np.zeros((len(present), 1))
    k = n0
    for i, (W, (Cs, Ds)) in enumerate(present):
        AW, BW, CW, DW = (np.asarray(M, float) for M in (W.A, W.B, W.C, W.D))
        sl = slice(k, k + AW.shape[0])
        A[sl, sl] = AW
        A[sl, :n0] = BW @ Cs
        B[sl] = BW @ Ds
        C[i, :n0] = (DW @ Cs)[0]
        C[i, sl] = CW[0]
        D[i] = (DW @ Ds)[0]
        k += AW.shape[0]
    return control.ss(A, B, C, D, dt)


def _sigma_max(A: NDArray, B: NDArray, C: NDArray, D: NDArray,
               theta: NDArray) -> NDArray:
    """Largest singular value of C (e^{j theta} I - A)^{-1} B + D per theta."""
    n = A.shape[0]
    zs = np.exp(1j * np.asarray(theta, float))
    if n == 0:
        H = np.broadcast_to(D.astype(complex), (zs.size,) + D.shape)
    else:
        # Batched dense LU solves, in chunks to bound memory (n is small here:
        # plant + controller + weights, typically < 20 states).
        H = np.empty((zs.size,) + D.shape, complex)
        eye = np.eye(n)
        for k in range(0, zs.size, _SWEEP_CHUNK):
            zc = zs[k:k + _SWEEP_CHUNK]
            X = np.linalg.solve(zc[:, None, None] * eye - A, np.broadcast_to(
                B.astype(complex), (zc.size,) + B.shape))
            H[k:k + zc.size] = C @ X + D
    if H.shape[1] == 1 or H.shape[2] == 1:
        return np.sqrt(np.sum(np.abs(H) ** 2, axis=(1, 2)))
    return np.linalg.svd(H, compute_uv=False)[:, 0]


def hinf_norm_discrete(sys: control.StateSpace | control.TransferFunction, *,
                       n_grid: int = _N_GRID_DEFAULT) -> tuple[float, float]:
    """H-infinity norm of a stable discrete system by frequency sweep.

    Evaluates the largest singular value on the unit circle at ``theta = 0``,
    ``theta = pi``, ``n_grid`` log-spaced points in ``[1e-7, pi]`` and
    ``n_grid`` linear points in ``[0, pi]`` (rad/sample), then refines the
    largest few local maxima by golden-section search inside their grid
    bracket.  It uses no SLICOT routine, so it can check SLICOT's results.

    Accuracy: relative error below :data:`HINF_NORM_RTOL` for any peak wider
    than the local grid spacing; a resonance narrower than the grid can be
    missed (there is no guarantee, unlike Hamiltonian-based methods).

    Parameters
    ----------
    sys : StateSpace or TransferFunction
        Discrete system (any ``dt``); must be stable.
    n_grid : int
        Points in each of the log and linear base grids.

    Returns
    -------
    peak : float
        ``max_theta sigma_max(H(e^{j theta}))``; ``inf`` if ``sys`` has a pole
        on or outside the unit circle.
    theta_peak : float
        Frequency of the peak [rad/sample] (divide by ``dt`` for rad/s).
    """
    S = control.ss(sys)
    if S.dt is None or S.dt == 0:
        raise DesignError("hinf_norm_discrete needs a discrete-time system")
    A, B, C, D = (np.asarray(M, float) for M in (S.A, S.B, S.C, S.D))
    if A.shape[0] and np.max(np.abs(np.linalg.eigvals(A))) >= 1 - UNIT_CIRCLE_TOL:
        return math.inf, math.nan
    if n_grid < 16:
        raise DesignError(f"n_grid must be at least 16, got {n_grid}")
    grid = np.unique(np.concatenate([
        [0.0, math.pi],
        np.geomspace(_THETA_MIN, math.pi, n_grid),
        np.linspace(0.0, math.pi, n_grid),
    ]))
    vals = _sigma_max(A, B, C, D, grid)
    # Local maxima of the base grid (endpoints included), largest first.
    is_max = np.ones(grid.size, bool)
    is_max[1:] &= vals[1:] >= vals[:-1]
    is_max[:-1] &= vals[:-1] >= vals[1:]
    idx = np.flatnonzero(is_max)
    idx = idx[np.argsort(vals[idx])[::-1][:_N_PEAKS_REFINED]]
    best_v, best_t = float(vals.max()), float(grid[np.argmax(vals)])
    invphi = (math.sqrt(5.0) - 1.0) / 2.0

    def f(t: float) -> float:
        return float(_sigma_max(A, B, C, D, np.array([t]))[0])

    for i in idx:
        a = grid[max(i - 1, 0)]
        b = grid[min(i + 1, grid.size - 1)]
        c = b - invphi * (b - a)
        d = a + invphi * (b - a)
        fc, fd = f(c), f(d)
        for _ in range(_GOLDEN_ITERS):
            if fc >= fd:
                b, d, fd = d, c, fc
                c = b - invphi * (b - a)
                fc = f(c)
            else:
                a, c, fc = c, d, fd
                d = a + invphi * (b - a)
                fd = f(d)
        for t, v in ((c, fc), (d, fd)):
            if v > best_v:
                best_v, best_t = v, float(t)
    return best_v, best_t


# --- the public synthesis ---------------------------------------------------------


def _margins(Gss: control.StateSpace, K: control.StateSpace) -> tuple[float, float, float, float]:
    """Gain margins (reduction, increase), smallest phase margin [deg] and its crossover [rad/s] of G K."""
    with warnings.catch_warnings():
        # python-control announces its fallback from the polynomial to the
        # frequency-response method for this (unstable-plant) loop; the
        # fallback is what we want, the message is noise for a core module.
        warnings.filterwarnings("ignore", message="stability_margins",
                                category=UserWarning)
        gms, pms, _sms, _wpc, wgc, _wms = control.stability_margins(
            Gss * K, returnall=True)
    gms = np.atleast_1d(np.asarray(gms, float))
    pms = np.atleast_1d(np.asarray(pms, float))
    wgc = np.atleast_1d(np.asarray(wgc, float))
    below, above = gms[gms < 1.0], gms[gms > 1.0]
    gm_low = float(below.max()) if below.size else 0.0
    gm_high = float(above.min()) if above.size else math.inf
    if pms.size:
        j = int(np.argmin(np.abs(pms)))
        pm, w_c = float(pms[j]), float(wgc[j])
    else:
        pm, w_c = math.inf, math.nan
    return gm_low, gm_high, pm, w_c


def _ro(M: NDArray) -> NDArray:
    """A read-only copy of ``M`` (a controller's matrices are never changed after the design)."""
    M = np.array(M, copy=True)
    M.setflags(write=False)
    return M


def mixsyn_discrete(G: control.StateSpace | control.TransferFunction,
                    W1: Weight | None, W2: Weight | None, W3: Weight | None, *,
                    backoff: float = DEFAULT_BACKOFF,
                    method: Method = "bilinear") -> MixsynDesign:
    """Discrete mixed-sensitivity H-infinity design of a SISO controller.

    Minimises ``|| [W1 S; W2 K S; W3 T] ||_inf`` over stabilising ``K`` with
    ``e = r - y``, ``v = K e``, ``S = 1/(1 + G K)``, ``T = G K S``, then
    returns the central controller at ``gamma = gamma_opt * (1 + backoff)``.

    Parameters
    ----------
    G : StateSpace or TransferFunction
        Discrete SISO plant ``v [V] -> y [V]`` (e.g. the ZOH model of one
        maglev at ``dt = T0``).  Must be stabilisable and detectable.
    W1, W2, W3 : float, TransferFunction, StateSpace or None
        Weights on ``S``, ``K S`` and ``T`` (dimensionless): constants, or
        proper discrete systems at the plant's ``dt`` with all poles strictly
        inside the unit circle.  ``None`` omits that channel.  ``W2`` (or
        ``W3`` times the plant's feedthrough) must be nonzero at ``z = -1``
        for the problem to be regular.
    backoff : float
        Relative margin above ``gamma_opt`` (>= 0).  The central controller
        exactly at ``gamma_opt`` is degenerate: a pole runs to ``z = -1``
        (``s = infinity`` in the bilinear domain) and the realisation becomes
        ill conditioned, so a small margin is used; default
        :data:`DEFAULT_BACKOFF` (1 %).
    method : {"bilinear", "discrete"}
        ``"bilinear"``: normalised bilinear map + SLICOT SB10AD;
        ``"discrete"``: SLICOT SB10DD with gamma bisection.

    Returns
    -------
    MixsynDesign
        Controller of order ``n_G + n_W1 + n_W2 + n_W3``, checked for
        closed-loop stability, with its measured weighted norm.

    Raises
    ------
    DesignError
        Bad plant (not SISO/discrete, not stabilisable/detectable), bad weight
        (improper, unstable, wrong ``dt``; the message names the weight),
        an irregular problem, or a design that fails its own checks.
    InfeasibleError
        No stabilising controller with gamma below :data:`GAMMA_MAX`.
    """
    if not (isinstance(backoff, (int, float)) and math.isfinite(backoff)
            and backoff >= 0):
        raise DesignError(f"backoff must be a finite number >= 0, got {backoff!r}")
    if method not in ("bilinear", "discrete"):
        raise DesignError(f"method must be 'bilinear' or 'discrete', got {method!r}")
    Gss = _check_plant(G)
    dt = float(Gss.dt)
    Ws = [_weight_ss(W, nm, dt) for W, nm in zip((W1, W2, W3), ("W1", "W2", "W3"))]
    if all(W is None for W in Ws):
        raise DesignError("at least one of W1, W2, W3 must be given")
    A, B, C, D, _ = _augmented_plant(Gss, Ws)
    P_d = (A, B, C, D)
    if method == "bilinear":
        gopt, Kd, gamma = _bilinear_design(P_d, backoff)
    else:
        gopt, Kd, gamma = _discrete_design(P_d, backoff)
    AK, BK, CK, DK = Kd
    n_expected = A.shape[0]
    if AK.shape[0] != n_expected:
        raise DesignError(f"controller order {AK.shape[0]} differs from plant "
                          f"plus weight order {n_expected}")
    K = control.ss(AK, BK, CK, DK, dt)
    Acl = _loop_matrices(Gss, K)[0]
    cl_poles = np.linalg.eigvals(Acl)
    rho = float(np.max(np.abs(cl_poles)))
    if not rho < 1.0:
        raise DesignError(f"{method} design at gamma={gamma:.6g} does not "
                          f"stabilise the plant (closed-loop spectral radius "
                          f"{rho:.6g})")
    achieved, _ = hinf_norm_discrete(weighted_closed_loop(Gss, K, *Ws))
    if achieved > gamma * (1.0 + ACHIEVED_GAMMA_RTOL):
        raise DesignError(f"{method} design: measured weighted norm "
                          f"{achieved:.6g} exceeds the design gamma {gamma:.6g}")
    gm_low, gm_high, pm, w_c = _margins(Gss, K)

    return MixsynDesign(
        local=LocalController(
            name="", A=_ro(AK), B=_ro(BK), C=_ro(CK), D=_ro(DK), T0=dt,
            gamma_opt=gopt, gamma=gamma, gamma_achieved=float(achieved),
            backoff=float(backoff), method=method,
        ),
        closed_loop_poles=_ro(cl_poles), closed_loop_spectral_radius=rho,
        gain_margin_low=gm_low, gain_margin_high=gm_high,
        phase_margin_deg=pm, crossover_frequency_rad_s=w_c,
    )


def assess_given(G: control.StateSpace | control.TransferFunction, ctrl: tuple[NDArray, NDArray, NDArray, NDArray],
                 W1: Weight | None, W2: Weight | None, W3: Weight | None, *,
                 backoff: float = DEFAULT_BACKOFF) -> MixsynDesign:
    """A controller given by the user (not designed here), assessed like a design.

    Its weighted norm under the spec's weights is measured by
    :func:`hinf_norm_discrete` (``gamma`` and ``gamma_achieved``), the optimum
    of the same problem by a synthesis (``gamma_opt``, for comparison only),
    and ``backoff`` is how far above the optimum the given controller sits.

    Raises
    ------
    DesignError
        If the controller does not stabilise the plant (closed-loop spectral radius >= 1).
    """
    Gss = _check_plant(G)
    dt = float(Gss.dt)
    AK, BK, CK, DK = (np.atleast_2d(np.asarray(M, dtype=float)) for M in ctrl)
    n = AK.shape[0] if AK.size else 0
    AK, BK, CK, DK = AK.reshape(n, n), BK.reshape(n, 1), CK.reshape(1, n), DK.reshape(1, 1)
    K = control.ss(AK, BK, CK, DK, dt)
    cl_poles = np.linalg.eigvals(_loop_matrices(Gss, K)[0])
    rho = float(np.max(np.abs(cl_poles)))
    if not rho < 1.0:
        raise DesignError(f"the given controller does not stabilise the actuator's model (closed-loop spectral "
                          f"radius {rho:.6g} with e = r - y, v = K e; check the controller's sign convention)")
    Ws = [_weight_ss(W, nm, dt) for W, nm in zip((W1, W2, W3), ("W1", "W2", "W3"))]
    achieved, _ = hinf_norm_discrete(weighted_closed_loop(Gss, K, *Ws))
    gopt = mixsyn_discrete(Gss, W1, W2, W3, backoff=backoff).local.gamma_opt
    gm_low, gm_high, pm, w_c = _margins(Gss, K)

    return MixsynDesign(
        local=LocalController(
            name="", A=_ro(AK), B=_ro(BK), C=_ro(CK), D=_ro(DK), T0=dt,
            gamma_opt=float(gopt), gamma=float(achieved), gamma_achieved=float(achieved),
            backoff=float(achieved / gopt - 1.0), method="given",
        ),
        closed_loop_poles=_ro(cl_poles), closed_loop_spectral_radius=rho,
        gain_margin_low=gm_low, gain_margin_high=gm_high,
        phase_margin_deg=pm, crossover_frequency_rad_s=w_c,
    )
