"""Tailored primal-dual interior-point method for the common-gain margin LMI.

Problem (the one :mod:`maglevctl.remote.lmi` poses, in balanced coordinates)
-------------------------------------------------------------------------
For pairs ``(A_d, B_d)``, d = 1..p, and a fixed ``lam``::

    maximise t   over X = X' (n x n), M (m x n), t
    s.t.  L_d(X, M) - t I >= 0   (2n x 2n, every d),    I - X >= 0,

    L_d = [[lam X, (A_d X - B_d M)'], [A_d X - B_d M, X]].

Written as the conic LP ``min c'x  s.t.  S = h - G(x) in K`` with
``x = (svec X, vec M, t)``, ``G_d(x) = -L_d(X, M) + t I``, ``G_X(x) = X``,
``h_d = 0``, ``h_X = I`` and K the product of the p + 1 PSD cones.

Method
------
Nesterov-Todd scaled primal-dual path following with Mehrotra's
predictor-corrector, as in CVXOPT's ``conelp`` (Vandenberghe 2010) but

* *feasible from the start*: ``x0 = (I/2, 0, lambda_min - 1)`` is strictly
  primal feasible and ``Z_d = diag(a I, b I)``, ``Z_X = p (lam a + b) I`` is
  strictly dual feasible, so every iterate keeps ``L_d(X, M) - t I > 0``
  exactly as computed (S is recomputed from x each iteration, never
  accumulated): the returned (X, M) satisfy the LMIs with margin t by
  construction, whatever the stopping point;
* *Schur complement assembled from the structure*: every block of G is
  ``K(x) + K(x)'`` with ``K = sum_q P_q Y_q Q_q'`` over a handful of terms
  (``Y_q`` = X or M; e.g. ``-E2 A_d X E1'``).  The normal-equation matrix
  ``H = G* (W^-1 . W^-1) G`` then needs only the small products
  ``Q' W^-1 P``, ``Q' W^-1 Q``, ``P' W^-1 P`` and one GEMM per variable pair
  (the "kron trick"), instead of ``W^-1 G_i W^-1`` for each of the few
  hundred basis matrices G_i.  On the paper's rig (n = 21, 3 delays) one
  iteration costs a few milliseconds instead of CVXOPT's ~60 ms.

The loop itself is written once (:class:`_PredictorCorrector`); :class:`MarginSDP`
and :class:`BlockSDP` (the general block LMIs of the deployable design) plug
in their slacks, linear map, adjoint, Schur complement and starting points.

Nothing returned here is trusted by the caller: :func:`maglevctl.remote.lmi.
certified_decay` re-checks (X, M) with numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve, eigh

from maglevctl.remote.lmi_kernels import svec_xx

try:  # numpy's batched Cholesky gufunc: a failed factor comes back as NaNs instead of an exception
    from numpy.linalg import _umath_linalg
except ImportError:  # pragma: no cover - another numpy layout: one factorisation at a time
    _umath_linalg = None

#: Print one line per iteration (development aid).
_TRACE = False

__all__ = ["MarginSDP", "BlockSDP", "LMIBlock", "IPMResult", "IPM_ABSTOL", "IPM_RELTOL", "IPM_MAXITERS"]

#: Stop when the duality gap <S, Z> is below this (absolute).  The margin t*
#: near the optimal decay rate is ~1e-9 on the rig, so the gap must resolve
#: well below that for the primal point to sit in the middle of the (thin)
#: feasible set; CVXOPT stops at ~3e-8 there and its answers still pass.
IPM_ABSTOL = 1e-10

#: Stop when the gap is below this fraction of |t| (t well away from zero).
IPM_RELTOL = 1e-7

#: Dual residual ||G*(Z) + c|| accepted at stop (relative to 1 + ||c||): the
#: iterates start dual feasible and drift only by rounding in the Schur solve
#: (~1e-7 at gap 1e-12 on the rig).  Only the dual bound depends on it: the
#: primal point, the only thing the caller uses, is feasible by construction.
IPM_FEASTOL = 1e-6

#: Iteration cap: Mehrotra's method takes 15-30 here.
IPM_MAXITERS = 80

#: Dual residual below which :meth:`BlockSDP.solve` with ``decide`` trusts ``t + gap`` as an upper
#: bound on the margin (to first order in the residual) and declares the problem infeasible.
DECIDE_FEASTOL = 1e-5

#: Normalisation ``tr X >= TRACE_FLOOR`` besides ``X <= I``.  Without it X = 0,
#: t = 0 is always feasible, so an infeasible lam only gives t* = 0 (the
#: solver returns +-1e-10 noise); with it t* < 0 strictly when infeasible and
#: t*(theta) changes sign at the optimum, which the search interpolates.  When
#: feasible the margin-optimal X is large (the LMIs are homogeneous) and the
#: floor is inactive.  1/2 keeps ``X = X_START I`` strictly inside for n = 1.
TRACE_FLOOR = 0.5

#: Primal start ``X = X_START I``: strictly between the two normalisations.
X_START = 0.75

#: Fraction of the distance to the cone boundary taken by a step.
STEP_FRACTION = 0.99

#: Relative eigenvalue floor of the Schur complement when Cholesky fails near
#: the optimum (H ill-conditioned): a Levenberg-type shift of this size keeps
#: the step a descent direction and changes it by ~1e-13 relative.
SCHUR_SHIFT = 1e-13

#: Shifted Cholesky retries before the eigendecomposition (see _factor_schur),
#: the shift growing by this factor each time: 1e-13 .. 1e-9 relative.
SCHUR_SHIFT_TRIES = 3
SCHUR_SHIFT_GROWTH = 100.0


@dataclass(frozen=True)
class IPMResult:
    """Outcome of one solve.

    Attributes
    ----------
    status : str
        "optimal" (gap and residual tolerances met), "maxiters" or "stalled"
        (the iterate is still strictly primal feasible).
    t : float
        Margin of the returned primal point: ``L_d(X, M) >= t I``.
    X, M : ndarray
    iterations : int
    gap : float
        <S, Z> at the returned point.
    """

    status: str
    t: float
    X: np.ndarray
    M: np.ndarray
    iterations: int
    gap: float


def _factor_schur(H: np.ndarray, tries: int = SCHUR_SHIFT_TRIES):
    """Cholesky factor of H, shifted by a multiple of SCHUR_SHIFT when H is numerically singular.

    Near the optimum H is ill-conditioned and a plain Cholesky fails a few
    times per solve.  The shift ``SCHUR_SHIFT * max(diag H, 1)`` (the largest
    diagonal entry is within a factor nv of the largest eigenvalue) is tried
    first, growing by SCHUR_SHIFT_GROWTH up to ``tries`` times, and
    only then the eigenvalue floor by a full eigendecomposition: at 66 lifted
    states (nv = 3004) one ``eigh`` costs as much as 30 Cholesky factorisations
    and had been half of a solve's time.  Returns ``(factor, None, None)`` or
    ``(None, eigenvalues, eigenvectors)``.
    """
    try:
        return cho_factor(H, lower=True, check_finite=False), None, None
    except LinAlgError:
        pass
    shift = SCHUR_SHIFT * max(float(np.max(np.diag(H))), 1.0) if tries else 0.0
    for _ in range(tries):
        Hs = H.copy()
        Hs[np.diag_indices_from(Hs)] += shift
        try:
            return cho_factor(Hs, lower=True, check_finite=False), None, None
        except LinAlgError:
            shift *= SCHUR_SHIFT_GROWTH
    w, U = eigh(H)
    w = np.maximum(w, SCHUR_SHIFT * max(w[-1], 1.0))
    return None, w, U


#: The shift that proves a matrix cannot hold the smallest eigenvalue (:func:`_min_eigenvalue`), relative
#: to its Frobenius norm: far above the backward error of a Cholesky factorisation (~k^2 eps, 3e-13 at
#: k = 52), so a factorisation that succeeds proves it whatever the rounding.
EIG_PROOF_SHIFT = 1e-9


def _cholesky_ok(a: np.ndarray) -> np.ndarray:
    """Per matrix of the stack a (b, k, k): whether its Cholesky factorisation succeeds (no exception)."""
    if _umath_linalg is not None:
        with np.errstate(invalid="ignore", over="ignore", divide="ignore", under="ignore"):
            L = _umath_linalg.cholesky_lo(a, signature="d->d")
        return ~np.isnan(L).any(axis=(1, 2))
    ok = np.ones(len(a), dtype=bool)
    for i, m in enumerate(a):
        try:
            np.linalg.cholesky(m)
        except np.linalg.LinAlgError:
            ok[i] = False
    return ok


def _min_eigenvalue(stacks: list[np.ndarray]) -> float:
    """``min(0, smallest eigenvalue of every matrix of every stack)``, bit for bit as eigvalsh of every stack gives it.

    Only the matrices that can hold the minimum are decomposed.  A candidate (the matrix with the most
    negative diagonal entry, an upper bound of its smallest eigenvalue) is decomposed first, giving
    tau = min(0, its smallest eigenvalue); a matrix Y for which ``Y - (tau + delta) I`` has a Cholesky
    factor (delta = EIG_PROOF_SHIFT times its norm and |tau|) has every eigenvalue above tau and is left
    out; the others are decomposed.  LAPACK decomposes each matrix of a stack on its own, so a matrix
    gets the same eigenvalues in a sub-stack as in the whole one; a step-length rule needs only this
    minimum, and about a tenth of the cost of the eigenvalues of every matrix.
    """
    emin = 0.0
    flat, cand, best = [], None, np.inf
    for Y in stacks:
        Yf = Y.reshape(-1, Y.shape[-2], Y.shape[-1])
        if not np.isfinite(Yf).all():  # as before: the whole stack's eigenvalues (nan is no minimum)
            emin = min(emin, float(np.min(np.linalg.eigvalsh(Yf)[..., 0])))
            continue
        flat.append(Yf)
        dmin = np.diagonal(Yf, axis1=1, axis2=2).min(axis=1)
        j = int(np.argmin(dmin))
        if dmin[j] < best:
            best, cand = float(dmin[j]), (len(flat) - 1, j)
    if cand is None:
        return emin
    e1 = float(np.linalg.eigvalsh(flat[cand[0]][cand[1]:cand[1] + 1])[0, 0])
    tau = min(0.0, e1)
    emin = min(emin, tau)
    for i, Yf in enumerate(flat):
        k = Yf.shape[-1]
        delta = EIG_PROOF_SHIFT * (np.sqrt(np.einsum("bij,bij->b", Yf, Yf)) + abs(tau))
        shifted = Yf - (tau + delta)[:, None, None] * np.eye(k)
        need = ~_cholesky_ok(shifted)
        if i == cand[0]:
            need[cand[1]] = False
        if need.any():
            emin = min(emin, float(np.min(np.linalg.eigvalsh(Yf[need])[..., 0])))
    return emin


def _jordan_inv(lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Solve ``diag(lam) o Y = r`` (Jordan product (LY + YL)/2) for Y; lam (..., k), r (..., k, k)."""
    return 2.0 * r / (lam[..., :, None] + lam[..., None, :])


