"""Compiled (numba) pieces of the interior-point solver :mod:`maglevctl.remote.lmi_ipm`.

:func:`svec_xx` assembles the X-X block of the normal-equation matrix in
svec coordinates.  With the factors of :meth:`MarginSDP._xx_factors
<maglevctl.remote.lmi_ipm.MarginSDP._xx_factors>`, in vec coordinates

    H[(i,j),(k,l)] = 2 sum_t M1[j,k,t] M2[i,l,t] + M3[j,l,t] M4[i,k,t]

(M2 and M4 stored transposed: for a row (i, j) every read is in the slices
M1[j], M2[i], M3[j], M4[i] or, for the swapped pair, M1[i], M2[j], ..., n x t
each, which stay in cache while the row is filled),

and the svec entry of the basis pair (i <= j), (k <= l) is the sum of H over
(i,j) and, off the diagonal, (j,i), times (k,l) and (l,k).  Computing those
n(n+1)/2 x n(n+1)/2 entries directly, each as a few length-t inner products,
avoids the n^2 x n^2 vec-coordinate matrix (150 MB at n = 66), its strided
transposes and the gather that reduced it: those memory passes, not the
arithmetic, were the cost.  H is symmetric, so only b >= a is computed.
"""

from __future__ import annotations

import os

from numba import config, njit, prange

# The per-delay searches and the deployable design's scenario checks fork
# worker processes (maglevctl.domain.parallel) after the common search has
# run this parallel kernel; GNU OpenMP, numba's default layer where it is
# installed, kills a forked child ("fork() called from a process already
# using GNU OpenMP"), and numba's own workqueue layer does not.  A layer the
# user chose explicitly is kept.
if "NUMBA_THREADING_LAYER" not in os.environ:
    config.THREADING_LAYER = "workqueue"


@njit(cache=True, fastmath={"reassoc", "contract"}, inline="always")
def _row(a, M1, M2, M3, M4, I, J, out):  # pragma: no cover - compiled
    # reassoc/contract let LLVM vectorise the length-t inner products (a strict
    # left-to-right sum is latency bound); the sum's rounding then depends on
    # the machine's vector width only, like the BLAS calls around it.
    nX = I.shape[0]
    T = M1.shape[2]
    i, j = I[a], J[a]
    for b in range(a, nX):
        k, l = I[b], J[b]
        s = 0.0
        for t in range(T):
            s += M1[j, k, t] * M2[i, l, t] + M3[j, l, t] * M4[i, k, t]
        if k != l:
            for t in range(T):
                s += M1[j, l, t] * M2[i, k, t] + M3[j, k, t] * M4[i, l, t]
        if i != j:
            for t in range(T):
                s += M1[i, k, t] * M2[j, l, t] + M3[i, l, t] * M4[j, k, t]
            if k != l:
                for t in range(T):
                    s += M1[i, l, t] * M2[j, k, t] + M3[i, k, t] * M4[j, l, t]
        out[a, b] = 2.0 * s
        out[b, a] = 2.0 * s


@njit(parallel=True, cache=True)
def svec_xx(M1, M2, M3, M4, I, J, out):  # pragma: no cover - compiled
    """Fill ``out`` (nX x nX) with the svec X-X block; rows (I[a], J[a]), i <= j, are svec's order.

    Rows a and nX-1-a go to the same thread, so the triangle b >= a splits
    evenly over the threads.
    """
    nX = I.shape[0]
    half = (nX + 1) // 2
    for h in prange(half):
        _row(h, M1, M2, M3, M4, I, J, out)
        if nX - 1 - h != h:
            _row(nX - 1 - h, M1, M2, M3, M4, I, J, out)
