"""verify's ``robust`` check's parameter-dependent certificates: ``P(u) = W'Q(u)W``, ``Q(u)`` affine or quadratic
in the parameters, proved on a box in ball arithmetic.

The parameters are constant in time (only the delay switches), so ``P(u) > 0`` and
``P(u) - M(d; u)'P(u)M(d; u) > 0`` for every delay and every ``u`` of a box prove stability under arbitrary
delay switching for every plant of the box (not for parameters that vary in time).  The float ``Q_i``
(``Q_ij``) are candidates only; see :mod:`maglevctl.certify.robust_proof` for when they are tried.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from flint import arb, arb_mat


from maglevctl.domain.design import Array, Design

from maglevctl.certify.robust_loop import _Loop, _factors, deployed_loops
from maglevctl.certify.robust_balls import (
    _Certificate,
    _K_slopes,
    _K_taylor,
    _arb_mat,
    _candidate_list,
    _certificate,
    _curvature_supported,
    _first_order_k,
    _margin_of,
    _positive_margin,
    _prove_box,
    _second_order_K_slopes,
)


#: Factor by which ``k`` is lowered while no box is proved, and the smallest ``k`` tried (the common
#: function's search in :mod:`maglevctl.certify.robust_proof` and the parameter-dependent one here).
K_DESCENT = 2.0
K_FLOOR = 1e-5


#: The affine parameter-dependent certificate (tried when the common function falls short of the gate): float
#: screen points per ``k`` (seeded random vertices, besides the search's direction of either sign), the
#: geometric bisections once a box is proved and the ratio at which they stop, the sub-boxes per bisection
#: step, the largest step of the descent's quadratic model (below 1: each failure lowers ``k``) and the cap on
#: steps.  Each whole-box attempt costs about 2 s on the rig (136 parameter pairs).
AFFINE_SCREEN_VERTICES = 8


AFFINE_SCREEN_SEED = 0x0AFF14


AFFINE_BISECTIONS = 2


AFFINE_RATIO_TARGET = 1.1


AFFINE_BOX_BUDGET = 2


AFFINE_MODEL_CAP = 0.9


AFFINE_STEPS = 24


#: Candidates (besides the common one's W) on which an affine certificate is built and probed, by largest
#: first-order forecast, and the probe's k as a multiple of the common function's proved k (the k to beat).
AFFINE_CANDIDATES = 3


#: Conjugate-gradient stop (relative residual) and iteration cap of the affine function's least squares (floating
#: point: the terms are a candidate, so their accuracy is a choice; the normal equations are well conditioned,
#: ``1 - |lambda_i lambda_j|`` bounded away from 0 by the loops' spectral radii, and converge in tens of steps).
AFFINE_CG_TOLERANCE = 1e-10


#: Step in u of the central differences that give the quadratic certificate's second derivatives of M
#: (floating point: only the candidate Q_ij depend on it).
QUADRATIC_STEP = 1e-3


AFFINE_CG_ITERATIONS = 500


@dataclasses.dataclass
class _AffineCertificate:
    """``P(u) = W' Q(u) W`` with ``Q(u) = I + sum_i u_i Q_i`` (``Q_i`` symmetric floats, one per moving
    parameter ``i``; ``W`` and the congruences ``Z(d)`` the common certificate's), and its fixed parts in
    balls: ``Q_i`` and ``Y(d)' Q_i Y(d)``, ``Y(d) = W Z(d)``."""

    base: _Certificate
    Q: dict[int, Array]
    Qa: dict[int, arb_mat]
    YQY: dict[tuple[int, int], arb_mat]
    residual: float
    how: str
    #: the second-order terms ``Q_ij`` (``i <= j``) of a quadratic ``Q(u)`` (empty: affine), in balls, and
    #: ``Y(d)' Q_ij Y(d)`` keyed ``(i, j, d)``
    Q2: dict[tuple[int, int], Array] = dataclasses.field(default_factory=dict)
    Q2a: dict[tuple[int, int], arb_mat] = dataclasses.field(default_factory=dict)
    YQ2Y: dict[tuple[int, int, int], arb_mat] = dataclasses.field(default_factory=dict)
    #: the quadratic form's parts that depend on a box's centre alone, for the last centre (a cache: the same
    #: balls whether or not it is used)
    centres: dict[Any, Any] = dataclasses.field(default_factory=dict)

    @property
    def kind(self) -> str:
        return "quadratic" if self.Q2 else "affine"

    def Q_at(self, u: Array) -> Array:
        """``Q(u)`` in floating point (for the screen and the tests)."""
        out = np.eye(self.base.W.shape[0])
        for i, q in self.Q.items():
            out = out + float(u[i]) * q
        for (i, j), q in self.Q2.items():
            out = out + float(u[i]) * float(u[j]) * q
        return 0.5 * (out + out.T)