def _svec_xx(M1, M2, M3, M4, I, J, out) -> None:
    """The X-X block of H in svec coordinates (:func:`maglevctl.remote.lmi_kernels.svec_xx`)."""
    # imported here: only an interior-point solve needs numba (~0.3 s to import)

    svec_xx(M1, M2, M3, M4, I, J, out)


def _sym(Y: np.ndarray) -> np.ndarray:
    return 0.5 * (Y + np.swapaxes(Y, -1, -2))


class _PredictorCorrector:
    """The Nesterov-Todd predictor-corrector that :class:`MarginSDP` and :class:`BlockSDP` both run.

    The problem is ``maximise t`` (``min c'x``, c = -e_t) over x = (svec X, vec M, t) subject to
    ``S = C + A(x)`` in a product of PSD cones, held as a list of *stacks*: an array (k, k) for one
    block or (G, k, k) for G blocks of one size.  The loop (NT scaling per stack, the Schur complement's
    factor, the predictor and Mehrotra's corrector, the step to STEP_FRACTION of the boundary, the
    stopping tests) is here once; a problem plugs in its own parts:

    ``nv``, ``_unpack(x)``
        the variables (:class:`_XMVariables`);
    ``_start()``
        ``(x, Zs, nu)``: a strictly primal feasible x, the dual start, the barrier degree;
    ``_slacks(x)``, ``_linear(dx)``, ``_adjoint(Zs)``
        ``C + A(x)``, ``A(dx)`` and ``A*(Z)`` in x coordinates;
    ``_schur(Vs)``
        ``H = A*(V A(.) V)`` for the scalings ``V = W^-1`` of the stacks;
    ``_inner(Ss, Zs)``, ``_total(Ys)``, ``_diag(values)``
        ``<S, Z>``, the sum of the entries and diagonal stacks, each block counted as often as it
        stands (:attr:`LMIBlock.multiplicity`);
    ``_nt_columns(LzU, lv)``
        ``Lz U diag(lv)^-1/2``, the inverse NT scaling's factor;
    ``_schur_shift_tries``
        shifted Cholesky retries of H before its eigenvalue floor (:func:`_factor_schur`).

    ``_nt_columns``, ``_linear`` and the shift tries differ between the two problems only in their
    rounding (how the factor is scaled, how ``A(dx)`` is formed, when the eigenvalue floor takes
    over): each keeps its own, so that each solver's iterates are the ones it had with its own loop,
    bit for bit.
    """

    nv: int
    _schur_shift_tries: int = 0

    def _nt_scaling(self, Ss: list[np.ndarray], Zs: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Per stack ``(G^-T, l)`` with ``S = G diag(l) G'``, ``Z = G^-T diag(l) G^-1`` (one batched
        factorisation per stack); raises LinAlgError when S or Z is not numerically positive definite."""
        Gis, ls = [], []
        for S, Z in zip(Ss, Zs):
            Ls = np.linalg.cholesky(S)
            Lz = np.linalg.cholesky(Z)
            U, lv, _ = np.linalg.svd(np.swapaxes(Lz, -1, -2) @ Ls)
            Gis.append(self._nt_columns(Lz @ U, lv))
            ls.append(lv)
        return Gis, ls

    def _predictor_corrector(self, abstol: float, reltol: float, maxiters: int, decide: bool = False,
                             stop_infeasible: bool = False) -> IPMResult:
        """Run the method from :meth:`_start` (``decide``, ``stop_infeasible``: :meth:`BlockSDP.solve`)."""
        c = np.zeros(self.nv)
        c[-1] = -1.0
        x, Zs, nu = self._start()
        Ss = self._slacks(x)
        status, it, gap = "maxiters", 0, float("inf")
        best = None
        for it in range(1, maxiters + 1):
            rd = -c + self._adjoint(Zs)  # dual residual
            gap = self._inner(Ss, Zs)
            t = float(x[-1])
            best = (x.copy(), gap)
            rdn = float(np.linalg.norm(rd))
            if _TRACE:
                print(it, f"t={t:.4e} gap={gap:.2e} rd={rdn:.2e}")
            if rdn <= IPM_FEASTOL * (1.0 + np.linalg.norm(c)) and (gap <= abstol or gap <= reltol * abs(t)):
                status = "optimal"
                break
            if decide and t > 0 and gap <= t:
                status = "feasible"
                break
            if (decide or stop_infeasible) and rdn <= DECIDE_FEASTOL and t + gap < 0:
                status = "infeasible"
                break
            mu = gap / nu
            try:
                Gis, ls = self._nt_scaling(Ss, Zs)
            except np.linalg.LinAlgError:
                status = "stalled"
                break
            GiTs = [np.swapaxes(Gi, -1, -2) for Gi in Gis]
            H = self._schur([Gi @ GiT for Gi, GiT in zip(Gis, GiTs)])  # W^-1 = G^-T G^-1
            factor = _factor_schur(H, self._schur_shift_tries)

            # predictor
            lams = self._diag(ls)
            dxa, sha, zha = self._direction([-L for L in lams], rd, Gis, GiTs, factor)
            aa = min(1.0, _max_step(ls, sha, zha))
            gap_a = self._total([(L + aa * s_) * (L + aa * z_) for L, s_, z_ in zip(lams, sha, zha)])
            sigma = min(1.0, max(0.0, gap_a / gap)) ** 3
            # corrector: diag(l) o (s + z) = sigma mu I - l^2 - s_a o z_a
            qs = []
            for lv, D, s_, z_ in zip(ls, self._diag([sigma * mu - lv * lv for lv in ls]), sha, zha):
                qs.append(_jordan_inv(lv, D - 0.5 * (s_ @ z_ + z_ @ s_)))
            dx, sh, zh = self._direction(qs, rd, Gis, GiTs, factor)
            alpha = min(1.0, STEP_FRACTION * _max_step(ls, sh, zh))
            if _TRACE:
                print("   alpha", alpha, "sigma", sigma, "aa", aa)
            if alpha < 1e-12:
                status = "stalled"
                break
            x = x + alpha * dx
            Ss = self._slacks(x)
            Zs = [_sym(Z + alpha * (Gi @ z_ @ GiT)) for Z, Gi, z_, GiT in zip(Zs, Gis, zh, GiTs)]
        else:
            status = "maxiters"
        xb, gap = best if status not in ("optimal", "feasible", "infeasible") else (x, gap)
        X, M, t = self._unpack(xb)
        return IPMResult(status=status, t=t, X=X, M=M, iterations=it, gap=gap)

    def _direction(self, qs: list[np.ndarray], rd: np.ndarray, Gis: list[np.ndarray], GiTs: list[np.ndarray],
                   factor: tuple) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        """The Newton direction for the scaled right-hand sides ``qs``: ``(dx, ds_hat, dz_hat)``.

        ``H dx = rd + A*(G^-T q G^-1)``, ``ds_hat = G^-1 A(dx) G^-T``, ``dz_hat = q - ds_hat`` (no
        primal residual: the primal iterates are feasible by construction).
        """
        rhs = rd + self._adjoint([Gi @ q @ GiT for Gi, q, GiT in zip(Gis, qs, GiTs)])
        dx = _solve_factored(factor, rhs)
        sh = [GiT @ ds @ Gi for Gi, ds, GiT in zip(Gis, self._linear(dx), GiTs)]
        zh = [q - s for q, s in zip(qs, sh)]
        return dx, sh, zh


def _solve_factored(factor: tuple, r: np.ndarray) -> np.ndarray:
    """``H^-1 r`` from :func:`_factor_schur`'s factor (Cholesky, or the floored eigendecomposition)."""
    fac, w, U = factor
    if fac is not None:
        return cho_solve(fac, r, check_finite=False)
    return U @ ((U.T @ r) / w)


