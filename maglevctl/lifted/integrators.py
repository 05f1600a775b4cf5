"""The output map and the remote integrators of the lifted loop (docs/method.md §4.1-4.2).

``Psi = (chi, r_{k-1})`` is the lifted state; ``y = C* Psi`` the gaps at the
start of the period; remote integral action appends ``s_{k+1} = s_k - C_int y_k``.
These are definitions of the runtime (what the remote controller measures
and sums), not a lifting: verify applies them to its own rebuilt pairs.
"""

from __future__ import annotations

import numpy as np

from maglevctl.domain.errors import DesignError

__all__ = ["output_map", "augment_integral", "integrator_map"]


def output_map(C0: np.ndarray, n: int) -> np.ndarray:
    """``C* = [C0 0]``: the output y read from ``Psi = (chi, r_{k-1})``.

    Parameters
    ----------
    C0 : ndarray, shape (n_y, n_chi)
    n : int
        Number of references (size of the r_{k-1} block).
    """
    C0 = np.atleast_2d(np.asarray(C0, dtype=float))
    return np.hstack([C0, np.zeros((C0.shape[0], n))])


def augment_integral(
    A_star: np.ndarray, B_star: np.ndarray, C_star: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Append the remote integrator ``s_{k+1} = s_k - C* Psi_k`` (docs/method.md §4.2).

    The augmented state is ``(Psi, s)``:

        A_aug = [[A*, 0], [-C*, I]],   B_aug = [[B*], [0]].

    Parameters
    ----------
    A_star, B_star : ndarray
        Lifted pair, shapes (n_psi, n_psi), (n_psi, n).
    C_star : ndarray, shape (n_y, n_psi)
        Output map from Psi (see :func:`output_map`).

    Returns
    -------
    A_aug : ndarray, shape (n_psi + n_y, n_psi + n_y)
    B_aug : ndarray, shape (n_psi + n_y, n)
    """
    A_star = np.atleast_2d(np.asarray(A_star, dtype=float))
    B_star = np.atleast_2d(np.asarray(B_star, dtype=float))
    C_star = np.atleast_2d(np.asarray(C_star, dtype=float))
    n_psi = A_star.shape[0]
    if A_star.shape != (n_psi, n_psi) or B_star.shape[0] != n_psi:
        raise DesignError(
            f"A_star must be square and B_star have as many rows: {A_star.shape}, {B_star.shape}"
        )
    if C_star.shape[1] != n_psi:
        raise DesignError(f"C_star must have {n_psi} columns, got shape {C_star.shape}")
    n_y = C_star.shape[0]
    A_aug = np.block([[A_star, np.zeros((n_psi, n_y))], [-C_star, np.eye(n_y)]])
    B_aug = np.vstack([B_star, np.zeros((n_y, B_star.shape[1]))])
    return A_aug, B_aug


def integrator_map(C_star: np.ndarray, rtol: float = 1e-9) -> np.ndarray | None:
    """What the remote integrators accumulate: ``s_{k+1} = s_k - C_int y_k``; None means C_int = I.

    With as many independent outputs as references (the paper's three
    maglevs) every gap is integrated (None).  On a rigid platform of n > 3
    maglevs the gaps ``y = K3 J q`` span only rank(J) = 3 directions, and the
    n - 3 integrators of the combinations that are identically zero could
    never be driven back (an eigenvalue 1 no gain moves).  Then C_int (r x n)
    holds orthonormal rows spanning the outputs' range (the left singular
    vectors of C*, each signed so its largest entry is positive): the
    integrators accumulate the r combinations of the gaps that move.
    """
    C_star = np.atleast_2d(np.asarray(C_star, dtype=float))
    U, sv, _ = np.linalg.svd(C_star, full_matrices=False)
    rank = int(np.sum(sv > rtol * sv[0])) if sv.size and sv[0] > 0 else 0
    if rank == C_star.shape[0]:
        return None
    W = U[:, :rank].T.copy()
    for i in range(rank):
        j = int(np.argmax(np.abs(W[i])))
        if W[i, j] < 0:
            W[i] = -W[i]
    return W