def _stein_least_squares(Mt: Sequence[Array], R: Sequence[Array]) -> Array:
    """The symmetric ``X`` minimising ``sum_d ||X - Mt_d' X Mt_d - R_d||_F^2`` (conjugate gradients on the
    normal equations ``sum_d L_d*(L_d(X) - R_d) = 0``, ``L_d(X) = X - Mt_d' X Mt_d``, ``L_d*(Y) = Y - Mt_d Y
    Mt_d'``; positive definite on the symmetric matrices when every ``Mt_d`` is Schur stable).  Floating
    point: a candidate only, its accuracy is never relied on."""

    def L(X: Array, A: Array) -> Array:
        return X - A.T @ X @ A

    def Lt(Y: Array, A: Array) -> Array:
        return Y - A @ Y @ A.T

    def normal(X: Array) -> Array:
        return sum(Lt(L(X, A), A) for A in Mt)

    b = sum(Lt(Rd, A) for A, Rd in zip(Mt, R))
    X = np.zeros_like(b)
    r = b.copy()
    p = r.copy()
    rr = float(np.sum(r * r))
    stop = (AFFINE_CG_TOLERANCE ** 2) * rr
    for _ in range(AFFINE_CG_ITERATIONS):
        if rr <= stop:
            break
        Ap = normal(p)
        a = rr / float(np.sum(p * Ap))
        X = X + a * p
        r = r - a * Ap
        rr_new = float(np.sum(r * r))
        p = r + (rr_new / rr) * p
        rr = rr_new
    return 0.5 * (X + X.T)


def _affine_certificate(loop: _Loop, cert: _Certificate, M: dict[int, Array],
                        slopes: Sequence[dict[int, Array]]) -> _AffineCertificate:
    """The affine function's terms: in ``P0 = W'W = I`` coordinates (``Mt = W M W^-1``, ``Gt = W dM/du_i W^-1``,
    the slopes by central differences), ``Q_i`` cancels the first-order term of
    ``S(d; u) = Q(u) - Mt(u)' Q(u) Mt(u)`` at nominal, ``Q_i - Mt' Q_i Mt - (Gt' Mt + Mt' Gt)``, in the
    least-squares sense over the delays (one ``Q_i`` for every delay: the residual is reported).  Only the
    choice is floating point; the proof (:func:`_affine_margin`) holds for whatever ``Q_i`` it gets."""
    W = cert.W
    Wi = np.linalg.inv(W)
    Mt = [W @ M[d] @ Wi for d in loop.delays]
    moving = [int(i) for i in np.flatnonzero(loop.box.sigma > 0)]
    Q, Qa, YQY = {}, {}, {}
    residual = 0.0
    Ya = {d: cert.Wa * cert.Za[d] for d in loop.delays}
    for i, sl in zip(moving, slopes):
        Gt = [W @ sl[d] @ Wi for d in loop.delays]
        R = [g.T @ m + m.T @ g for g, m in zip(Gt, Mt)]
        X = _stein_least_squares(Mt, R)
        residual += max(float(np.linalg.norm(X - m.T @ X @ m - r, 2)) for m, r in zip(Mt, R))
        Q[i], Qa[i] = X, _arb_mat(X)
        for d in loop.delays:
            YQY[(i, d)] = Ya[d].transpose() * Qa[i] * Ya[d]
    how = (f"parameter-dependent affine P(u) = W'(I + sum_i u_i Q_i)W (Q_i: first-order cancellation by least "
           f"squares over the delays), W: {cert.how}")
    return _AffineCertificate(cert, Q, Qa, YQY, residual, how)