def _max_step(ls: list[np.ndarray], sh: list[np.ndarray], zh: list[np.ndarray]) -> float:
    """The largest step a keeping ``diag(l) + a ds_hat`` and ``diag(l) + a dz_hat`` PSD in every stack
    (inf when every step does): ``-1/e`` for e < 0 the smallest eigenvalue of ``l^-1/2 o (ds_hat, dz_hat) o
    l^-1/2`` over every block (-1/e rises with e)."""
    Ys = []
    for lv, s_, z_ in zip(ls, sh, zh):
        r = 1.0 / np.sqrt(lv)
        Ys.append(r[..., :, None] * _sym(np.stack([s_, z_])) * r[..., None, :])
    emin = _min_eigenvalue(Ys)
    return np.inf if emin >= 0 else -1.0 / emin


class _XMVariables:
    """The decision vector of both SDPs below: x = (svec X, vec M, t), X symmetric n x n (its upper
    triangle, row-major), M general m x n, t the margin."""

    def _init_variables(self, n: int, m: int) -> None:
        self.n, self.m = n, m
        self.iu = np.triu_indices(n)
        self.nX = len(self.iu[0])
        self.nv = self.nX + m * n + 1
        i, j = self.iu
        self._r1 = i * n + j  # row-major index of (i, j) in vec X
        self._r2 = j * n + i
        self._off = (i != j).astype(float)

    def _unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        n, m = self.n, self.m
        X = np.zeros((n, n))
        X[self.iu] = x[: self.nX]
        X = X + np.triu(X, 1).T
        M = x[self.nX : self.nX + m * n].reshape(m, n)
        return X, M, float(x[-1])

    def _svec_grad(self, Gx: np.ndarray) -> np.ndarray:
        """Gradient w.r.t. svec X of <Gx, X> (Gx general n x n)."""
        g = Gx.ravel()
        return g[self._r1] + self._off * g[self._r2]


