"""The deployed loop of verify's ``robust`` check in floating point: the uncertainty box, the loop ``M(d; p)``
built from the spec, and the search for a destabilising parameter vector (``k_unstable``).

See :mod:`maglevctl.certify.robust_proof` for what the check proves; this module holds the parts that are
not a proof: the model (the platform's physics, the ZOH, the closed-form lifting, the runtime observer's
maps read from :class:`~maglevctl.domain.controllers.RemoteControllerState`) and the counterexample search.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.linalg import expm

from scipy.linalg import block_diag

from maglevctl.domain.controllers import RemoteControllerState
from maglevctl.plant.model import platform_matrices
from maglevctl.plant.uncertainty import (
    OPTIONAL_ACTUATOR_PARAMETERS,
    optional_parameters,
    period_index,
    position_index,
    spreads,
    vector_base,
    vector_labels,
)
from maglevctl.domain.design import Array, Design
from maglevctl.domain.spec import PlantSpec


#: Longest periodic delay sequence the instability search evaluates.
SEARCH_SEQUENCE_LENGTH = 3


#: Refinements of a search direction (sign of the gradient at the crossing point).
SEARCH_REFINEMENTS = 2


#: Seeded random vertex directions the search starts from besides the gradient's sign at nominal.
SEARCH_RANDOM_STARTS = 0


SEARCH_SEED = 0x0B5EA2C4


#: First k the search tries along a direction (then doubled up to k_max).
SEARCH_FIRST_K = 1.0 / 16


#: Relative accuracy of the bisection along a direction (k_unstable is its upper end).
SEARCH_TOLERANCE = 1e-2


PARAMETERS = ("R", "L", "K1", "K2", "Q")


@dataclasses.dataclass(frozen=True)
class _Box:
    labels: list[str]
    nominal: Array  # nominal values, as_vector order of maglevctl.plant.uncertainty
    sigma: Array
    #: each entry's value at nominal: 1 for a factor, 0 for a position offset (the entry is base + sigma u)
    base: Array
    #: what never moves in the proof although the schema could move it (no spread): labels
    fixed_extra: list[str]


def _parameter_box(spec: PlantSpec) -> _Box:
    acts = spec.actuators
    extra = optional_parameters(spec)
    labels = vector_labels(spec)
    nominal = np.array([getattr(a, p) for p in PARAMETERS for a in acts] + [spec.platform.mass]
                       + [getattr(a, p) for p in extra for a in acts]
                       + ([a.position[c] for c in (0, 1) for a in acts] if position_index(spec) is not None
                          else [])
                       + ([spec.sampling.T0] if period_index(spec) is not None else []), dtype=float)
    names = [a.name for a in acts]
    absent = [f"{p}[{a}]" for p in OPTIONAL_ACTUATOR_PARAMETERS if p not in extra for a in names]
    if spec.platform.kind == "rigid" and position_index(spec) is None:
        absent += [f"{c}[{a}]" for c in ("x", "y") for a in names]
    if period_index(spec) is None:
        absent.append("T0")
    return _Box(labels, nominal, np.asarray(spreads(spec), dtype=float), vector_base(spec), absent)


def _period(spec: PlantSpec, T0: float, f: Sequence[Any], one: Any) -> Any:
    """The fast period the plant is sampled at: ``T0`` times the ``T0`` factor when it has a spread."""
    t = period_index(spec)
    return one * T0 if t is None else one * T0 * f[t]


def _sensor_rows(spec: PlantSpec, f: Sequence[Any], one: Any) -> list[list[Any]]:
    """The sensor map's rows ``J_i = [1, y_i, -x_i]`` (floats when the positions have no spread, else numbers
    of ``one``'s type with the offsets of ``f`` added)."""
    acts = spec.actuators
    p = position_index(spec)
    if p is None:
        return [[1.0, float(a.position[1]), -float(a.position[0])] for a in acts]
    n = len(acts)
    return [[1.0, one * float(a.position[1]) + f[p + n + i], -(one * float(a.position[0]) + f[p + i])]
            for i, a in enumerate(acts)]


