"""Cyclic symmetry of regular-polygon platforms: the lifted LMI splits into small blocks.

A platform of n identical maglevs on a regular polygon (``maglevctl
new-plant`` without jitter) looks the same after turning it by 2 pi / n and
renumbering the actuators i -> i + 1.  On the lifted state
``Psi = (I_1..I_n, z, zdot, alpha, alphadot, beta, betadot, xc_1..xc_n,
r_1..r_n [, s_1..s_n])`` (docs/method.md §8) that turn is the orthogonal map

    G = blockdiag(P, kron(Rq, I_2), kron(P, I_nc), P [, P]),

with P the cyclic permutation of the actuators, Rq the induced rotation of
(z, alpha, beta) (``P Cq = Cq Rq`` for the gap map Cq), and nc the order of
one local controller; the inputs (the n references) turn by P.  If
``G A(d) G' = A(d)`` and ``G B(d) = B(d) P`` for every delay -- checked
numerically here, never assumed -- then:

* the gridded decay-rate LMI is invariant under the group, and it is convex,
  so averaging any feasible (X, M) over the group gives a feasible pair that
  commutes with it: the symmetric problem has the same optimal theta;
* in the real Fourier basis of the group (eigenvectors of (G + G')/2, one
  subspace per frequency k = 0..floor(n/2)) every A(d), B(d) and every
  commuting (X, F) is block diagonal.

So the LMI is solved block by block: n = 12 at N = 4 has 66 lifted states
but blocks of 7, 14, 10, 10, 10, 10 and 5 states, and the interior-point
cost (~dim^6) falls by three orders of magnitude.  Any gains and
certificates per block assemble into a gain and a certificate of the whole
system (the closed loop is block diagonal in that basis); the assembled pair
is re-checked on the full lifted model, and ``verify`` checks it from
scratch like any other design.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
import time

import numpy as np

from maglevctl.domain.errors import DesignError
from maglevctl.domain.linalg import spectral_radius
from maglevctl.remote.lmi import (
    BACKOFF_FRACTION,
    CommonGainResult,
    DelayDecay,
    best_decay_per_delay,
    certified_decay,
    design_common_gain,
    design_rate,
    open_loop_decay,
    solve_at,
)
from scipy.linalg import block_diag
from scipy.sparse.csgraph import connected_components

Array = np.ndarray

#: Commutation residual accepted, relative to the largest entry of the
#: matrices: the lifted models of identical maglevs agree to rounding
#: (~1e-15); a jittered platform misses by the jitter (>= 1e-6).
SYMMETRY_REL_TOL = 1e-10

#: Eigenvalues of (G + G')/2 are cos(2 pi k / n); clusters closer than this
#: are one frequency (for n <= 1000 the gaps are >= 1e-5).
CLUSTER_TOL = 1e-7

#: Gram-Schmidt on an orthogonal projector's columns accepts a column whose
#: remainder exceeds this: a column in the span already has a remainder at
#: rounding level (~1e-15), a new direction one of order 1/sqrt(n) or more.
CANONICAL_RESIDUAL = 1e-6


@dataclass(frozen=True)
class SymmetryBlocks:
    """Orthonormal state and input bases of the frequency blocks.

    Attributes
    ----------
    n : int
        Order of the cyclic group (number of actuators).
    frequencies : tuple of int
        Fourier index k of each block (0 .. n // 2).
    T : tuple of ndarray
        State basis of each block, (n_psi, k_c); together an orthogonal matrix.
    U : tuple of ndarray
        Input basis of each block, (n, m_c); together an orthogonal matrix.
    """

    n: int
    frequencies: tuple[int, ...]
    T: tuple[Array, ...]
    U: tuple[Array, ...]

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(t.shape[1] for t in self.T)

    def split(self, A: Mapping[int, Array], B: Mapping[int, Array]) -> list[tuple[dict[int, Array], dict[int, Array]]]:
        """The block pairs ``(T_c' A(d) T_c, T_c' B(d) U_c)`` per block."""
        return [({d: t.T @ A[d] @ t for d in A}, {d: t.T @ B[d] @ u for d in B}) for t, u in zip(self.T, self.U)]

    def join_gain(self, Fs: list[Array]) -> Array:
        """F = sum_c U_c F_c T_c' (block gains to the full gain)."""
        return sum(u @ f @ t.T for u, f, t in zip(self.U, Fs, self.T))

    def join_state(self, Xs: list[Array]) -> Array:
        """X = sum_c T_c X_c T_c' (block certificates to the full one)."""
        X = sum(t @ x @ t.T for t, x in zip(self.T, Xs))
        return 0.5 * (X + X.T)


def cyclic_permutation(n: int) -> Array:
    """P with ``(P v)_{i+1} = v_i`` (actuator i goes where actuator i + 1 was)."""
    P = np.zeros((n, n))
    P[(np.arange(n) + 1) % n, np.arange(n)] = 1.0
    return P


def lifted_rotation(n: int, Cq: Array, nc: int, integrators: Array | None = None) -> tuple[Array, Array] | None:
    """(G, P) for the lifted state of docs/method.md §8, or None if the gaps do not turn into each other.

    Parameters
    ----------
    n : int
        Number of actuators.
    Cq : ndarray, shape (n, 3)
        Outputs against (z, alpha, beta): the gap sensors' rows.
    nc : int
        Order of each local controller (all equal).
    integrators : ndarray, optional
        With remote integral action, the integrated output map C_int (n_s, n)
        (the identity when every gap is integrated): the integrators turn by
        ``C_int P C_int'``, which must be orthogonal (C_int's row space turns
        into itself).
    """
    P = cyclic_permutation(n)
    Rq, *_ = np.linalg.lstsq(Cq, P @ Cq, rcond=None)
    scale = max(1.0, float(np.max(np.abs(Cq))))
    if np.max(np.abs(Cq @ Rq - P @ Cq)) > SYMMETRY_REL_TOL * scale:
        return None
    if np.max(np.abs(Rq.T @ Rq - np.eye(3))) > 1e-9:
        return None
    blocks = [P, np.kron(Rq, np.eye(2)), np.kron(P, np.eye(nc)), P]
    if integrators is not None:
        W = np.asarray(integrators, dtype=float)
        Gs = W @ P @ W.T
        if np.max(np.abs(Gs.T @ Gs - np.eye(W.shape[0]))) > 1e-9 or np.max(np.abs(W @ P - Gs @ W)) > 1e-9:
            return None
        blocks.append(Gs)

    return block_diag(*blocks), P


def _canonical_basis(V: Array) -> Array:
    """An orthonormal basis of span(V) that does not depend on which basis V is.

    ``eigh`` returns an arbitrary orthonormal basis of a repeated eigenvalue's
    eigenspace, and which one depends on the LAPACK/BLAS kernel.  The
    projector ``V V'`` is the same for every basis (to rounding); Gram-Schmidt
    on its columns in their natural order gives the same basis on every
    machine (for a cyclic permutation: the cos / sin Fourier vectors).
    """
    k = V.shape[1]
    Pi = V @ V.T
    basis: list[Array] = []
    for j in range(Pi.shape[1]):
        v = Pi[:, j].copy()
        for _ in range(2):  # twice is enough (Kahan-Parlett)
            for b in basis:
                v -= (b @ v) * b
        nv = float(np.linalg.norm(v))
        # a column whose remainder is this small lies (to rounding) in what is
        # already spanned; the projector's columns have norm <= 1
        if nv > CANONICAL_RESIDUAL:
            basis.append(v / nv)
            if len(basis) == k:
                break
    if len(basis) != k:  # cannot happen for an orthogonal projector; keep the eigensolver's basis
        return V
    return np.column_stack(basis)


def _clusters(S: Array) -> list[tuple[float, Array]]:
    """Eigenvalue clusters of the symmetric S, each with a canonical orthonormal eigenbasis."""
    w, V = np.linalg.eigh(S)
    out: list[tuple[float, Array]] = []
    start = 0
    for i in range(1, len(w) + 1):
        if i == len(w) or w[i] - w[i - 1] > CLUSTER_TOL:
            out.append((float(np.mean(w[start:i])), _canonical_basis(V[:, start:i])))
            start = i
    return out


def _components(G: Array) -> list[Array]:
    """Index sets of the connected components of G's sparsity graph, in order of their first index.

    The turn G is block diagonal by physical group (the currents, each
    position and each velocity of the body, each controller state, the
    references): a basis vector built inside one component mixes no units, so
    the diagonal balancing of the LMI solve (docs/method.md §4.2) still
    applies to every block.  An eigenbasis of the whole G may mix, say, an
    angle with an angular rate inside a repeated eigenvalue's eigenspace, and
    such a block is ill-conditioned beyond what balancing can repair.
    """
    count, labels = connected_components((np.abs(G) + np.abs(G.T)) > 0, directed=False)
    comps = [np.flatnonzero(labels == c) for c in range(count)]
    return sorted(comps, key=lambda idx: int(idx[0]))


def _frequency_bases(G: Array) -> list[tuple[float, Array]]:
    """Per eigenvalue cluster of (G + G')/2: a basis of its eigenspace made of vectors that each
    live in one component of G (:func:`_components`), canonical within each (:func:`_canonical_basis`)."""
    m = G.shape[0]
    found: list[tuple[float, Array]] = []
    for idx in _components(G):
        sub = G[np.ix_(idx, idx)]
        for c, V in _clusters(0.5 * (sub + sub.T)):
            full = np.zeros((m, V.shape[1]))
            full[idx, :] = V
            found.append((c, full))
    found.sort(key=lambda cv: cv[0])
    out: list[tuple[float, list[Array]]] = []
    for c, V in found:
        if out and abs(c - out[-1][0]) <= CLUSTER_TOL:
            out[-1][1].append(V)
        else:
            out.append((c, [V]))
    return [(c, np.hstack(Vs)) for c, Vs in out]


def cyclic_blocks(A: Mapping[int, Array], B: Mapping[int, Array], G: Array, P: Array) -> SymmetryBlocks | None:
    """Frequency blocks of the lifted pairs under the turn (G, P), or None if it is not a symmetry."""
    ds = sorted(A)
    scale = max(1.0, max(float(np.max(np.abs(A[d]))) for d in ds), max(float(np.max(np.abs(B[d]))) for d in ds))
    for d in ds:
        if np.max(np.abs(G @ A[d] - A[d] @ G)) > SYMMETRY_REL_TOL * scale:
            return None
        if np.max(np.abs(G @ B[d] - B[d] @ P)) > SYMMETRY_REL_TOL * scale:
            return None
    n = P.shape[0]
    states = _frequency_bases(G)
    inputs = {round(c, 6): U for c, U in _clusters(0.5 * (P + P.T))}
    freqs, Ts, Us = [], [], []
    for c, Tc in states:
        Uc = inputs.get(round(c, 6))
        if Uc is None:  # a frequency the references do not carry: not handled, use the full problem
            return None
        k = int(round(np.arccos(np.clip(c, -1.0, 1.0)) * n / (2 * np.pi)))
        freqs.append(k)
        Ts.append(Tc)
        Us.append(Uc)
    blocks = SymmetryBlocks(n=n, frequencies=tuple(freqs), T=tuple(Ts), U=tuple(Us))
    # The decomposition must be exact: off-block couplings at rounding level.
    Tfull = np.hstack(Ts)
    Ufull = np.hstack(Us)
    sizes, msizes = blocks.sizes, [u.shape[1] for u in Us]
    mask_a = _block_mask(sizes, sizes)
    mask_b = _block_mask(sizes, msizes)
    for d in ds:
        At = Tfull.T @ A[d] @ Tfull
        Bt = Tfull.T @ B[d] @ Ufull
        if np.max(np.abs(At[~mask_a]), initial=0.0) > SYMMETRY_REL_TOL * scale * 10:
            return None
        if np.max(np.abs(Bt[~mask_b]), initial=0.0) > SYMMETRY_REL_TOL * scale * 10:
            return None
    return blocks


def _block_mask(rows: list[int] | tuple[int, ...], cols: list[int] | tuple[int, ...]) -> Array:
    mask = np.zeros((sum(rows), sum(cols)), dtype=bool)
    r0 = c0 = 0
    for r, c in zip(rows, cols):
        mask[r0:r0 + r, c0:c0 + c] = True
        r0, c0 = r0 + r, c0 + c
    return mask


def solve_blocks_at(parts: list[tuple[dict[int, Array], dict[int, Array]]], T: float, theta: float,
                    solver: str = "auto") -> list:
    """One margin solve per block pair (from :meth:`SymmetryBlocks.split`) at ``theta``:
    :func:`maglevctl.remote.lmi.solve_at`'s answer per block ((F_c, X_c, certified theta, step), or None
    where the block's check fails), in block order."""
    return [solve_at(a, b, T, theta, solver) for a, b in parts]


def design_common_gain_blocks(
    blocks: SymmetryBlocks,
    A_stars: Mapping[int, Array],
    B_stars: Mapping[int, Array],
    T: float,
    *,
    theta_bounds: tuple[float, float] | None = None,
    tol: float = 0.1,
    solver: str = "auto",
    on_step=None,
    backoff: float | None = None,
    theta_design: float | None = None,
):
    """:func:`maglevctl.remote.lmi.design_common_gain` block by block.

    theta_max is the smallest block optimum (each block's best verified rate);
    every block is then re-solved at the common theta_used (a block whose
    re-solve fails keeps its best gain, which certifies a higher rate), and
    the assembled (F, X) is re-checked on the full lifted pairs.

    Raises
    ------
    InfeasibleError, DesignError
        As design_common_gain; DesignError also if the assembled pair fails
        the full check.
    """
    t0 = time.perf_counter()
    backoff = BACKOFF_FRACTION if backoff is None else backoff
    parts = blocks.split(A_stars, B_stars)
    results = [design_common_gain(a, b, T, theta_bounds=theta_bounds, tol=tol, solver=solver, on_step=on_step,
                                  resolve=False) for a, b in parts]

    def whole(reason: str) -> CommonGainResult:
        # The split is exact in exact arithmetic (the whole problem's optimum is a symmetric pair), so it
        # can only lose to the whole LMI numerically; where it may have, the whole LMI decides.
        full = design_common_gain(A_stars, B_stars, T, theta_bounds=theta_bounds, tol=tol, solver=solver,
                                  on_step=on_step, backoff=backoff, theta_design=theta_design)
        return replace(full, split_fallback=reason)

    suspect = _suspect_block(parts, results, T, tol)
    if suspect is not None:
        return whole(suspect)
    theta_max = min(r.theta_max for r in results)
    theta_used = design_rate(theta_max, backoff, theta_design)
    Fs, Xs, steps = [], [], [s for r in results for s in r.steps]
    for got, r in zip(solve_blocks_at(parts, T, theta_used, solver), results):
        if got is None:
            Fs.append(r.F)
            Xs.append(r.X)
            continue
        F, X, _, step = got
        steps.append(step)
        if on_step is not None:
            on_step(step)
        Fs.append(F)
        Xs.append(X)
    F = blocks.join_gain(Fs)
    # The closed loop is block diagonal, so each block's certificate may be
    # scaled freely: give every block lambda_max(X_c) = 1, or blocks solved at
    # different scales would make the assembled X needlessly ill conditioned.
    X = blocks.join_state([Xc / float(np.linalg.eigvalsh(0.5 * (Xc + Xc.T))[-1]) for Xc in Xs])
    theta_cert = certified_decay(A_stars, B_stars, F, X, T)
    if not theta_cert >= theta_used * (1 - 1e-6):
        return whole(f"the gain assembled from the {len(parts)} blocks certifies only {theta_cert:.4g} 1/s on the "
                     f"full lifted model (asked {theta_used:.4g})")
    ds = sorted(A_stars)
    return CommonGainResult(
        F=F, X=X, theta_max=float(theta_max), theta_used=float(theta_used), theta_certified=float(theta_cert),
        backoff=float(theta_used / theta_max) if theta_max > 0 else 1.0, lam=float(np.exp(-2 * theta_used * T)),
        spectral_radii={d: spectral_radius(A_stars[d] - B_stars[d] @ F) for d in ds}, solver=results[0].solver,
        n_solves=len(steps), solve_time_s=time.perf_counter() - t0, steps=tuple(steps),
        scaling=np.ones(F.shape[1]),
    )


#: A block search whose solver reported one of these statuses may have stopped short of the block's
#: optimum (the check rejects what it cannot verify, so it never certifies too much, only too little).
UNRELIABLE_STATUSES = frozenset({"inaccurate", "optimal_inaccurate", "unknown"})


def _suspect_block(parts, results, T: float, tol: float) -> str | None:
    """Why a block's answer may be below what the whole LMI certifies, or None.

    Two signs: a solve the solver itself calls inaccurate, and a block
    optimum below the block's open-loop rate (F = 0 reaches every rate below
    it on a lifted pair, docs/method.md §4.2, so a search that ends lower has
    failed numerically)."""
    for k, ((A, _), r) in enumerate(zip(parts, results)):
        bad = sorted({s.status for s in r.steps} & UNRELIABLE_STATUSES)
        if bad:
            return f"block {k}'s solver reported '{bad[0]}'"
        ol = open_loop_decay(A, T).bound
        if np.isfinite(ol) and r.theta_max < ol - tol:
            return (f"block {k} certifies {r.theta_max:.4g} 1/s, below its open-loop rate {ol:.4g} 1/s")
    return None


def best_decay_per_delay_blocks(
    blocks: SymmetryBlocks,
    A_stars: Mapping[int, Array],
    B_stars: Mapping[int, Array],
    T: float,
    *,
    tol: float = 0.1,
    solver: str = "auto",
    theta_floor: float | None = None,
    theta_cap: float | None = None,
):
    """:func:`maglevctl.remote.lmi.best_decay_per_delay` block by block: each delay's rate is its
    smallest block rate, its gain the assembled block gains."""
    ds = sorted(A_stars)
    per_block = [best_decay_per_delay(a, b, T, tol=tol, solver=solver, theta_floor=theta_floor, theta_cap=theta_cap)
                 for a, b in blocks.split(A_stars, B_stars)]
    # (no floor gain per block: a block search ending below the common rate reports what it found)
    out = {}
    for d in ds:
        theta = min(pb[d].theta_max for pb in per_block)
        F = blocks.join_gain([pb[d].F for pb in per_block])
        out[d] = DelayDecay(d=d, theta_max=float(theta), F=F,
                            spectral_radii={dd: spectral_radius(A_stars[dd] - B_stars[dd] @ F) for dd in ds})
    return out