class MarginSDP(_XMVariables):
    """The margin LMI family for fixed pairs; :meth:`solve` for each lam.

    Parameters
    ----------
    A_list, B_list : list of ndarray
        Pairs (n x n, n x m), ideally balanced.
    """

    def __init__(self, A_list: list[np.ndarray], B_list: list[np.ndarray]):
        self.A_list = [np.asarray(A, dtype=float) for A in A_list]
        self.B_list = [np.asarray(B, dtype=float) for B in B_list]
        n = self.A_list[0].shape[0]
        m = self.B_list[0].shape[1]
        self._init_variables(n, m)
        self.p = len(A_list)
        I, Z = np.eye(n), np.zeros((n, n))
        self._E1 = np.vstack([I, Z])
        self._E2 = np.vstack([Z, I])
        self._E2A = [self._E2 @ A for A in self.A_list]
        self._E2B = [self._E2 @ B for B in self.B_list]

    # -- the linear map G and its adjoint -----------------------------------
    def _terms(self, d: int, lam: float):
        """(P, Q) lists for X and for M with G_d(x) = K + K' + t I, K = sum P Y Q'.

        The two X terms with Q = E1, ``-lam/2 E1`` and ``-E2 A_d``, are one term
        ``(-lam/2 E1 - E2 A_d, E1)`` (their rows do not overlap, so the sum is
        exact): two terms instead of three make the X-X Schur assembly, whose
        work grows with the square of the term count, about twice as cheap.
        """
        E1, E2 = self._E1, self._E2
        tx = [(-0.5 * lam * E1 - self._E2A[d], E1), (-0.5 * E2, E2)]
        tm = [(self._E2B[d], E1)]
        return tx, tm

    def _slacks(self, x: np.ndarray, lam: float) -> list[np.ndarray]:
        """S = h - G(x): [L_d - t I for each d] + [I - X]."""
        X, M, t = self._unpack(x)
        n = self.n
        out = []
        for A, B in zip(self.A_list, self.B_list):
            Gm = A @ X - B @ M
            S = np.empty((2 * n, 2 * n))
            S[:n, :n] = lam * X
            S[n:, :n] = Gm
            S[:n, n:] = Gm.T
            S[n:, n:] = X
            S[np.diag_indices(2 * n)] -= t
            out.append(S)
        out.append(np.eye(n) - X)
        out.append(np.array([[np.trace(X) - TRACE_FLOOR]]))
        return out

    def _adjoint(self, Zs: list[np.ndarray], lam: float) -> np.ndarray:
        """G*(Z) in x coordinates."""
        n, m = self.n, self.m
        gX = np.zeros((n, n))
        gM = np.zeros((m, n))
        gt = 0.0
        p = self.p
        for d in range(p):
            Z = Zs[d]
            tx, tm = self._terms(d, lam)
            for P, Q in tx:
                gX += 2.0 * P.T @ Z @ Q
            for P, Q in tm:
                gM += 2.0 * P.T @ Z @ Q
            gt += float(np.trace(Z))
        gX += Zs[p]  # G_X(x) = X: <Z_X, X>
        gX -= float(Zs[p + 1][0, 0]) * np.eye(n)  # G_tr(x) = -tr X
        return np.concatenate([self._svec_grad(gX), gM.ravel(), [gt]])

    # -- Schur complement ------------------------------------------------------
    @staticmethod
    def _pair(Vs, terms_v, terms_w, rv, cv, rw, cw) -> np.ndarray:
        """Sum over blocks b and terms q in v, r in w of the two trace terms.

        ``H[(i,j),(k,l)] = 2 sum (Q_q'VP_r)[j,k] (Q_r'VP_q)[l,i]
        + 2 sum (Q_q'VQ_r)[j,l] (P_r'VP_q)[k,i]``, as one GEMM per kind
        (the blocks and term pairs stacked in the inner dimension).
        """
        A1, B1, A2, B2 = [], [], [], []
        for V, tv, tw in zip(Vs, terms_v, terms_w):
            Pv = np.hstack([P for P, _ in tv])
            Qv = np.hstack([Q for _, Q in tv])
            Pw = np.hstack([P for P, _ in tw])
            Qw = np.hstack([Q for _, Q in tw])
            nq, nr = len(tv), len(tw)
            VPv, VPw, VQw = V @ Pv, V @ Pw, V @ Qw
            QvVPw = (Qv.T @ VPw).reshape(nq, cv, nr, rw)  # [q,j,r,k]
            QwVPv = (Qw.T @ VPv).reshape(nr, cw, nq, rv)  # [r,l,q,i]
            QvVQw = (Qv.T @ VQw).reshape(nq, cv, nr, cw)  # [q,j,r,l]
            PwVPv = (Pw.T @ VPv).reshape(nr, rw, nq, rv)  # [r,k,q,i]
            A1.append(QvVPw.transpose(1, 3, 0, 2).reshape(cv * rw, nq * nr))  # (j,k),(q,r)
            B1.append(QwVPv.transpose(2, 0, 1, 3).reshape(nq * nr, cw * rv))  # (q,r),(l,i)
            A2.append(QvVQw.transpose(1, 3, 0, 2).reshape(cv * cw, nq * nr))  # (j,l),(q,r)
            B2.append(PwVPv.transpose(2, 0, 1, 3).reshape(nq * nr, rw * rv))  # (q,r),(k,i)
        C1 = (np.hstack(A1) @ np.vstack(B1)).reshape(cv, rw, cw, rv)  # [j,k,l,i]
        C2 = (np.hstack(A2) @ np.vstack(B2)).reshape(cv, cw, rw, rv)  # [j,l,k,i]
        H = C1.transpose(3, 0, 1, 2) + C2.transpose(3, 0, 2, 1)
        return 2.0 * H.reshape(rv * cv, rw * cw)

    def _schur(self, Vs: list[np.ndarray], lam: float) -> np.ndarray:
        """The normal-equation matrix H in x = (svec X, vec M, t) coordinates.

        The X-X block, the largest (svec X has n(n+1)/2 entries), is assembled
        directly in svec coordinates by :func:`_svec_xx` from n x n products
        of V with the terms' factors (see :meth:`_xx_factors`), without the
        n^2 x n^2 vec-coordinate matrix and its reduction; the X-M and M-M
        blocks use :meth:`_pair`.  :meth:`_schur_vec` is the former all-GEMM
        assembly, kept as the reference the tests compare against.
        """
        n, m, nX = self.n, self.m, self.nX
        terms = [self._terms(d, lam) for d in range(self.p)]
        tx = [tt[0] for tt in terms]
        tm = [tt[1] for tt in terms]
        Vl = Vs[: self.p]
        M1, M2, M3, M4 = self._xx_factors(Vl, tx, Vs[self.p])
        H = np.empty((self.nv, self.nv))
        # written in place into H's X-X block (a strided view): no copy of the largest block
        _svec_xx(M1, M2, M3, M4, self.iu[0].astype(np.int64), self.iu[1].astype(np.int64), H[:nX, :nX])
        return self._assemble(H, Vs, lam, tx, tm)

    def _xx_factors(self, Vl, tx, VX) -> tuple[np.ndarray, ...]:
        """Factors of the X-X block: ``H[(i,j),(k,l)] = 2 sum_t M1[j,k,t] M2[i,l,t] + M3[j,l,t] M4[i,k,t]``.

        One t per block and term pair (q, r): ``M1 = Q_q'V P_r``, ``M2 = Q_r'V P_q``,
        ``M3 = Q_q'V Q_r``, ``M4 = P_r'V P_q`` (the identities of :meth:`_pair`; M2
        and M4 stored transposed, so that a row a = (i, j) of H reads only the
        slices M[i], M[j] of each factor, which stay in cache),
        plus ``G_X(x) = X``'s ``tr(V_X X V_X Y)`` as ``M1 = V_X``, ``M2 = V_X / 2``
        (exact: a power of two), ``M3 = M4 = 0``.  Laid out (n, n, t), t
        contiguous, for the inner products of :func:`_svec_xx`.
        """
        n = self.n
        parts: list[list[np.ndarray]] = [[], [], [], []]
        for V, tv in zip(Vl, tx):
            Pv = np.hstack([P for P, _ in tv])
            Qv = np.hstack([Q for _, Q in tv])
            nq = len(tv)
            VPv, VQv = V @ Pv, V @ Qv
            QVP = (Qv.T @ VPv).reshape(nq, n, nq, n)  # [q,j,r,k]
            QVQ = (Qv.T @ VQv).reshape(nq, n, nq, n)  # [q,j,r,l]
            PVP = (Pv.T @ VPv).reshape(nq, n, nq, n)  # [r,k,q,i]
            parts[0].append(QVP.transpose(1, 3, 0, 2).reshape(n, n, nq * nq))  # [j,k,(q,r)]
            parts[1].append(QVP.transpose(3, 1, 2, 0).reshape(n, n, nq * nq))  # [i,l,(q,r)] = (Q_r'VP_q)[l,i]
            parts[2].append(QVQ.transpose(1, 3, 0, 2).reshape(n, n, nq * nq))  # [j,l,(q,r)]
            parts[3].append(PVP.transpose(3, 1, 2, 0).reshape(n, n, nq * nq))  # [i,k,(q,r)] = (P_r'VP_q)[k,i]
        zero = np.zeros((n, n, 1))
        parts[0].append(VX[:, :, None])
        parts[1].append(0.5 * VX.T[:, :, None])
        parts[2].append(zero)
        parts[3].append(zero)
        return tuple(np.ascontiguousarray(np.concatenate(q, axis=2)) for q in parts)

    def _schur_vec(self, Vs: list[np.ndarray], lam: float) -> np.ndarray:
        """The former assembly: the X-X block in vec coordinates (n^2 x n^2), then reduced to svec."""
        n, m, nX = self.n, self.m, self.nX
        nn = n * n
        terms = [self._terms(d, lam) for d in range(self.p)]
        tx = [tt[0] for tt in terms]
        tm = [tt[1] for tt in terms]
        Vl = Vs[: self.p]
        HXX = self._pair(Vl, tx, tx, n, n, n, n)
        # X block: G_X(x) = X -> tr(V X V Y) = sum X_ij V_jk Y_kl V_li.
        VX = Vs[self.p]
        HXX += np.multiply.outer(VX, VX).transpose(3, 0, 1, 2).reshape(nn, nn)
        # reduce X coordinates to svec
        r1, r2, off = self._r1, self._r2, self._off
        Hx = HXX[r1] + off[:, None] * HXX[r2]
        Hx = Hx[:, r1] + Hx[:, r2] * off[None, :]
        H = np.empty((self.nv, self.nv))
        H[:nX, :nX] = Hx
        return self._assemble(H, Vs, lam, tx, tm)

    def _assemble(self, H: np.ndarray, Vs: list[np.ndarray], lam: float, tx, tm) -> np.ndarray:
        """Complete H (nv x nv) whose svec X-X block is filled (without the trace term): the trace,
        X-M, M-M and t parts, in place."""
        n, m, nX = self.n, self.m, self.nX
        Vl = Vs[: self.p]
        r1, r2, off = self._r1, self._r2, self._off
        # trace block: G_tr(x) = -tr X, a rank-one term v^2 g g' on the diagonal entries of svec X
        dg = np.flatnonzero(r1 == r2)
        H[np.ix_(dg, dg)] += float(Vs[self.p + 1][0, 0]) ** 2
        HXM = self._pair(Vl, tx, tm, n, n, m, n)
        HMM = self._pair(Vl, tm, tm, m, n, m, n)
        Hxm = HXM[r1] + off[:, None] * HXM[r2]
        H[:nX, nX:-1] = Hxm
        H[nX:-1, :nX] = Hxm.T
        H[nX:-1, nX:-1] = HMM
        # t column: G_t = I in the L blocks -> h(t, y) = <V^2, G(y)>
        V2 = [V @ V for V in Vl] + [np.zeros((n, n)), np.zeros((1, 1))]
        ht = self._adjoint(V2, lam)
        H[:, -1] = ht
        H[-1, :] = ht
        return H

    # -- the solver ----------------------------------------------------------------
    def solve(self, lam: float) -> IPMResult:
        """Maximise the margin t at this lam.

        Parameters
        ----------
        lam : float
            exp(-2 theta T), in (0, 1].
        """
        return _MarginAtLam(self, lam)._predictor_corrector(IPM_ABSTOL, IPM_RELTOL, IPM_MAXITERS)


