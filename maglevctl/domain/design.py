"""The containers that travel between stages (and into design.h5).

State orderings follow docs/method.md: the local closed loop chi = (x, X_C1..X_Cn),
the lifted state Psi = (chi, r_{k-1}), and with remote integral action
(Psi, s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
import scipy.signal

if TYPE_CHECKING:
    import control

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LocalController:
    """One actuator's discrete controller, e -> v, at T0.

    X_C+ = A X_C + B e,  v = C X_C + D e,  e = r - y.
    """

    name: str
    A: Array
    B: Array
    C: Array
    D: Array
    T0: float
    gamma_opt: float
    gamma: float
    gamma_achieved: float
    backoff: float
    method: str
    weights: dict[str, Any] = field(default_factory=dict)

    @property
    def order(self) -> int:
        """Number of controller states."""
        return int(self.A.shape[0])

    @property
    def ss(self) -> control.StateSpace:
        """The controller ``e -> v`` as a discrete python-control StateSpace at ``dt = T0``."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, self.T0)

    @property
    def zpk(self) -> tuple[NDArray[np.complex128], NDArray[np.complex128], float]:
        """Zeros, poles (z-plane) and gain ``k`` of ``K(z) = k prod(z - zeros) / prod(z - poles)``."""
        z, p, k = scipy.signal.ss2zpk(self.A, self.B, self.C, self.D)
        return np.asarray(z), np.asarray(p), float(np.real(k))

    @property
    def zeros(self) -> NDArray[np.complex128]:
        """Controller zeros (z-plane)."""
        return self.zpk[0]

    @property
    def poles(self) -> NDArray[np.complex128]:
        """Controller poles (z-plane), the eigenvalues of ``A``."""
        return np.linalg.eigvals(self.A)

    @property
    def gain(self) -> float:
        """Leading gain ``k`` of the zpk form (negative on the paper's rig: K1 < 0)."""
        return self.zpk[2]

    @property
    def dc_gain(self) -> float:
        """``K(z = 1)``; ``inf`` if the controller has a pole at z = 1 (to working precision)."""
        if self.order == 0:
            return float(self.D[0, 0])
        M = np.eye(self.order) - self.A
        if np.linalg.cond(M) > 1 / np.finfo(float).eps:
            return math.inf
        return float((self.C @ np.linalg.solve(M, self.B) + self.D)[0, 0])


@dataclass(frozen=True)
class RemoteController:
    """The common remote state feedback r_k = -F Psi_k and its lifted models.

    ``A_star``/``B_star`` are keyed by delay d (units of T0).  With integral
    action ``A_aug``/``B_aug`` hold the augmented pairs the LMI was solved on
    and F acts on (Psi, s); ``C_star`` picks y from Psi.
    """

    F: Array
    X: Array
    theta: float
    theta_max: float
    backoff: float
    lam: float
    N: int
    T0: float
    delays: tuple[int, ...]
    probabilities: tuple[float, ...]
    A_star: dict[int, Array]
    B_star: dict[int, Array]
    C_star: Array
    integral: bool
    A_aug: dict[int, Array]
    B_aug: dict[int, Array]
    solver: str
    n_solves: int
    #: Wall time of the design [s]; reported, never stored in design.h5 (it
    #: would break byte-reproducibility), so 0.0 when read back.
    solve_time_s: float
    theta_open_loop: float
    theta_per_delay: dict[int, float]
    #: Decay rate [1/s] the written (F, X) certifies by design-remote's own check.
    theta_certified: float = float("nan")
    #: Integrated output combinations, s_{k+1} = s_k - C_int y_k (None: every output,
    #: C_int = I); see :func:`maglevctl.lifted.lifting.integrator_map`.
    C_int: Array | None = None
    # -- deployable design (docs/remote-design.md); None in designs made before it --
    #: Bound on ||T_zw(d)||_inf [m per unit w] of the lifted closed loop, every delay and design scenario.
    gamma: float | None = None
    #: Lifted disturbance input on xi (n_xi, n_w); channel "load": w = 1 is the spec's load.
    E_w: Array | None = None
    #: Performance output z = the n gaps [m] read from xi (n, n_xi), and its feedthrough (n, n_w).
    C_z: Array | None = None
    D_zw: Array | None = None
    w_names: tuple[str, ...] = ()
    z_names: tuple[str, ...] = ()
    #: Invariant-ellipsoid parameter and the amplitude limits [V] it certifies on {xi' X^-1 xi <= 1}.
    alpha: float | None = None
    r_max: Array | None = None
    v_max: Array | None = None
    #: Scenario set the common X was designed on (k, p), factors in Scenario.as_vector order, nominal first.
    scenarios: Array | None = None
    scenario_names: tuple[str, ...] = ()
    robust_rounds: int = 0
    #: Delay policy (remote/policies.py): "gridded" (each slave applies r on arrival, any delay of the
    #: set) or "buffered" (every slave applies r at the d_max-th T0 tick; ``delays`` is then (d_max,)).
    policy: str = "gridded"
    #: Buffered policy: probability that a packet arrives after d_max (a dropout: the previous r holds
    #: for the period), from the spec's network.late_probability.
    late_probability: float = 0.0
    #: What the written gain maximises: "worst-case" (decay under any delay sequence) or "mean-square"
    #: (decay of E|Psi|^2 under i.i.d. delays; then ``theta`` is a mean-square rate and X its certificate).
    objective: str = "worst-case"
    #: Lyapunov certificate of the gain: "common" (P = X^-1) or "delay-dependent" (P_d = X_delay[d]^-1
    #: per delay, checked on every delay pair; ``X`` then holds X_delay of the most probable delay).
    certificate: str = "common"
    X_delay: dict[int, Array] = field(default_factory=dict)
    #: Buffered policy: the dropout mode on Psi (lifted/modes.late_pair), keyed N among the modes.
    A_late: Array | None = None
    B_late: Array | None = None

    @property
    def d_max(self) -> int:
        """The largest delay of the design [T0]: where a buffered slave applies r."""
        return int(max(self.delays))

    def mode_pair(self, d: int) -> tuple[Array, Array]:
        """(A*(d), B*(d)) of a period with delay d; under the buffered policy d = N is the dropout mode
        (previous reference held for the period, lifted/modes.late_pair)."""
        if self.policy == "buffered" and d == self.N and self.A_late is not None and self.B_late is not None:
            return self.A_late, self.B_late
        return self.A_star[d], self.B_star[d]

    @property
    def integrator_map(self) -> Array:
        """C_int, (n_s, n_y): the identity when every output is integrated."""
        return np.eye(self.C_star.shape[0]) if self.C_int is None else self.C_int

    @property
    def T(self) -> float:
        return self.N * self.T0

    def closed_loop(self, d: int) -> Array:
        """A_cl(d) = A(d) - B(d) F on the state the gain acts on."""
        A, B = (self.A_aug, self.B_aug) if self.integral else (self.A_star, self.B_star)
        return A[d] - B[d] @ self.F


@dataclass(frozen=True)
class KalmanGains:
    """Steady-state gains and covariances of the delay-dependent Kalman filter, per delay."""

    V: Array
    W: Array
    C: Array
    L: dict[int, Array]
    P: dict[int, Array]


@dataclass(frozen=True)
class Design:
    """Everything in a design.h5."""

    plant_name: str
    plant_sha256: str
    plant_text: str
    plant_json: str  # the validated spec with CSV model files resolved (what the design used)
    local: tuple[LocalController, ...]
    remote: RemoteController | None = None
    kalman: KalmanGains | None = None
    local_closed_loop: dict[str, Array] | None = None
