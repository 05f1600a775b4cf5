"""Ball-arithmetic enclosures of verify's ``robust`` loop over a parameter box, and the proofs on them.

The common Lyapunov function's candidates (floating point, any way: only candidates), the direct enclosure
of the loop on a box (parameter balls, ``arb_mat.exp`` for the ZOH, lifting and observer in balls), its
mean-value form from ball slopes (:mod:`maglevctl.certify.dual_balls`) and second-order Taylor form, and the
positive-definiteness tests on an enclosure (Gershgorin, scaled diagonal dominance) with the adaptive
subdivision of a box.  See :mod:`maglevctl.certify.robust_proof` for the check.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from flint import arb, arb_mat

from scipy.linalg import solve_discrete_lyapunov

from maglevctl.certify.dual_balls import Dual2Ball, DualBall, dual2_inputs, dual_inputs
from maglevctl.certify.estimator import estimator_coordinates
from maglevctl.plant.uncertainty import optional_parameters, period_index
from maglevctl.domain.design import Array, Design
from maglevctl.domain.spec import PlantSpec

from maglevctl.certify.robust_loop import (
    _Loop,
    _factors,
    _geometry_moves,
    _output_entries,
    _period,
    _platform_entries,
    _sensor_factors,
    deployed_loops,
)


#: Step in u of the central differences that forecast each candidate's reach (floating point, a choice only).
SLOPE_STEP = 1e-6


#: Rates at which the estimation error's Lyapunov equation is solved for the composed candidates (those
#: above the error's own spectral radius; relative ones are added, see RATE_FRACTIONS).
ERROR_RATES = (0.6,)


#: Rates relative to a loop's own spectral radius rho also tried: rho + f (1 - rho) (candidates for any platform).
RATE_FRACTIONS = (0.25, 0.5)


#: Rates of the joint loop's Lyapunov equations in the estimator coordinates (candidates).
JOINT_RATES = (0.65, 0.7, 0.75, 0.8)


#: Candidates (best nominal contraction first) whose contraction is evaluated on the probe plants.
CANDIDATES_PROBED = 64


def _arb_mat(A: Array) -> arb_mat:
    return arb_mat([[float(x) for x in row] for row in np.asarray(A, dtype=float)])


@dataclasses.dataclass
class _Certificate:
    """The Lyapunov candidate and the fixed parts of the proof, in ball arithmetic."""

    W: Array
    Z: dict[int, Array]
    # K(d) = Lw(d) X(d) + C0(d); X(d) = A0^N Ga(d) + S_prev(d) Gb(d) + S_new(d) Gc(d)
    Lw: dict[int, arb_mat]
    C0: dict[int, arb_mat]
    Ga: dict[int, arb_mat]
    Gb: dict[int, arb_mat]
    Gc: dict[int, arb_mat]
    D0: dict[int, arb_mat]
    contraction: float
    how: str
    #: W and the congruences Z(d) in balls, for the parts that move with the sensor gains (K3 with a spread)
    Wa: arb_mat
    Za: dict[int, arb_mat]


def _max_norm(W: Array, mats: Sequence[Array]) -> float:
    Wi = np.linalg.inv(W)
    return max(float(np.linalg.norm(W @ A @ Wi, 2)) for A in mats)


def _radius(A: Array) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _rates(fixed: Sequence[float], radius: float) -> list[float]:
    """The rates of a family of Lyapunov equations for a loop of spectral radius ``radius``: the fixed ones
    above it, and ``radius + f (1 - radius)`` for ``f`` in :data:`RATE_FRACTIONS` (so that a loop slower
    than the fixed rates still gets candidates)."""
    out = [r for r in fixed if r > radius]
    for f in RATE_FRACTIONS:
        r = radius + f * (1.0 - radius)
        if r < 1.0 and all(abs(r - q) > 0.01 for q in out):
            out.append(float(r))
    return out


def _composed_candidates(loop: _Loop, design: Design, M: dict[int, Array]) -> list[tuple[Array, str]]:
    """``W = chol(diag(X^-1, kappa P_e, mu I)) T`` in the estimator coordinates ``T`` = (xi, e, delta)
    (:func:`maglevctl.certify.estimator.estimator_coordinates`), weights from a scan on powers of 2."""


    r = design.remote
    assert r is not None
    n_psi = loop.n_chi + loop.n
    sizes = {"psi_hat": n_psi, "r_prev": loop.n, "s": r.integrator_map.shape[0]}
    C_star = np.hstack([loop.C, np.zeros((loop.n, n_psi - loop.n_x))])
    coords = estimator_coordinates(r, C_star, loop.fields, [sizes[f] for f in loop.fields])
    if coords is None:
        return []
    T, n_e = coords
    Ti = np.linalg.inv(T)
    Mt = [T @ A @ Ti for A in M.values()]
    n_xi = r.X.shape[0]
    n_d = loop.dim - n_xi - n_e
    P1 = np.linalg.inv(np.asarray(r.X, dtype=float))
    P1 = 0.5 * (P1 + P1.T)
    P1 = P1 / np.linalg.norm(P1, 2)
    L1 = np.linalg.cholesky(P1).T
    E = [A[n_xi:n_xi + n_e, n_xi:n_xi + n_e] for A in Mt]
    out = []
    for rho in _rates(ERROR_RATES, max(_radius(A) for A in E)):
        try:
            P2 = sum(solve_discrete_lyapunov((A / rho).T, np.eye(n_e)) for A in E)
            L2 = np.linalg.cholesky(0.5 * (P2 + P2.T) / np.linalg.norm(P2, 2)).T
        except (np.linalg.LinAlgError, ValueError):
            continue

        def W_of(lk: int, lm: int) -> Array:
            Wt = np.zeros((loop.dim, loop.dim))
            Wt[:n_xi, :n_xi] = L1
            Wt[n_xi:n_xi + n_e, n_xi:n_xi + n_e] = 2.0 ** (lk / 2) * L2
            Wt[n_xi + n_e:, n_xi + n_e:] = 2.0 ** (lm / 2) * np.eye(n_d)
            return Wt

        def val(lk: int, lm: int) -> float:
            return _max_norm(W_of(lk, lm), Mt)

        for a in range(-12, 73, 4):
            for b in (a, a + 8):
                W = W_of(a, b)
                out.append((W @ T, f"chol(diag(X^-1, 2^{a} P_e({rho:.3g}), 2^{b} I)) in the estimator coordinates "
                                   f"(xi, e, delta)"))
        # Lyapunov equations of the joint loop in those coordinates at unit weights: they couple xi and e,
        # which the block-diagonal ones cannot, and so lose less of their decrease when the plant moves
        W1 = W_of(0, 0) @ T
        W1i = np.linalg.inv(W1)
        Mw = [W1 @ A @ W1i for A in M.values()]
        for rate in _rates(JOINT_RATES, max(_radius(A) for A in M.values())):
            try:
                P = sum(solve_discrete_lyapunov((A / rate).T, np.eye(loop.dim)) for A in Mw)
                L = np.linalg.cholesky(0.5 * (P + P.T)).T
            except (np.linalg.LinAlgError, ValueError):
                continue
            out.append((L @ W1, f"sum of discrete Lyapunov equations at {rate:.3g} in the estimator coordinates "
                                f"(xi, e, delta) scaled by chol(diag(X^-1, P_e({rho:.3g}), I))"))
    return out


def _slopes_float(loop: _Loop) -> list[dict[int, Array]]:
    """``dM(d)/du_i`` at nominal for every moving parameter, by central differences (floating point: only
    for choosing the candidate and the first ``k`` to try)."""
    m = len(loop.box.sigma)
    out = []
    for i in np.flatnonzero(loop.box.sigma > 0):
        e = np.zeros(m)
        e[i] = SLOPE_STEP
        Mp, Mm = deployed_loops(loop, _factors(loop, e)), deployed_loops(loop, _factors(loop, -e))
        out.append({d: (Mp[d] - Mm[d]) / (2 * SLOPE_STEP) for d in loop.delays})
    return out


def _first_order_k(W: Array, M: dict[int, Array], slopes: Sequence[dict[int, Array]], beat: float = -np.inf
                   ) -> tuple[float, float]:
    """``(c, k1)``: the contraction ``c = max_d ||W M(d) W^-1||`` and the first-order estimate
    ``k1 = (1 - c) / max_d sum_i ||W dM(d)/du_i W^-1||`` of the ``k`` the mean-value form can reach with W
    (floating point: a forecast, not a proof).

    ``beat``: the caller only needs ``k1`` if it is above this; the sums stop as soon as a partial sum shows
    it is not (``k1`` is then returned as ``-inf``).  The sums run in the same order either way, so a ``k1``
    that is returned has the same bits as without ``beat`` (a float sum of non-negative terms never
    decreases, so ``(1 - c) / partial <= beat`` implies ``k1 <= beat``)."""
    Wi = np.linalg.inv(W)
    c = max(float(np.linalg.norm(W @ A @ Wi, 2)) for A in M.values())
    if c >= 1.0:
        return c, 0.0
    sens = 0.0
    for d in M:
        total = 0.0
        for s in slopes:
            total += float(np.linalg.norm(W @ s[d] @ Wi, 2))
            if total > 0 and (1.0 - c) / total <= beat:
                return c, -np.inf
        sens = max(sens, total)
    return c, (1.0 - c) / sens if sens > 0 else np.inf


def _candidate_list(loop: _Loop, design: Design, M: dict[int, Array]) -> list[tuple[Array, str]]:
    """Every float candidate ``W`` of the families (composed, joint-loop and plain Lyapunov equations)."""
    mats = list(M.values())
    dim = mats[0].shape[0]
    cands = _composed_candidates(loop, design, M)
    for rho in (0.97, 0.8, 0.6):
        try:
            P = sum(solve_discrete_lyapunov((B / rho).T, np.eye(dim)) for B in mats)
            cands.append((np.linalg.cholesky(0.5 * (P + P.T)).T, f"sum of discrete Lyapunov equations at {rho}"))
        except (np.linalg.LinAlgError, ValueError):
            continue
    return cands


def _lyapunov_candidate(loop: _Loop, design: Design, M: dict[int, Array], slopes: Sequence[dict[int, Array]]
                        ) -> tuple[Array, str, float]:
    """A float W (V = |W z|^2) and its forecast ``k1``: among a few families of candidates, the one whose
    first-order forecast :func:`_first_order_k` is largest (the nominal contraction alone when nothing
    moves)."""

    mats = list(M.values())
    dim = mats[0].shape[0]
    cands = _candidate_list(loop, design, M)
    if not cands:
        # no candidate exists when some delay's loop is not Schur stable on its own (a mean-square or
        # delay-dependent design may have one): the identity, whose contraction then proves nothing
        return np.eye(dim), "the identity (no Lyapunov candidate: some delay's loop is not stable on its own)", 0.0
    nominal = [_max_norm(W, mats) for W, _ in cands]
    # the forecast only for the candidates that contract best at nominal
    short = sorted(range(len(cands)), key=lambda i: nominal[i])[:CANDIDATES_PROBED]
    if not slopes:
        return cands[short[0]][0], cands[short[0]][1], 0.0
    best, score = short[0], -1.0
    for i in short:
        if nominal[i] >= 1.0:
            continue
        k1 = _first_order_k(cands[i][0], M, slopes, beat=score)[1]
        if k1 > score:
            best, score = i, k1
    return cands[best][0], cands[best][1], max(score, 0.0)


def _certificate(loop: _Loop, W: Array, how: str) -> _Certificate:
    M = deployed_loops(loop, loop.box.base)
    Wi = np.linalg.inv(W)
    n_chi, n = loop.n_chi, loop.n
    Pchi = np.hstack([np.eye(n_chi), np.zeros((n_chi, n))])  # chi from Psi
    Pr = np.hstack([np.zeros((n, n_chi)), np.eye(n)])  # r_{k-1} from Psi
    Wa = _arb_mat(W)
    Z, Lw, C0, Ga, Gb, Gc, D0 = {}, {}, {}, {}, {}, {}, {}
    worst = 0.0
    for d in loop.delays:
        G = W @ M[d] @ Wi
        worst = max(worst, float(np.linalg.norm(G, 2)))
        S = np.eye(loop.dim) - G.T @ G
        _, U = np.linalg.eigh(0.5 * (S + S.T))
        Z[d] = Wi @ U
        Za = _arb_mat(Z[d])
        # Y(d) = A*(d) Jp + B*(d) Er Jq with A* = Pchi' (A0^N Pchi + S_prev Pr), B* = Pchi' S_new + Pr'
        # H = Jp' + Gq C*, products in balls (Jp' Pchi', C* Pchi', Pr' Er Jq are selections: exact)
        Lw[d], C0[d] = _measured_parts(loop, d, Wa, Za, _arb_mat(loop.C_star))
        Ga[d] = _arb_mat(Pchi @ loop.Jp) * Za
        Gb[d] = _arb_mat(Pr @ loop.Jp) * Za
        Gc[d] = _arb_mat(loop.ErJq) * Za
        WZ = Wa * Za
        D0[d] = WZ.transpose() * WZ
    return _Certificate(W, Z, Lw, C0, Ga, Gb, Gc, D0, worst, how, Wa,
                        {d: _arb_mat(Z[d]) for d in loop.delays})


def _measured_parts(loop: _Loop, d: int, Wa: arb_mat, Za: arb_mat, C_star: arb_mat, constant: bool = True
                    ) -> tuple[arb_mat, arb_mat]:
    """``Lw(d) = W H Pchi'`` and ``C0(d) = W (H Pr' Er Jq + K0(d)) Z(d)`` with ``H = Jp' + Gq(d) C*`` (balls;
    ``C*`` the true measurement map: the nominal one, or enclosed over a sub-box when K3 moves).  With
    ``constant=False`` the parts without ``Jp'`` and ``K0`` (their derivative along a slope ``C*``)."""
    n_chi, n = loop.n_chi, loop.n
    Pchi = np.hstack([np.eye(n_chi), np.zeros((n_chi, n))])
    Pr = np.hstack([np.zeros((n, n_chi)), np.eye(n)])
    Ha = _arb_mat(loop.Gq[d]) * C_star
    if constant:
        Ha = _arb_mat(loop.Jp.T) + Ha
    C0 = Ha * _arb_mat(Pr.T @ loop.ErJq)
    if constant:
        C0 = C0 + _arb_mat(loop.K0[d])
    return Wa * (Ha * _arb_mat(Pchi.T)), Wa * C0 * Za