def _output_entries(spec: PlantSpec, f: Sequence[Any], one: Any) -> list[list[Any]]:
    """The platform's output map ``C`` (rows ``K3_i J_i`` at z, alpha, beta) as numbers of ``one``'s type, with
    the factors and offsets of ``f`` (used when the geometry moves)."""
    acts = spec.actuators
    n = len(acts)
    k3 = _sensor_factors(spec, f, one)
    J = _sensor_rows(spec, f, one)
    zero = one * 0
    C = [[zero] * (n + 6) for _ in range(n)]
    for i in range(n):
        for c, col in enumerate((n, n + 2, n + 4)):
            C[i][col] = k3[i] * float(acts[i].K3) * J[i][c]
    return C


def _geometry_moves(spec: PlantSpec) -> bool:
    return position_index(spec) is not None


def _sensor_factors(spec: PlantSpec, f: Sequence[Any], one: Any) -> list[Any]:
    """The factors on each sensor gain K3 (1 where K3 has no spread), as numbers of ``one``'s type."""
    n = len(spec.actuators)
    if "K3" not in optional_parameters(spec):
        return [one] * n
    base = len(PARAMETERS) * n + 1
    return [one * f[base + i] for i in range(n)]


def _platform_entries(spec: PlantSpec, f: Sequence[Any], one: Any) -> tuple[list[list[Any]], list[list[Any]]]:
    """A and B of the platform (docs/method.md §2.2) as nested lists of numbers (float or arb).

    ``f`` are the parameter *factors* in as_vector order (mass after ``R, L, K1, K2, Q``; the position
    entries are offsets [m]); the nominal values are the spec's.  Same physics as
    :func:`maglevctl.plant.model.geometric_platform`, written for any number type.
    """
    acts = spec.actuators
    n = len(acts)
    zero = one * 0

    def par(p: str, i: int) -> Any:
        return one * getattr(acts[i], p) * f[PARAMETERS.index(p) * n + i]

    mf = f[len(PARAMETERS) * n]
    if spec.platform.kind == "single":
        R, L, K1, K2, Q = (par(p, 0) for p in PARAMETERS)
        m = one * spec.platform.mass * mf
        A = [[-R / L, zero, -Q / L], [zero, zero, one], [K1 / m, K2 / m, zero]]
        return A, [[one / L], [zero], [zero]]
    inr = spec.platform.inertia
    assert inr is not None
    J = _sensor_rows(spec, f, one)
    minv = [one / (one * spec.platform.mass * mf), one / (one * inr.Jxx * mf), one / (one * inr.Jyy * mf)]
    nx = n + 6
    A = [[zero] * nx for _ in range(nx)]
    B = [[zero] * n for _ in range(nx)]
    pos, vel = [n, n + 2, n + 4], [n + 1, n + 3, n + 5]
    for i in range(n):
        R, L, Q = par("R", i), par("L", i), par("Q", i)
        A[i][i] = -R / L
        for c, v in enumerate(vel):
            A[i][v] = -(Q / L) * J[i][c]
        B[i][i] = one / L
    for p, v in zip(pos, vel):
        A[p][v] = one
    for r in range(3):
        for i in range(n):
            A[vel[r]][i] = minv[r] * J[i][r] * par("K1", i)
        for c in range(3):
            s = zero
            for i in range(n):
                s = s + J[i][r] * par("K2", i) * J[i][c]
            A[vel[r]][pos[c]] = minv[r] * s
    return A, B


@dataclasses.dataclass
class _Loop:
    """Everything of the deployed loop that does not move with the parameters (float)."""

    spec: PlantSpec
    box: _Box
    N: int
    T0: float
    delays: list[int]
    n_x: int
    n: int
    Ac: Array
    Bc: Array
    Cc: Array
    Dc: Array
    C: Array  # nominal plant output map (rows scaled by the K3 factors when K3 has a spread; rebuilt from the
    # moved geometry when the positions have one)
    # joint loop on the kept coordinates: M(d) = H Y(d) + K0(d), Y(d) = A*(d) Jp + B*(d) Er Jq
    H: dict[int, Array]
    K0: dict[int, Array]
    Jp: Array
    ErJq: Array
    fields: list[str]
    dim: int
    # H = Jp' + Gq C* with Gq the embedded Gamma (exact); the proof forms the product in balls
    Gq: dict[int, Array]
    C_star: Array

    @property
    def n_chi(self) -> int:
        return self.n_x + self.Ac.shape[0]


