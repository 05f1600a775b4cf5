"""Compiled per-step arithmetic of the closed-loop simulation (numba).

:func:`fast_steps` advances a batch of runs over consecutive fast (T0)
steps with a given applied reference per step: sensor outputs with noise,
the local controllers (``e = r - y``, output saturated and held for T0), the
plant (nonlinear: classical RK4 substeps of
:func:`maglevctl.plant.nonlinear.derivative`; linear: the ZOH step), the fall
test and the running peak / final-window statistics.  It is the per-step
body of :func:`maglevctl.simulate.engine.run_batch` (``engine="numpy"`` keeps
the array-at-a-time original as the reference); the random draws, the remote
level and the network policy stay in the engine, which computes the applied
reference of each step before calling this.

Why this is fast: the loops are the numpy path's, written out with the run
axis innermost, so there is no per-call cost (numpy pays ~1 us on each of
~30 small array operations per RK4 substep, and allocates each result),
every intermediate of a batch stays in the L1 cache, and LLVM vectorises
the run loop (several runs per SIMD instruction, the divisions pipelined).
A per-run scalar loop (every run's state in registers) was measured first
and was 5x slower: its chains of dependent divisions left the units idle.  Every expression
is evaluated in the same order as the numpy path and without ``fastmath``
(no reassociation, no fused multiply-add); the only change is multiplying
by precomputed reciprocals of the inductances and inertias, so the results
agree with the numpy path to rounding, and a run's numbers still do not
depend on its batch (every operation is elementwise over runs).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def _deriv(x, v, J, g0, I0, kf, P0, R, inv_L, Q, w, inv_MM, pbuf, tmp, out):  # pragma: no cover - compiled
    # plant.nonlinear.derivative with the same expressions in the same order,
    # except that 1/L and 1/MM are multiplied (precomputed per batch): a
    # division costs ~8 multiplications' throughput and these two were 2/3 of
    # the kernel's divisions; the result differs by rounding only.  The run
    # axis is the innermost loop everywhere so that LLVM vectorises it.
    n, nq = J.shape
    K = x.shape[1]
    for i in range(n):
        for col in range(K):
            tmp[col] = J[i, 0] * x[n, col]
        for c in range(1, nq):
            for col in range(K):
                tmp[col] = tmp[col] + J[i, c] * x[n + 2 * c, col]
        for col in range(K):
            gap = g0[i, col] + tmp[col]
            cur = I0[i, col] + x[i, col]
            pbuf[i, col] = P0[i, col] - kf[i, col] * (cur * cur) / (gap * gap)
        for col in range(K):
            tmp[col] = J[i, 0] * x[n + 1, col]
        for c in range(1, nq):
            for col in range(K):
                tmp[col] = tmp[col] + J[i, c] * x[n + 1 + 2 * c, col]
        for col in range(K):
            out[i, col] = (v[i, col] - R[i, col] * x[i, col] - Q[i, col] * tmp[col]) * inv_L[i, col]
    for c in range(nq):
        for col in range(K):
            tmp[col] = J[0, c] * pbuf[0, col]
        for i in range(1, n):
            for col in range(K):
                tmp[col] = tmp[col] + J[i, c] * pbuf[i, col]
        for col in range(K):
            out[n + 2 * c, col] = x[n + 1 + 2 * c, col]
            out[n + 1 + 2 * c, col] = (tmp[col] + w[c, col]) * inv_MM[c, col]


@njit(cache=True, error_model="numpy")
def _deriv3(x, v, J, g0, I0, kf, P0, R, inv_L, Q, w, inv_MM, f, out):  # pragma: no cover - compiled
    # _deriv for a rigid platform (n_q = 3, any n): the same sums in the same
    # order, fused so that each actuator is one pass over the runs (n + 1
    # vectorised loops instead of ~12 n) with the running force sums f (3, K).
    n = J.shape[0]
    K = x.shape[1]
    for i in range(n):
        j0, j1, j2 = J[i, 0], J[i, 1], J[i, 2]
        for col in range(K):
            gap = g0[i, col] + (j0 * x[n, col] + j1 * x[n + 2, col] + j2 * x[n + 4, col])
            cur = I0[i, col] + x[i, col]
            p = P0[i, col] - kf[i, col] * (cur * cur) / (gap * gap)
            if i == 0:
                f[0, col] = j0 * p
                f[1, col] = j1 * p
                f[2, col] = j2 * p
            else:
                f[0, col] = f[0, col] + j0 * p
                f[1, col] = f[1, col] + j1 * p
                f[2, col] = f[2, col] + j2 * p
            d = j0 * x[n + 1, col] + j1 * x[n + 3, col] + j2 * x[n + 5, col]
            out[i, col] = (v[i, col] - R[i, col] * x[i, col] - Q[i, col] * d) * inv_L[i, col]
    for col in range(K):
        out[n, col] = x[n + 1, col]
        out[n + 1, col] = (f[0, col] + w[0, col]) * inv_MM[0, col]
        out[n + 2, col] = x[n + 3, col]
        out[n + 3, col] = (f[1, col] + w[1, col]) * inv_MM[1, col]
        out[n + 4, col] = x[n + 5, col]
        out[n + 5, col] = (f[2, col] + w[2, col]) * inv_MM[2, col]


@njit(cache=True, error_model="numpy")
def _axpy(x, a, k, out):  # pragma: no cover - compiled
    # out = x + a k over the flattened (C-order) arrays: one loop, vectorised
    xf, kf, of = x.reshape(-1), k.reshape(-1), out.reshape(-1)
    for t in range(xf.shape[0]):
        of[t] = xf[t] + a * kf[t]


@njit(cache=True, error_model="numpy")
def _matvec_into(M, x, out):  # pragma: no cover - compiled
    # engine._matvec: out = M[:, 0] x[0] + M[:, 1] x[1] + ... in this order
    n_out, n_in = M.shape
    K = x.shape[1]
    for a in range(n_out):
        if n_in == 0:
            for col in range(K):
                out[a, col] = 0.0
            continue
        for col in range(K):
            out[a, col] = M[a, 0] * x[0, col]
        for b in range(1, n_in):
            for col in range(K):
                out[a, col] = out[a, col] + M[a, b] * x[b, col]


@njit(cache=True, error_model="numpy")
def _gaps(linear, J, Cl, K3, x, out):  # pragma: no cover - compiled
    # gap deviations dz (n, K): J q (nonlinear) or C x / K3 (linear)
    n = K3.shape[0]
    K = x.shape[1]
    if linear:
        _matvec_into(Cl, x, out)
        for i in range(n):
            for col in range(K):
                out[i, col] = out[i, col] / K3[i, col]
    else:
        nq = J.shape[1]
        for i in range(n):
            for col in range(K):
                out[i, col] = J[i, 0] * x[n, col]
            for c in range(1, nq):
                for col in range(K):
                    out[i, col] = out[i, col] + J[i, c] * x[n + 2 * c, col]


@njit(cache=True, error_model="numpy", nogil=True)
def fast_steps(j0, j1, r_seq, noise, x, xc, alive, fall_time, z_abs_max, z_sum, v_last,
               linear, J, g0, I0, kf, P0, R, inv_L, Q, K3, lim, fall_gap, inv_MM_free, inv_MM_load, w_load,
               Ad, Bd, Ed, Cl, cA, cB, cC, cD, aw, use_aw, h, substeps, load_step, load_end, final_from, T0, keep,
               tr_states, tr_y, tr_v, tr_r):  # pragma: no cover - compiled
    """Advance fast steps ``j0 <= j < j1`` of every run in place.

    Array layouts follow the engine (trailing run axis K, C order): ``x``
    (n_x, K), ``xc`` (n_c, K), ``alive`` (K,), ``v_last`` (n, K) the last applied v (written), ``r_seq`` (j1 - j0, n, K)
    applied references, ``noise`` (n_steps, n, K), per-run plant parameters
    (n, K) / (n_q, K) with the reciprocals ``inv_L = 1 / L`` and ``inv_MM_* =
    1 / MM`` (unloaded / loaded generalised inertia); the linear plant's ``Ad, Bd, Ed, Cl`` and the local
    bank ``cA, cB, cC, cD`` are shared by all runs; ``load_end``: the load is lifted off at this
    step (past the run: never); ``use_aw``: add the anti-windup term
    ``aw[:, i] (v_sat_i - v_i)`` (``aw`` (n_c, n), block-diagonal like the bank) to the controller
    state of a run whose output i saturated in the step (domain/controllers.LocalControllerState).  ``keep``: write the
    traces ``tr_*`` (time axis first, as in the engine).  A fallen run keeps
    being stepped with its plant state frozen, exactly as in the numpy loop.
    """
    nx, K = x.shape
    n = K3.shape[0]
    nc = xc.shape[0]
    nw = w_load.shape[0]
    zc = n
    xn = np.empty((nx, K))
    xt = np.empty((nx, K))
    k1 = np.empty((nx, K))
    k2 = np.empty((nx, K))
    k3 = np.empty((nx, K))
    k4 = np.empty((nx, K))
    pbuf = np.empty((max(n, 3), K))  # (P0 - pull) per actuator, or the force sums of _deriv3
    tmp = np.empty(K)
    xcn = np.empty((nc, K))
    dz = np.empty((n, K))
    y = np.empty((n, K))
    e = np.empty((n, K))
    v = np.empty((n, K))
    u = np.empty((nx, K))
    w_zero = np.zeros((nw, K))
    out = np.empty(K, dtype=np.bool_)
    half = 0.5 * h
    sixth = h / 6.0
    for j in range(j0, j1):
        _gaps(linear, J, Cl, K3, x, dz)
        for i in range(n):
            for col in range(K):
                y[i, col] = K3[i, col] * dz[i, col] + noise[j, i, col]
                e[i, col] = r_seq[j - j0, i, col] - y[i, col]
        # local controllers: v = C xc + D e, xc+ = A xc + B e, then saturation
        _matvec_into(cC, xc, v)
        for i in range(n):
            for col in range(K):
                v[i, col] = v[i, col] + cD[i] * e[i, col]
        _matvec_into(cA, xc, xcn)
        _matvec_into(cB, e, xc)
        for a in range(nc):
            for col in range(K):
                xc[a, col] = xcn[a, col] + xc[a, col]
        for i in range(n):
            for col in range(K):
                lo = -lim[i, col]
                t = v[i, col]
                t = lo if t < lo else t  # np.maximum(v, -lim) for finite v
                t = lim[i, col] if t > lim[i, col] else t
                if use_aw and t != v[i, col]:
                    dv = t - v[i, col]
                    for a in range(nc):
                        xc[a, col] = xc[a, col] + aw[a, i] * dv
                v[i, col] = t
                v_last[i, col] = t
        loaded = j >= load_step and j < load_end
        if linear:
            _matvec_into(Ad, x, xn)
            _matvec_into(Bd, v, u)
            for a in range(nx):
                for col in range(K):
                    xn[a, col] = xn[a, col] + u[a, col]
            if loaded:
                _matvec_into(Ed, w_load, u)
                for a in range(nx):
                    for col in range(K):
                        xn[a, col] = xn[a, col] + u[a, col]
        else:
            inv_MM = inv_MM_load if loaded else inv_MM_free
            w = w_load if loaded else w_zero
            xn[:, :] = x
            rigid = J.shape[1] == 3
            xnf, k1f, k2f, k3f, k4f = xn.reshape(-1), k1.reshape(-1), k2.reshape(-1), k3.reshape(-1), k4.reshape(-1)
            for _ in range(substeps):
                if rigid:
                    _deriv3(xn, v, J, g0, I0, kf, P0, R, inv_L, Q, w, inv_MM, pbuf, k1)
                    _axpy(xn, half, k1, xt)
                    _deriv3(xt, v, J, g0, I0, kf, P0, R, inv_L, Q, w, inv_MM, pbuf, k2)
                    _axpy(xn, half, k2, xt)
                    _deriv3(xt, v, J, g0, I0, kf, P0, R, inv_L, Q, w, inv_MM, pbuf, k3)
                    _axpy(xn, h, k3, xt)
                    _deriv3(xt, v, J, g0, I0, kf, P0, R, inv_L, Q, w, inv_MM, pbuf, k4)
                else:
                    _deriv(xn, v, J, g0, I0, kf, P0, R, inv_L, Q, w, inv_MM, pbuf, tmp, k1)
                    _axpy(xn, half, k1, xt)
                    _deriv(xt, v, J, g0, I0, kf, P0, R, inv_L, Q, w, inv_MM, pbuf, tmp, k2)
                    _axpy(xn, half, k2, xt)
                    _deriv(xt, v, J, g0, I0, kf, P0, R, inv_L, Q, w, inv_MM, pbuf, tmp, k3)
                    _axpy(xn, h, k3, xt)
                    _deriv(xt, v, J, g0, I0, kf, P0, R, inv_L, Q, w, inv_MM, pbuf, tmp, k4)
                for t in range(xnf.shape[0]):
                    xnf[t] = xnf[t] + sixth * (k1f[t] + 2.0 * k2f[t] + 2.0 * k3f[t] + k4f[t])
        # fall test on the new gaps (NaN / inf count as a fall)
        _gaps(linear, J, Cl, K3, xn, dz)
        for col in range(K):
            out[col] = False
        for i in range(n):
            for col in range(K):
                out[col] = out[col] or not (abs(dz[i, col]) <= fall_gap[i, col])
        for col in range(K):
            if alive[col] and out[col]:
                fall_time[col] = (j + 1) * T0
            alive[col] = alive[col] and not out[col]
        for a in range(nx):
            for col in range(K):
                if alive[col]:
                    x[a, col] = xn[a, col]
        for col in range(K):
            if alive[col]:
                zabs = abs(x[zc, col])
                z_abs_max[col] = zabs if zabs > z_abs_max[col] else z_abs_max[col]
        if j + 1 > final_from:
            for col in range(K):
                z_sum[col] = z_sum[col] + x[zc, col]
        if keep:
            tr_states[j + 1, :, :] = x
            tr_y[j, :, :] = y
            tr_v[j, :, :] = v
            tr_r[j, :, :] = r_seq[j - j0]