def _scaled_rows(M: Array, k: Sequence[Any]) -> arb_mat:
    """``diag(k) M`` with ``k`` balls (exact float ``M``)."""
    return arb_mat([[k[i] * arb(float(M[i, j])) for j in range(M.shape[1])] for i in range(M.shape[0])])


def _ball(lo: float, hi: float) -> arb:
    return arb(lo).union(arb(hi))


def _box_factors(loop: _Loop, lo: Array, hi: Array) -> list[arb]:
    return [arb(float(c)) + arb(float(s)) * _ball(float(a), float(b))
            for c, s, a, b in zip(loop.box.base, loop.box.sigma, lo, hi)]


def _ball_output_map(loop: _Loop, f: Sequence[Any]) -> arb_mat:
    """The measured output map ``C`` over the parameter balls ``f`` (arb)."""
    if _geometry_moves(loop.spec):
        return arb_mat(_output_entries(loop.spec, f, arb(1)))
    return _scaled_rows(loop.C, _sensor_factors(loop.spec, f, arb(1)))


def _ball_star(loop: _Loop, C: arb_mat) -> arb_mat:
    """``[C, 0]`` in balls (the zero columns exact)."""
    z = arb(0)
    width = loop.C_star.shape[1]
    return arb_mat([[C[i, j] if j < loop.n_x else z for j in range(width)] for i in range(loop.n)])