def _local_blocks(design: Design) -> tuple[Array, Array, Array, Array]:

    ctl = design.local
    n = len(ctl)
    n_c = sum(c.order for c in ctl)
    Ac = block_diag(*[c.A for c in ctl]).reshape(n_c, n_c)
    Bc = block_diag(*[c.B for c in ctl]).reshape(n_c, n)
    Cc = block_diag(*[c.C for c in ctl]).reshape(n, n_c)
    Dc = np.diag([float(c.D[0, 0]) for c in ctl])
    return Ac, Bc, Cc, Dc


def _runtime_maps(design: Design, delays: Sequence[int], n_psi: int, n_y: int
                  ) -> tuple[dict[int, Array], dict[int, Array], list[str], list[int]]:
    """``q+ = Phi(d) q + Gamma(d) y`` of the runtime controller's memory (probed with unit states)."""

    r, k = design.remote, design.kalman
    probe = RemoteControllerState(r, k)
    fields = [f.name for f in dataclasses.fields(probe) if isinstance(getattr(probe, f.name), np.ndarray)]
    sizes = [int(getattr(probe, f).size) for f in fields]
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    nq = int(offs[-1])
    Phi, Gam = {}, {}
    for d in delays:
        P_, G_ = np.zeros((nq, nq)), np.zeros((nq, n_y))
        for col in range(nq + n_y):
            z = np.zeros(nq)
            y = np.zeros(n_y)
            if col < nq:
                z[col] = 1.0
            else:
                y[col - nq] = 1.0
            st = RemoteControllerState(r, k, **{f: z[offs[i]:offs[i + 1]].copy() for i, f in enumerate(fields)})
            st.step(y, d)
            out = np.concatenate([np.asarray(getattr(st, f), dtype=float).ravel() for f in fields])
            if col < nq:
                P_[:, col] = out
            else:
                G_[:, col - nq] = out
        Phi[d], Gam[d] = P_, G_
    return Phi, Gam, fields, sizes


def build_loop(spec: PlantSpec, design: Design, delays: Sequence[int]) -> _Loop:
    """The deployed loop's fixed parts (everything that does not move with the parameters)."""
    box = _parameter_box(spec)
    Ac, Bc, Cc, Dc = _local_blocks(design)
    C = np.asarray(platform_matrices(spec).C, dtype=float)
    n, n_x = C.shape
    n_chi = n_x + Ac.shape[0]
    n_psi = n_chi + n
    delays = sorted(int(d) for d in delays)
    Phi, Gam, fields, sizes = _runtime_maps(design, delays, n_psi, n)
    C_star = np.hstack([C, np.zeros((n, n_psi - n_x))])
    nq = sum(sizes)
    # Runtime fields nothing depends on (the integrator without integral action) are outputs, not
    # states of the loop: dropped (their columns are zero outside their own rows).
    r_idx = fields.index("r_prev")
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    keep_q: list[int] = []
    kept: list[str] = []
    for i, f in enumerate(fields):
        cols = list(range(offs[i], offs[i + 1]))
        others = [j for j in range(nq) if j not in cols]
        feeds = f == "r_prev" or any(np.any(Phi[d][np.ix_(others, cols)]) for d in delays)
        if feeds:
            keep_q += cols
            kept.append(f)
    kq = np.array(keep_q, dtype=int)
    nk = len(kq)
    dim = n_psi + nk
    Jp = np.hstack([np.eye(n_psi), np.zeros((n_psi, nk))])
    Jq = np.hstack([np.zeros((nk, n_psi)), np.eye(nk)])
    Er = np.zeros((n, nk))
    r_cols = list(range(offs[r_idx], offs[r_idx + 1]))
    for a, c in enumerate(r_cols):
        Er[a, keep_q.index(c)] = 1.0
    H, K0, Gq = {}, {}, {}
    for d in delays:
        Phk = Phi[d][np.ix_(kq, kq)]
        Gk = Gam[d][kq, :]
        H[d] = Jp.T + Jq.T @ Gk @ C_star
        K0[d] = Jq.T @ Phk @ Jq  # an embedding of the probed matrix: exact
        Gq[d] = Jq.T @ Gk  # an embedding: exact
    return _Loop(spec, box, spec.sampling.N, float(spec.sampling.T0), delays, n_x, n, Ac, Bc, Cc, Dc, C, H, K0,
                 Jp, Er @ Jq, kept, dim, Gq, C_star)


