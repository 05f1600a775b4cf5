"""The controllers as they run online: the one reference implementation.

Code generation (its C step functions are tested against these) and the
simulator both use these definitions, so there is one meaning of "the
controller".

Local controller i at T0 (docs/method.md §3)::

    v = C x + D e;  x <- A x + B e          (e = r - y)

Remote controller at T = N T0 (docs/method.md §4.2, 4.3, 5), once per period k,
with y_k the frozen measurement and d_prev = d((k-1)T) learned from the bus
timing::

    Psi_pred = A*(d_prev) Psihat_{k-1} + B*(d_prev) r_{k-1}
    Psihat_k = Psi_pred + L(d_prev) (y_k - C Psi_pred)
    r_k      = -F Psihat_k                    (or -F [Psihat_k; s_k] with integral action)
    s_{k+1}  = s_k - C_int y_k                (integral action: accumulated position error; C_int = I
                                               unless the platform has more maglevs than rigid-body
                                               directions, see lifting.integrator_map)

L(d) is the steady-state Kalman gain of the recursion at fixed d (the
recursion's gains converge to it within a few periods; an embedded target
stores three gains instead of running a Riccati recursion).  At start-up
Psihat = 0, r_{-1} = 0, s_0 = 0 and the first period's d_prev is taken as
the most probable delay.

Buffered policy (remote/policies.py): each slave keeps a :class:`ReferenceBuffer`;
a packet that arrives at or before tick d_max of the period is applied at tick
d_max, a later one is discarded and the previous reference holds; the remote
side is told ``d_prev = N`` after a late period.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.signal

from maglevctl.domain.design import Array, KalmanGains, LocalController, RemoteController


@dataclass
class LocalControllerState:
    """Running state of one local controller."""

    ctrl: LocalController
    x: Array = field(default=None)  # type: ignore[assignment]
    #: Amplifier limit |v| <= limit [V] (inf: no saturation, the design's linear controller).
    limit: float = math.inf
    #: Anti-windup gain L_aw (order,), or None for none (see :func:`anti_windup_gain`).
    aw: Array | None = None

    def __post_init__(self) -> None:
        if self.x is None:
            self.x = np.zeros(self.ctrl.order)

    def step(self, e: float) -> float:
        """One T0 step: return the (saturated) v for error e and advance the state."""
        c = self.ctrl
        v = float((c.C @ self.x)[0] + c.D[0, 0] * e) if c.order else float(c.D[0, 0] * e)
        v_sat = min(max(v, -self.limit), self.limit)
        if c.order:
            self.x = c.A @ self.x + c.B[:, 0] * e
            if self.aw is not None and v_sat != v:
                self.x = self.x + self.aw * (v_sat - v)
        return v_sat

    def switch_to(self, ctrl: LocalController, v_prev: float, e: float,
                  gains: tuple[Array, Array] | None = None) -> None:
        """Bumpless transfer to ``ctrl`` at a tick with error e: its state becomes ``g_v v_prev + g_e e``
        (:func:`bumpless_gains`), so its first output is the last applied ``v_prev``."""
        g_v, g_e = bumpless_gains(ctrl) if gains is None else gains
        self.ctrl = ctrl
        self.x = g_v * v_prev + g_e * e


@dataclass
class RemoteControllerState:
    """Running state of the remote observer-based controller."""

    remote: RemoteController
    kalman: KalmanGains
    psi_hat: Array = field(default=None)  # type: ignore[assignment]
    r_prev: Array = field(default=None)  # type: ignore[assignment]
    s: Array = field(default=None)  # type: ignore[assignment]
    started: bool = False
    #: Reference limit |r_i| <= r_limit applied by the slaves [V] (inf: none).
    r_limit: float = math.inf
    #: Condition the integrator on a clipped reference (anti-windup; integral action only).
    anti_windup: bool = False

    def __post_init__(self) -> None:
        n_psi = next(iter(self.remote.A_star.values())).shape[0]
        n_r = self.remote.F.shape[0]
        if self.psi_hat is None:
            self.psi_hat = np.zeros(n_psi)
        if self.r_prev is None:
            self.r_prev = np.zeros(n_r)
        if self.s is None:
            self.s = np.zeros(self.remote.integrator_map.shape[0])

    def step(self, y: Array, d_prev: int) -> Array:
        """One remote period: measurement y_k and the previous period's delay -> r_k."""
        r = self.remote
        A, B = r.mode_pair(d_prev)  # buffered policy: d_prev = N after a late packet (the dropout mode)
        C = self.kalman.C
        L = self.kalman.L[d_prev]
        psi_pred = A @ self.psi_hat + B @ self.r_prev
        self.psi_hat = psi_pred + L @ (np.asarray(y, dtype=float) - C @ psi_pred)
        return self.output(y)

    def output(self, y: Array) -> Array:
        """The second half of a period (also after :meth:`reinitialise`): r_k from Psihat and s, clipped,
        then the integrator's step and its conditioning; the predictor keeps the applied r."""
        r = self.remote
        state = np.concatenate([self.psi_hat, self.s]) if r.integral else self.psi_hat
        r_k = -(r.F @ state)
        r_sat = np.clip(r_k, -self.r_limit, self.r_limit)
        if r.integral:
            self.s = self.s - self.remote.integrator_map @ np.asarray(y, dtype=float)
            if self.anti_windup and np.any(r_sat != r_k):
                self.s = self.s + integrator_conditioning_gain(r) @ (r_k - r_sat)
        self.r_prev = r_sat
        return r_sat

    def reinitialise(self, y: Array, r_applied: Array, d: int) -> None:
        """Reconnection after a loss: restart the predictor from the fresh measurement y.

        Psihat becomes the Kalman update of a zero prior with the stationary covariance P(d)
        (``P C' (C P C' + W)^-1 y``), its reference part the slaves' applied reference, and the
        previous reference ``r_applied``; the integrator keeps its value (it was frozen during the loss).
        """
        y = np.asarray(y, dtype=float)
        self.psi_hat = reinitialisation_gain(self.kalman, d) @ y
        n_r = self.r_prev.shape[0]
        self.psi_hat[-n_r:] = r_applied
        self.r_prev = np.asarray(r_applied, dtype=float).copy()


