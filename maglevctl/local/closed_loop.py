"""Local (fast-rate) closed loop of the platform with its SISO controllers.

docs/method.md §3: the plant ``x+ = Ad x + Bd u, y = C x`` (sampled at T0) is closed by
one SISO controller per actuator,

    Xc_i+ = Ac_i Xc_i + Bc_i e_i,   v_i = Cc_i Xc_i + Dc_i e_i,   e = r - y,

and the closed loop in the contract state ``chi = (x, Xc_1, ..., Xc_n)`` is
``chi+ = A0 chi + B0 r, y = C0 chi``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag

from maglevctl.domain.errors import DesignError

__all__ = [
    "LocalClosedLoop",
    "local_closed_loop",
    "spectral_radius",
    "decay_rate",
    "static_offset",
]

#: ``I - A0`` is treated as singular (a closed-loop pole at z = 1, e.g. an exact
#: integrator) below this reciprocal condition number: the static gain of such a
#: loop is not defined and the offset question has no finite answer.
SINGULAR_RCOND = 1e-13


@dataclass(frozen=True)
class LocalClosedLoop:
    """Local closed loop ``chi+ = A0 chi + B0 r``, ``y = C0 chi`` at T0.

    Attributes
    ----------
    A0 : ndarray, shape (n_x + n_c, n_x + n_c)
    B0 : ndarray, shape (n_x + n_c, n)
    C0 : ndarray, shape (n, n_x + n_c)
    n_plant : int
        n_x, number of plant states (first block of chi).
    controller_orders : tuple of int
        Order of each local controller, in actuator order (blocks after x).
    """

    A0: np.ndarray
    B0: np.ndarray
    C0: np.ndarray
    n_plant: int
    controller_orders: tuple[int, ...]


Controller = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _as2d(name: str, M: np.ndarray) -> np.ndarray:
    arr = np.atleast_2d(np.asarray(M, dtype=float))
    if arr.ndim != 2:
        raise DesignError(f"{name} must be a matrix, got shape {np.shape(M)}")
    return arr


def local_closed_loop(
    Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, controllers: Sequence[Controller]
) -> LocalClosedLoop:
    """Close the plant with one SISO controller per actuator.

    Parameters
    ----------
    Ad, Bd, C : ndarray
        Plant at T0: (n_x, n_x), (n_x, n), (n, n_x).  Input i (volts) and
        output i (volts) belong to actuator i.
    controllers : sequence of (Ac, Bc, Cc, Dc)
        n discrete SISO controllers at T0, acting on e_i = r_i - y_i.  A static
        controller has Ac of shape (0, 0).

    Returns
    -------
    LocalClosedLoop

    Raises
    ------
    DesignError
        On inconsistent shapes.
    """
    Ad, Bd, C = _as2d("Ad", Ad), _as2d("Bd", Bd), _as2d("C", C)
    n_x = Ad.shape[0]
    n = len(controllers)
    if Ad.shape != (n_x, n_x):
        raise DesignError(f"Ad must be square, got {Ad.shape}")
    if Bd.shape != (n_x, n):
        raise DesignError(f"Bd must be ({n_x}, {n}) for {n} controllers, got {Bd.shape}")
    if C.shape != (n, n_x):
        raise DesignError(f"C must be ({n}, {n_x}) for {n} controllers, got {C.shape}")
    Acs, Bcs, Ccs, Dcs, orders = [], [], [], [], []
    for i, ctrl in enumerate(controllers):
        Ac, Bc, Cc, Dc = (np.asarray(M, dtype=float) for M in ctrl)
        k = Ac.shape[0] if Ac.size else 0
        try:
            Acs.append(Ac.reshape(k, k))
            Bcs.append(Bc.reshape(k, 1))
            Ccs.append(Cc.reshape(1, k))
            Dcs.append(Dc.reshape(1, 1))
        except ValueError as exc:
            raise DesignError(f"controller {i} is not a SISO state-space of order {k}") from exc
        orders.append(k)
    n_c = sum(orders)
    Ak = block_diag(*Acs) if n_c else np.zeros((0, 0))
    Bk = block_diag(*Bcs) if n_c else np.zeros((0, n))
    Ck = block_diag(*Ccs) if n_c else np.zeros((n, 0))
    Dk = block_diag(*Dcs)
    Ak, Bk, Ck = Ak.reshape(n_c, n_c), Bk.reshape(n_c, n), Ck.reshape(n, n_c)
    # u = Ck Xc + Dk (r - C x);  Xc+ = Ak Xc + Bk (r - C x)
    A0 = np.block([[Ad - Bd @ Dk @ C, Bd @ Ck], [-Bk @ C, Ak]])
    B0 = np.vstack([Bd @ Dk, Bk])
    C0 = np.hstack([C, np.zeros((n, n_c))])
    return LocalClosedLoop(A0, B0, C0, n_x, tuple(orders))


def spectral_radius(A: np.ndarray) -> float:
    """Largest eigenvalue modulus of a square matrix."""
    A = np.asarray(A, dtype=float)
    if A.size == 0:
        return 0.0
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def decay_rate(rho: float, T: float) -> float:
    """Continuous-time decay rate ``-ln(rho) / T`` [1/s] of a discrete spectral radius.

    Parameters
    ----------
    rho : float
        Spectral radius (>= 0) of a system sampled with period ``T`` [s].
    T : float
        Sampling period [s], > 0.

    Returns
    -------
    float
        +inf for rho = 0 (deadbeat); negative when rho > 1 (divergence rate).
    """
    if T <= 0:
        raise DesignError(f"sampling period T must be > 0, got {T}")
    if rho < 0:
        raise DesignError(f"spectral radius must be >= 0, got {rho}")
    if rho == 0:
        return float("inf")
    return float(-np.log(rho) / T)


def static_offset(loop: LocalClosedLoop, Ed: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Steady-state output deviation of the local loop under a constant disturbance.

    The plant is ``x+ = Ad x + Bd u + Ed w`` with ``w`` constant (e.g. a load
    force on the platform as a generalised force, ZOH-discretised by the
    caller), ``r = 0``.  The offset is ``y_ss = C0 (I - A0)^-1 E0 w`` with
    ``E0 = [Ed; 0]``.

    Parameters
    ----------
    loop : LocalClosedLoop
    Ed : ndarray, shape (n_x, n_w)
        Disturbance input matrix of the plant at T0.
    w : ndarray, shape (n_w,)
        Constant disturbance, in the units Ed expects.

    Returns
    -------
    ndarray, shape (n,)
        Output deviation (sensor units, volts for the rig).

    Raises
    ------
    DesignError
        If the loop is unstable (no steady state) or has a pole at z = 1.
    """
    Ed = np.atleast_2d(np.asarray(Ed, dtype=float))
    if Ed.shape[0] != loop.n_plant:
        Ed = Ed.reshape(loop.n_plant, -1)
    w = np.asarray(w, dtype=float).reshape(Ed.shape[1])
    n_chi = loop.A0.shape[0]
    rho = spectral_radius(loop.A0)
    if rho >= 1.0:
        raise DesignError(
            f"local closed loop is unstable (spectral radius {rho:.4g} >= 1): "
            "there is no steady-state offset"
        )
    E0 = np.vstack([Ed, np.zeros((n_chi - loop.n_plant, Ed.shape[1]))])
    IA = np.eye(n_chi) - loop.A0
    if 1.0 / np.linalg.cond(IA) < SINGULAR_RCOND:
        raise DesignError("I - A0 is singular (pole at z = 1): static offset undefined")
    return loop.C0 @ np.linalg.solve(IA, E0 @ w)