class _MarginAtLam(_PredictorCorrector):
    """:class:`MarginSDP` at one lam, as the parts of :class:`_PredictorCorrector`.

    In its conic form ``S = h - G(x)``: the skeleton's ``A`` is ``-G``, its stacks the p margin blocks
    (2n x 2n), ``I - X`` (n x n) and ``tr X - TRACE_FLOOR`` (1 x 1), one array each.
    """

    #: Shifted Cholesky retries of H before the eigenvalue floor (:func:`_factor_schur`).
    _schur_shift_tries = SCHUR_SHIFT_TRIES

    def __init__(self, sdp: MarginSDP, lam: float):
        self.sdp, self.lam = sdp, lam
        self.nv = sdp.nv
        self._unpack = sdp._unpack

    def _start(self) -> tuple[np.ndarray, list[np.ndarray], float]:
        """Strictly feasible on both sides: X = X_START I, M = 0, t 1 below the margin blocks' smallest
        eigenvalue; Z_d = diag(a I, b I) with sum_d tr Z_d = 1 and Z_X, Z_tr making G*(Z) = -c."""
        sdp, lam = self.sdp, self.lam
        n, p = sdp.n, sdp.p
        x = np.zeros(sdp.nv)
        x[: sdp.nX] = X_START * np.eye(n)[sdp.iu]
        Ss = sdp._slacks(x, lam)
        x[-1] = min(np.linalg.eigvalsh(S)[0] for S in Ss[:p]) - 1.0
        a = b = 1.0 / (2.0 * n * p)
        Zs = [np.diag(np.r_[np.full(n, a), np.full(n, b)]) for _ in range(p)]
        ztr = p * (lam * a + b)
        Zs.append((p * (lam * a + b) + ztr) * np.eye(n))
        Zs.append(np.array([[ztr]]))
        return x, Zs, p * 2 * n + n + 1

    def _slacks(self, x: np.ndarray) -> list[np.ndarray]:
        return self.sdp._slacks(x, self.lam)

    def _linear(self, dx: np.ndarray) -> list[np.ndarray]:
        """-G(dx), formed as ``S(dx) - h`` (the constants I and -TRACE_FLOOR added and taken off again:
        the rounding this solver's iterates have always had)."""
        p = self.sdp.p
        dS = self.sdp._slacks(dx, self.lam)
        dS[p] = dS[p] - np.eye(self.sdp.n)
        dS[p + 1] = dS[p + 1] + TRACE_FLOOR
        return dS

    def _adjoint(self, Zs: list[np.ndarray]) -> np.ndarray:
        return -self.sdp._adjoint(Zs, self.lam)  # (-G)*; r - G*(Z) is r + (-G*(Z)) exactly

    def _schur(self, Vs: list[np.ndarray]) -> np.ndarray:
        return self.sdp._schur(Vs, self.lam)

    def _inner(self, Ss: list[np.ndarray], Zs: list[np.ndarray]) -> float:
        return float(sum(np.vdot(S, Z) for S, Z in zip(Ss, Zs)))

    def _total(self, Ys: list[np.ndarray]) -> float:
        return sum(float(np.sum(Y)) for Y in Ys)

    def _diag(self, values: list[np.ndarray]) -> list[np.ndarray]:
        return [np.diag(v) for v in values]

    def _nt_columns(self, LzU: np.ndarray, lv: np.ndarray) -> np.ndarray:
        return LzU * (1.0 / np.sqrt(lv))[None, :]


