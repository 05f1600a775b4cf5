"""Nonlinear rigid-body maglev platform for simulation (docs/method.md §2).

Coordinates are deviations from the operating point, in the contract state
order ``x = (dI_1..dI_n, z, zdot, alpha, alphadot, beta, betadot)`` (a single
maglev: ``(dI, z, zdot)``).  ``z`` is the air gap, positive DOWNWARD: gravity
and a load push ``+z``.

Force law
---------
Magnet i pulls the platform UP with

    P_i = k_i (I0_i + dI_i)^2 / (g0_i + dz_i)^2,      dz_i = J_i q,

(force growing with the current squared, falling with the gap squared), so
its contribution to the downward force at its attachment point is ``-P_i``.
The operating point carries the weight,

    sum_i J_i' P0_i = (M g, 0, 0)                      (equilibrium)

(``P0 = J^-T (M g, 0, 0)`` for three actuators: each maglev's static share of
the weight; ``P0 = M g`` for a single maglev), and the partial derivatives of
the downward force ``-P_i`` at the operating point equal the spec's constants:

    d(-P_i)/dI = -2 k_i I0_i / g0_i^2   = -2 P0_i / I0_i = K1_i     (1)
    d(-P_i)/dz = +2 k_i I0_i^2 / g0_i^3 = +2 P0_i / g0_i = K2_i     (2)

hence

    I0_i = -2 P0_i / K1_i,   g0_i = 2 P0_i / K2_i,   k_i = P0_i K1_i^2 / K2_i^2.

This needs K1 < 0 (more current pulls up) and K2 > 0 (the pull weakens with
the gap), the paper's signs, and every P0_i > 0 (centre of mass inside the
support polygon).  The linearisation at the operating point is then the
linear model of :func:`maglevctl.plant.model.geometric_platform` exactly.

Rigid body and coils
--------------------
``MM qddot = (M g, 0, 0) + w_load - sum_i J_i' P_i`` with ``MM = diag(M,
Jxx, Jyy)`` and the kinematics of docs/method.md §2.2, ``dz_i = J_i q`` (the linear
small-rotation kinematics: the model is nonlinear in the magnetic force, not
in the angles, and gyroscopic terms, quadratic in the rates, are neglected).
The coils obey ``L_i dI_i/dt = -R_i I_i - Q_i J_i qdot + V0_i + v_i`` with the
amplifier's bias ``V0_i = R_i I0_i`` and the controller's command ``v_i``
(a deviation, saturated at the actuator's ``voltage_limit``).  A load adds its
weight ``J(p)' m g`` and its mass (``M += m``, ``Jxx += m y^2``, ``Jyy += m
x^2``) when it is placed.

All arrays carry a trailing run axis, so one call integrates many Monte Carlo
runs, each with its own parameters; every operation is elementwise or a sum
in a fixed order, so a run's numbers do not depend on which other runs share
the batch (bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from maglevctl.plant.model import GRAVITY, load_generalised_force, sensor_map
from maglevctl.domain.errors import SpecError
from maglevctl.domain.spec.model import PlantSpec

Array = NDArray[np.float64]

#: Finite-difference step of :func:`linearise`, relative to the operating
#: point's scale (current I0, gap g0, and their rates per second): central
#: differences have error ~ (step)^2 times the third derivative, and rounding
#: ~ eps / step, balanced near eps^(1/3) ~ 6e-6.
FD_RELATIVE_STEP = 1e-5

#: Default fall criterion: a gap deviation beyond this fraction of the
#: operating gap g0.  There the pull has changed by a factor 4 (gap halved)
#: or 0.44 (gap x 1.5): far outside the linear regime the controllers were
#: designed for, and on the paper's rig (g0 ~ 27 mm) about the sensor range
#: (10 V / 680 V/m ~ 15 mm).
FALL_GAP_FRACTION = 0.5


@dataclass(frozen=True)
class OperatingPoint:
    """Static operating point of every actuator (per run: shape (n, runs)).

    Attributes
    ----------
    P0 : ndarray
        Static upward pull carried by each maglev [N].
    I0 : ndarray
        Operating current [A].
    g0 : ndarray
        Operating air gap [m].
    k : ndarray
        Force-law constant ``P = k I^2 / g^2`` [N m^2 / A^2].
    V0 : ndarray
        Amplifier bias voltage ``R I0`` [V].
    """

    P0: Array
    I0: Array
    g0: Array
    k: Array
    V0: Array


@dataclass(frozen=True)
class NonlinearPlatform:
    """Parameters of the nonlinear platform for a batch of runs.

    Per-actuator arrays have shape (n, runs); ``mass``/``inertia`` shape
    (runs,) / (2, runs).  ``J`` (n, n_q) is the sensor map shared by all runs
    (n_q = 3 for a rigid platform, 1 for a single maglev).
    """

    kind: str
    J: Array
    R: Array
    L: Array
    Q: Array
    K1: Array
    K2: Array
    K3: Array
    voltage_limit: Array
    mass: Array
    inertia: Array
    op: OperatingPoint
    load_force: Array  # generalised force of the spec's load, (n_q,)
    load_mass: float
    load_position: tuple[float, float]
    fall_gap: Array  # |dz_i| beyond this is a fall [m], (n, runs)

    @property
    def n(self) -> int:
        return int(self.J.shape[0])

    @property
    def n_q(self) -> int:
        return int(self.J.shape[1])

    @property
    def n_x(self) -> int:
        return self.n + 2 * self.n_q

    @property
    def runs(self) -> int:
        return int(self.R.shape[1])


def operating_point(J: Array, K1: Array, K2: Array, R: Array, mass: Array) -> OperatingPoint:
    """Operating point of the force law from K1, K2 and the static weight share.

    Parameters
    ----------
    J : ndarray, shape (n, n_q)
        Sensor map rows ``J_i``.
    K1, K2, R : ndarray, shape (n, runs)
        Force per current [N/A] (< 0), force per gap [N/m] (> 0), resistance [ohm].
    mass : ndarray, shape (runs,)
        Levitated mass [kg].

    Raises
    ------
    SpecError
        If the signs of K1, K2 or the weight shares do not admit the force law.
    """
    if np.any(K1 >= 0):
        raise SpecError("the nonlinear force law needs K1 < 0 (more current pulls the platform up)", "actuators.K1")
    if np.any(K2 <= 0):
        raise SpecError("the nonlinear force law needs K2 > 0 (the pull weakens as the gap opens)", "actuators.K2")
    # J' P0 = (M g, 0, 0): the least-norm share (exact for n = n_q).  Only the
    # first column of pinv(J') meets a non-zero weight; an elementwise product
    # keeps every run's share independent of the batch it is computed in.
    share = np.linalg.pinv(J.T)[:, 0]
    P0 = share[:, None] * (mass * GRAVITY)[None, :]
    if np.any(P0 <= 0):
        raise SpecError("a maglev carries no weight at the operating point: the centre of mass is outside "
                        "the actuators' support polygon", "actuators.position")
    I0 = -2.0 * P0 / K1
    g0 = 2.0 * P0 / K2
    k = P0 * K1 * K1 / (K2 * K2)
    return OperatingPoint(P0=P0, I0=I0, g0=g0, k=k, V0=R * I0)


def nonlinear_platform(
    spec: PlantSpec,
    factors: dict[str, Array] | None = None,
    runs: int = 1,
    fall_gap_fraction: float = FALL_GAP_FRACTION,
) -> NonlinearPlatform:
    """The nonlinear platform of a spec, optionally with per-run parameter factors.

    Parameters
    ----------
    spec : PlantSpec
    factors : dict, optional
        Multiplicative factors for ``R, L, K1, K2, Q``, ``K3`` (shape (n, runs)) and
        ``mass`` (shape (runs,); it scales the inertia too).  Missing keys are 1.
    runs : int
        Number of runs when ``factors`` is not given.
    fall_gap_fraction : float
        Fall criterion as a fraction of each operating gap.
    """
    acts = spec.actuators
    n = len(acts)
    if factors:
        runs = next(iter(factors.values())).shape[-1]
    f = factors or {}

    def per_act(name: str) -> Array:
        nominal = np.array([getattr(a, name) for a in acts], dtype=float)[:, None]
        return nominal * f.get(name, np.ones((n, runs)))

    if spec.platform.kind == "single":
        J = np.ones((1, 1))
        inertia = np.zeros((2, runs))
    else:
        J = sensor_map(np.array([a.position for a in acts]))
        inr = spec.platform.inertia
        assert inr is not None  # guaranteed by the spec validator
        inertia = np.array([[inr.Jxx], [inr.Jyy]]) * f.get("mass", np.ones(runs))[None, :]
    mass = spec.platform.mass * f.get("mass", np.ones(runs))
    R, L, K1, K2, Q = (per_act(k) for k in ("R", "L", "K1", "K2", "Q"))
    K3 = per_act("K3")
    op = operating_point(J, K1, K2, R, mass)
    load = spec.disturbances.load
    return NonlinearPlatform(
        kind=spec.platform.kind, J=J, R=R, L=L, Q=Q, K1=K1, K2=K2, K3=K3,
        voltage_limit=np.array([a.voltage_limit for a in acts], dtype=float)[:, None] * np.ones((1, runs)),
        mass=mass, inertia=inertia, op=op, load_force=load_generalised_force(spec),
        load_mass=0.0 if load is None else load.mass,
        load_position=(0.0, 0.0) if load is None else load.position,
        fall_gap=fall_gap_fraction * op.g0,
    )


def _rows(J: Array, q: Array) -> Array:
    """``J @ q`` for q of shape (n_q, runs), summed in a fixed order (batch independent)."""
    out = J[:, 0, None] * q[0]
    for c in range(1, J.shape[1]):
        out = out + J[:, c, None] * q[c]
    return out


def _cols(J: Array, p: Array) -> Array:
    """``J' @ p`` for p of shape (n, runs), summed in a fixed order."""
    out = J[0, :, None] * p[0]
    for i in range(1, J.shape[0]):
        out = out + J[i, :, None] * p[i]
    return out


