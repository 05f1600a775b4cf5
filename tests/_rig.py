"""Builders for the paper's triple-maglev rig, used by the remote-level tests.

Independent of ``maglevctl.domain.spec`` (being written in parallel): the platform
model is derived here from the geometry of docs/method.md §2.2 with the parameters of
docs/method.md §2.3, so the remote-level numerics can be tested on the real problem.

Local controllers come from ``maglevctl.local.hinf.mixsyn_discrete`` when that
module exists; otherwise from a stand-in: python-control's continuous
``mixsyn`` on the bilinear (Tustin) transform of the ZOH-discretised single
maglev, mapped back by Tustin (the H-infinity norm is invariant under that
map, docs/method.md §3).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import control
import numpy as np
from scipy.linalg import expm
from scipy.signal import cont2discrete
from slycot import sb10ad

T0 = 0.005  # fast period [s], docs/method.md §1
N = 4  # T = N T0 = 20 ms
DELAYS = (1, 2, 3)

R = np.array([4.6, 5.0, 4.2])  # [ohm]
L = np.array([52e-3, 73e-3, 32e-3])  # [H]
K1 = np.array([-0.56, -0.70, -0.82])  # [N/A]
K2 = np.array([98.0, 98.0, 98.0])  # [N/m]
K3 = np.array([680.0, 700.0, 705.0])  # [V/m]
Q = np.array([0.5, 0.5, 0.5])  # [V s/m]
M_PLATFORM = 0.406  # [kg]
JXX = JYY = 0.00293  # [kg m^2]
ARM = 0.117  # [m]
M_LOCAL_DESIGN = 0.423 / 3  # single-maglev mass the paper's controllers match
#: suboptimal H-infinity level as a multiple of gamma_opt (MATLAB stops within 1 %).
GAMMA_MARGIN = 1.01


def actuator_positions(arm: float = ARM) -> np.ndarray:
    """(x_i, y_i) of the three maglevs: (0, arm), then +120 and +240 degrees."""
    ang = np.pi / 2 + np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    return np.column_stack([arm * np.cos(ang), arm * np.sin(ang)])


def platform_continuous() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Geometric platform model of docs/method.md §2.2 (continuous time).

    Returns
    -------
    A, B, C, J
        9x9, 9x3, 3x9 in the contract order (I1..I3, z, zd, a, ad, b, bd);
        J (3x3) stacks the rows J_i = [1, y_i, -x_i].
    """
    p = actuator_positions()
    J = np.column_stack([np.ones(3), p[:, 1], -p[:, 0]])
    Minv = np.diag(1.0 / np.array([M_PLATFORM, JXX, JYY]))
    n = 3
    A = np.zeros((9, 9))
    B = np.zeros((9, n))
    # q = (z, a, b) at state indices 3, 5, 7; qdot at 4, 6, 8.
    iq, iqd = [3, 5, 7], [4, 6, 8]
    for k in range(3):
        A[iq[k], iqd[k]] = 1.0
    A[np.ix_(iqd, range(n))] = Minv @ J.T @ np.diag(K1)
    A[np.ix_(iqd, iq)] = Minv @ J.T @ np.diag(K2) @ J
    for i in range(n):
        A[i, i] = -R[i] / L[i]
        A[i, iqd] = -Q[i] * J[i] / L[i]
        B[i, i] = 1.0 / L[i]
    C = np.zeros((n, 9))
    C[:, iq] = np.diag(K3) @ J
    return A, B, C, J