@dataclass
class ReferenceBuffer:
    """One slave's reference under the buffered policy: apply r at the d_max-th T0 tick of the period.

    Per T0 tick, in order: :meth:`freeze` at the period's first tick (FREEZE), :meth:`receive` when a
    packet arrives during the tick, then :meth:`step`, which returns the reference the local controller
    uses in that tick.  A packet received after tick d_max (a late packet) is discarded.
    """

    d_max: int
    r: float = 0.0
    pending: float = 0.0
    has_pending: bool = False
    tick: int = 0

    def freeze(self) -> None:
        """Start of a slow period: the tick count restarts, an unapplied packet is dropped."""
        self.tick = 0
        self.has_pending = False

    def receive(self, r: float) -> bool:
        """A packet with reference r arrives in the current tick; False (discarded) if late."""
        if self.tick > self.d_max:
            return False
        self.pending, self.has_pending = float(r), True
        return True

    def step(self) -> float:
        """The reference for this tick (the pending one from tick d_max on), then advance the tick."""
        if self.tick == self.d_max and self.has_pending:
            self.r, self.has_pending = self.pending, False
        self.tick += 1
        return self.r


def most_probable_delay(remote: RemoteController) -> int:
    """The delay assumed for the first period, before the bus has revealed one."""
    return int(remote.delays[int(np.argmax(remote.probabilities))])


#: Anti-windup: controller modes slower than this many T0 (|lambda| > exp(-1/this)) are the ones a saturation
#: winds up; the anti-windup gain places them at this time constant (10 T0 = 50 ms on the rig, about the local
#: closed loop's own time constants), leaving faster modes alone.
ANTI_WINDUP_TAU = 10.0


def anti_windup_gain(ctrl: LocalController) -> Array:
    """Anti-windup gain L_aw (order,) of a local controller: modal back-calculation.

    ``x <- A x + B e + L_aw (v_sat - v)`` has, while the output saturates, the state matrix A - L_aw C.
    L_aw is designed so that A - L_aw C keeps every mode of A faster than :data:`ANTI_WINDUP_TAU` T0
    and pulls the slower ones (the integral weight's near-integrator) in to that time constant, at
    their own angle (pole placement on (A', C'); one output, so the gain is unique).  A controller
    without slow modes (a constant weight) gets L_aw = 0: its state forgets a saturation within a
    few ticks by itself.  Zero too for a static controller, or if a slow mode is unobservable from v
    (then no output feedback can move it).
    """
    n = ctrl.order
    if n == 0:
        return np.zeros(0)
    A, C = np.asarray(ctrl.A, dtype=float), np.asarray(ctrl.C, dtype=float).reshape(1, n)
    rho = math.exp(-1.0 / ANTI_WINDUP_TAU)
    poles = np.linalg.eigvals(A)
    slow = np.abs(poles) > rho
    if not slow.any():
        return np.zeros(n)
    target = np.where(slow, poles / np.abs(np.where(slow, poles, 1.0)) * rho, poles)
    try:
        # distinct targets, as place_poles needs (a repeated pole is nudged by a relative 1e-6)
        for i in range(n):
            for j in range(i):
                if abs(target[i] - target[j]) < 1e-9:
                    target[i] = target[i] * (1.0 - 1e-6)
        L = scipy.signal.place_poles(A.T, C.T, target).gain_matrix.T[:, 0]
    except (ValueError, np.linalg.LinAlgError):
        return np.zeros(n)
    return np.asarray(L, dtype=float)


