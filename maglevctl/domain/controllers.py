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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from maglevctl.domain.design import Array, KalmanGains, LocalController, RemoteController


@dataclass
class LocalControllerState:
    """Running state of one local controller."""

    ctrl: LocalController
    x: Array = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.x is None:
            self.x = np.zeros(self.ctrl.order)

    def step(self, e: float) -> float:
        """One T0 step: return v for error e and advance the state."""
        c = self.ctrl
        v = float((c.C @ self.x)[0] + c.D[0, 0] * e) if c.order else float(c.D[0, 0] * e)
        if c.order:
            self.x = c.A @ self.x + c.B[:, 0] * e
        return v


@dataclass
class RemoteControllerState:
    """Running state of the remote observer-based controller."""

    remote: RemoteController
    kalman: KalmanGains
    psi_hat: Array = field(default=None)  # type: ignore[assignment]
    r_prev: Array = field(default=None)  # type: ignore[assignment]
    s: Array = field(default=None)  # type: ignore[assignment]
    started: bool = False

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
        A, B = r.A_star[d_prev], r.B_star[d_prev]
        C = self.kalman.C
        L = self.kalman.L[d_prev]
        psi_pred = A @ self.psi_hat + B @ self.r_prev
        self.psi_hat = psi_pred + L @ (np.asarray(y, dtype=float) - C @ psi_pred)
        state = np.concatenate([self.psi_hat, self.s]) if r.integral else self.psi_hat
        r_k = -(r.F @ state)
        if r.integral:
            self.s = self.s - self.remote.integrator_map @ np.asarray(y, dtype=float)
        self.r_prev = r_k
        return r_k


def most_probable_delay(remote: RemoteController) -> int:
    """The delay assumed for the first period, before the bus has revealed one."""
    return int(remote.delays[int(np.argmax(remote.probabilities))])
