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

Why a per-run scalar loop: every run is independent, and its state (9 plant
plus ~12 controller numbers on the paper's rig) fits in registers, so the
time loop of one run runs without the per-call cost numpy pays on every
small array operation (about 30 of them per RK4 substep).  Every expression
is evaluated in the same order as the numpy path and without ``fastmath``
(no reassociation, no fused multiply-add), so the results agree with it to
rounding (in practice bit for bit) and a run's numbers do not depend on its
batch.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy", inline="always")
def _deriv(x, v, n, nq, J, g0, I0, kf, P0, R, Lc, Q, w, MM, out):  # pragma: no cover - compiled
    # Same expressions, same order as plant.nonlinear.derivative.
    for i in range(n):
        s = J[i, 0] * x[n]
        for c in range(1, nq):
            s = s + J[i, c] * x[n + 2 * c]
        gap = g0[i] + s
        cur = I0[i] + x[i]
        # the pull itself is not stored: (P0 - pull) goes straight into the force sum below
        out[n + 2 * nq + i] = P0[i] - kf[i] * (cur * cur) / (gap * gap)
        d = J[i, 0] * x[n + 1]
        for c in range(1, nq):
            d = d + J[i, c] * x[n + 1 + 2 * c]
        out[i] = (v[i] - R[i] * x[i] - Q[i] * d) / Lc[i]
    for c in range(nq):
        f = J[0, c] * out[n + 2 * nq]
        for i in range(1, n):
            f = f + J[i, c] * out[n + 2 * nq + i]
        f = f + w[c]
        out[n + 2 * c] = x[n + 1 + 2 * c]
        out[n + 1 + 2 * c] = f / MM[c]


@njit(cache=True, error_model="numpy")
def fast_steps(j0, j1, r_seq, noise, x, xc, alive, fall_time, z_abs_max, z_sum,
               linear, J, g0, I0, kf, P0, R, Lc, Q, K3, lim, fall_gap, MM_free, MM_load, w_load,
               Ad, Bd, Ed, Cl, cA, cB, cC, cD, h, substeps, load_step, final_from, T0, keep,
               tr_states, tr_y, tr_v, tr_r):  # pragma: no cover - compiled
    """Advance fast steps ``j0 <= j < j1`` of every run in place.

    Array layouts follow the engine (trailing run axis K): ``x`` (n_x, K),
    ``xc`` (n_c, K), ``r_seq`` (j1 - j0, n, K) applied references,
    ``noise`` (n_steps, n, K), per-run plant parameters (n, K) / (n_q, K),
    the linear plant's ``Ad, Bd, Ed, Cl`` and the local bank ``cA, cB, cC,
    cD`` shared by all runs.  ``keep``: write the traces ``tr_*`` (time axis
    first, as in the engine); a fallen run is then still stepped (its plant
    state frozen) so that its trace matches the numpy path up to the NaN
    mask; otherwise it is skipped.
    """
    nx, K = x.shape
    n = K3.shape[0]
    nq = (nx - n) // 2
    nc = xc.shape[0]
    nw = w_load.shape[0]
    xs = np.empty(nx)
    xn = np.empty(nx)
    xt = np.empty(nx)
    k1 = np.empty(nx + n)
    k2 = np.empty(nx + n)
    k3 = np.empty(nx + n)
    k4 = np.empty(nx + n)
    xcs = np.empty(nc)
    xcn = np.empty(nc)
    y = np.empty(n)
    e = np.empty(n)
    v = np.empty(n)
    dz = np.empty(n)
    w = np.empty(nw)
    MM = np.empty(nq)
    zero_w = np.zeros(nw)
    half = 0.5 * h
    sixth = h / 6.0
    for col in range(K):
        if not alive[col] and not keep:
            continue
        for a in range(nx):
            xs[a] = x[a, col]
        for a in range(nc):
            xcs[a] = xc[a, col]
        up = alive[col]
        zmax = z_abs_max[col]
        zs = z_sum[col]
        gcol = g0[:, col]
        icol = I0[:, col]
        kcol = kf[:, col]
        pcol = P0[:, col]
        rcol = R[:, col]
        lcol = Lc[:, col]
        qcol = Q[:, col]
        for j in range(j0, j1):
            # sensors
            if linear:
                for i in range(n):
                    s = Cl[i, 0] * xs[0]
                    for a in range(1, nx):
                        s = s + Cl[i, a] * xs[a]
                    dz[i] = s / K3[i, col]
            else:
                for i in range(n):
                    s = J[i, 0] * xs[n]
                    for c in range(1, nq):
                        s = s + J[i, c] * xs[n + 2 * c]
                    dz[i] = s
            for i in range(n):
                y[i] = K3[i, col] * dz[i] + noise[j, i, col]
                e[i] = r_seq[j - j0, i, col] - y[i]
            # local controllers: v = C xc + D e, xc+ = A xc + B e, then saturation
            for i in range(n):
                if nc > 0:
                    s = cC[i, 0] * xcs[0]
                    for a in range(1, nc):
                        s = s + cC[i, a] * xcs[a]
                else:
                    s = 0.0
                v[i] = s + cD[i] * e[i]
            for a in range(nc):
                s = cA[a, 0] * xcs[0]
                for b in range(1, nc):
                    s = s + cA[a, b] * xcs[b]
                t = cB[a, 0] * e[0]
                for i in range(1, n):
                    t = t + cB[a, i] * e[i]
                xcn[a] = s + t
            for a in range(nc):
                xcs[a] = xcn[a]
            for i in range(n):
                lo = -lim[i, col]
                v[i] = min(max(v[i], lo), lim[i, col])
            loaded = j >= load_step
            # plant
            if linear:
                for a in range(nx):
                    s = Ad[a, 0] * xs[0]
                    for b in range(1, nx):
                        s = s + Ad[a, b] * xs[b]
                    t = Bd[a, 0] * v[0]
                    for i in range(1, n):
                        t = t + Bd[a, i] * v[i]
                    xn[a] = s + t
                    if loaded:
                        u = Ed[a, 0] * w_load[0, col]
                        for c in range(1, nw):
                            u = u + Ed[a, c] * w_load[c, col]
                        xn[a] = xn[a] + u
            else:
                for c in range(nq):
                    MM[c] = MM_load[c, col] if loaded else MM_free[c, col]
                    w[c] = w_load[c, col] if loaded else zero_w[c]
                for a in range(nx):
                    xn[a] = xs[a]
                for _ in range(substeps):
                    _deriv(xn, v, n, nq, J, gcol, icol, kcol, pcol, rcol, lcol, qcol, w, MM, k1)
                    for a in range(nx):
                        xt[a] = xn[a] + half * k1[a]
                    _deriv(xt, v, n, nq, J, gcol, icol, kcol, pcol, rcol, lcol, qcol, w, MM, k2)
                    for a in range(nx):
                        xt[a] = xn[a] + half * k2[a]
                    _deriv(xt, v, n, nq, J, gcol, icol, kcol, pcol, rcol, lcol, qcol, w, MM, k3)
                    for a in range(nx):
                        xt[a] = xn[a] + h * k3[a]
                    _deriv(xt, v, n, nq, J, gcol, icol, kcol, pcol, rcol, lcol, qcol, w, MM, k4)
                    for a in range(nx):
                        xn[a] = xn[a] + sixth * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])
            # fall test on the new gaps (NaN / inf count as a fall)
            out = False
            for i in range(n):
                if linear:
                    s = Cl[i, 0] * xn[0]
                    for a in range(1, nx):
                        s = s + Cl[i, a] * xn[a]
                    d = s / K3[i, col]
                else:
                    s = J[i, 0] * xn[n]
                    for c in range(1, nq):
                        s = s + J[i, c] * xn[n + 2 * c]
                    d = s
                if not (abs(d) <= fall_gap[i, col]):
                    out = True
            if up and out:
                fall_time[col] = (j + 1) * T0
                up = False
            if up:
                for a in range(nx):
                    xs[a] = xn[a]
                zmax = max(zmax, abs(xs[n]))
            if j + 1 > final_from:
                zs = zs + xs[n]
            if keep:
                for a in range(nx):
                    tr_states[j + 1, a, col] = xs[a]
                for i in range(n):
                    tr_y[j, i, col] = y[i]
                    tr_v[j, i, col] = v[i]
                    tr_r[j, i, col] = r_seq[j - j0, i, col]
            elif not up:
                break
        for a in range(nx):
            x[a, col] = xs[a]
        for a in range(nc):
            xc[a, col] = xcs[a]
        alive[col] = up
        z_abs_max[col] = zmax
        z_sum[col] = zs