def reinitialisation_gain(kalman: KalmanGains, d: int) -> Array:
    """``P(d) C' (C P(d) C' + W)^-1`` (n_psi, n_y): the Kalman update of a zero prior with the stationary
    covariance of mode d (the most probable delay's when the mode has none), applied to a fresh y."""
    P = kalman.P[d] if d in kalman.P else next(iter(kalman.P.values()))
    C = kalman.C
    return P @ C.T @ np.linalg.inv(C @ P @ C.T + kalman.W)


def integrator_conditioning_gain(remote: RemoteController) -> Array:
    """G_s = pinv(F_s) (n_s, n_r): the integrator change that makes -F (Psi, s) equal the applied reference."""
    n_s = remote.integrator_map.shape[0]
    return np.linalg.pinv(remote.F[:, -n_s:])


def bumpless_gains(ctrl: LocalController) -> tuple[Array, Array]:
    """(g_v, g_e), each (order,): the incoming controller's state at a switch is ``x = g_v v_prev + g_e e``.

    Its first output equals the last applied one, ``C x + D e = v_prev``, and its state is the one it
    would settle to under the current error: in the real Schur basis of A, split into the modes faster
    than :data:`ANTI_WINDUP_TAU` (w_1) and the slower ones (w_2, the integral weight's near-integrator),
    the fast modes sit at their steady state for the error e and the slow state, ``w_1 = (I - T_11)^-1
    (T_12 w_2 + b_1 e)``, and the slow modes carry what the output needs (the least-norm w_2).  Without slow
    modes the fast steady state is corrected by the least-norm state change that makes the output
    continuous.  Zero for a static controller.
    """
    n = ctrl.order
    if n == 0:
        return np.zeros(0), np.zeros(0)
    A = np.asarray(ctrl.A, dtype=float)
    B = np.asarray(ctrl.B, dtype=float).reshape(n)
    C = np.asarray(ctrl.C, dtype=float).reshape(n)
    D = float(np.asarray(ctrl.D).reshape(-1)[0])
    rho = math.exp(-1.0 / ANTI_WINDUP_TAU)
    T, Z, k = scipy.linalg.schur(A, output="real", sort=lambda re, im: math.hypot(re, im) <= rho)
    if k == n:
        x_e = np.linalg.solve(np.eye(n) - A, B)
        g_v = C / (C @ C)
        return g_v, x_e - g_v * (C @ x_e + D)
    Z1, Z2 = Z[:, :k], Z[:, k:]
    inv = np.linalg.inv(np.eye(k) - T[:k, :k]) if k else np.zeros((0, 0))
    b1 = (Z.T @ B)[:k]
    M = Z1 @ inv @ T[:k, k:] + Z2           # x = M w_2 + Z1 inv b1 e
    h = C @ M                               # C x = h w_2 + c1 e
    c1 = float(C @ Z1 @ inv @ b1)
    h_pinv = h / (h @ h)
    g_v = M @ h_pinv
    return g_v, -(D + c1) * g_v + Z1 @ inv @ b1


@dataclass
class SlaveLink:
    """One slave's view of the remote level: missed-update counter, hold, ramp and blend.

    Call :meth:`update` once per remote period, when the period's reference is applied (or would have
    been), with the packet's reference or None if it missed (lost, or later than the period).  The
    returned reference is what the slave applies until the next update:

    * received, connected: the packet's r (clipped to ``limit``);
    * 1..K misses: the last applied reference held; K+1..K+M: ramped linearly to zero
      (``r_hold (1 - (m - K)/M)``); later: 0 (local level alone);
    * the j-th packet after a miss (j = 1..M): ``(1 - j/M) r_base + (j/M) r``, r_base the reference
      applied when the packet came, so the reference never steps.
    """

    hold: int
    ramp: int
    limit: float = math.inf
    r: float = 0.0
    misses: int = 0
    r_hold: float = 0.0
    r_base: float = 0.0
    blend: int = 0  # packets received since reconnection, while blending (0: not blending)

    def update(self, packet: float | None) -> float:
        if packet is None:
            if self.misses == 0:
                self.r_hold = self.r
            self.misses += 1
            self.blend = 0
            m = self.misses
            if m <= self.hold:
                self.r = self.r_hold
            elif m < self.hold + self.ramp:
                self.r = self.r_hold * (1.0 - (m - self.hold) / self.ramp)
            else:
                self.r = 0.0
            return self.r
        r_new = min(max(float(packet), -self.limit), self.limit)
        if self.misses > 0:
            self.misses = 0
            self.r_base = self.r
            self.blend = 1
        if self.blend:
            w = self.blend / self.ramp
            self.r = (1.0 - w) * self.r_base + w * r_new
            self.blend = 0 if self.blend >= self.ramp else self.blend + 1
        else:
            self.r = r_new
        return self.r