def zoh(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation by the augmented matrix exponential."""
    n, m = B.shape
    E = expm(np.block([[A, B], [np.zeros((m, n + m))]]) * T)
    return E[:n, :n], E[:n, n:]


def platform_discrete() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Platform ZOH at T0: (Ad, Bd, C, Ed) with Ed the ZOH map of a generalised force.

    Ed (9x3) takes a constant generalised force (F_z [N], tau_a, tau_b [N m])
    on the platform.
    """
    A, B, C, _ = platform_continuous()
    Ad, Bd = zoh(A, B, T0)
    Ef = np.zeros((9, 3))
    Ef[[4, 6, 8], :] = np.diag(1.0 / np.array([M_PLATFORM, JXX, JYY]))
    _, Ed = zoh(A, Ef, T0)
    return Ad, Bd, C, Ed


def single_maglev(i: int, m: float = M_LOCAL_DESIGN) -> control.StateSpace:
    """Decoupled maglev i of docs/method.md §2.1, continuous, states (I, z, zd)."""
    A = np.array(
        [[-R[i] / L[i], 0.0, -Q[i] / L[i]], [0.0, 0.0, 1.0], [K1[i] / m, K2[i] / m, 0.0]]
    )
    B = np.array([[1.0 / L[i]], [0.0], [0.0]])
    C = np.array([[0.0, K3[i], 0.0]])
    return control.ss(A, B, C, 0.0)


def _d2c_tustin(Ad, Bd, Cd, Dd, T):
    """Inverse bilinear map of a discrete state-space model (balanced form)."""
    a = 2.0 / T
    n = Ad.shape[0]
    E = np.linalg.inv(np.eye(n) + Ad)
    Ac = a * E @ (Ad - np.eye(n))
    Bc = np.sqrt(2 * a) * E @ Bd
    Cc = np.sqrt(2 * a) * Cd @ E
    Dc = Dd - Cd @ E @ Bd
    return Ac, Bc, Cc, Dc


def independent_local(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Maglev ``i``'s controller by a second route: SLICOT SB10AD on the Tustin image, straight from slycot."""
    G = single_maglev(i)
    Ad, Bd = zoh(G.A, G.B, T0)
    Gw = control.ss(*_d2c_tustin(Ad, Bd, G.C, G.D, T0))
    P = control.augw(Gw, control.ss([], [], [], 1.0),
                     control.ss([], [], [], 0.2), control.ss([], [], [], 0.6))
    n, m, p = P.A.shape[0], P.B.shape[1], P.C.shape[0]
    gamma_opt = sb10ad(n, m, p, 1, 1, 1e100, P.A, P.B, P.C, P.D)[0]
    # The central controller exactly at gamma_opt is degenerate (a pole runs to
    # z = -1, docs/method.md §3); sit GAMMA_MARGIN above it like MATLAB's gamma iteration.
    out = sb10ad(n, m, p, 1, 1, GAMMA_MARGIN * gamma_opt, P.A, P.B, P.C, P.D, job=4)
    Kd = cont2discrete(tuple(out[1:5]), T0, method="bilinear")
    return tuple(np.asarray(x, dtype=float) for x in Kd[:4])  # type: ignore[return-value]


@dataclass(frozen=True)
class Rig:
    """The paper's rig, ready for the remote level."""

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    Ed: np.ndarray
    controllers: tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], ...]
    source: str  # which local design produced the controllers


@lru_cache(maxsize=1)
def paper_rig() -> Rig:
    """Platform at T0 plus three local H-infinity controllers (W1=1, W2=0.2, W3=0.6) from maglevctl.

    No fallback: if the synthesis fails, the tests that use the rig fail.
    (:func:`independent_local` is a second route, compared in test_hinf.)
    """
    from maglevctl.local import hinf

    Ad, Bd, C, Ed = platform_discrete()
    ctrls = []
    for i in range(3):
        Gd = control.c2d(single_maglev(i), T0, "zoh")
        local = hinf.mixsyn_discrete(Gd, 1.0, 0.2, 0.6).local
        ctrls.append(tuple(np.atleast_2d(np.asarray(getattr(local, k), dtype=float)) for k in "ABCD"))
    return Rig(Ad, Bd, C, Ed, tuple(ctrls), "maglevctl.local.hinf.mixsyn_discrete")  # type: ignore[arg-type]


def rig_lifted_pairs(integral: bool):
    """Local closed loop and the lifted pairs A*(d), B*(d) of the paper's rig (augmented if ``integral``).

    Returns
    -------
    loop : LocalClosedLoop
    A, B : dict[int, ndarray]
    """
    from maglevctl.local.closed_loop import local_closed_loop
    from maglevctl.lifted.lifting import augment_integral, lift_all, output_map

    rig = paper_rig()
    loop = local_closed_loop(rig.Ad, rig.Bd, rig.C, rig.controllers)
    models = lift_all(loop.A0, loop.B0, N, DELAYS)
    A = {d: m.A_star for d, m in models.items()}
    B = {d: m.B_star for d, m in models.items()}
    if integral:
        Cs = output_map(loop.C0, 3)
        aug = {d: augment_integral(A[d], B[d], Cs) for d in A}
        A, B = {d: a for d, (a, _) in aug.items()}, {d: b for d, (_, b) in aug.items()}
    return loop, A, B