def fast_loop(loop: _Loop, factors: Array) -> tuple[Array, Array, Array]:
    """``(A, A0, B0)`` at one parameter vector: the continuous plant matrix and the fast-rate closed loop
    of plant and local controllers (``chi+ = A0 chi + B0 r``), in floating point."""
    A_l, B_l = _platform_entries(loop.spec, list(factors), 1.0)
    A, B = np.array(A_l, dtype=float), np.array(B_l, dtype=float)
    n_x, n = loop.n_x, loop.n
    T0 = _period(loop.spec, loop.T0, list(factors), 1.0)
    big = np.zeros((n_x + n, n_x + n))
    big[:n_x, :n_x], big[:n_x, n_x:] = A * T0, B * T0
    E = expm(big)
    Ad, Bd = E[:n_x, :n_x], E[:n_x, n_x:]
    C = _float_output_map(loop, factors)
    A0 = np.block([[Ad - Bd @ loop.Dc @ C, Bd @ loop.Cc], [-loop.Bc @ C, loop.Ac]])
    B0 = np.vstack([Bd @ loop.Dc, loop.Bc])
    return A, A0, B0


def _float_output_map(loop: _Loop, factors: Array) -> Array:
    """The plant's output map at one parameter vector (floating point): the nominal one with its rows scaled
    by the K3 factors, or rebuilt from the moved geometry when the positions have a spread."""
    if _geometry_moves(loop.spec):
        return np.array(_output_entries(loop.spec, list(factors), 1.0), dtype=float)
    return np.array(_sensor_factors(loop.spec, list(factors), 1.0), dtype=float)[:, None] * loop.C


def _star(loop: _Loop, C: Array) -> Array:
    """``C* = [C, 0]`` on the lifted state Psi."""
    return np.hstack([C, np.zeros((loop.n, loop.C_star.shape[1] - loop.n_x))])


def measurement_maps(loop: _Loop, factors: Array) -> dict[int, Array]:
    """``H(d) = Jp' + Gq(d) C*(p)``: the joint state after a period from the true lifted state (the runtime
    controller reads ``y = C*(p) Psi``, with the true sensor gains and the true geometry)."""
    if _geometry_moves(loop.spec):
        C_star = _star(loop, _float_output_map(loop, factors))
        return {d: loop.Jp.T + loop.Gq[d] @ C_star for d in loop.delays}
    k3 = np.array(_sensor_factors(loop.spec, list(factors), 1.0), dtype=float)
    if np.all(k3 == 1.0):
        return dict(loop.H)
    return {d: loop.Jp.T + loop.Gq[d] @ (k3[:, None] * loop.C_star) for d in loop.delays}


def _lifted_float(loop: _Loop, factors: Array, fast: tuple[Array, Array, Array] | None = None
                  ) -> tuple[dict[int, Array], dict[int, Array]]:
    _, A0, B0 = fast_loop(loop, factors) if fast is None else fast
    n = loop.n
    N = loop.N
    pw = [np.eye(A0.shape[0])]
    for _ in range(N):
        pw.append(A0 @ pw[-1])
    n_chi = A0.shape[0]
    As, Bs = {}, {}
    for d in loop.delays:
        prev = sum((pw[N - 1 - j] @ B0 for j in range(d)), np.zeros_like(B0))
        new = sum((pw[N - 1 - j] @ B0 for j in range(d, N)), np.zeros_like(B0))
        As[d] = np.block([[pw[N], prev], [np.zeros((n, n_chi + n))]])
        Bs[d] = np.vstack([new, np.eye(n)])
    return As, Bs


def deployed_loops(loop: _Loop, factors: Array, fast: tuple[Array, Array, Array] | None = None,
                   H: dict[int, Array] | None = None) -> dict[int, Array]:
    """The joint matrices ``M(d)`` of the deployed loop at one parameter vector (factors); ``fast`` and ``H``
    are :func:`fast_loop`'s and :func:`measurement_maps`' results at those factors, if the caller has them."""
    As, Bs = _lifted_float(loop, factors, fast)
    H = measurement_maps(loop, factors) if H is None else H
    return {d: H[d] @ (As[d] @ loop.Jp + Bs[d] @ loop.ErJq) + loop.K0[d] for d in loop.delays}


