"""The lifted models a deployable remote design needs, for one scenario plant.

For a plant (nominal or a scenario of :mod:`maglevctl.plant.uncertainty`)
closed by the design's *fixed* local controllers, this module builds, on the
state xi the remote gain acts on (Psi = (chi, r_{k-1}), or (Psi, s) with
integral action; docs/remote-design.md):

* the lifted pairs A(d), B(d) of :func:`maglevctl.remote.family.lift_design`;
* the lifted load input E_w: a constant generalised force (the spec's load,
  w = 1) held over the slow period enters as sum_{j<N} A0^j E0 in the chi
  rows, nothing in the r_{k-1} and s rows;
* the performance output z = the n gaps in metres (C* scaled by 1/K3);
* the coil-voltage deviations at each fast step j = 0..N-1 of the period,
  ``v_j = G_j(d) xi + H_j(d) r_k + J_j w`` (from the local controllers'
  output equation v = Cc Xc + Dc (r - y) and the fast-rate recursion with the
  reference switched from r_{k-1} to r_k after d fast steps).

The voltage maps are checked in tests against a brute-force fast-rate
simulation of the local loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag

from maglevctl.domain.design import Array, LocalController
from maglevctl.domain.spec import PlantSpec
from maglevctl.plant.uncertainty import Scenario, nominal_scenario, perturbed_spec
from maglevctl.local.design import local_loop
from maglevctl.plant.model import load_generalised_force, platform_matrices, zoh_disturbance
from maglevctl.remote.family import lift_design

__all__ = ["ScenarioModel", "scenario_model", "voltage_maps", "load_input_chi", "LOAD_CHANNEL"]

#: Name of the load channel of w (contract with verify: w = 1 is the spec's load).
LOAD_CHANNEL = "load"


@dataclass(frozen=True)
class ScenarioModel:
    """What the deployable LMIs need of one scenario plant.

    Attributes
    ----------
    scenario : Scenario
    A, B : dict[int, ndarray]
        Lifted pairs on xi, per delay.
    E_w : ndarray, shape (n_xi, n_w)
        Lifted disturbance input (channel 0 = the spec's load).
    C_z : ndarray, shape (n, n_xi)
        Gaps [m] read from xi.
    D_zw : ndarray, shape (n, n_w)
    G, H : dict[int, ndarray]
        Voltage maps, shapes (N n, n_xi) and (N n, n); row ``j n + i`` is
        actuator i at fast step j of the period.
    J : ndarray, shape (N n, n_w)
        Direct effect of w on the voltages within the period.
    A0, B0, C0 : ndarray
        The scenario's local closed loop at T0.
    local_offset : float
        Static gap offset of the local level alone under the load [m] (2-norm).
    """

    scenario: Scenario
    A: dict[int, Array]
    B: dict[int, Array]
    E_w: Array
    C_z: Array
    D_zw: Array
    G: dict[int, Array]
    H: dict[int, Array]
    J: Array
    A0: Array
    B0: Array
    C0: Array
    #: The local level's own static gap offset under the load (2-norm over the maglevs) [m];
    #: nan when the local loop alone is unstable.
    local_offset: float = float("nan")

    @property
    def n_xi(self) -> int:
        return int(self.E_w.shape[0])

    def closed_loop(self, d: int, F: Array) -> Array:
        return self.A[d] - self.B[d] @ F


def controller_output_map(C0: Array, local: Sequence[LocalController], n_plant: int) -> tuple[Array, Array]:
    """``v = Kc chi + Dc r``: the local controllers' outputs from the local closed-loop state.

    With e = r - y, y = C0 chi: v = Cc Xc + Dc (r - C0 chi).
    """
    n = len(local)
    Cc = block_diag(*[np.asarray(c.C, dtype=float).reshape(1, c.order) for c in local]) if sum(
        c.order for c in local) else np.zeros((n, 0))
    Dc = np.diag([float(np.asarray(c.D).ravel()[0]) for c in local])
    Kc = -Dc @ C0
    Kc[:, n_plant:] += Cc.reshape(n, -1)
    return Kc, Dc


def voltage_maps(A0: Array, B0: Array, E0: Array, Kc: Array, Dc: Array, N: int, d: int
                 ) -> tuple[Array, Array, Array]:
    """G (N n, n_chi + n), H (N n, n), J (N n, n_w) of ``v_j = G_j Psi + H_j r_k + J_j w``, j = 0..N-1.

    chi_j = A0^j chi_0 + sum_{i<j} A0^{j-1-i} (B0 r_i + E0 w), r_i = r_{k-1} for
    i < d and r_k from i = d on; v_j = Kc chi_j + Dc r_j.
    """
    n_chi, n = B0.shape
    n_w = E0.shape[1]
    P = [np.eye(n_chi)]
    for _ in range(N):
        P.append(A0 @ P[-1])
    G = np.zeros((N * n, n_chi + n))
    H = np.zeros((N * n, n))
    J = np.zeros((N * n, n_w))
    for j in range(N):
        rows = slice(j * n, (j + 1) * n)
        Sold = sum((P[j - 1 - i] @ B0 for i in range(min(j, d))), np.zeros((n_chi, n)))
        Snew = sum((P[j - 1 - i] @ B0 for i in range(d, j)), np.zeros((n_chi, n)))
        Sw = sum((P[j - 1 - i] @ E0 for i in range(j)), np.zeros((n_chi, n_w)))
        G[rows, :n_chi] = Kc @ P[j]
        G[rows, n_chi:] = Kc @ Sold + (Dc if j < d else 0.0)
        H[rows] = Kc @ Snew + (Dc if j >= d else 0.0)
        J[rows] = Kc @ Sw
    return G, H, J


def load_input_chi(spec: PlantSpec, n_chi: int) -> Array:
    """E0 (n_chi, 1): ZOH input of the spec's load (its generalised force, w = 1) into chi at T0."""
    m = platform_matrices(spec)
    Ed = zoh_disturbance(m.A, m.E, spec.sampling.T0) @ load_generalised_force(spec)
    E0 = np.zeros((n_chi, 1))
    E0[: Ed.shape[0], 0] = Ed
    return E0


def scenario_model(spec: PlantSpec, local: Sequence[LocalController], integral: bool,
                   scenario: Scenario | None = None, delays: Sequence[int] | None = None) -> ScenarioModel:
    """The lifted models of ``scenario`` (default nominal) with the fixed local controllers, at ``delays``
    (default every delay of the design grid; the buffered policy designs at d_max alone)."""
    sc = nominal_scenario(spec) if scenario is None else scenario
    pspec = spec if scenario is None else perturbed_spec(spec, sc)
    loop = local_loop(pspec, local)
    fam = lift_design(pspec, loop)
    A, B = fam.pairs(integral)
    if delays is not None:
        A, B = {d: A[d] for d in delays}, {d: B[d] for d in delays}
    N = spec.sampling.N
    n = spec.n_actuators
    A0, B0, C0 = loop.A0, loop.B0, loop.C0
    n_chi = A0.shape[0]
    n_psi = n_chi + n
    n_xi = next(iter(A.values())).shape[0]
    E0 = load_input_chi(pspec, n_chi)
    Ew = np.zeros((n_xi, 1))
    Ew[:n_chi] = sum(np.linalg.matrix_power(A0, j) for j in range(N)) @ E0
    K3 = np.array([a.K3 for a in pspec.actuators])  # the scenario's sensor gains: C_z reads the physical gaps
    C_z = np.zeros((n, n_xi))
    C_z[:, :n_psi] = fam.C_star / K3[:, None]
    Kc, Dc = controller_output_map(C0, local, loop.n_plant)
    G, H = {}, {}
    J = None
    for d in sorted(A):
        g, h, J = voltage_maps(A0, B0, E0, Kc, Dc, N, d)
        Gx = np.zeros((g.shape[0], n_xi))
        Gx[:, :n_psi] = g
        G[d], H[d] = Gx, h
    local_offset = float("nan")
    if np.max(np.abs(np.linalg.eigvals(A0))) < 1:
        chi = np.linalg.solve(np.eye(n_chi) - A0, E0)
        local_offset = float(np.linalg.norm((C0 @ chi)[:, 0] / K3))
    return ScenarioModel(scenario=sc, A=dict(A), B=dict(B), E_w=Ew, C_z=C_z, D_zw=np.zeros((n, 1)),
                         G=G, H=H, J=J, A0=A0, B0=B0, C0=C0, local_offset=local_offset)