@dataclasses.dataclass
class _Fast:
    """The fast loop over a box (balls): the ZOH pair, the measured C, ``A0``, ``B0`` and ``T0 [A B; 0 0]``."""

    Ad: arb_mat
    Bd: arb_mat
    Cm: arb_mat
    A0: arb_mat
    B0: arb_mat
    big: list[list[arb]]


def _fast_blocks(loop: _Loop, TL: arb_mat, TR: arb_mat, BL: arb_mat, top: arb_mat, constant: bool
                 ) -> tuple[arb_mat, arb_mat]:
    """``A0 = [[TL, TR], [BL, Ac]]`` and ``B0 = [[top], [Bc]]`` (``Ac``, ``Bc`` replaced by zeros for a
    derivative: ``constant=False``)."""
    n_x, nc, n = loop.n_x, loop.Ac.shape[0], loop.n
    z = arb(0)
    A0 = arb_mat([[TL[i, j] for j in range(n_x)] + [TR[i, j] for j in range(nc)] for i in range(n_x)]
                 + [[BL[i, j] for j in range(n_x)]
                    + [arb(float(loop.Ac[i, j])) if constant else z for j in range(nc)] for i in range(nc)])
    B0 = arb_mat([[top[i, j] for j in range(n)] for i in range(n_x)]
                 + [[arb(float(loop.Bc[i, j])) if constant else z for j in range(n)] for i in range(nc)])
    return A0, B0