def _sequences(delays: Sequence[int], length: int) -> list[tuple[int, ...]]:
    """Periodic delay sequences up to ``length``, one per rotation class (primitive words only)."""
    out: list[tuple[int, ...]] = []
    for k in range(1, length + 1):
        for w in itertools.product(delays, repeat=k):
            if any(w[i:] + w[:i] < w for i in range(1, k)):
                continue
            if k > 1 and any(k % p == 0 and w == w[:p] * (k // p) for p in range(1, k)):
                continue
            out.append(w)
    return out


def _worst_growth(M: dict[int, Array], seqs: Sequence[tuple[int, ...]]) -> tuple[float, tuple[int, ...]]:
    """Largest ``rho(M(w_k) ... M(w_1))^(1/k)`` over the sequences, and its sequence."""
    best, arg = -1.0, seqs[0]
    for w in seqs:
        prod = M[w[0]]
        for d in w[1:]:
            prod = M[d] @ prod
        g = float(np.max(np.abs(np.linalg.eigvals(prod)))) ** (1.0 / len(w))
        if g > best:
            best, arg = g, w
    return best, arg


def _factors(loop: _Loop, u: Array) -> Array:
    return loop.box.base + loop.box.sigma * u


def _search_unstable(loop: _Loop, k_max: float) -> dict[str, Any] | None:
    """The smallest ``k`` found at which some parameter vector with ``|u|_inf = k`` is unstable."""
    moving = np.flatnonzero(loop.box.sigma > 0)
    seqs = _sequences(loop.delays, 2)
    m = len(loop.box.sigma)
    evals = [0]

    def growth(u: Array) -> tuple[float, tuple[int, ...]]:
        evals[0] += 1
        return _worst_growth(deployed_loops(loop, _factors(loop, u)), seqs)

    def gradient(u: Array, h: float) -> Array:
        g0 = growth(u)[0]
        g = np.zeros(m)
        for i in moving:
            e = u.copy()
            e[i] += h
            g[i] = (growth(e)[0] - g0) / h
        return g

    def crossing(s: Array) -> float | None:
        """Smallest t in (0, k_max] with growth(t s) >= 1 found by doubling from SEARCH_FIRST_K, then
        bisection; None if none."""
        lo, hi = 0.0, None
        t = min(SEARCH_FIRST_K, k_max)
        while True:
            if growth(t * s)[0] >= 1.0:
                hi = t
                break
            if t >= k_max:
                return None
            lo, t = t, min(2.0 * t, k_max)
        while hi - lo > SEARCH_TOLERANCE * hi:
            mid = 0.5 * (lo + hi)
            if growth(mid * s)[0] >= 1.0:
                hi = mid
            else:
                lo = mid
        return hi

    best: dict[str, Any] | None = None
    g = gradient(np.zeros(m), 1e-3)
    rng = np.random.default_rng(np.random.SeedSequence([SEARCH_SEED, m]))
    starts = [np.sign(g)] + [np.sign(rng.standard_normal(m)) for _ in range(SEARCH_RANDOM_STARTS)]
    tried: set[tuple[float, ...]] = set()
    for s0 in starts:
        s = s0.copy()
        s[loop.box.sigma == 0] = 0.0
        s[s == 0] = 1.0 * (loop.box.sigma[s == 0] > 0)
        for _ in range(SEARCH_REFINEMENTS + 1):
            key = tuple(s)
            if key in tried:
                break
            tried.add(key)
            t = crossing(s)
            if t is None:
                break
            if best is None or t < best["k"]:
                best = {"k": t, "u": t * s, "direction": s.copy()}
            gs = gradient(t * s, 1e-3 * max(t, 1e-3))
            s = np.where(np.abs(gs) > 0, np.sign(gs), s)
            s[loop.box.sigma == 0] = 0.0
    if best is not None:
        gval, seq = _worst_growth(deployed_loops(loop, _factors(loop, best["u"])),
                                  _sequences(loop.delays, SEARCH_SEQUENCE_LENGTH))
        best.update(growth=gval, sequence=list(seq), evaluations=evals[0])
    return best
