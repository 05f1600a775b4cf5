"""Small linear-algebra helpers every stage shares: one spectral radius, one balancing.

They live in ``domain`` because the local design, the remote design and the
checks all need the same definition of "the spectral radius" (LAPACK
``geev``, which balances first: the lifted states mix amps, metres and
volts) and of "a common power-of-two balancing" of a family of matrices.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["spectral_radius", "spectral_radii", "balancing_scale", "pow2", "frequency_peak"]

#: Frequencies of the attenuation sweep on (0, pi/T], log-spaced, plus
#: omega = 0; the peak found is then refined by golden-section search.
SWEEP_POINTS = 1024

#: Lowest swept frequency relative to the Nyquist frequency pi/T.
SWEEP_LOW_FRACTION = 1e-5

#: Golden-section iterations of the refinement around the sweep's peak.
SWEEP_REFINE_ITERATIONS = 60



def spectral_radius(A: np.ndarray) -> float:
    """Largest eigenvalue modulus of a square matrix (0 for an empty one).

    Parameters
    ----------
    A : ndarray, shape (n, n)

    Returns
    -------
    float
        ``max |eig(A)|`` by ``numpy.linalg.eigvals`` (LAPACK ``geev``, which
        balances the matrix first: what badly scaled physical states need).
    """
    A = np.asarray(A, dtype=float)
    if A.size == 0:
        return 0.0
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def spectral_radii(family: Mapping[int, np.ndarray]) -> dict[int, float]:
    """:func:`spectral_radius` of every member of a delay-keyed family, keys sorted."""
    return {int(d): spectral_radius(family[d]) for d in sorted(family)}


def pow2(x: np.ndarray) -> np.ndarray:
    """Nearest power of two of positive ``x``: scaling by it is exact in binary floating point."""
    return np.ldexp(1.0, np.round(np.log2(x)).astype(int))


def balancing_scale(family: Iterable[np.ndarray]) -> Array:
    """Power-of-two diagonal ``s`` such that ``diag(s)^-1 A diag(s)`` is balanced for the whole family.

    LAPACK's balancing (``scipy.linalg.matrix_balance``, no permutation) of
    ``sum |A|`` over the family; its factors are powers of two, so the
    similarity adds no rounding error.

    Parameters
    ----------
    family : iterable of ndarray, each (n, n)

    Returns
    -------
    ndarray, shape (n,)
    """
    mats = [np.asarray(A, dtype=float) for A in family]
    total = np.sum([np.abs(A) for A in mats], axis=0)
    _, (scale, _) = sla.matrix_balance(total, permute=False, separate=True)
    return np.asarray(scale, dtype=np.float64)


#: Largest eigenvector-matrix condition number for which :func:`frequency_peak` evaluates the
#: transfer function through the eigendecomposition (relative error ~ cond * eps: 1e-8 at 1e8).
SWEEP_EIGVEC_COND_MAX = 1e8


def frequency_peak(Acl: Array, E: Array, Cz: Array, D: Array, T: float, points: int = SWEEP_POINTS,
                   refine: int = SWEEP_REFINE_ITERATIONS) -> tuple[float, float, float]:
    """Largest singular value of ``C_z (z I - A_cl)^-1 E + D`` on the unit circle: (peak, omega, DC gain).

    Log-spaced sweep of ``points`` frequencies on (0, pi/T] plus omega = 0,
    then ``refine`` golden-section steps between the peak's neighbours.
    A lower bound of the H-infinity norm (the exact bounded-real check is
    the proof that it is below gamma).
    """
    n = Acl.shape[0]
    nyq = np.pi / T
    E, Cz, D = np.atleast_2d(E), np.atleast_2d(Cz), np.atleast_2d(D)

    def norm2(G: Array) -> Array:
        if G.shape[2] == 1 or G.shape[1] == 1:  # one input or one output: the vector 2-norm, no SVD
            return np.sqrt(np.sum(G.real ** 2 + G.imag ** 2, axis=(1, 2)))
        return np.linalg.norm(G, ord=2, axis=(1, 2))

    # Diagonalised, C_z (z I - A)^-1 E = (C_z V) diag(1 / (z - lam)) (V^-1 E): one eigendecomposition,
    # then a product per frequency instead of a solve.  Used only when V is well conditioned (the
    # error grows as cond(V) eps); otherwise the resolvent is solved at every frequency.
    lam, V = np.linalg.eig(Acl)
    diagonal = bool(np.all(np.isfinite(lam))) and np.linalg.cond(V) < SWEEP_EIGVEC_COND_MAX
    if diagonal:
        CV, VE = Cz @ V, np.linalg.solve(V, E)

    def gain(omegas: Array) -> Array:
        z = np.exp(1j * omegas * T)
        if diagonal:
            G = np.einsum("ij,fj,jk->fik", CV, 1.0 / (z[:, None] - lam[None, :]), VE) + D[None]
        else:
            M = z[:, None, None] * np.eye(n)[None] - Acl[None]
            G = np.einsum("ij,fjk->fik", Cz, np.linalg.solve(M, np.broadcast_to(E, (len(z),) + E.shape))) + D[None]
        return norm2(G)

    omegas = np.concatenate([[0.0], np.geomspace(SWEEP_LOW_FRACTION * nyq, nyq, points)])
    g = gain(omegas)
    k = int(np.argmax(g))
    lo, hi = omegas[max(k - 1, 0)], omegas[min(k + 1, len(omegas) - 1)]
    phi = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - phi * (hi - lo), lo + phi * (hi - lo)
    ga, gb = gain(np.array([a, b]))
    for _ in range(refine):
        if ga > gb:
            hi, b, gb = b, a, ga
            a = hi - phi * (hi - lo)
            ga = float(gain(np.array([a]))[0])
        else:
            lo, a, ga = a, b, gb
            b = lo + phi * (hi - lo)
            gb = float(gain(np.array([b]))[0])
    peak, w_peak = float(g[k]), float(omegas[k])
    for w_, g_ in ((a, ga), (b, gb)):
        if g_ > peak:
            peak, w_peak = float(g_), float(w_)
    return peak, w_peak, float(g[0])