def _block(E: arb_mat, r0: int, r1: int, c0: int, c1: int) -> arb_mat:
    return arb_mat([[E[i, j] for j in range(c0, c1)] for i in range(r0, r1)])


def _enclosed_fast(loop: _Loop, f: Sequence[Any]) -> _Fast:
    """The fast loop of plant and local controllers enclosed over the parameter balls ``f`` (factors:
    arb, or :class:`DualBall` whose values are used)."""
    vals = [x.v if isinstance(x, DualBall) else x for x in f]
    A_l, B_l = _platform_entries(loop.spec, vals, arb(1))
    n_x, n = loop.n_x, loop.n
    T0 = arb(loop.T0) if period_index(loop.spec) is None else _period(loop.spec, loop.T0, vals, arb(1))
    big = [[arb(0)] * (n_x + n) for _ in range(n_x + n)]
    for i in range(n_x):
        for j in range(n_x):
            big[i][j] = A_l[i][j] * T0
        for j in range(n):
            big[i][n_x + j] = B_l[i][j] * T0
    E = arb_mat(big).exp()
    Ad, Bd = _block(E, 0, n_x, 0, n_x), _block(E, 0, n_x, n_x, n_x + n)
    Cm, Dc = _ball_output_map(loop, vals), _arb_mat(loop.Dc)
    A0, B0 = _fast_blocks(loop, Ad - Bd * Dc * Cm, Bd * _arb_mat(loop.Cc), _arb_mat(-loop.Bc) * Cm, Bd * Dc, True)
    return _Fast(Ad, Bd, Cm, A0, B0, big)


def _lift(loop: _Loop, A0: arb_mat, B0: arb_mat) -> tuple[arb_mat, dict[int, arb_mat], dict[int, arb_mat],
                                                          list[arb_mat], list[arb_mat]]:
    """``A0^N``, ``S_prev(d)``, ``S_new(d)`` (sums of ``A0^(N-1-j) B0``), and the powers ``A0^k`` (k = 1..N,
    index k) and terms ``A0^j B0`` (j = 0..N-1) they are made of."""
    N = loop.N
    pw = [A0, A0]  # pw[k] = A0^k for k >= 1 (pw[0] unused)
    for _ in range(N - 1):
        pw.append(A0 * pw[-1])
    terms = [B0]
    for _ in range(N - 1):
        terms.append(A0 * terms[-1])
    return (pw[N], *_delay_sums(loop, terms, arb_mat(A0.nrows(), loop.n)), pw, terms)


def _delay_sums(loop: _Loop, terms: Sequence[arb_mat], zero: arb_mat
                ) -> tuple[dict[int, arb_mat], dict[int, arb_mat]]:
    """``S_prev(d) = sum_{j<d} terms[N-1-j]`` and ``S_new(d) = sum_{j>=d} terms[N-1-j]``."""
    N = loop.N
    S_prev, S_new = {}, {}
    for d in loop.delays:
        sp, sn = zero, zero
        for j in range(N):
            if j < d:
                sp = sp + terms[N - 1 - j]
            else:
                sn = sn + terms[N - 1 - j]
        S_prev[d], S_new[d] = sp, sn
    return S_prev, S_new


def _enclosed_lifting(loop: _Loop, lo: Array, hi: Array, f: list[arb] | None = None
                      ) -> tuple[arb_mat, dict[int, arb_mat], dict[int, arb_mat]]:
    """Enclosures of A0^N and of S_prev(d), S_new(d) (sums of A0^(N-1-j) B0) over the sub-box of u
    (``f``: the sub-box's factor balls, if the caller has them already)."""
    f = _box_factors(loop, lo, hi) if f is None else f
    fast = _enclosed_fast(loop, f)
    AN, S_prev, S_new, _, _ = _lift(loop, fast.A0, fast.B0)
    return AN, S_prev, S_new


@dataclasses.dataclass
class _Slope:
    """Enclosures over a box of the derivatives with respect to one ``u_i`` (the mean-value form's slopes)."""

    AN: arb_mat
    S_prev: dict[int, arb_mat]
    S_new: dict[int, arb_mat]
    C_star: arb_mat | None  # d C*/d u_i (exact rows) when u_i is a sensor gain, else None
    #: what they are made of (for the second derivatives): dA0, dB0, d(A0^k) (index k = 1..N; index 0 unused)
    #: and d(A0^j B0) (j = 0..N-1)
    dA0: arb_mat | None = None
    dB0: arb_mat | None = None
    dpw: list[arb_mat] | None = None
    dterms: list[arb_mat] | None = None


