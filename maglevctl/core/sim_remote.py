"""Remote designs for simulation when a design file has none yet.

``maglevctl design-remote`` writes the certified remote level.  Tests,
examples and benchmarks of the simulator need remote designs of both kinds
(with and without the remote integrator) quickly; :func:`remote_for_simulation`
builds one from the local closed loop:

* lifted pairs A*(d), B*(d) by :func:`maglevctl.core.lifting.lift_dual_rate`;
* the gain F by the gridded LMI (:func:`maglevctl.core.lmi.design_common_gain`,
  ``method="lmi"``) or, as a fast stand-in, a discrete LQR on the most
  probable delay (``method="lqr"``), checked stable at every delay;
* the Kalman gains by :func:`maglevctl.core.kalman.design_kalman` with the
  spec's V and W.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from maglevctl.core.closed_loop import spectral_radius
from maglevctl.core.design import Array, KalmanGains, RemoteController
from maglevctl.core.kalman import design_kalman
from maglevctl.core.lifting import augment_integral, lift_all, output_map
from maglevctl.errors import DesignError
from maglevctl.spec.model import PlantSpec

#: LQR stand-in weights: Q = C*' C* / LQR_OUTPUT_SCALE^2 + LQR_STATE_WEIGHT I
#: on the lifted state (outputs in volts; chosen by a sweep on the paper's rig as a gain that stabilises every delay with a decay near the local loop's own), R = I on the
#: references (volts); the integrator states get LQR_INTEGRAL_WEIGHT.
LQR_OUTPUT_SCALE = 3.0
LQR_STATE_WEIGHT = 1e-6
LQR_INTEGRAL_WEIGHT = 0.1


def remote_for_simulation(
    spec: PlantSpec, A0: Array, B0: Array, C0: Array, integral: bool, method: str = "lqr"
) -> tuple[RemoteController, KalmanGains]:
    """A remote controller and Kalman gains for the spec's delays.

    Parameters
    ----------
    spec : PlantSpec
        Sampling (T0, N), network (delays, probabilities) and Kalman noise.
    A0, B0, C0 : ndarray
        Local closed loop at T0 (DESIGN 3).
    integral : bool
        Append the remote integrator (DESIGN 4.2).
    method : {"lqr", "lmi"}

    Raises
    ------
    DesignError
        If the stand-in LQR gain does not stabilise every delay.
    """
    N, T0 = spec.sampling.N, spec.sampling.T0
    T = N * T0
    delays = tuple(sorted(spec.network.delays))
    probs = dict(zip(spec.network.delays, spec.network.delay_probabilities))
    lifted = lift_all(A0, B0, N, delays)
    A_star = {d: m.A_star for d, m in lifted.items()}
    B_star = {d: m.B_star for d, m in lifted.items()}
    n = B0.shape[1]
    C_star = output_map(C0, n)
    A_aug: dict[int, Array] = {}
    B_aug: dict[int, Array] = {}
    if integral:
        for d in delays:
            A_aug[d], B_aug[d] = augment_integral(A_star[d], B_star[d], C_star)
    A_use, B_use = (A_aug, B_aug) if integral else (A_star, B_star)
    d_main = max(delays, key=lambda d: probs[d])
    if method == "lmi":
        from maglevctl.core.lmi import design_common_gain

        res = design_common_gain(A_use, B_use, T)
        F, X, theta, theta_max, lam, solver, n_solves, t_solve = (
            res.F, res.X, res.theta_certified, res.theta_max, res.lam, res.solver, res.n_solves, res.solve_time_s)
    elif method == "lqr":
        A, B = A_use[d_main], B_use[d_main]
        Cq = C_star if not integral else np.hstack([C_star, np.zeros((n, n))])
        Qw = Cq.T @ Cq / LQR_OUTPUT_SCALE**2 + LQR_STATE_WEIGHT * np.eye(A.shape[0])
        if integral:
            Qw[-n:, -n:] += LQR_INTEGRAL_WEIGHT * np.eye(n)
        P = solve_discrete_are(A, B, Qw, np.eye(n))
        F = np.linalg.solve(np.eye(n) + B.T @ P @ B, B.T @ P @ A)
        X = np.linalg.inv(P)
        rho = max(spectral_radius(A_use[d] - B_use[d] @ F) for d in delays)
        if rho >= 1:
            raise DesignError(f"LQR stand-in on d = {d_main} does not stabilise every delay (rho {rho:.4g})")
        theta = theta_max = float(-np.log(rho) / T)
        lam, solver, n_solves, t_solve = float(np.exp(-2 * theta * T)), "lqr-standin", 0, 0.0
    else:
        raise DesignError(f"unknown remote design method '{method}' (use 'lqr' or 'lmi')")
    rho_d = {d: spectral_radius(A_use[d] - B_use[d] @ F) for d in delays}
    remote = RemoteController(
        F=np.asarray(F), X=np.asarray(X), theta=float(theta), theta_max=float(theta_max), backoff=1.0,
        lam=float(lam), N=N, T0=T0, delays=delays, probabilities=tuple(probs[d] for d in delays),
        A_star=A_star, B_star=B_star, C_star=C_star, integral=integral, A_aug=A_aug, B_aug=B_aug,
        solver=solver, n_solves=int(n_solves), solve_time_s=float(t_solve), theta_open_loop=0.0,
        theta_per_delay={d: float(-np.log(r) / T) for d, r in rho_d.items()},
    )
    n_psi = A_star[d_main].shape[0]
    kd = design_kalman(A_star, C_star, spec.kalman.V * np.eye(n_psi), spec.kalman.W * np.eye(n))
    return remote, KalmanGains(V=kd.V, W=kd.W, C=kd.C, L=kd.L, P=kd.P)
