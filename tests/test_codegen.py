"""Codegen: numbers, names, gate, reproducibility, float safety, LabVIEW files.

Test designs are built here directly (the design-remote stage is not needed):
real local H-infinity controllers from ``run_design_local`` on
plants/triple_maglev.yaml, the lifted models from
``maglevctl.core.lifting.lift_dual_rate`` on the design's own local closed
loop, a remote gain F from an LQR on the d = 2 lifted pair (checked
stabilising at every delay below; not an LMI design, which does not matter
for rendering), and the Kalman gains from ``maglevctl.core.kalman.design_kalman``
with the noise covariances of DESIGN 2.3.
"""

from __future__ import annotations

import configparser
import csv
import json
import re
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from tests.conftest import PLANTS

#: Paper's delay distribution (DESIGN 2.3) and slow/fast ratio of the rig.
DELAYS = (1, 2, 3)
PROBABILITIES = (0.0821, 0.723, 0.1949)
N_RIG = 4


@lru_cache(maxsize=None)
def local_design():
    """The real local design of the paper's rig (about 3 s, cached per process)."""
    from maglevctl.spec import load_spec_file
    from maglevctl.workflow import run_design_local

    return run_design_local(load_spec_file(PLANTS / "triple_maglev.yaml")).design


@lru_cache(maxsize=None)
def full_design(integral: bool = False):
    """Local design plus a synthetic but stabilising remote level and Kalman gains."""
    import scipy.linalg as sl

    from maglevctl.core.closed_loop import spectral_radius
    from maglevctl.core.design import KalmanGains, RemoteController
    from maglevctl.core.kalman import design_kalman
    from maglevctl.core.lifting import augment_integral, lift_dual_rate, output_map

    d = local_design()
    A0, B0, C0 = (d.local_closed_loop[k] for k in ("A0", "B0", "C0"))
    A_star, B_star = {}, {}
    for delay in DELAYS:
        A_star[delay], B_star[delay] = lift_dual_rate(A0, B0, N_RIG, delay)
    C_star = output_map(C0, B0.shape[1])
    A_aug, B_aug = {}, {}
    if integral:
        for delay in DELAYS:
            A_aug[delay], B_aug[delay] = augment_integral(A_star[delay], B_star[delay], C_star)
    A, B = (A_aug, B_aug) if integral else (A_star, B_star)
    n = A[2].shape[0]
    Q, R = 1e-2 * np.eye(n), 10.0 * np.eye(B[2].shape[1])
    P = sl.solve_discrete_are(A[2], B[2], Q, R)
    F = np.linalg.solve(R + B[2].T @ P @ B[2], B[2].T @ P @ A[2])
    assert all(spectral_radius(A[k] - B[k] @ F) < 1 for k in DELAYS)
    n_psi = A_star[1].shape[0]
    kd = design_kalman(A_star, C_star, 0.0062 * np.eye(n_psi), 0.01 * np.eye(C_star.shape[0]))
    remote = RemoteController(
        F=F, X=np.eye(n), theta=10.0, theta_max=10.0, backoff=0.0, lam=0.5, N=N_RIG, T0=d.local[0].T0,
        delays=DELAYS, probabilities=PROBABILITIES, A_star=A_star, B_star=B_star, C_star=C_star,
        integral=integral, A_aug=A_aug, B_aug=B_aug, solver="test-lqr", n_solves=0, solve_time_s=0.0,
        theta_open_loop=0.0, theta_per_delay={k: 10.0 for k in DELAYS},
    )
    kalman = KalmanGains(V=kd.V, W=kd.W, C=kd.C, L=kd.L, P=kd.P)
    return replace(d, remote=remote, kalman=kalman)