def _affine_positive(aff: _AffineCertificate, lo: Array, hi: Array) -> bool:
    """``Q(u) > 0`` on the box, proved in balls: Gershgorin on ``Q(c) + sum_i t_i Q_i`` (``t_i`` the balls
    ``[-h_i, h_i]``), or Weyl's inequality ``lambda_min(Q(c) + E) >= lambda_min(Q(c)) - ||E||_2`` with
    ``lambda_min(Q(c))`` bounded below by Gershgorin on ``Q(c)`` and ``||E||_2 <= sum_i h_i ||Q_i||_F``."""
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    n = aff.base.W.shape[0]
    Qc, _, _, _ = _recentred(aff, c, [int(i) for i in np.flatnonzero(hi > lo)])
    E = arb_mat(n, n)
    spread = arb(0)
    for i, q in aff.Qa.items():
        if h[i] > 0:
            E = E + q * arb(0, float(h[i]))
            fro = arb(0)
            for a in range(n):
                for b in range(n):
                    fro += q[a, b] * q[a, b]
            spread += arb(float(h[i])) * fro.sqrt()
    if _positive_margin(Qc + E)[0]:
        return True
    # every Gershgorin disc of Q(c) lies to the right of the spread: lambda_min(Q(c)) > sum_i h_i ||Q_i||_F
    for a in range(n):
        off = arb(0)
        for b in range(n):
            if b != a:
                off += Qc[a, b].abs_upper()
        if not bool(Qc[a, a] - off - spread > 0):
            return False
    return True


def _affine_S(loop: _Loop, aff: _AffineCertificate, lo: Array, hi: Array) -> dict[int, arb_mat]:
    """Ball enclosures, for every delay, of ``Z' S(d; u) Z`` with ``S = P(u) - M(d; u)' P(u) M(d; u)`` over the
    box: ``Y' Q(u) Y - K(u)' Q(u) K(u)`` (``Y = W Z``, ``K = W M Z``).  With ``c`` the box's centre,
    ``t_i = u_i - c_i`` in ``[-h_i, h_i]``, ``Q(u) = Q(c) + dQ``, ``dQ = sum_i t_i Q_i`` (exactly: ``Q`` is affine)
    and ``K(u) = K(c) + dK``, ``dK = sum_i t_i G_i`` with every entry of ``G_i`` in the enclosure of ``dK/du_i``
    over the box (the mean-value theorem, entrywise: :func:`_K_slopes`),

        Y'QY - K'QK = [Y'Q(c)Y - K(c)'Q(c)K(c)]
                      + sum_i t_i [Y'Q_iY - K(c)'Q_i K(c) - K(c)'Q(c) G_i - G_i'Q(c) K(c)]
                      - [K(c)' dQ dK + dK' dQ K(c) + dK' Q(u) dK],

    an identity for every ``u`` of the box.  Each first-order coefficient is formed as a ball matrix before
    it is scaled by the ball ``t_i``: where ``Q_i`` cancels the first-order term it is small, and what is
    left is the slopes' spread over the box and the second-order terms."""
    cert = aff.base
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    centre, G = (_second_order_K_slopes if _curvature_supported(loop.spec) else _K_slopes)(loop, cert, lo, hi)
    n = cert.W.shape[0]
    Qc, _, YQc, _ = _recentred(aff, c, [int(i) for i in np.flatnonzero(hi > lo)], cert.D0)
    out = {}
    for d in loop.delays:
        Kc = centre.K[d]
        KcT = Kc.transpose()
        YQcY = YQc[d]
        KQc = KcT * Qc
        S = YQcY - KQc * Kc
        dK = arb_mat(Kc.nrows(), Kc.ncols())
        dQ = arb_mat(n, n)
        for i, Gi in G[d].items():
            t = arb(0, float(h[i]))
            cross = KQc * Gi
            first = aff.YQY[(i, d)] - KcT * aff.Qa[i] * Kc - (cross + cross.transpose())
            S = S + first * t
            dK = dK + Gi * t
            dQ = dQ + aff.Qa[i] * t
        second = KcT * dQ * dK
        out[d] = S - (second + second.transpose() + dK.transpose() * (Qc + dQ) * dK)
    return out


