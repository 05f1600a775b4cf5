"""Physical models of docs/method.md §2 as ``control.StateSpace``.

State orders are a contract shared by every artefact:

* single maglev: x = (I, z, zdot), u = v, y = K3 z;
* platform: x = (I_1..I_n, z, zdot, alpha, alphadot, beta, betadot),
  u = (v_1..v_n), y = (y_1..y_n).

Units: amperes, metres, radians, seconds, volts.  ``z`` is the air gap
(positive downward, so gravity and a load push it up and K2 > 0 is the
destabilising magnetic stiffness).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from maglevctl.domain.spec.model import Actuator, PlantSpec

if TYPE_CHECKING:  # annotations only: python-control is imported where a system is built
    import control

#: Standard gravity [m/s^2], for load disturbances.
GRAVITY = 9.80665

Array = NDArray[np.float64]


def single_maglev(R: float, L: float, K1: float, K2: float, K3: float, Q: float, mass: float) -> control.StateSpace:
    """Continuous model of one maglev (docs/method.md §2.1).

    ``L dI/dt = -R I - Q zdot + v``, ``m zddot = K1 I + K2 z``, ``y = K3 z``.

    Parameters
    ----------
    R, L, K1, K2, K3, Q
        Coil resistance [ohm], inductance [H], force/current [N/A],
        force/gap [N/m], sensor gain [V/m], motional EMF [V s/m].
    mass
        Levitated mass carried by this maglev [kg].
    """
    import control  # here, not at import: `maglevctl check` needs only the matrices (start-up time)

    A, B, C = single_maglev_matrices(R, L, K1, K2, K3, Q, mass)
    return control.ss(A, B, C, np.zeros((1, 1)), states=["I", "z", "zdot"], inputs=["v"], outputs=["y"])


def single_maglev_matrices(R: float, L: float, K1: float, K2: float, K3: float, Q: float,
                           mass: float) -> tuple[Array, Array, Array]:
    """(A, B, C) of :func:`single_maglev`, as plain arrays (state I, z, zdot)."""
    A = np.array([[-R / L, 0.0, -Q / L], [0.0, 0.0, 1.0], [K1 / mass, K2 / mass, 0.0]])
    B = np.array([[1.0 / L], [0.0], [0.0]])
    C = np.array([[0.0, K3, 0.0]])
    return A, B, C


def actuator_model(act: Actuator, mass: float) -> control.StateSpace:
    """The single-maglev model of one spec actuator, with signal names carrying its name."""
    import control

    sys = single_maglev(act.R, act.L, act.K1, act.K2, act.K3, act.Q, mass)
    n = act.name
    return control.ss(sys.A, sys.B, sys.C, sys.D, states=[f"I_{n}", f"z_{n}", f"zdot_{n}"],
                      inputs=[f"v_{n}"], outputs=[f"y_{n}"])


def sensor_map(positions: Array) -> Array:
    """Rows J_i = [1, y_i, -x_i]: actuator displacement z_i = J_i q, q = (z, alpha, beta)."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    return np.column_stack([np.ones(len(positions)), positions[:, 1], -positions[:, 0]])


def state_names(spec: PlantSpec) -> list[str]:
    """Names of the platform states in the contract order."""
    currents = [f"I_{a.name}" for a in spec.actuators]
    if spec.platform.kind == "single":
        return currents + ["z", "zdot"]
    return currents + ["z", "zdot", "alpha", "alphadot", "beta", "betadot"]


@dataclass(frozen=True)
class PlatformMatrices:
    """A, B, C of the platform plus the generalised-force input map.

    ``E`` maps generalised forces (F_z [N], tau_alpha [N m], tau_beta [N m])
    to state derivatives, for load disturbances (for a single maglev it maps
    one force on z).
    """

    A: Array
    B: Array
    C: Array
    E: Array