def generalised_inertia(plant: NonlinearPlatform, loaded: bool) -> Array:
    """Diagonal of MM per run, shape (n_q, runs), with the load's mass if it is on."""
    m = plant.mass + (plant.load_mass if loaded else 0.0)
    if plant.n_q == 1:
        return m[None, :]
    x, y = plant.load_position
    extra = plant.load_mass if loaded else 0.0
    return np.stack([m, plant.inertia[0] + extra * y * y, plant.inertia[1] + extra * x * x])


def derivative(plant: NonlinearPlatform, x: Array, v: Array, w: Array, MM: Array) -> Array:
    """State derivative of the nonlinear platform.

    Parameters
    ----------
    plant : NonlinearPlatform
    x : ndarray, shape (n_x, runs)
        Deviation state in the contract order.
    v : ndarray, shape (n, runs)
        Coil voltage deviation from the bias [V] (already saturated).
    w : ndarray, shape (n_q, runs) or (n_q, 1)
        External generalised force (the load's weight) [N, N m].
    MM : ndarray, shape (n_q, runs)
        Diagonal of the generalised inertia.
    """
    n, nq = plant.n, plant.n_q
    dI = x[:n]
    q = x[n::2][:nq]
    qd = x[n + 1::2][:nq]
    op = plant.op
    gap = op.g0 + _rows(plant.J, q)
    cur = op.I0 + dI
    pull = op.k * (cur * cur) / (gap * gap)
    # Gravity's generalised force is (M g, 0, 0); the static pull balances it
    # exactly, so write the net force as (P0 - P) to keep rounding small.
    force = _cols(plant.J, op.P0 - pull) + w
    dzdot = _rows(plant.J, qd)
    # L dI/dt = -R (I0 + dI) - Q dzdot + (V0 + v), V0 = R I0.
    dIdt = (v - plant.R * dI - plant.Q * dzdot) / plant.L
    out = np.empty_like(x)
    out[:n] = dIdt
    out[n::2][:nq] = qd
    out[n + 1::2][:nq] = force / MM
    return out