def _quadratic_certificate(loop: _Loop, aff: _AffineCertificate) -> _AffineCertificate:
    """The affine certificate with second-order terms: ``Q(u) = I + sum_i u_i Q_i + sum_{i<=j} u_i u_j Q_ij``,
    each ``Q_ij`` cancelling the second-order term of ``S(d; u) = Q(u) - Mt(u)' Q(u) Mt(u)`` at nominal in the
    least-squares sense over the delays: ``Q_ij - Mt' Q_ij Mt = R_ij`` with, for ``i < j``,
    ``R_ij = Gt_i'Gt_j + Gt_j'Gt_i + Mt'Ht_ij + Ht_ij'Mt + Gt_i'Q_j Mt + Mt'Q_j Gt_i + Gt_j'Q_i Mt + Mt'Q_i Gt_j``
    and for ``i = j`` ``R_ii = Gt_i'Gt_i + (Mt'Ht_ii + Ht_ii'Mt) / 2 + Gt_i'Q_i Mt + Mt'Q_i Gt_i`` (``Gt``, ``Ht``
    the first and second derivatives of ``Mt = W M W^-1`` by central differences with step
    :data:`QUADRATIC_STEP`).  Floating point: a candidate; the proof (:func:`_quadratic_S`) holds for any
    ``Q_ij``."""
    cert = aff.base
    W = cert.W
    Wi = np.linalg.inv(W)
    moving = sorted(aff.Q)
    m = len(loop.box.sigma)
    step = QUADRATIC_STEP

    def Mt_at(u: Array) -> list[Array]:
        Mu = deployed_loops(loop, _factors(loop, u))
        return [W @ Mu[d] @ Wi for d in loop.delays]

    def unit(i: int) -> Array:
        e = np.zeros(m)
        e[i] = step
        return e

    M0 = Mt_at(np.zeros(m))
    G = {}
    for i in moving:
        p, q = Mt_at(unit(i)), Mt_at(-unit(i))
        G[i] = [(a - b) / (2 * step) for a, b in zip(p, q)]
    Q2, Q2a, YQ2Y = {}, {}, {}
    Ya = {d: cert.Wa * cert.Za[d] for d in loop.delays}
    for a, i in enumerate(moving):
        Qi = aff.Q[i]
        for j in moving[a:]:
            Qj = aff.Q[j]
            if i == j:
                p, q = Mt_at(unit(i)), Mt_at(-unit(i))
                H = [(x - 2 * y + z) / step ** 2 for x, y, z in zip(p, M0, q)]
                R = [g.T @ g + 0.5 * (mt.T @ hh + hh.T @ mt) + g.T @ Qi @ mt + mt.T @ Qi @ g
                     for mt, g, hh in zip(M0, G[i], H)]
            else:
                e = [Mt_at(si * unit(i) + sj * unit(j)) for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
                H = [(w - x - y + z) / (4 * step ** 2) for w, x, y, z in zip(*e)]
                R = [gi.T @ gj + gj.T @ gi + mt.T @ hh + hh.T @ mt + gi.T @ Qj @ mt + mt.T @ Qj @ gi
                     + gj.T @ Qi @ mt + mt.T @ Qi @ gj for mt, gi, gj, hh in zip(M0, G[i], G[j], H)]
            X = _stein_least_squares(M0, R)
            Q2[(i, j)], Q2a[(i, j)] = X, _arb_mat(X)
            for d in loop.delays:
                YQ2Y[(i, j, d)] = Ya[d].transpose() * Q2a[(i, j)] * Ya[d]
    how = aff.how.replace("parameter-dependent affine P(u) = W'(I + sum_i u_i Q_i)W (Q_i: first-order "
                          "cancellation by least squares over the delays)",
                          "parameter-dependent quadratic P(u) = W'(I + sum_i u_i Q_i + sum_{i<=j} u_i u_j Q_ij)W "
                          "(Q_i, Q_ij: first- and second-order cancellation by least squares over the delays)")
    return dataclasses.replace(aff, Q2=Q2, Q2a=Q2a, YQ2Y=YQ2Y, how=how, centres={})


def _recentred(aff: _AffineCertificate, c: Array, moving: Sequence[int], YY: dict[int, arb_mat] | None = None
               ) -> tuple[arb_mat, dict[int, arb_mat], dict[int, arb_mat], dict[int, dict[int, arb_mat]]]:
    """``Q(c + t) = Q(c) + sum_i t_i Q'_i + sum_{i<=j} t_i t_j Q_ij``: ``Q(c)`` and the ``Q'_i`` (moving ``i``) in
    balls, and the same for ``Y(d)' Q Y(d)`` (``YY[d] = Y'Y = D0``): ``Y'Q(c)Y`` and ``Y'Q'_iY`` per delay."""
    n = aff.base.W.shape[0]
    ball = {i: arb(float(c[i])) for i in aff.Q}

    def recentre(value: arb_mat, linear: dict[int, arb_mat], quadratic: dict[tuple[int, int], arb_mat]
                 ) -> tuple[arb_mat, dict[int, arb_mat]]:
        """``f(c)`` and the slopes ``f'_i(c)`` (moving ``i``) of ``f(u) = value + sum_i u_i linear[i] +
        sum_{i<=j} u_i u_j quadratic[(i, j)]``, in balls."""
        for i, q in linear.items():
            if c[i] != 0:
                value = value + q * ball[i]
        slopes = {i: linear[i] for i in moving}
        for (i, j), q in quadratic.items():
            if c[i] != 0 and c[j] != 0:
                value = value + q * (ball[i] * ball[j])
            if i == j and i in slopes and c[i] != 0:
                slopes[i] = slopes[i] + q * (2 * ball[i])
            elif i != j:
                if i in slopes and c[j] != 0:
                    slopes[i] = slopes[i] + q * ball[j]
                if j in slopes and c[i] != 0:
                    slopes[j] = slopes[j] + q * ball[i]
        return value, slopes

    Qc, Qp = recentre(_arb_mat(np.eye(n)), aff.Qa, aff.Q2a)
    YQc: dict[int, arb_mat] = {}
    YQp: dict[int, dict[int, arb_mat]] = {}
    for d in (YY or {}):
        YQc[d], YQp[d] = recentre(YY[d], {i: aff.YQY[(i, d)] for i in aff.Q},
                                  {ij: aff.YQ2Y[(ij[0], ij[1], d)] for ij in aff.Q2a})
    return Qc, Qp, YQc, YQp


def _pair_ball(h: Array, i: int, j: int) -> arb:
    """The ball of ``t_i t_j`` over ``|t| <= h``: ``[-h_i h_j, h_i h_j]``, and ``[0, h_i^2]`` for ``i = j``."""
    if i == j:
        half = 0.5 * float(h[i]) ** 2
        return arb(half, half)
    return arb(0, float(h[i]) * float(h[j]))


def _quadratic_S(loop: _Loop, aff: _AffineCertificate, lo: Array, hi: Array) -> dict[int, arb_mat]:
    """Ball enclosures, for every delay, of ``Z' S(d; u) Z = Y'Q(u)Y - K(u)'Q(u)K(u)`` over the box for the
    quadratic ``Q(u)``, from the second-order Taylor form of ``K`` (:func:`_K_taylor`):
    ``K(c + t) = K(c) + L + R``, ``L = sum_i t_i G_i(c)`` exactly, ``R = 1/2 sum_ij t_i t_j H_ij`` with every
    entry of ``H_ij`` in the enclosure of ``d2K/du_i du_j`` over the box (Taylor's theorem with the Lagrange
    remainder, entrywise), and ``Q(c + t) = Q(c) + dQ1 + dQ2`` (:func:`_recentred`).  Then, an identity for
    every ``u`` of the box,

        Y'QY - K'QK = [Y'Q(c)Y - K(c)'Q(c)K(c)] + sum_i t_i F_i + sum_{i<=j} t_i t_j (Y'Q_ijY - C_ij) - T3,

    ``F_i = Y'Q'_iY - K(c)'Q'_iK(c) - K(c)'Q(c)G_i - G_i'Q(c)K(c)``, ``C_ij`` the second-order coefficient of
    ``K'QK`` (``K(c)'Q_ijK(c)``, ``K(c)'Q'_iG_j + G_j'Q'_iK(c)`` and the same with ``i, j`` swapped,
    ``G_i'Q(c)G_j + G_j'Q(c)G_i`` and ``K(c)'Q(c)H_ij + H_ij'Q(c)K(c)``; for ``i = j`` each once and the
    ``H`` term halved) and ``T3`` the rest (third order and up:
    ``K(c)'dQ2 L + L'dQ2 K(c) + L'(dQ1 + dQ2)L + K(c)'(dQ1 + dQ2)R + R'(dQ1 + dQ2)K(c) + L'QR + R'QL + R'QR``).
    Every coefficient is formed as a ball matrix before it is scaled by its ball ``t_i`` or ``t_i t_j``."""
    cert = aff.base
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    centre, Gc, H = _K_taylor(loop, cert, lo, hi)
    moving = [int(i) for i in np.flatnonzero(hi > lo)]
    Qc, Qp, YQc, YQp = _recentred(aff, c, moving, cert.D0)
    n = cert.W.shape[0]
    t = {i: arb(0, float(h[i])) for i in moving}
    pairs = [(i, j) for a, i in enumerate(moving) for j in moving[a:]]
    tt = {(i, j): _pair_ball(h, i, j) for i, j in pairs}
    dQ1, dQ2 = arb_mat(n, n), arb_mat(n, n)
    for i in moving:
        dQ1 = dQ1 + Qp[i] * t[i]
    for (i, j) in pairs:
        if (i, j) in aff.Q2a:
            dQ2 = dQ2 + aff.Q2a[(i, j)] * tt[(i, j)]
    dQ = dQ1 + dQ2
    Qu = Qc + dQ
    key = (c.tobytes(), tuple(moving))
    fixed = aff.centres.get(key)
    if fixed is None:
        # what depends on the centre alone (not on the box's width): the centre's value and the coefficients
        # without the second derivatives, kept for the next box with this centre (the search's whole boxes)
        fixed = {}
        for d in loop.delays:
            Kc = centre.K[d]
            KcT = Kc.transpose()
            KQc = KcT * Qc
            A = {i: KcT * Qp[i] for i in moving}
            QcG = {i: Qc * Gc[d][i] for i in moving}
            F = {}
            for i in moving:
                cross = KQc * Gc[d][i]
                F[i] = YQp[d][i] - A[i] * Kc - (cross + cross.transpose())
            C0 = {}
            for (i, j) in pairs:
                Gi, Gj = Gc[d][i], Gc[d][j]
                X = A[i] * Gi if i == j else A[i] * Gj + A[j] * Gi + Gi.transpose() * QcG[j]
                C = X + X.transpose() + (Gi.transpose() * QcG[i] if i == j else arb_mat(n, n))
                if (i, j) in aff.Q2a:
                    C0[(i, j)] = aff.YQ2Y[(i, j, d)] - KcT * aff.Q2a[(i, j)] * Kc - C
                else:
                    C0[(i, j)] = -C
            fixed[d] = (YQc[d] - KQc * Kc, KQc, F, C0)
        aff.centres.clear()
        aff.centres[key] = fixed
    out = {}
    for d in loop.delays:
        S, KQc, F, C0 = fixed[d]
        Kc = centre.K[d]
        KcT = Kc.transpose()
        L = arb_mat(n, n)
        for i in moving:
            S = S + F[i] * t[i]
            L = L + Gc[d][i] * t[i]
        R = arb_mat(n, n)
        for (i, j) in pairs:
            Hij = H[d][(i, j)]
            KQH = KQc * Hij
            if i == j:
                S = S + (C0[(i, j)] - (KQH + KQH.transpose()) * arb(0.5)) * tt[(i, j)]
                R = R + Hij * (tt[(i, j)] * arb(0.5))
            else:
                S = S + (C0[(i, j)] - (KQH + KQH.transpose())) * tt[(i, j)]
                R = R + Hij * tt[(i, j)]
        LT, RT = L.transpose(), R.transpose()
        T3 = KcT * dQ2 * L
        T3 = T3 + T3.transpose() + LT * dQ * L
        KdR = KcT * dQ * R
        LQR = LT * Qu * R
        T3 = T3 + KdR + KdR.transpose() + LQR + LQR.transpose() + RT * Qu * R
        out[d] = S - T3
    return out


def _quadratic_positive(aff: _AffineCertificate, lo: Array, hi: Array) -> bool:
    """``Q(u) > 0`` on the box for the quadratic ``Q``: :func:`_positive_margin` on ``Q(c) + dQ1 + dQ2`` in balls
    (the ``t_i t_j`` balls of :func:`_pair_ball`)."""
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    moving = [int(i) for i in np.flatnonzero(hi > lo)]
    Qc, Qp, _, _ = _recentred(aff, c, moving)
    E = arb_mat(Qc.nrows(), Qc.ncols())
    for i in moving:
        E = E + Qp[i] * arb(0, float(h[i]))
    for (i, j), q in aff.Q2a.items():
        if h[i] > 0 and h[j] > 0:
            E = E + q * _pair_ball(h, i, j)
    return _positive_margin(Qc + E)[0]


def _affine_margin(loop: _Loop, aff: _AffineCertificate, lo: Array, hi: Array) -> tuple[bool, float]:
    """The affine function on one sub-box: (proved, smallest Gershgorin lower bound).  Proved when ``Q(u) > 0``
    on the box (:func:`_affine_positive`) and Gershgorin shows every ``Z' S(d; u) Z`` of
    :func:`_affine_S` positive definite: then ``V_u(z) = z' P(u) z`` is positive and decreases on every
    ``M(d; u)``, for every ``u`` of the box."""
    if aff.Q2:
        ok, v = _margin_of(loop, _quadratic_S(loop, aff, lo, hi))
        return (ok and _quadratic_positive(aff, lo, hi)), v
    ok, v = _margin_of(loop, _affine_S(loop, aff, lo, hi))
    if not ok:
        return False, v
    return _affine_positive(aff, lo, hi), v


def _affine_screen(loop: _Loop, aff: _AffineCertificate, points: Sequence[Array]) -> bool:
    """Floating point: some point where ``Q(u)`` is not positive definite or ``V_u`` does not decrease on some
    delay (no proof on a box containing it can succeed)."""
    W = aff.base.W
    Wi = np.linalg.inv(W)
    for u in points:
        Qu = aff.Q_at(u)
        try:
            L = np.linalg.cholesky(Qu).T
        except np.linalg.LinAlgError:
            return True
        Li = np.linalg.inv(L)
        Mu = deployed_loops(loop, _factors(loop, u))
        if any(float(np.linalg.norm(L @ W @ A @ Wi @ Li, 2)) >= 1.0 for A in Mu.values()):
            return True
    return False


def affine_work(loop: _Loop) -> float:
    """The affine certificate's work measure: pairs of moving parameters x joint dimension^3 (the second
    derivatives of the slopes, :func:`_second_order_K_slopes`, are the bulk)."""
    m = float(np.count_nonzero(loop.box.sigma > 0))
    return 0.5 * m * (m + 1) * float(loop.dim) ** 3


def _affine_choice(loop: _Loop, design: Design, M: dict[int, Array], slopes: Sequence[dict[int, Array]],
                   common: _Certificate, k_probe: float
                   ) -> tuple[_AffineCertificate, float, float, bool, list[dict[str, Any]]]:
    """The affine certificate to search with: built on the common candidate's ``W`` and on the
    :data:`AFFINE_CANDIDATES` candidates with the largest first-order forecast among all that contract at
    nominal (not only the best-contracting ones the common function chooses among: the affine function
    cancels most of the first-order term, so a slower nominal contraction with a smaller sensitivity can
    reach further), each proved once on the whole box ``|u| <= k_probe``.  The one whose quadratic model
    ``k_root = k_probe sqrt(m0 / (m0 - v))`` (``m0`` the centre's Gershgorin value, ``v`` the box's) is largest
    is chosen: (certificate, m0, k_root, whether it proved ``k_probe``, the probes as attempts)."""
    moving = loop.box.sigma > 0
    zero = np.zeros(len(loop.box.sigma))
    lo, hi = np.where(moving, -k_probe, 0.0), np.where(moving, k_probe, 0.0)
    scored = []
    for W, how in _candidate_list(loop, design, M):
        c, k1 = _first_order_k(W, M, slopes)
        if c < 1.0 and not np.array_equal(W, common.W):
            scored.append((k1, W, how))
    scored.sort(key=lambda x: -x[0])
    picks: list[tuple[Array, str, _Certificate | None]] = [(common.W, common.how, common)]
    picks += [(W, how, None) for _, W, how in scored[:AFFINE_CANDIDATES]]
    best: tuple[_AffineCertificate, float, float, bool] | None = None
    attempts = []
    for W, how, cert in picks:
        aff = _affine_certificate(loop, cert if cert is not None else _certificate(loop, W, how), M, slopes)
        m0 = _affine_margin(loop, aff, zero, zero)[1]
        ok, v = _affine_margin(loop, aff, lo, hi)
        root = k_probe * float(np.sqrt(m0 / (m0 - v))) if m0 > 0 and v < m0 else (np.inf if m0 > 0 else 0.0)
        attempts.append({"k": k_probe, "proved": ok, "sub_boxes": 1, "screened": False, "certificate": "affine",
                         "probe": how})
        if best is None or root > best[2]:
            best = (aff, m0, root, ok)
    assert best is not None
    return (*best, attempts)


def _affine_search(loop: _Loop, aff: _AffineCertificate, order: Array, k_start: float, k_gate: float,
                   k_floor: float, m0: float, proved: float, direction: Array | None
                   ) -> tuple[float, list[dict[str, Any]], int]:
    """The largest ``k`` (above ``k_floor``, at most ``k_gate``) at which :func:`_affine_margin` proves the box
    ``|u| <= k``: (k, attempts, sub-boxes examined).  ``proved``: a ``k`` already proved (0: none).  From
    ``k_start``, a ``k`` whose box holds a float point where the affine function does not decrease
    (:func:`_affine_screen` at the destabilising direction of either sign and seeded random vertices) is
    skipped without a proof; after a whole-box proof with Gershgorin value ``v`` the next ``k`` is the root of
    the quadratic model ``m0 (1 - (k / k_root)^2)`` through ``v`` (``m0`` the centre's value), within
    ``[1 / K_DESCENT, AFFINE_MODEL_CAP]`` of ``k`` going down and ``[1 / AFFINE_MODEL_CAP, K_DESCENT]`` going
    up; once a proved and a failed ``k`` bracket the reach, geometric bisection with up to
    :data:`AFFINE_BOX_BUDGET` sub-boxes.  Stops at ``k_floor`` (the common function's ``k``: nothing to gain
    below it)."""
    m = len(loop.box.sigma)
    moving = loop.box.sigma > 0
    rng = np.random.default_rng(np.random.SeedSequence([AFFINE_SCREEN_SEED, m]))
    dirs = [np.where(moving, np.sign(rng.standard_normal(m)), 0.0) for _ in range(AFFINE_SCREEN_VERTICES)]
    if direction is not None and np.any(direction):
        dirs = [direction, -direction] + dirs
    attempts: list[dict[str, Any]] = []
    boxes, lo_k, hi_k = 0, proved, None
    k = min(k_start, k_gate)
    floor = max(k_floor, K_FLOOR)
    bisections = 0

    def margin(lo: Array, hi: Array) -> tuple[bool, float]:
        return _affine_margin(loop, aff, lo, hi)

    for _ in range(AFFINE_STEPS):
        bracketed = lo_k > 0.0 and hi_k is not None
        if bracketed and (bisections >= AFFINE_BISECTIONS or hi_k / lo_k < AFFINE_RATIO_TARGET):
            break
        if lo_k == 0.0 and k <= floor:
            break
        skip = _affine_screen(loop, aff, [k * s for s in dirs])
        v = None
        if skip:
            ok, used = False, 0
        elif not bracketed:
            ok, v = margin(np.where(moving, -k, 0.0), np.where(moving, k, 0.0))
            used = 1
        else:
            ok, used = _prove_box(loop, aff.base, k, order, AFFINE_BOX_BUDGET, margin=margin)
        bisections += 1 if bracketed and not skip else 0
        boxes += used
        attempts.append({"k": k, "proved": ok, "sub_boxes": used, "screened": skip, "certificate": "affine"})
        if ok:
            lo_k = max(lo_k, k)
        else:
            hi_k = k if hi_k is None else min(hi_k, k)
        if lo_k > 0.0 and hi_k is not None:
            k = float(np.sqrt(lo_k * hi_k))
            continue
        root = k * float(np.sqrt(m0 / (m0 - v))) if v is not None and m0 > 0 and v < m0 else None
        if ok:
            if k >= k_gate:
                break
            k = min(k_gate, k * (float(np.clip(root / k, 1.0 / AFFINE_MODEL_CAP, K_DESCENT)) if root
                                 else K_DESCENT))
        else:
            k *= float(np.clip(root / k, 1.0 / K_DESCENT, AFFINE_MODEL_CAP)) if root else 1.0 / K_DESCENT
    return lo_k, attempts, boxes