def geometric_platform(spec: PlantSpec) -> PlatformMatrices:
    """Derive the platform model from the geometry (docs/method.md §2.2).

    ``MM qddot = sum_i J_i' f_i`` with ``f_i = K1_i I_i + K2_i J_i q`` (virtual
    work: the force map is the transpose of the sensor map),
    ``L_i dI_i/dt = -R_i I_i - Q_i J_i qdot + v_i`` and ``y_i = K3_i J_i q``.
    """
    acts = spec.actuators
    n = len(acts)
    if spec.platform.kind == "single":
        sys = single_maglev(**_params(acts[0]), mass=spec.platform.mass)
        E = np.array([[0.0], [0.0], [1.0 / spec.platform.mass]])
        return PlatformMatrices(sys.A, sys.B, sys.C, E)
    inertia = spec.platform.inertia
    assert inertia is not None  # guaranteed by the spec validator
    J = sensor_map(np.array([a.position for a in acts]))
    R = np.array([a.R for a in acts])
    L = np.array([a.L for a in acts])
    K1 = np.array([a.K1 for a in acts])
    K2 = np.array([a.K2 for a in acts])
    K3 = np.array([a.K3 for a in acts])
    Qe = np.array([a.Q for a in acts])
    Minv = np.diag(1.0 / np.array([spec.platform.mass, inertia.Jxx, inertia.Jyy]))

    nx = n + 6
    A = np.zeros((nx, nx))
    B = np.zeros((nx, n))
    C = np.zeros((n, nx))
    pos = [n, n + 2, n + 4]  # indices of z, alpha, beta
    vel = [n + 1, n + 3, n + 5]
    # Coil equations.
    A[:n, :n] = np.diag(-R / L)
    A[np.ix_(range(n), vel)] = -(Qe / L)[:, None] * J
    B[:n, :] = np.diag(1.0 / L)
    # Kinematics.
    for p, v in zip(pos, vel):
        A[p, v] = 1.0
    # Dynamics: qddot = Minv (J' diag(K1) I + J' diag(K2) J q).
    A[np.ix_(vel, range(n))] = Minv @ J.T @ np.diag(K1)
    A[np.ix_(vel, pos)] = Minv @ J.T @ np.diag(K2) @ J
    C[:, pos] = K3[:, None] * J
    E = np.zeros((nx, 3))
    E[vel, :] = Minv
    return PlatformMatrices(A, B, C, E)


def platform_matrices(spec: PlantSpec) -> PlatformMatrices:
    """The platform model of a spec: the explicit one if given, else the geometric one."""
    geometric = geometric_platform(spec)
    lm = spec.platform.linear_model
    if lm is None:
        return geometric
    # The disturbance map is kinematic (it needs only mass and inertia), so
    # it is taken from the geometry-free part of the derivation.
    return PlatformMatrices(np.array(lm.A, dtype=float), np.array(lm.B, dtype=float),
                            np.array(lm.C, dtype=float), geometric.E)


def platform_model(spec: PlantSpec) -> control.StateSpace:
    """Continuous platform model with named states, inputs and outputs (contract order)."""
    import control

    m = platform_matrices(spec)
    names = [a.name for a in spec.actuators]
    return control.ss(m.A, m.B, m.C, np.zeros((len(names), len(names))), states=state_names(spec),
                      inputs=[f"v_{n}" for n in names], outputs=[f"y_{n}" for n in names])


def discretise(sys: control.StateSpace, T0: float) -> control.StateSpace:
    """Zero-order-hold discretisation at period ``T0`` [s], keeping signal names."""
    return sys.sample(T0, method="zoh")


def zoh_disturbance(A: Array, E: Array, T0: float) -> Array:
    """ZOH discretisation of a disturbance input map: Ed = int_0^T0 e^{A s} ds E."""
    n, m = E.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n] = A * T0
    big[:n, n:] = E * T0
    return expm(big)[:n, n:]


def load_generalised_force(spec: PlantSpec) -> Array:
    """Generalised force of the spec's load on the platform (F_z, tau_alpha, tau_beta).

    The load's weight m g acts downward at (x, y), i.e. in the +z (gap)
    direction: by virtual work its generalised force is J(p)' m g.  Zero if
    the spec has no load.
    """
    load = spec.disturbances.load
    width = 1 if spec.platform.kind == "single" else 3
    if load is None:
        return np.zeros(width)
    weight = load.mass * GRAVITY
    if width == 1:
        return np.array([weight])
    return sensor_map(np.array([load.position]))[0] * weight


def local_design_mass(spec: PlantSpec) -> float:
    """Mass carried by each maglev in the single-maglev design model [kg]."""
    if spec.local_design.model_mass is not None:
        return spec.local_design.model_mass
    return spec.platform.mass / spec.n_actuators


def _params(act: Actuator) -> dict[str, float]:
    return {"R": act.R, "L": act.L, "K1": act.K1, "K2": act.K2, "K3": act.K3, "Q": act.Q}