# ==========================================================================
# General block LMIs in (X, M) with a common margin (the deployable design)
# ==========================================================================


@dataclass(frozen=True)
class LMIBlock:
    """One symmetric block ``S(X, M, t) = C + sum (P X Q' + Q X P') + sum (P M Q' + Q M' P') - t I``.

    Attributes
    ----------
    C : ndarray, shape (k, k)
        Constant part (symmetric).
    x_terms, m_terms : tuple of (P, Q)
        P (k, n) and Q (k, n) for X terms; P (k, m), Q (k, n) for M terms.
    margin : bool
        Whether the common margin t is subtracted (``- t I``); a block without
        it (a normalisation such as ``X <= c I``) must hold strictly at the
        starting point.
    multiplicity : int
        How many identical copies of the block this one stands for.  The copies
        of a block have the same slack and, from the same start, the same dual
        iterate at every step, so the method with one copy weighted by the
        count (in the dual residual, the Schur complement, the duality gap and
        the barrier parameter) takes the steps of the method with every copy,
        in exact arithmetic; the problem is the same, at the cost of one copy.
    """

    C: np.ndarray
    x_terms: tuple
    m_terms: tuple
    margin: bool = True
    multiplicity: int = 1

    @property
    def size(self) -> int:
        return int(self.C.shape[0])