def rk4_step(plant: NonlinearPlatform, x: Array, v: Array, w: Array, MM: Array, h: float, substeps: int) -> Array:
    """Advance ``substeps`` classical RK4 steps of length ``h`` with v and w held."""
    for _ in range(substeps):
        k1 = derivative(plant, x, v, w, MM)
        k2 = derivative(plant, x + (0.5 * h) * k1, v, w, MM)
        k3 = derivative(plant, x + (0.5 * h) * k2, v, w, MM)
        k4 = derivative(plant, x + h * k3, v, w, MM)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def gap_deviation(plant: NonlinearPlatform, x: Array) -> Array:
    """Each actuator's air-gap deviation ``dz_i = J_i q`` [m], shape (n, runs)."""
    return _rows(plant.J, x[plant.n::2][:plant.n_q])


def outputs(plant: NonlinearPlatform, x: Array) -> Array:
    """Noise-free sensor outputs ``y_i = K3_i dz_i`` [V] (zero at the operating point)."""
    return plant.K3 * gap_deviation(plant, x)


def linearise(plant: NonlinearPlatform, run: int = 0) -> tuple[Array, Array]:
    """Central finite-difference Jacobians (A, B) at the operating point, unloaded.

    Steps are :data:`FD_RELATIVE_STEP` times each state's natural scale
    (current I0, gap g0, and the same per second for the rates).
    """
    one = _select_run(plant, run)
    n, nq, nx = one.n, one.n_q, one.n_x
    scale = np.empty(nx)
    scale[:n] = one.op.I0[:, 0]
    g = float(np.mean(one.op.g0))
    scale[n:] = g
    MM = generalised_inertia(one, loaded=False)
    w = np.zeros((nq, 1))
    A = np.zeros((nx, nx))
    B = np.zeros((nx, n))
    zero_v = np.zeros((n, 1))
    for j in range(nx):
        dx = np.zeros((nx, 1))
        dx[j, 0] = FD_RELATIVE_STEP * scale[j]
        A[:, j] = ((derivative(one, dx, zero_v, w, MM) - derivative(one, -dx, zero_v, w, MM)) / (2 * dx[j, 0]))[:, 0]
    for i in range(n):
        dv = np.zeros((n, 1))
        dv[i, 0] = FD_RELATIVE_STEP * float(one.op.V0[i, 0])
        zero_x = np.zeros((nx, 1))
        B[:, i] = ((derivative(one, zero_x, dv, w, MM) - derivative(one, zero_x, -dv, w, MM)) / (2 * dv[i, 0]))[:, 0]
    return A, B


def _select_run(plant: NonlinearPlatform, run: int) -> NonlinearPlatform:
    sl = slice(run, run + 1)
    op = plant.op
    return NonlinearPlatform(
        kind=plant.kind, J=plant.J, R=plant.R[:, sl], L=plant.L[:, sl], Q=plant.Q[:, sl], K1=plant.K1[:, sl],
        K2=plant.K2[:, sl], K3=plant.K3[:, sl], voltage_limit=plant.voltage_limit[:, sl], mass=plant.mass[sl],
        inertia=plant.inertia[:, sl],
        op=OperatingPoint(P0=op.P0[:, sl], I0=op.I0[:, sl], g0=op.g0[:, sl], k=op.k[:, sl], V0=op.V0[:, sl]),
        load_force=plant.load_force, load_mass=plant.load_mass, load_position=plant.load_position,
        fall_gap=plant.fall_gap[:, sl],
    )