def _lifting_slopes(loop: _Loop, f: Sequence[DualBall], moving: Sequence[int], fast: _Fast,
                    pw: Sequence[arb_mat], terms: Sequence[arb_mat]) -> dict[int, _Slope]:
    """For every moving parameter, the derivatives of ``A0^N``, ``S_prev(d)``, ``S_new(d)`` enclosed over the
    box: the ZOH's by the exponential of ``[[T0 G, T0 dG], [0, T0 G]]`` (its upper right block is the
    derivative of ``exp(T0 G)``, ``G = [A B; 0 0]``), the rest by the product rule, all in balls with the
    parameters' balls (``f``: factors with their slopes ``sigma_i``) and the box's own enclosures."""
    n_x, n = loop.n_x, loop.n
    s = n_x + n
    N = loop.N
    A_l, B_l = _platform_entries(loop.spec, f, DualBall(arb(1)))
    k3 = _sensor_factors(loop.spec, f, DualBall(arb(1)))
    k3_moves = "K3" in optional_parameters(loop.spec)
    geometry = _geometry_moves(loop.spec)
    C_dual = _output_entries(loop.spec, f, DualBall(arb(1))) if geometry else None
    T0 = arb(loop.T0)
    # with a T0 spread the exponent T0 (1 + sigma u) G moves with u too: its slope is d(T0 G)/du_i
    T0_dual = None if period_index(loop.spec) is None else _period(loop.spec, loop.T0, f, DualBall(arb(1)))
    Dc = _arb_mat(loop.Dc)
    out = {}
    for q, i in enumerate(moving):
        big = [[arb(0)] * (2 * s) for _ in range(2 * s)]
        for a in range(s):
            for b in range(s):
                big[a][b] = big[s + a][s + b] = fast.big[a][b]
        for a in range(n_x):
            for b in range(n_x):
                big[a][s + b] = A_l[a][b].grad(q) * T0 if T0_dual is None else (A_l[a][b] * T0_dual).grad(q)
            for b in range(n):
                big[a][s + n_x + b] = (B_l[a][b].grad(q) * T0 if T0_dual is None
                                       else (B_l[a][b] * T0_dual).grad(q))
        E = arb_mat(big).exp()
        dAd, dBd = _block(E, 0, n_x, s, s + n_x), _block(E, 0, n_x, s + n_x, 2 * s)
        dk3 = [x.grad(q) for x in k3]
        if C_dual is not None:
            dCm = arb_mat([[x.grad(q) for x in row] for row in C_dual])
        else:
            dCm = _scaled_rows(loop.C, dk3)
        dA0, dB0 = _fast_blocks(loop, dAd - dBd * Dc * fast.Cm - fast.Bd * Dc * dCm, dBd * _arb_mat(loop.Cc),
                                _arb_mat(-loop.Bc) * dCm, dBd * Dc, False)
        dAN = dA0  # d(A0^k) = dA0 A0^(k-1) + A0 d(A0^(k-1))
        dpw = [dA0, dA0]
        for k in range(2, N + 1):
            dAN = dA0 * pw[k - 1] + fast.A0 * dAN
            dpw.append(dAN)
        dterms = [dB0]  # d(A0^j B0) = dA0 A0^(j-1) B0 + A0 d(A0^(j-1) B0)
        for j in range(1, N):
            dterms.append(dA0 * terms[j - 1] + fast.A0 * dterms[j - 1])
        dS_prev, dS_new = _delay_sums(loop, dterms, arb_mat(fast.A0.nrows(), n))
        if C_dual is not None:
            moves_C = any(bool(x.grad(q) != 0) for row in C_dual for x in row)
            dC = _ball_star(loop, dCm) if moves_C else None
        else:
            dC = _scaled_rows(loop.C_star, dk3) if k3_moves and any(bool(x != 0) for x in dk3) else None
        out[i] = _Slope(dAN, dS_prev, dS_new, dC, dA0, dB0, dpw, dterms)
    return out


def _gershgorin_margin(S: arb_mat) -> tuple[bool, float]:
    """Whether every row has ``S_ii - sum_j!=i |S_ij| > 0`` (rigorously: then S is positive definite),
    and the smallest of those bounds' lower ends (for reading)."""
    n = S.nrows()
    proved, worst = True, np.inf
    for i in range(n):
        off = arb(0)
        for j in range(n):
            if j != i:
                off += S[i, j].abs_upper()
        v = S[i, i] - off
        proved = proved and bool(v > 0)
        worst = min(worst, float(v.lower()))
    return proved, worst


def _box_margin(loop: _Loop, cert: _Certificate, lo: Array, hi: Array, mean_value: bool = True
                ) -> tuple[bool, float]:
    """The proof on one sub-box: (proved for every delay, smallest Gershgorin lower bound).

    Two enclosures of ``S(d; p) = D0(d) - K(d; p)' K(d; p)``, ``K = W M(d; p) Z(d)``, over the box, each
    sound on its own: the *direct* one (the lifting evaluated with the parameters' balls) and, when that
    fails on a box of positive width, the *mean-value* one (:func:`_mean_value_S`), whose width is
    first order in the box with the derivatives' own size where the direct one's carries the lifting's
    overestimation.  The box is proved when either proves it."""
    box = _BoxParts.of(loop, cert, lo, hi)
    ok, v = _margin_of(loop, {d: cert.D0[d] - K.transpose() * K for d, K in box.K.items()})
    if ok or not mean_value or not np.any(hi > lo):
        return ok, v
    ok2, v2 = _margin_of(loop, _mean_value_S(loop, cert, lo, hi, box))
    return ok2, max(v, v2)


