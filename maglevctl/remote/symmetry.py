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
from dataclasses import dataclass

import numpy as np

from maglevctl.domain.lattice import Verdict
from maglevctl.remote.lmi import certified_decay, margin_solves, open_loop_decay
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

    def solves(self, A_stars: Mapping[int, Array], B_stars: Mapping[int, Array], T: float, solver: str,
               on_step=None) -> BlockSolves:
        """The split's solve at theta of the lifted pairs (a :class:`maglevctl.remote.lmi.Split`)."""
        return BlockSolves(self, A_stars, B_stars, T, solver, on_step)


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


#: A block search whose solver reported one of these statuses may have stopped short of the block's
#: optimum (the check rejects what it cannot verify, so it never certifies too much, only too little).
UNRELIABLE_STATUSES = frozenset({"inaccurate", "optimal_inaccurate", "unknown"})

#: The assembled pair must certify the rate it is written at on the full lifted model to this relative
#: tolerance (the blocks' checks and the full one differ by rounding).
ASSEMBLED_REL_TOL = 1e-6


class BlockSolves:
    """The margin LMI solved at a rate block by block: the split's "solve at theta".

    The one search of :func:`maglevctl.remote.lmi.design_common_gain` (and of
    :func:`maglevctl.remote.lmi.best_decay_per_delay`) runs on :meth:`verdict`: a rate
    passes if every block's answer passes its own check there (each block in its
    own balanced coordinates, an exact similarity of the full problem's); the
    answer is the assembled (F, X) and certifies the smallest of the blocks'
    rates.  The pair to be written is re-checked on the full lifted model.
    """

    def __init__(self, blocks: SymmetryBlocks, A_stars: Mapping[int, Array], B_stars: Mapping[int, Array],
                 T: float, solver: str, on_step) -> None:
        self.blocks, self.A_stars, self.B_stars, self.T = blocks, A_stars, B_stars, T
        self.parts = blocks.split(A_stars, B_stars)
        self.solves = [margin_solves(a, b, T, solver, on_step) for a, b in self.parts]
        self.steps: list = []
        self.scaling = np.ones(next(iter(A_stars.values())).shape[0])
        #: the lowest rate each block's answer was rejected at [1/s]
        self.rejected = [float("inf")] * len(self.parts)

    def verdict(self, theta: float) -> Verdict:
        got = []
        for k, S in enumerate(self.solves):
            v = S.verdict(theta)
            self.steps.append(S.steps[-1])
            if not v.passed:
                self.rejected[k] = min(self.rejected[k], float(theta))
            got.append(v)
        passed = all(v.passed for v in got)
        if any(v.answer is None for v in got):
            return Verdict(passed)
        F = self.blocks.join_gain([v.answer[0] for v in got])
        # The closed loop is block diagonal, so each block's certificate may be
        # scaled freely: give every block lambda_max(X_c) = 1, or blocks solved at
        # different scales would make the assembled X needlessly ill conditioned.
        X = self.blocks.join_state([Xc / float(np.linalg.eigvalsh(0.5 * (Xc + Xc.T))[-1])
                                    for _F, Xc in (v.answer for v in got)])
        return Verdict(passed, min(v.certified for v in got), (F, X))

    def recheck(self, F: Array, X: Array, theta: float) -> tuple[float, str | None]:
        cert = certified_decay(self.A_stars, self.B_stars, F, X, self.T)
        if cert >= theta * (1 - ASSEMBLED_REL_TOL):
            return cert, None
        return cert, (f"the gain assembled from the {len(self.parts)} blocks certifies only {cert:.4g} 1/s on the "
                      f"full lifted model (asked {theta:.4g})")

    def doubt(self, tol: float) -> str | None:
        """Why the blocks' answers may be below what the whole LMI certifies, or None.

        Two signs: a solve the solver itself calls inaccurate, and a block
        rejected below its own open-loop rate (F = 0 reaches every rate below
        it on a lifted pair, docs/method.md §4.2, so a rejection there is a
        numerical failure)."""
        for k, ((A, _), S) in enumerate(zip(self.parts, self.solves)):
            bad = sorted({st.status for st in S.steps} & UNRELIABLE_STATUSES)
            if bad:
                return f"block {k}'s solver reported '{bad[0]}'"
            ol = open_loop_decay(A, self.T).bound
            if np.isfinite(ol) and self.rejected[k] < ol - tol:
                return f"block {k} fails at {self.rejected[k]:.4g} 1/s, below its open-loop rate {ol:.4g} 1/s"
        return None
