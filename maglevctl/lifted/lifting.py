"""Dual-rate lifted model of the local loop with a delayed reference (docs/method.md §4.1).

The remote controller updates the reference every ``T = N T0``; the update
computed at ``kT`` is applied ``d T0`` later (``1 <= d <= N - 1``) and the
previous reference holds until then.  Over one slow period

    chi_{k+1} = A0^N chi_k + B1(d) r_{k-1} + B2(d) r_k,
    B1(d) = A0^(N-d) sum_{j=1..d} A0^(j-1) B0,
    B2(d) = sum_{i=1..N-d} A0^(i-1) B0,

and with the augmented state ``Psi_k = (chi_k, r_{k-1})`` (a contract)

    Psi_{k+1} = A*(d) Psi_k + B*(d) r_k,
    A*(d) = [[A0^N, B1(d)], [0, 0]],   B*(d) = [[B2(d)], [I]].
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from maglevctl.domain.errors import DesignError

# The output map and the remote integrators, re-exported: the design side reads them with the lifting.
from maglevctl.lifted.integrators import augment_integral, integrator_map, output_map  # noqa: F401

__all__ = ["LiftedModel", "lift_dual_rate", "lift_all", "augment_integral", "output_map", "integrator_map"]


@dataclass(frozen=True)
class LiftedModel:
    """Lifted pair for one delay: ``Psi+ = A_star Psi + B_star r``.

    Attributes
    ----------
    d : int
        Delay in fast periods T0.
    N : int
        Fast periods per slow period.
    A_star : ndarray, shape (n_chi + n, n_chi + n)
    B_star : ndarray, shape (n_chi + n, n)
    """

    d: int
    N: int
    A_star: np.ndarray
    B_star: np.ndarray


def _check(A0: np.ndarray, B0: np.ndarray, N: int, d: int, d_min: int = 1) -> tuple[np.ndarray, np.ndarray]:
    A0 = np.atleast_2d(np.asarray(A0, dtype=float))
    B0 = np.asarray(B0, dtype=float)
    if B0.ndim == 1:
        B0 = B0.reshape(-1, 1)
    n_chi = A0.shape[0]
    if A0.shape != (n_chi, n_chi):
        raise DesignError(f"A0 must be square, got shape {A0.shape}")
    if B0.shape[0] != n_chi:
        raise DesignError(f"B0 must have {n_chi} rows like A0, got shape {B0.shape}")
    if int(N) != N or N < 2:
        raise DesignError(f"N (fast periods per slow period) must be an integer >= 2, got {N}")
    if int(d) != d or not d_min <= d <= N - 1:
        raise DesignError(f"delay d must be an integer in {d_min}..N-1 = {d_min}..{N - 1}, got {d}")
    return A0, B0


def lift_dual_rate(
    A0: np.ndarray, B0: np.ndarray, N: int, d: int, *, allow_zero_delay: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Lifted pair ``(A*(d), B*(d))`` of docs/method.md §4.1.

    Parameters
    ----------
    A0, B0 : ndarray
        Local closed loop at T0, shapes (n_chi, n_chi) and (n_chi, n).
    N : int
        Fast periods per slow period (>= 2).
    d : int
        Delay in fast periods, ``1 <= d <= N - 1``.
    allow_zero_delay : bool
        Also accept ``d = 0`` (reference applied at once), for analysing
        delays outside a design grid; designs grid over 1..N-1 only.

    Returns
    -------
    A_star : ndarray, shape (n_chi + n, n_chi + n)
    B_star : ndarray, shape (n_chi + n, n)

    Raises
    ------
    DesignError
        If d is outside 1..N-1 or the shapes are inconsistent.
    """
    A0, B0 = _check(A0, B0, N, d, d_min=0 if allow_zero_delay else 1)
    n_chi, n = B0.shape
    powers = [np.eye(n_chi)]
    for _ in range(N):
        powers.append(A0 @ powers[-1])
    B1 = powers[N - d] @ sum((powers[j] @ B0 for j in range(d)), np.zeros_like(B0))
    B2 = sum((powers[i] @ B0 for i in range(N - d)), np.zeros_like(B0))
    A_star = np.block([[powers[N], B1], [np.zeros((n, n_chi + n))]])
    B_star = np.vstack([B2, np.eye(n)])
    return A_star, B_star


def lift_all(
    A0: np.ndarray, B0: np.ndarray, N: int, delays: Iterable[int]
) -> dict[int, LiftedModel]:
    """Lifted models for every delay in ``delays`` (sorted, duplicates dropped).

    Raises
    ------
    DesignError
        If ``delays`` is empty or holds a delay outside 1..N-1.
    """
    ds = sorted({int(d) for d in delays})
    if not ds:
        raise DesignError("the delay set is empty: give at least one delay in 1..N-1")
    out: dict[int, LiftedModel] = {}
    for d in ds:
        A_star, B_star = lift_dual_rate(A0, B0, N, d)
        out[d] = LiftedModel(d=d, N=int(N), A_star=A_star, B_star=B_star)
    return out