@dataclasses.dataclass
class _BoxParts:
    """The direct enclosures over a box: factors, fast loop, lifting powers, X(d), (Lw, C0)(d) and K(d)."""

    f: list[arb]
    fast: _Fast
    pw: list[arb_mat]
    terms: list[arb_mat]
    X: dict[int, arb_mat]
    parts: dict[int, tuple[arb_mat, arb_mat]]
    K: dict[int, arb_mat]

    @classmethod
    def of(cls, loop: _Loop, cert: _Certificate, lo: Array, hi: Array) -> _BoxParts:
        f = _box_factors(loop, lo, hi)
        fast = _enclosed_fast(loop, f)
        AN, S_prev, S_new, pw, terms = _lift(loop, fast.A0, fast.B0)
        k3_moves = "K3" in optional_parameters(loop.spec)
        if _geometry_moves(loop.spec):
            C_star = _ball_star(loop, fast.Cm)
        else:
            C_star = _scaled_rows(loop.C_star, _sensor_factors(loop.spec, f, arb(1))) if k3_moves else None
        X = {d: AN * cert.Ga[d] + S_prev[d] * cert.Gb[d] + S_new[d] * cert.Gc[d] for d in loop.delays}
        parts = {d: _measured_parts(loop, d, cert.Wa, cert.Za[d], C_star) if C_star is not None
                 else (cert.Lw[d], cert.C0[d]) for d in loop.delays}
        return cls(f, fast, pw, terms, X, parts, {d: parts[d][0] * X[d] + parts[d][1] for d in loop.delays})


def _mean_value_S(loop: _Loop, cert: _Certificate, lo: Array, hi: Array, box: _BoxParts | None = None
                  ) -> dict[int, arb_mat]:
    """The mean-value enclosure of ``S(d; p) = D0 - K'K`` over the box, for every delay.

    ``K(p) = K(c) + sum_i t_i G_i`` with ``c`` the box's centre, ``t_i = u_i - c_i`` in ``[-h_i, h_i]`` and
    each entry of ``G_i`` in the enclosure of ``dK/du_i`` over the box (the mean-value theorem, entry by
    entry; the slopes from :func:`_lifting_slopes`).  Then
    ``K'K = K(c)'K(c) + sum_i t_i (K(c)' G_i + G_i' K(c)) + dK' dK``, ``dK = sum_i t_i G_i``, each product
    formed before the scaling by the ball ``t_i`` so that the balls keep the products' cancellations."""
    centre, G = _K_slopes(loop, cert, lo, hi, box)
    out = {}
    for d in loop.delays:
        Kc = centre.K[d]
        S = cert.D0[d] - Kc.transpose() * Kc
        dK = arb_mat(Kc.nrows(), Kc.ncols())
        for i, Gi in G[d].items():
            t = arb(0, float(0.5 * (hi[i] - lo[i])))
            cross = Kc.transpose() * Gi
            S = S - (cross + cross.transpose()) * t
            dK = dK + Gi * t
        out[d] = S - dK.transpose() * dK
    return out


def _K_slopes(loop: _Loop, cert: _Certificate, lo: Array, hi: Array, box: _BoxParts | None = None
              ) -> tuple[_BoxParts, dict[int, dict[int, arb_mat]]]:
    """The centre's parts and, per delay and moving parameter ``i``, a ball matrix enclosing ``dK(d)/du_i`` at
    every point of the box (``K = W M(d) Z(d)``; the lifting's slopes from :func:`_lifting_slopes`, the
    measured parts' when the sensor gains or the geometry move)."""
    box = _BoxParts.of(loop, cert, lo, hi) if box is None else box
    moving = [int(i) for i in np.flatnonzero(hi > lo)]
    slopes = _lifting_slopes(loop, dual_inputs(box.f, loop.box.sigma, moving), moving, box.fast, box.pw,
                             box.terms)
    c = 0.5 * (lo + hi)
    centre = _BoxParts.of(loop, cert, c, c)
    out: dict[int, dict[int, arb_mat]] = {}
    for d in loop.delays:
        out[d] = {}
        for i in moving:
            sl = slopes[i]
            G = box.parts[d][0] * (sl.AN * cert.Ga[d] + sl.S_prev[d] * cert.Gb[d] + sl.S_new[d] * cert.Gc[d])
            if sl.C_star is not None:
                # Lw and C0 are affine in C*: their slopes are the parts without the constants
                dLw, dC0 = _measured_parts(loop, d, cert.Wa, cert.Za[d], sl.C_star, constant=False)
                G = G + dLw * box.X[d] + dC0
            out[d][i] = G
    return centre, out


def _curvature_supported(spec: PlantSpec) -> bool:
    """Whether :func:`_second_order_K_slopes` covers the spec: the parameters move only the continuous ``A``
    and ``B`` (no spread on the sensor gains, the geometry or the period, which move ``C`` or the ZOH's
    step and are left to the direct slopes)."""
    return ("K3" not in optional_parameters(spec) and not _geometry_moves(spec) and period_index(spec) is None)