class _BlockGroup:
    """The blocks of one size, with their (P, Q) terms stacked for batched products.

    A block with fewer terms than the group's most gets zero terms (their
    products are exact zeros), so that every linear-map and adjoint product
    of the group is one batched matmul instead of a Python loop over blocks.
    """

    def __init__(self, index: list[int], blocks: list[LMIBlock], n: int, m: int):
        self.index = index
        G, k = len(blocks), blocks[0].size
        self.G, self.k = G, k
        tx = max(len(b.x_terms) for b in blocks)
        tm = max(len(b.m_terms) for b in blocks)
        self.C = np.stack([b.C for b in blocks])
        self.Px, self.Qx = np.zeros((G, tx, k, n)), np.zeros((G, tx, k, n))
        self.Pm, self.Qm = np.zeros((G, tm, k, m)), np.zeros((G, tm, k, n))
        for g, b in enumerate(blocks):
            for t, (P, Q) in enumerate(b.x_terms):
                self.Px[g, t], self.Qx[g, t] = P, Q
            for t, (P, Q) in enumerate(b.m_terms):
                self.Pm[g, t], self.Qm[g, t] = P, Q
        self.PxT, self.QxT = np.swapaxes(self.Px, 2, 3).copy(), np.swapaxes(self.Qx, 2, 3).copy()
        self.PmT, self.QmT = np.swapaxes(self.Pm, 2, 3).copy(), np.swapaxes(self.Qm, 2, 3).copy()
        self.x_rows, self.m_rows = _selector_rows(self.Qx), _selector_rows(self.Qm)
        self.margin = np.array([1.0 if b.margin else 0.0 for b in blocks])
        #: The blocks' multiplicities (:class:`LMIBlock`), or None when every one is 1 (then every sum
        #: over the group's blocks is formed exactly as without multiplicities).
        w = np.array([float(b.multiplicity) for b in blocks])
        self.weight = w if np.any(w != 1.0) else None
        self.count = float(np.sum(w))
        self.diag = np.arange(k)
        # the terms side by side per block (P_1 .. P_t): (G, k, t n) and (G, k, t m), for the Schur complement
        # (and, where every Q is a selector, the rows it picks, in the stacked order)
        self.x_stacked = (self.Px.transpose(0, 2, 1, 3).reshape(G, k, tx * n),
                          self.Qx.transpose(0, 2, 1, 3).reshape(G, k, tx * n), tx,
                          None if self.x_rows is None or not tx else np.concatenate(self.x_rows))
        self.m_stacked = (self.Pm.transpose(0, 2, 1, 3).reshape(G, k, tm * m),
                          self.Qm.transpose(0, 2, 1, 3).reshape(G, k, tm * n), tm,
                          None if self.m_rows is None or not tm else np.concatenate(self.m_rows))

    def linear(self, X: np.ndarray, M: np.ndarray, t: float) -> np.ndarray:
        """A(x) of every block of the group, (G, k, k)."""
        K = np.zeros((self.G, self.k, self.k))
        if self.Px.shape[1]:
            K += _times_qt(self.Px @ X, self.QxT, self.x_rows, self.k).sum(axis=1)
        if self.Pm.shape[1]:
            K += _times_qt(self.Pm @ M, self.QmT, self.m_rows, self.k).sum(axis=1)
        S = K + np.swapaxes(K, 1, 2)
        S[:, self.diag, self.diag] -= t * self.margin[:, None]
        return S

    def adjoint(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """The group's share of A*(Z): (gX, gM, gt), each block counted with its multiplicity."""
        if self.weight is not None:
            Z = Z * self.weight[:, None, None]
        Zb = Z[:, None]
        gX = 2.0 * _times_q(self.PxT @ Zb, self.Qx, self.x_rows).sum(axis=(0, 1)) if self.Px.shape[1] else 0.0
        gM = 2.0 * _times_q(self.PmT @ Zb, self.Qm, self.m_rows).sum(axis=(0, 1)) if self.Pm.shape[1] else 0.0
        gt = -float(self.margin @ np.trace(Z, axis1=1, axis2=2))
        return gX, gM, gt

    def inner(self, S: np.ndarray, Z: np.ndarray) -> float:
        """The sum over the group's blocks of multiplicity * <S_b, Z_b>."""
        if self.weight is None:
            return float(np.vdot(S, Z))
        return float(self.weight @ np.einsum("gij,gij->g", S, Z))

    def total(self, Y: np.ndarray) -> float:
        """The sum over the group's blocks of multiplicity * (the sum of Y_b's entries)."""
        if self.weight is None:
            return float(np.sum(Y))
        return float(self.weight @ Y.sum(axis=(1, 2)))

    def eye(self, scale: np.ndarray | float = 1.0) -> np.ndarray:
        """(G, k, k) with ``scale`` (per block and diagonal entry, or a number) on the diagonals."""
        D = np.zeros((self.G, self.k, self.k))
        D[:, self.diag, self.diag] = scale
        return D


def _selector_rows(Q: np.ndarray) -> list[np.ndarray] | None:
    """Per term t of a group's stacked Q (G, t, k, c): the row of the single 1 in each column of Q_t, if
    Q_t is the same for every block of the group and every column of it is a column of the identity
    (no row used twice); else None.

    Every Q of the deployable blocks is such a selector (it places X or M in a block row).  A product
    with a selector only copies entries: each output entry is one entry times 1 plus exact zeros, so
    :func:`_times_qt` and :func:`_times_q` copy them instead, with the same result bit for bit.
    """
    G, tq, k, c = Q.shape
    rows = []
    for t in range(tq):
        Qt = Q[0, t]
        if not np.all(Q[:, t] == Qt[None]):
            return None
        r = np.argmax(Qt != 0.0, axis=0)
        if not (np.array_equal(Qt[r, np.arange(c)], np.ones(c)) and np.count_nonzero(Qt) == c
                and len(np.unique(r)) == c):
            return None
        rows.append(r)
    return rows


def _times_qt(Y: np.ndarray, QT: np.ndarray, rows: list[np.ndarray] | None, k: int) -> np.ndarray:
    """``Y @ QT`` for Y (G, t, k, c) and the stacked Q' (G, t, c, k): a copy into Q's rows for selectors."""
    if rows is None:
        return Y @ QT
    out = np.zeros(Y.shape[:-1] + (k,))
    for t, r in enumerate(rows):
        out[:, t][:, :, r] = Y[:, t]
    return out


def _times_q(Y: np.ndarray, Q: np.ndarray, rows: list[np.ndarray] | None) -> np.ndarray:
    """``Y @ Q`` for Y (G, t, c', k) and the stacked Q (G, t, k, c): Q's rows of Y's columns for selectors."""
    if rows is None:
        return Y @ Q
    return np.stack([Y[:, t][:, :, r] for t, r in enumerate(rows)], axis=1)


def _merge_terms(terms: tuple) -> tuple:
    """The same linear map with the terms that share a Q summed: ``sum_p (P_p Y Q' + Q Y P_p')`` is
    ``(sum_p P_p) Y Q' + Q Y (sum_p P_p)'``.  Fewer terms make every product of the solve cheaper (the
    Schur complement's cost grows with the square of a block's term count)."""
    merged: list[list] = []
    for P, Q in terms:
        for entry in merged:
            if entry[1].shape == Q.shape and np.array_equal(entry[1], Q):
                entry[0] = entry[0] + P
                break
        else:
            merged.append([np.asarray(P, dtype=float), Q])
    return tuple((P, Q) for P, Q in merged)


class BlockSDP(_XMVariables, _PredictorCorrector):
    """maximise t s.t. every :class:`LMIBlock` is positive semidefinite.

    The same Nesterov-Todd predictor-corrector as :class:`MarginSDP`
    (:class:`_PredictorCorrector`: strictly feasible primal iterates by
    construction, the Schur complement assembled from the (P, Q) terms of
    each block), for any list of blocks affine in a symmetric X (n x n), a
    general M (m x n) and the margin t.  The dual
    start is not feasible: its residual is driven to zero by the Newton steps
    (as in CVXOPT's conelp).  Blocks of one size are held as one stack
    (:class:`_BlockGroup`): the scaling, the step length, the linear map and
    its adjoint are batched over each stack.

    Parameters
    ----------
    n, m : int
        Sizes of X and M.
    blocks : list of LMIBlock
    x_start : float
        Primal start X = x_start I, M = 0 (t then set below every block's
        smallest eigenvalue).  Every block without margin must be strictly
        feasible there.
    """

    def __init__(self, n: int, m: int, blocks: list[LMIBlock], x_start: float = 1.0):
        self._init_variables(n, m)
        self.blocks = list(blocks)
        self.x_start = float(x_start)
        sizes: dict[int, list[int]] = {}
        for i, b in enumerate(self.blocks):
            sizes.setdefault(b.size, []).append(i)
        merged = [LMIBlock(b.C, _merge_terms(b.x_terms), _merge_terms(b.m_terms), b.margin, b.multiplicity)
                  for b in self.blocks]
        self.groups = [_BlockGroup(idx, [merged[i] for i in idx], n, m) for idx in sizes.values()]

    @staticmethod
    def _pair_groups(Vs, sv, sw, rv, cv, rw, cw, weights=None) -> np.ndarray:
        """:meth:`MarginSDP._pair` batched over the blocks of each group.

        ``Vs``: one (G, k, k) stack per group; ``sv``, ``sw``: per group the
        terms side by side, (P (G, k, t r), Q (G, k, t c), t, the rows Q selects
        or None).  A product with a selector Q is the copy of the rows or columns
        it selects (:func:`_selector_rows`: the same bits).  Every block's
        products are those of the per-block formula; the sum over blocks and
        term pairs is one matrix product over all groups.  ``weights``: per
        group the blocks' multiplicities (None: all 1), applied to the left
        factor of each block's products.
        """
        A1, B1, A2, B2 = [], [], [], []
        same = sv is sw  # a diagonal block of H (X-X, M-M): V P_w is V P_v and Q_w' V P_v is Q_v' V P_w
        weights = [None] * len(Vs) if weights is None else weights
        for V, (Pv, Qv, nq, Rv), (Pw, Qw, nr, Rw), wg in zip(Vs, sv, sw, weights):
            if nq == 0 or nr == 0:
                continue
            G = V.shape[0]
            VPv = V @ Pv
            VPw = VPv if same else V @ Pw
            PwT = np.swapaxes(Pw, 1, 2)
            if Rv is not None and Rw is not None:
                QvVPw_ = VPw[:, Rv]
                QwVPv_ = QvVPw_ if same else VPv[:, Rw]
                QvVQw_ = V[:, Rv][:, :, Rw]
            else:
                VQw = V @ Qw
                QvT, QwT = np.swapaxes(Qv, 1, 2), np.swapaxes(Qw, 1, 2)
                QvVPw_ = QvT @ VPw
                QwVPv_ = QvVPw_ if same else QwT @ VPv
                QvVQw_ = QvT @ VQw
            QvVPw = QvVPw_.reshape(G, nq, cv, nr, rw)
            QwVPv = QwVPv_.reshape(G, nr, cw, nq, rv)
            QvVQw = QvVQw_.reshape(G, nq, cv, nr, cw)
            PwVPv = (PwT @ VPv).reshape(G, nr, rw, nq, rv)
            if wg is not None:  # the left factors only (QwVPv may share QvVPw_'s memory)
                QvVPw = QvVPw * wg[:, None, None, None, None]
                QvVQw = QvVQw * wg[:, None, None, None, None]
            A1.append(QvVPw.transpose(2, 4, 0, 1, 3).reshape(cv * rw, G * nq * nr))
            B1.append(QwVPv.transpose(0, 3, 1, 2, 4).reshape(G * nq * nr, cw * rv))
            A2.append(QvVQw.transpose(2, 4, 0, 1, 3).reshape(cv * cw, G * nq * nr))
            B2.append(PwVPv.transpose(0, 3, 1, 2, 4).reshape(G * nq * nr, rw * rv))
        if not A1:
            return np.zeros((rv * cv, rw * cw))
        C1 = (np.hstack(A1) @ np.vstack(B1)).reshape(cv, rw, cw, rv)
        C2 = (np.hstack(A2) @ np.vstack(B2)).reshape(cv, cw, rw, rv)
        H = C1.transpose(3, 0, 1, 2) + C2.transpose(3, 0, 2, 1)
        return 2.0 * H.reshape(rv * cv, rw * cw)

    def _linear(self, x: np.ndarray) -> list[np.ndarray]:
        """The linear part A(x) of every block (no constant), one (G, k, k) stack per group."""
        X, M, t = self._unpack(x)
        return [g.linear(X, M, t) for g in self.groups]

    def _slacks(self, x: np.ndarray) -> list[np.ndarray]:
        return [g.C + L for g, L in zip(self.groups, self._linear(x))]

    def slacks(self, x: np.ndarray) -> list[np.ndarray]:
        """S_b = C_b + A_b(x) of every block, in the order of ``blocks``."""
        out: list = [None] * len(self.blocks)
        for g, S in zip(self.groups, self._slacks(x)):
            for j, i in enumerate(g.index):
                out[i] = S[j]
        return out

    def _adjoint(self, Zs: list[np.ndarray]) -> np.ndarray:
        """A*(Z) in x coordinates (A the linear part, S = C + A(x)); Z one stack per group."""
        gX = np.zeros((self.n, self.n))
        gM = np.zeros((self.m, self.n))
        gt = 0.0
        for g, Z in zip(self.groups, Zs):
            x_, m_, t_ = g.adjoint(Z)
            gX += x_
            gM += m_
            gt += t_
        return np.concatenate([self._svec_grad(gX), gM.ravel(), [gt]])

    def _schur(self, Vs: list[np.ndarray]) -> np.ndarray:
        """The Schur complement H for the scalings V (one (G, k, k) stack per group)."""
        n, m, nX = self.n, self.m, self.nX
        xs = [g.x_stacked for g in self.groups]
        ms = [g.m_stacked for g in self.groups]
        ws = [g.weight for g in self.groups]
        HXX = self._pair_groups(Vs, xs, xs, n, n, n, n, ws)
        HXM = self._pair_groups(Vs, xs, ms, n, n, m, n, ws)
        HMM = self._pair_groups(Vs, ms, ms, m, n, m, n, ws)
        r1, r2, off = self._r1, self._r2, self._off
        Hx = HXX[r1] + off[:, None] * HXX[r2]
        Hx = Hx[:, r1] + Hx[:, r2] * off[None, :]
        Hxm = HXM[r1] + off[:, None] * HXM[r2]
        H = np.empty((self.nv, self.nv))
        H[:nX, :nX] = Hx
        H[:nX, nX:-1] = Hxm
        H[nX:-1, :nX] = Hxm.T
        H[nX:-1, nX:-1] = HMM
        # t: A_t = -I on margin blocks -> H(t, y) = <V (-I) V, A(y)> = A*(-V^2)
        ht = self._adjoint([-(V @ V) * g.margin[:, None, None] for g, V in zip(self.groups, Vs)])
        H[:, -1] = ht
        H[-1, :] = ht
        return H

    def solve(self, abstol: float = IPM_ABSTOL, reltol: float = IPM_RELTOL, maxiters: int = IPM_MAXITERS,
              decide: bool = False, stop_infeasible: bool = False) -> IPMResult:
        """Maximise the common margin t (feasible iff t* > 0).

        With ``decide`` the solve stops as soon as the sign of t* is settled
        well enough for a feasibility search: status ``"feasible"`` once the
        iterate's own margin is positive and at least the remaining gap (the
        point is strictly feasible by construction, and at least half as
        central as the optimum could be); status ``"infeasible"`` once the
        dual residual is small and ``t + gap < 0`` (the dual bound on t*).
        Neither verdict is trusted downstream: a "feasible" point is checked
        independently, and an "infeasible" one only makes a search conservative.

        ``stop_infeasible`` takes only the "infeasible" verdict: a problem it
        does not settle as infeasible is solved to the tolerances, along the
        same iterates as without it (the test reads the iterate, it does not
        change it).
        """
        return self._predictor_corrector(abstol, reltol, maxiters, decide, stop_infeasible)

    # -- the parts of the predictor-corrector (_PredictorCorrector) -------------------------------
    #: A failed Cholesky of H goes straight to the eigenvalue floor.
    _schur_shift_tries = 0

    def _start(self) -> tuple[np.ndarray, list[np.ndarray], float]:
        """X = x_start I, M = 0, t 1 below the smallest eigenvalue of the margin blocks; Z = I / (the
        number of margin rows, with multiplicities); nu, the rows of every block."""
        n, groups = self.n, self.groups
        x = np.zeros(self.nv)
        x[: self.nX] = self.x_start * np.eye(n)[self.iu]
        Ss = self._slacks(x)
        x[-1] = min(float(np.min(np.linalg.eigvalsh(S)[:, 0][g.margin > 0]))
                    for S, g in zip(Ss, groups) if np.any(g.margin > 0)) - 1.0
        total = sum(g.k * float(np.sum(g.margin if g.weight is None else g.margin * g.weight)) for g in groups)
        Zs = [g.eye(1.0 / total) for g in groups]
        nu = sum(g.count * g.k for g in groups)
        return x, Zs, nu

    def _inner(self, Ss: list[np.ndarray], Zs: list[np.ndarray]) -> float:
        return float(sum(g.inner(S, Z) for g, S, Z in zip(self.groups, Ss, Zs)))

    def _total(self, Ys: list[np.ndarray]) -> float:
        return sum(g.total(Y) for g, Y in zip(self.groups, Ys))

    def _diag(self, values: list[np.ndarray]) -> list[np.ndarray]:
        return [g.eye(v) for g, v in zip(self.groups, values)]

    def _nt_columns(self, LzU: np.ndarray, lv: np.ndarray) -> np.ndarray:
        return LzU / np.sqrt(lv)[:, None, :]
