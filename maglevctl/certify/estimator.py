"""The runtime estimator's coordinates of the deployed loop's joint state (a leaf of certify).

Shared by the observer check (:mod:`maglevctl.certify.deployed`) and the proven robustness
bracket (:mod:`maglevctl.certify.robust_proof`): both build their Lyapunov candidates in them.
"""

from __future__ import annotations

import numpy as np

from maglevctl.domain.design import Array, RemoteController

__all__ = ["estimator_coordinates"]


def estimator_coordinates(remote: RemoteController, C: Array, fields: list[str], sizes: list[int]
                          ) -> tuple[Array, int] | None:
    """Coordinates ``(xi, e, delta)`` of the joint state and the size of ``e``, or None if the runtime's
    memory is not ``(psi_hat, r_prev[, s])``.

    ``xi = (Psi, s_k)`` is the state the gain acts on (``s_k = s_{k+1} + C_int y_k``
    from the stored ``s_{k+1}``); ``e = Psi[:k] - psi_hat`` the estimation error
    of the leading ``k`` states the runtime estimates (all of ``Psi``, or only
    ``chi`` when the reference it sent is taken as known); ``delta = r_prev + F
    xi_hat`` with the known states taken from ``Psi`` (zero on every reachable
    state).  In them the joint loop is block triangular with ``A_cl(d)`` and the
    error dynamics on the diagonal, so ``diag(X^-1, kappa P_e, mu I)`` is a
    candidate for large enough weights.  Only a candidate: the proof is the
    check that follows.
    """
    names = dict(zip(fields, sizes))
    n_psi = C.shape[1]
    n_r = remote.F.shape[0]
    n_s = remote.integrator_map.shape[0] if remote.integral else 0
    k = names.get("psi_hat", -1)
    expected = {"psi_hat": k, "r_prev": n_r, **({"s": n_s} if n_s else {})}
    if names != expected or fields[:2] != ["psi_hat", "r_prev"] or not 0 < k <= n_psi:
        return None
    F_hat, F_known, F_s = remote.F[:, :k], remote.F[:, k:n_psi], remote.F[:, n_psi:]
    dim = n_psi + k + n_r + n_s
    T = np.zeros((dim, dim))
    i_hat, i_r, i_s = n_psi, n_psi + k, n_psi + k + n_r
    CiC = remote.integrator_map @ C if n_s else np.zeros((0, n_psi))
    # rows: Psi, s_k, e, delta
    T[0:n_psi, 0:n_psi] = np.eye(n_psi)
    row = n_psi
    if n_s:
        T[row:row + n_s, 0:n_psi] = CiC
        T[row:row + n_s, i_s:i_s + n_s] = np.eye(n_s)
        row += n_s
    T[row:row + k, 0:k] = np.eye(k)
    T[row:row + k, i_hat:i_hat + k] = -np.eye(k)
    row += k
    T[row:row + n_r, i_hat:i_hat + k] = F_hat
    T[row:row + n_r, k:n_psi] = F_known
    T[row:row + n_r, i_r:i_r + n_r] = np.eye(n_r)
    if n_s:
        T[row:row + n_r, 0:n_psi] += F_s @ CiC
        T[row:row + n_r, i_s:i_s + n_s] = F_s
    return T, k
