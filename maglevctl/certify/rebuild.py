"""The lifted model rebuilt by a fast-rate simulation, independently of design-remote's lifting code.

design-remote lifts the local closed loop with closed formulas (powers and
sums of A0, :mod:`maglevctl.lifted.lifting`).  verify does not reuse them: it
simulates one slow period of the *fast-rate* loop, step by step, as the rig
runs it (the method: ``docs/verify.md``):

* the plant sampled at T0, ``x+ = Ad x + Bd v + Ed w`` (``w`` the spec's load,
  held over the period), ``y = C x``;
* each local controller, ``X_C+ = A_c X_C + B_c e``, ``v = C_c X_C + D_c e``,
  ``e = u - y``;
* the reference ``u`` at fast step ``j`` is the previous period's ``r_{k-1}``
  for ``j < d`` and the new ``r_k`` from step ``d`` on.

Started from each unit vector of ``Psi = (chi, r_{k-1})`` (with ``r_k = 0``)
the state after ``N`` steps is a column of ``A*(d)``; started from zero with
``r_k`` a unit vector it is a column of ``B*(d)``; started from zero with a
unit load it is the load column of ``E_w``.  All columns are simulated at
once (one matrix of initial states).  The coil voltages met on the way give
the maps ``v_j = G_j(d) Psi + H_j(d) r_k + J_j(d) w`` of the amplitude check
(``J`` from the unit-load column: the load's direct effect inside the period).

The integrator of remote integral action is the runtime's
``s_{k+1} = s_k - C_int y_k`` with ``y_k = C x`` at the start of the period.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy.linalg import block_diag

from maglevctl.domain.design import Array, LocalController
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.spec import PlantSpec
from maglevctl.plant.model import discretise, load_generalised_force, platform_matrices, zoh_disturbance

__all__ = ["SimulatedFamily", "simulate_lifted"]


@dataclass(frozen=True)
class SimulatedFamily:
    """Lifted pairs, load input and coil-voltage maps from the fast-rate simulation.

    Attributes
    ----------
    A_star, B_star : dict[int, ndarray]
        Per delay, on ``Psi = (chi, r_{k-1})``.
    C_star : ndarray, shape (n, n_psi)
        y at the start of the period from Psi.
    E_load : ndarray, shape (n_psi,)
        State after one period from rest under the spec's load (zero without a load).
    G, H, J : dict[int, ndarray]
        Coil-voltage deviations at the N fast steps: ``G[d]`` has shape
        (N, n, n_psi), ``H[d]`` (N, n, n), ``J[d]`` (N, n):
        ``v_j = G[d][j] Psi + H[d][j] r_k + J[d][j] w`` with ``w`` the spec's load (1: the load itself).
    A0, B0 : ndarray
        The fast-rate closed loop, one step from each unit chi at r = 0 and from rest with each unit
        reference (``chi+ = A0 chi + B0 r``).
    N : int
    """

    A_star: dict[int, Array]
    B_star: dict[int, Array]
    C_star: Array
    E_load: Array
    G: dict[int, Array]
    H: dict[int, Array]
    A0: Array
    B0: Array
    N: int
    J: dict[int, Array]

    @property
    def n_psi(self) -> int:
        return int(self.C_star.shape[1])

    def pairs(self, C_int: Array | None) -> tuple[dict[int, Array], dict[int, Array]]:
        """The pairs the gain acts on: ``(A*, B*)``, or with the integrator map ``C_int`` the
        augmented ``(Psi, s)`` pairs ``[[A*, 0], [-C_int C*, I]]``, ``[[B*], [0]]``."""
        if C_int is None:
            return dict(self.A_star), dict(self.B_star)
        n_s = C_int.shape[0]
        A, B = {}, {}
        for d in sorted(self.A_star):
            A[d] = np.block([[self.A_star[d], np.zeros((self.n_psi, n_s))], [-C_int @ self.C_star, np.eye(n_s)]])
            B[d] = np.vstack([self.B_star[d], np.zeros((n_s, self.B_star[d].shape[1]))])
        return A, B

    def load_input(self, C_int: Array | None) -> Array:
        """The load column on the state the gain acts on (zero in the s rows)."""
        return self.E_load if C_int is None else np.concatenate([self.E_load, np.zeros(C_int.shape[0])])

    def voltage_maps(self, d: int, n_s: int = 0) -> tuple[Array, Array]:
        """``(G, H)`` at delay d with ``G`` padded by zeros for ``n_s`` integrator states."""
        G = self.G[d]
        if n_s:
            G = np.concatenate([G, np.zeros(G.shape[:2] + (n_s,))], axis=2)
        return G, self.H[d]


def _plant(spec: PlantSpec) -> tuple[Array, Array, Array, Array]:
    m = platform_matrices(spec)
    T0 = spec.sampling.T0
    sysd = discretise(control.ss(m.A, m.B, m.C, 0), T0)
    Ed = zoh_disturbance(m.A, m.E, T0) @ load_generalised_force(spec)
    return np.asarray(sysd.A), np.asarray(sysd.B), np.asarray(sysd.C), np.asarray(Ed).reshape(-1)


def simulate_lifted(spec: PlantSpec, controllers: Sequence[LocalController], delays: Iterable[int]) -> SimulatedFamily:
    """Rebuild the lifted model of the spec's plant with the given local controllers by simulation.

    Parameters
    ----------
    spec : PlantSpec
        The plant (possibly a perturbed scenario of it).
    controllers : sequence of LocalController
        One per actuator, in the spec's actuator order.
    delays : iterable of int
        Delays in fast periods, ``0 <= d <= N - 1`` (0 and N - 1 are allowed
        for the out-of-grid analysis).

    Returns
    -------
    SimulatedFamily

    Raises
    ------
    InputFileError
        If the controllers do not fit the spec's actuators or a delay is out of range.
    """
    names = [a.name for a in spec.actuators]
    if [c.name for c in controllers] != names:
        raise InputFileError(f"design's local controllers {[c.name for c in controllers]} do not match the "
                             f"spec's actuators {names}")
    N = spec.sampling.N
    ds = sorted({int(d) for d in delays})
    bad = [d for d in ds if not 0 <= d <= N - 1]
    if bad:
        raise InputFileError(f"delays {bad} outside 0..N-1 = 0..{N - 1}")
    Ad, Bd, C, Ed = _plant(spec)
    n_x, n = Bd.shape
    orders = [c.order for c in controllers]
    n_c = sum(orders)
    Ac = block_diag(*[c.A for c in controllers]).reshape(n_c, n_c)
    Bc = block_diag(*[c.B for c in controllers]).reshape(n_c, n)
    Cc = block_diag(*[c.C for c in controllers]).reshape(n, n_c)
    Dc = np.diag([float(c.D[0, 0]) for c in controllers])
    n_chi = n_x + n_c
    n_psi = n_chi + n
    # Probe columns: n_psi unit Psi's (r_k = 0), n unit r_k's, one unit load.
    cols = n_psi + n + 1
    chi0 = np.zeros((n_chi, cols))
    chi0[:, :n_chi] = np.eye(n_chi)
    r_prev = np.zeros((n, cols))
    r_prev[:, n_chi:n_psi] = np.eye(n)
    r_new = np.zeros((n, cols))
    r_new[:, n_psi:n_psi + n] = np.eye(n)
    w = np.zeros(cols)
    w[-1] = 1.0
    A_star, B_star, G, H, J = {}, {}, {}, {}, {}
    for d in ds:
        x, xc = chi0[:n_x].copy(), chi0[n_x:].copy()
        volts = np.zeros((N, n, cols))
        for j in range(N):
            u = r_prev if j < d else r_new
            e = u - C @ x
            v = Cc @ xc + Dc @ e
            volts[j] = v
            x, xc = Ad @ x + Bd @ v + np.outer(Ed, w), Ac @ xc + Bc @ e
        after = np.vstack([x, xc, r_new])
        A_star[d] = after[:, :n_psi]
        B_star[d] = after[:, n_psi:n_psi + n]
        G[d] = volts[:, :, :n_psi]
        H[d] = volts[:, :, n_psi:n_psi + n]
        J[d] = volts[:, :, -1]
        E_load = after[:, -1]
    if not ds:
        raise InputFileError("no delays given to rebuild")
    C_star = np.hstack([C, np.zeros((n, n_c + n))])
    # One fast step from each unit chi (r = 0) and from rest with each unit r: the local closed loop.
    z = np.hstack([np.eye(n_chi), np.zeros((n_chi, n))])
    u = np.hstack([np.zeros((n, n_chi)), np.eye(n)])
    e = u - C @ z[:n_x]
    v = Cc @ z[n_x:] + Dc @ e
    step = np.vstack([Ad @ z[:n_x] + Bd @ v, Ac @ z[n_x:] + Bc @ e])
    return SimulatedFamily(A_star, B_star, C_star, E_load, G, H, step[:, :n_chi], step[:, n_chi:], N, J)