def _K_taylor(loop: _Loop, cert: _Certificate, lo: Array, hi: Array, box: _BoxParts | None = None
              ) -> tuple[_BoxParts, dict[int, dict[int, arb_mat]], dict[int, dict[tuple[int, int], arb_mat]]]:
    """The second-order Taylor form of ``K = W M Z`` over the box: the centre's parts, the slopes at the centre
    ``dK(d)/du_i (c)`` (point balls) and, for every pair ``i <= j`` of moving parameters, a ball matrix enclosing
    ``d2K(d)/du_i du_j`` at every point of the box.  The continuous entries' second derivatives by second-order
    forward mode in balls (:class:`~maglevctl.certify.dual_balls.Dual2Ball`), the ZOH's as the upper right
    block of the exponential of ``[[X, X_i, X_j, X_ij], [0, X, 0, X_j], [0, 0, X, X_i], [0, 0, 0, X]]``
    (``X = T0 [A B; 0 0]``: the exponential in the algebra of two nilpotent directions), the lifting's by the
    product rule.  Only for :func:`_curvature_supported` specs (``C`` and ``T0`` fixed)."""
    box = _BoxParts.of(loop, cert, lo, hi) if box is None else box
    moving = [int(i) for i in np.flatnonzero(hi > lo)]
    c = 0.5 * (lo + hi)
    centre = _BoxParts.of(loop, cert, c, c)
    sigma = loop.box.sigma
    at_c = _lifting_slopes(loop, dual_inputs(centre.f, sigma, moving), moving, centre.fast, centre.pw,
                           centre.terms)
    over = _lifting_slopes(loop, dual_inputs(box.f, sigma, moving), moving, box.fast, box.pw, box.terms)
    n_x, n, N = loop.n_x, loop.n, loop.N
    s = n_x + n
    A2, B2 = _platform_entries(loop.spec, dual2_inputs(box.f, sigma, moving), Dual2Ball(arb(1)))
    T0 = arb(loop.T0)

    def entry(a: int, b: int) -> Dual2Ball | None:
        return A2[a][b] if b < n_x else B2[a][b - n_x]

    first = {q: [[arb(0)] * s for _ in range(s)] for q in range(len(moving))}
    for a in range(n_x):
        for b in range(s):
            e = entry(a, b)
            if isinstance(e, Dual2Ball):
                for q, x in e.g.items():
                    first[q][a][b] = x * T0
    Dc, Cc = _arb_mat(loop.Dc), _arb_mat(loop.Cc)
    zero_bl = arb_mat(loop.Ac.shape[0], n_x)
    zero_b = arb_mat(box.fast.A0.nrows(), n)
    out: dict[int, dict[int, arb_mat]] = {d: {} for d in loop.delays}
    hess: dict[int, dict[tuple[int, int], arb_mat]] = {d: {} for d in loop.delays}
    for d in loop.delays:
        for q, i in enumerate(moving):
            sl = at_c[i]
            out[d][i] = cert.Lw[d] * (sl.AN * cert.Ga[d] + sl.S_prev[d] * cert.Gb[d] + sl.S_new[d] * cert.Gc[d])
    for q, i in enumerate(moving):
        for r in range(q, len(moving)):
            j = moving[r]
            big = [[arb(0)] * (4 * s) for _ in range(4 * s)]
            for a in range(s):
                for b in range(s):
                    x = box.fast.big[a][b]
                    for blk in range(4):
                        big[blk * s + a][blk * s + b] = x
                    big[a][s + b] = big[2 * s + a][3 * s + b] = first[q][a][b]
                    big[a][2 * s + b] = big[s + a][3 * s + b] = first[r][a][b]
            for a in range(n_x):
                for b in range(s):
                    e = entry(a, b)
                    if isinstance(e, Dual2Ball):
                        big[a][3 * s + b] = e.hess(q, r) * T0
            E = arb_mat(big).exp()
            d2Ad, d2Bd = _block(E, 0, n_x, 3 * s, 3 * s + n_x), _block(E, 0, n_x, 3 * s + n_x, 4 * s)
            Cm = box.fast.Cm
            d2A0, d2B0 = _fast_blocks(loop, d2Ad - d2Bd * Dc * Cm, d2Bd * Cc, zero_bl, d2Bd * Dc, False)
            si, sj = over[i], over[j]
            assert si.dA0 is not None and sj.dA0 is not None and si.dpw and sj.dpw and si.dterms and sj.dterms
            # d2(A0^k) = d2A0 A0^(k-1) + dA0_i d_j(A0^(k-1)) + dA0_j d_i(A0^(k-1)) + A0 d2(A0^(k-1))
            d2P = d2A0
            for k in range(2, N + 1):
                d2P = (d2A0 * box.pw[k - 1] + si.dA0 * sj.dpw[k - 1] + sj.dA0 * si.dpw[k - 1]
                       + box.fast.A0 * d2P)
            d2T = [d2B0]
            for m in range(1, N):
                d2T.append(d2A0 * box.terms[m - 1] + si.dA0 * sj.dterms[m - 1] + sj.dA0 * si.dterms[m - 1]
                           + box.fast.A0 * d2T[m - 1])
            d2S_prev, d2S_new = _delay_sums(loop, d2T, zero_b)
            for d in loop.delays:
                hess[d][(i, j)] = cert.Lw[d] * (d2P * cert.Ga[d] + d2S_prev[d] * cert.Gb[d]
                                                + d2S_new[d] * cert.Gc[d])
    return centre, out, hess


