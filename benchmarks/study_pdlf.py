"""Float study: how far an affine parameter-dependent Lyapunov function ``P(u) = P0 + sum_i u_i P_i`` reaches
on the deployed loop of verify's ``robust`` check, against the constant ``P0``.

Run from the repository root::

    MAGLEVCTL_BLAS_THREADS=1 .venv/bin/python benchmarks/study_pdlf.py [--quadratic] [design.h5 ...]

(default: /tmp/s14/rig/design.h5 and design_integral.h5 of plants/triple_maglev.yaml).

``P0 = W'W`` is the check's own candidate (``robust_balls._lyapunov_candidate``).  ``P_i`` cancels, as well as
one matrix can for every delay at once, the first-order term of ``S_d(u) = P(u) - M_d(u)' P(u) M_d(u)`` at
nominal: ``P_i - M_d' P_i M_d = G_di' P0 M_d + M_d' P0 G_di`` (``G_di = dM_d/du_i`` by central differences),
solved by least squares over the delays in ``P0``-scaled coordinates (``Q_i = W^-T P_i W^-1``), optionally
weighted by ``S_d(0)^-1/2`` on both sides.  Reported per ``k``: the worst contraction
``max_d ||P(u)^1/2 M_d(u) P(u)^-1/2||_2`` over random vertices of ``|u| <= k`` and the search's destabilising
direction (both signs), the smallest eigenvalue of ``W^-T P(u) W^-1``, and the same contraction with the
constant ``P0``.  ``--quadratic`` adds ``Q(u) = I + sum_i u_i Q_i + sum_{i<=j} u_i u_j Q_ij`` with ``Q_ij``
cancelling the second-order term the same way (second derivatives by central differences).  Everything
floating point: a forecast of what a proof could reach, never a proof.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "plants" / "triple_maglev.yaml"
DEFAULT = ["/tmp/s14/rig/design.h5", "/tmp/s14/rig/design_integral.h5"]
KS = (0.02, 0.05, 0.07, 0.1, 0.15, 0.2, 0.5, 1.0)
VERTICES = 24
SEED = 14


def affine_terms(Mt: list[np.ndarray], Gt: list[list[np.ndarray]], weights: list[np.ndarray] | None = None
                 ) -> list[np.ndarray]:
    """``Q_i`` (symmetric) minimising ``sum_d ||V_d (Q - Mt_d' Q Mt_d - R_di) V_d||_F^2``, ``R_di = Gt_di' Mt_d +
    Mt_d' Gt_di`` (``V_d`` the weights, identity by default), all in ``P0 = I`` coordinates."""
    n = Mt[0].shape[0]
    eye = np.eye(n)
    V = [eye] * len(Mt) if weights is None else weights
    # vec(V (Q - M'QM) V) = kron(V, V) (I - kron(M', M')) vec(Q)  (column-major vec; V symmetric)
    ops = [np.kron(v, v) @ (np.eye(n * n) - np.kron(m.T, m.T)) for m, v in zip(Mt, V)]
    # symmetric Q: vec(Q) = D s with s the upper triangle
    iu = np.triu_indices(n)
    D = np.zeros((n * n, len(iu[0])))
    for c, (a, b) in enumerate(zip(*iu)):
        D[a + n * b, c] = 1.0
        D[b + n * a, c] = 1.0
    A = np.vstack([op @ D for op in ops])
    out = []
    Qf, Rf = np.linalg.qr(A)
    for gi in Gt:
        rhs = np.concatenate([(np.kron(v, v) @ (g.T @ m + m.T @ g).ravel(order="F")) for g, m, v in zip(gi, Mt, V)])
        s = np.linalg.solve(Rf, Qf.T @ rhs)
        Q = np.zeros((n, n))
        Q[iu] = s
        Q = Q + Q.T - np.diag(np.diag(Q))
        out.append(Q)
    return out


def stein_ls(Mt: list[np.ndarray], R: list[np.ndarray]) -> np.ndarray:
    """The symmetric least-squares solution of ``X - Mt_d' X Mt_d = R_d`` over the delays (the check's own
    conjugate gradients)."""
    from maglevctl.certify.robust_affine import _stein_least_squares

    return _stein_least_squares(Mt, R)


def quadratic_terms(loop, W: np.ndarray, Q1: list[np.ndarray], step: float = 1e-3) -> dict[tuple[int, int], np.ndarray]:
    """``Q_ij`` (``i <= j``) of ``Q(u) = I + sum_i u_i Q_i + sum_{i<=j} u_i u_j Q_ij`` cancelling the second-order
    term of ``S_d(u)`` at nominal in the least-squares sense over the delays, from the second derivatives
    of ``M_d`` by central differences (step ``step`` in u)."""
    from maglevctl.certify import robust_loop

    Wi = np.linalg.inv(W)
    moving = list(np.flatnonzero(loop.box.sigma > 0))
    m = len(loop.box.sigma)
    delays = loop.delays

    def Mt_at(u):
        Mu = robust_loop.deployed_loops(loop, robust_loop._factors(loop, u))
        return [W @ Mu[d] @ Wi for d in delays]

    M0 = Mt_at(np.zeros(m))
    G = {}
    for i in moving:
        e = np.zeros(m)
        e[i] = step
        p, q = Mt_at(e), Mt_at(-e)
        G[i] = [(a - b) / (2 * step) for a, b in zip(p, q)]
    Qi = dict(zip(moving, Q1))
    out = {}
    for a, i in enumerate(moving):
        for j in moving[a:]:
            ei, ej = np.zeros(m), np.zeros(m)
            ei[i], ej[j] = step, step
            if i == j:
                p, q = Mt_at(ei), Mt_at(-ei)
                H = [(x - 2 * y + z) / step ** 2 for x, y, z in zip(p, M0, q)]
                R = [g.T @ g + 0.5 * (mt.T @ h + h.T @ mt) + g.T @ Qi[i] @ mt + mt.T @ Qi[i] @ g
                     for mt, g, h in zip(M0, G[i], H)]
            else:
                pp, pm, mp, mm = Mt_at(ei + ej), Mt_at(ei - ej), Mt_at(-ei + ej), Mt_at(-ei - ej)
                H = [(w - x - y + z) / (4 * step ** 2) for w, x, y, z in zip(pp, pm, mp, mm)]
                R = [gi.T @ gj + gj.T @ gi + mt.T @ h + h.T @ mt + gi.T @ Qi[j] @ mt + mt.T @ Qi[j] @ gi
                     + gj.T @ Qi[i] @ mt + mt.T @ Qi[i] @ gj for mt, gi, gj, h in zip(M0, G[i], G[j], H)]
            out[(i, j)] = stein_ls(M0, R)
    return out


def contraction(L: np.ndarray, mats: list[np.ndarray]) -> float:
    Li = np.linalg.inv(L)
    return max(float(np.linalg.norm(L @ A @ Li, 2)) for A in mats)


def nominal_setup(spec, design):
    """The check's loop, its nominal matrices, slopes, candidate ``W`` and the counterexample search's result
    (the parts study_switched.py starts from too)."""
    from maglevctl.certify import robust_balls, robust_loop, robust_proof

    loop = robust_loop.build_loop(spec, design, sorted(design.remote.A_star))
    box = loop.box
    M = robust_loop.deployed_loops(loop, box.base)
    slopes = robust_balls._slopes_float(loop)
    W, how, k1 = robust_balls._lyapunov_candidate(loop, design, M, slopes)
    found = robust_loop._search_unstable(loop, robust_proof._largest_k(spec, box))
    return loop, box, M, slopes, W, how, k1, found


def study(spec, design, name: str) -> None:
    from maglevctl.certify import robust_loop

    t0 = time.perf_counter()
    loop, box, M, slopes, W, how, k1, found = nominal_setup(spec, design)
    Wi = np.linalg.inv(W)
    delays = loop.delays
    Mt = [W @ M[d] @ Wi for d in delays]
    Gt = [[W @ s[d] @ Wi for d in delays] for s in slopes]
    c0 = max(float(np.linalg.norm(A, 2)) for A in Mt)
    print(f"**{name}**: dim {loop.dim}, delays {delays}, {len(slopes)} moving parameters; candidate {how}; "
          f"nominal contraction {c0:.4f}, first-order forecast {k1:.4g}; k_unstable {found['k']:.3g} "
          f"(setup {time.perf_counter() - t0:.1f} s)")
    S0 = [np.eye(loop.dim) - A.T @ A for A in Mt]
    Vs = []
    for S in S0:
        w, U = np.linalg.eigh(0.5 * (S + S.T))
        Vs.append(U @ np.diag(w ** -0.5) @ U.T)
    t1 = time.perf_counter()
    variants = {"ls": affine_terms(Mt, Gt), "ls-S-weighted": affine_terms(Mt, Gt, Vs)}
    print(f"affine terms by least squares: {time.perf_counter() - t1:.1f} s")
    t1 = time.perf_counter()
    quad = quadratic_terms(loop, W, variants["ls"]) if QUADRATIC else None
    if quad is not None:
        print(f"quadratic terms (136 pairs, central differences, least squares): {time.perf_counter() - t1:.1f} s")
    for key, Q in variants.items():
        res = []
        for Qi, gi in zip(Q, Gt):
            worst = 0.0
            for m, g, v in zip(Mt, gi, Vs):
                dS = Qi - m.T @ Qi @ m - (g.T @ m + m.T @ g)
                worst = max(worst, float(np.linalg.norm(v @ dS @ v, 2)))
            res.append(worst)
        constant = sum(max(float(np.linalg.norm(v @ (g.T @ m + m.T @ g) @ v, 2)) for m, g, v in zip(Mt, gi, Vs))
                       for gi in Gt)
        print(f"  {key}: per-parameter first-order residual ||S^-1/2 dS/du_i S^-1/2|| max {max(res):.3g}, "
              f"sum {sum(res):.3g} (constant P0: sum {constant:.3g}); "
              f"sum_i ||Q_i|| {sum(float(np.linalg.norm(q, 2)) for q in Q):.3g}")
    moving = np.flatnonzero(box.sigma > 0)
    rng = np.random.default_rng(SEED)
    signs = [np.sign(rng.standard_normal(len(moving))) for _ in range(VERTICES)]
    names = list(variants) + (["quadratic"] if quad is not None else [])
    print("| k | constant P0: worst contraction | " + " | ".join(f"{k}: contraction / min eig P" for k in names)
          + " |")
    print("|---|---|" + "---|" * len(names))
    for k in KS:
        dirs = [found["direction"][moving], -found["direction"][moving]] + signs
        worst0 = 0.0
        worst = {key: (0.0, np.inf) for key in names}
        for s in dirs:
            u = np.zeros(len(box.sigma))
            u[moving] = k * s
            Mu = robust_loop.deployed_loops(loop, robust_loop._factors(loop, u))
            mats = [W @ Mu[d] @ Wi for d in delays]
            worst0 = max(worst0, contraction(np.eye(loop.dim), mats))
            for key in names:
                Q = variants["ls" if key == "quadratic" else key]
                Pu = np.eye(loop.dim) + sum(ui * q for ui, q in zip(u[moving], Q))
                if key == "quadratic":
                    Pu = Pu + sum(u[i] * u[j] * q for (i, j), q in quad.items())
                Pu = 0.5 * (Pu + Pu.T)
                lam = float(np.linalg.eigvalsh(Pu)[0])
                c = np.inf if lam <= 0 else contraction(np.linalg.cholesky(Pu).T, mats)
                worst[key] = (max(worst[key][0], c), min(worst[key][1], lam))
        print(f"| {k} | {worst0:.4f} | " + " | ".join(f"{c:.4f} / {lam:.3g}" for c, lam in worst.values()) + " |")
    print(f"(total {time.perf_counter() - t0:.1f} s)")


QUADRATIC = False


def main(argv: list[str]) -> None:
    from maglevctl.io.design_h5 import read_design

    from maglevctl.io.specs import load_spec_file

    global QUADRATIC
    if argv[:1] == ["--quadratic"]:
        QUADRATIC, argv = True, argv[1:]

    spec = load_spec_file(SPEC).spec
    for path in argv or DEFAULT:
        study(spec, read_design(path), Path(path).name)


if __name__ == "__main__":
    main(sys.argv[1:])