def _second_order_K_slopes(loop: _Loop, cert: _Certificate, lo: Array, hi: Array, box: _BoxParts | None = None
                           ) -> tuple[_BoxParts, dict[int, dict[int, arb_mat]]]:
    """As :func:`_K_slopes`, with the slopes enclosed by their own mean-value form: ``dK/du_i`` at a point of
    the box lies in ``dK/du_i(c) + sum_j t_j d2K/du_i du_j (box)`` (the mean-value theorem for each entry
    of the slope, ``t_j = u_j - c_j`` in ``[-h_j, h_j]``), from :func:`_K_taylor`.  The direct slopes carry
    the box's overestimation at first order in the box's width; these carry it at second order."""
    h = 0.5 * (hi - lo)
    centre, G, hess = _K_taylor(loop, cert, lo, hi, box)
    out = {d: dict(G[d]) for d in loop.delays}
    for d in loop.delays:
        for (i, j), H in hess[d].items():
            out[d][i] = out[d][i] + H * arb(0, float(h[j]))
            if j != i:
                out[d][j] = out[d][j] + H * arb(0, float(h[i]))
    return centre, out


def mean_value_work(loop: _Loop) -> float:
    """The mean-value form's work measure: moving parameters x joint dimension^3."""
    return float(np.count_nonzero(loop.box.sigma > 0)) * float(loop.dim) ** 3


def _scaled_dominance(S: arb_mat) -> tuple[bool, float]:
    """Whether ``D S D`` is strictly diagonally dominant with a positive diagonal for the positive diagonal
    ``D = diag(x)``, ``x`` the float solution of ``B x = 1`` with ``B`` the comparison matrix (``B_ii`` the
    lower end of ``S_ii``, ``B_ij = -|S_ij|`` upper ends): checked in balls row by row,
    ``S_ii x_i - sum_j!=i |S_ij| x_j > 0`` (then every symmetric member of ``S`` is positive definite: Gershgorin
    on ``D S D``, a congruence); and the smallest ``(row) / x_i`` (for reading).  ``x`` is only a choice
    (exists with ``x > 0`` exactly when ``B`` is a nonsingular M-matrix); plain Gershgorin is ``x = 1``."""
    n = S.nrows()
    B = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            B[i, j] = float(S[i, i].lower()) if i == j else -float(S[i, j].abs_upper())
    try:
        x = np.linalg.solve(B, np.ones(n))
    except np.linalg.LinAlgError:
        return False, -np.inf
    if not np.all(np.isfinite(x)) or np.any(x <= 0):
        return False, -np.inf
    proved, worst = True, np.inf
    for i in range(n):
        v = S[i, i] * arb(float(x[i]))
        for j in range(n):
            if j != i:
                v -= S[i, j].abs_upper() * arb(float(x[j]))
        proved = proved and bool(v > 0)
        worst = min(worst, float(v.lower()) / float(x[i]))
    return proved, worst


def _positive_margin(S: arb_mat) -> tuple[bool, float]:
    """Every symmetric member of ``S`` positive definite: Gershgorin, or when it fails the scaled diagonal
    dominance of :func:`_scaled_dominance`; (proved, value for reading: the test that proved it, else
    Gershgorin's)."""
    ok, v = _gershgorin_margin(S)
    if ok:
        return ok, v
    ok2, v2 = _scaled_dominance(S)
    return (True, v2) if ok2 else (False, v)


def _margin_of(loop: _Loop, S: dict[int, arb_mat]) -> tuple[bool, float]:
    """:func:`_positive_margin` on the enclosures ``S(d)`` for every delay (stops at the first delay not
    proved)."""
    proved, out = True, np.inf
    for d in loop.delays:
        ok, v = _positive_margin(S[d])
        proved, out = proved and ok, min(out, v)
        if not proved:
            break
    return proved, out


def _prove_box(loop: _Loop, cert: _Certificate, k: float, order: Array, budget: int, mean_value: bool = True,
               margin: Callable[[Array, Array], tuple[bool, float]] | None = None) -> tuple[bool, int]:
    """Prove the decrease on the box |u| <= k by adaptive bisection; (proved, sub-boxes examined).  ``margin``
    proves one sub-box (default: the common function's :func:`_box_margin`)."""
    if margin is None:
        def margin(lo: Array, hi: Array) -> tuple[bool, float]:
            return _box_margin(loop, cert, lo, hi, mean_value)
    moving = loop.box.sigma > 0
    lo0 = np.where(moving, -k, 0.0)
    hi0 = np.where(moving, k, 0.0)
    stack = [(lo0, hi0)]
    examined = 0
    while stack:
        lo, hi = stack.pop()
        examined += 1
        if examined > budget:
            return False, examined - 1
        if margin(lo, hi)[0]:
            continue
        w = (hi - lo) * order
        i = int(np.argmax(w))
        if w[i] <= 0:
            return False, examined
        mid = 0.5 * (lo[i] + hi[i])
        a_hi, b_lo = hi.copy(), lo.copy()
        a_hi[i], b_lo[i] = mid, mid
        stack += [(lo, a_hi), (b_lo, hi)]
    return True, examined


def _split_order(loop: _Loop, cert: _Certificate, k: float) -> Array:
    """How much each parameter widens the enclosure (one-at-a-time sub-boxes of width 2k): the split order."""
    m = len(loop.box.sigma)
    base = _box_margin(loop, cert, np.zeros(m), np.zeros(m), mean_value=False)[1]
    out = np.zeros(m)
    for i in np.flatnonzero(loop.box.sigma > 0):
        lo, hi = np.zeros(m), np.zeros(m)
        lo[i], hi[i] = -k, k
        out[i] = max(base - _box_margin(loop, cert, lo, hi, mean_value=False)[1], 1e-300) / (2 * k)
    return out
