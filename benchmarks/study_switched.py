"""Float study: does a delay-dependent (switched) Lyapunov function, possibly also depending on the
uncertain parameters, decrease on the deployed loop of verify's ``robust`` check at 1 sigma?

Run from the repository root::

    PYTHONPATH=. MAGLEVCTL_BLAS_THREADS=1 OPENBLAS_NUM_THREADS=1 nice -n 10 .venv/bin/python \
        benchmarks/study_switched.py [design.h5 ...]

(default: /tmp/s14/rig/design.h5 and design_integral.h5 of plants/triple_maglev.yaml).

Coordinates: the check's candidate ``W`` (``robust_balls._lyapunov_candidate``), ``Mt_d = W M_d W^-1``.
A family is a list of constraints ``(i, j, d)``: ``S = P_i - Mt_d' P_j Mt_d > 0``:

- ``common``: one ``P``, ``(0, 0, d)`` for every delay ``d``;
- ``last`` (the brief's form): ``V(z_k) = z_k' P_{d_{k-1}} z_k``, constraints ``(i, j, j)`` for all pairs;
- ``next`` (Daafouz, Riedinger, Iung 2002): ``V(z_k) = z_k' P_{d_k} z_k``, constraints ``(i, j, i)``.

Both switched forms prove stability under arbitrary switching and contain the common ``P``.
Nominal ``P_j``: maximise ``t`` subject to ``S_(i,j,d) >= t I`` and ``0 < P_j <= I`` (cvxpy + Clarabel), so that
``lambda_min(P_i^-1/2 S P_i^-1/2) >= t``; or ``P_j = I`` (the candidate's own ``W'W``).  Parameter terms:
``P_j(u) = P_j + sum_a u_a P_ja (+ sum_{a<=b} u_a u_b P_jab)``, each set ``{P_ja}_j`` the least-squares
solution (LSQR, Frobenius norm, optionally weighted by ``S(0)^-1/2`` on both sides) cancelling the first-
(second-) order term of every constraint at nominal (slopes and second derivatives of ``M_d`` by central
differences, as benchmarks/study_pdlf.py).  ``common`` with ``P = I`` and both orders is study_pdlf's
quadratic family (the baseline).

Reported per ``k``: the smallest ``lambda_min(P_i(u)^-1/2 S(u) P_i(u)^-1/2)`` over the constraints, 24 random
vertices of ``|u| <= k`` and the search's destabilising direction (both signs); ``-inf`` when some
``P_j(u)`` is not positive definite.  The reach: the largest ``k`` of the list with every value positive.
Everything floating point: a forecast, never a proof.

``--fine``: only the families with nominal ``P_j = I`` (no SDP), on a finer list of ``k``.  ``--pointwise``:
the nominal SDP re-solved at single parameter points at 1 sigma (the search's direction, the first random
vertex) for ``common`` and ``next``: the margin a function re-fitted at each point could have.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from study_pdlf import nominal_setup  # noqa: E402 (the same starting point)

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "plants" / "triple_maglev.yaml"
DEFAULT = ["/tmp/s14/rig/design.h5", "/tmp/s14/rig/design_integral.h5"]
KS = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0)
VERTICES = 24
SEED = 14
STEP = 1e-3


def constraints(kind: str, m: int) -> list[tuple[int, int, int]]:
    """``(i, j, d)`` (indices into the delay list): ``P_i - M_d' P_j M_d > 0``."""
    if kind == "common":
        return [(0, 0, d) for d in range(m)]
    if kind == "last":
        return [(i, j, j) for i in range(m) for j in range(m)]
    if kind == "next":
        return [(i, j, i) for i in range(m) for j in range(m)]
    raise ValueError(kind)


def n_modes(kind: str, m: int) -> int:
    return 1 if kind == "common" else m


def nominal_sdp(Mt: list[np.ndarray], cons: list[tuple[int, int, int]], modes: int
                ) -> tuple[list[np.ndarray], float, float]:
    """``max t`` s.t. ``P_i - Mt_d' P_j Mt_d >= t I``, ``P_j <= I``: ``(P, t, seconds)``."""
    import cvxpy as cp

    n = Mt[0].shape[0]
    P = [cp.Variable((n, n), symmetric=True) for _ in range(modes)]
    t = cp.Variable()
    eye = np.eye(n)
    cs = [eye - p >> 0 for p in P]
    for i, j, d in cons:
        E = P[i] - Mt[d].T @ P[j] @ Mt[d] - t * eye
        cs.append(0.5 * (E + E.T) >> 0)
    prob = cp.Problem(cp.Maximize(t), cs)
    t0 = time.perf_counter()
    prob.solve(solver=cp.CLARABEL)
    dt = time.perf_counter() - t0
    return [0.5 * (p.value + p.value.T) for p in P], float(t.value), dt


def lsqr_terms(Mt: list[np.ndarray], cons: list[tuple[int, int, int]], modes: int, rhs: list[np.ndarray],
               V: list[np.ndarray] | None) -> list[np.ndarray]:
    """Symmetric ``X_0..X_{modes-1}`` minimising ``sum_c ||V_c (X_i - Mt_d' X_j Mt_d - rhs_c) V_c||_F^2``."""
    from scipy.sparse.linalg import LinearOperator, lsqr

    n = Mt[0].shape[0]
    nn = n * n
    W = [np.eye(n)] * len(cons) if V is None else V

    def mv(x):
        X = x.reshape(modes, n, n)
        X = 0.5 * (X + X.transpose(0, 2, 1))
        return np.concatenate([(v @ (X[i] - Mt[d].T @ X[j] @ Mt[d]) @ v).ravel()
                               for (i, j, d), v in zip(cons, W)])

    def rmv(y):
        Y = y.reshape(len(cons), n, n)
        out = np.zeros((modes, n, n))
        for c, ((i, j, d), v) in enumerate(zip(cons, W)):
            R = v @ Y[c] @ v
            out[i] += R
            out[j] -= Mt[d] @ R @ Mt[d].T
        out = 0.5 * (out + out.transpose(0, 2, 1))
        return out.ravel()

    A = LinearOperator((len(cons) * nn, modes * nn), matvec=mv, rmatvec=rmv, dtype=float)
    b = np.concatenate([(v @ r @ v).ravel() for r, v in zip(rhs, W)])
    x = lsqr(A, b, atol=1e-12, btol=1e-12, iter_lim=2000)[0].reshape(modes, n, n)
    return [0.5 * (X + X.T) for X in x]


class Derivatives:
    """``Mt_d(u)`` slopes ``G[a][d]`` and second derivatives ``H[(a, b)][d]`` at nominal (central differences)."""

    def __init__(self, loop, W: np.ndarray, second: bool):
        self.loop, self.W, self.Wi = loop, W, np.linalg.inv(W)
        self.moving = list(np.flatnonzero(loop.box.sigma > 0))
        self.m = len(loop.box.sigma)
        self.M0 = self.at(np.zeros(self.m))
        self.G, self.H = {}, {}
        cache = {}
        for a in self.moving:
            e = np.zeros(self.m)
            e[a] = STEP
            cache[a] = (self.at(e), self.at(-e))
            self.G[a] = [(p - q) / (2 * STEP) for p, q in zip(*cache[a])]
        if not second:
            return
        for x, a in enumerate(self.moving):
            p, q = cache[a]
            self.H[(a, a)] = [(u - 2 * v + w) / STEP ** 2 for u, v, w in zip(p, self.M0, q)]
            for b in self.moving[x + 1:]:
                ea, eb = np.zeros(self.m), np.zeros(self.m)
                ea[a], eb[b] = STEP, STEP
                pp, pm, mp, mm = self.at(ea + eb), self.at(ea - eb), self.at(-ea + eb), self.at(-ea - eb)
                self.H[(a, b)] = [(w - x1 - y + z) / (4 * STEP ** 2) for w, x1, y, z in zip(pp, pm, mp, mm)]

    def at(self, u: np.ndarray) -> list[np.ndarray]:
        from maglevctl.certify import robust_loop

        Mu = robust_loop.deployed_loops(self.loop, robust_loop._factors(self.loop, u))
        return [self.W @ Mu[d] @ self.Wi for d in self.loop.delays]


class Family:
    def __init__(self, name: str, kind: str, P0: list[np.ndarray], der: Derivatives, order: int,
                 weighted: bool):
        self.name, self.kind, self.P0 = name, kind, P0
        m = len(der.M0)
        self.cons = constraints(kind, m)
        self.modes = n_modes(kind, m)
        Mt = der.M0
        self.V = None
        if weighted:
            self.V = []
            for i, j, d in self.cons:
                S = P0[i] - Mt[d].T @ P0[j] @ Mt[d]
                w, U = np.linalg.eigh(0.5 * (S + S.T))
                self.V.append(U @ np.diag(w ** -0.5) @ U.T)
        self.P1, self.P2 = {}, {}
        t0 = time.perf_counter()
        if order >= 1:
            for a in der.moving:
                G = der.G[a]
                rhs = [G[d].T @ P0[j] @ Mt[d] + Mt[d].T @ P0[j] @ G[d] for i, j, d in self.cons]
                self.P1[a] = lsqr_terms(Mt, self.cons, self.modes, rhs, self.V)
        if order >= 2:
            for (a, b), H in der.H.items():
                Ga, Gb = der.G[a], der.G[b]
                Pa, Pb = self.P1[a], self.P1[b]
                rhs = []
                for i, j, d in self.cons:
                    M0 = Mt[d]
                    if a == b:
                        r = (Ga[d].T @ P0[j] @ Ga[d] + 0.5 * (H[d].T @ P0[j] @ M0 + M0.T @ P0[j] @ H[d])
                             + Ga[d].T @ Pa[j] @ M0 + M0.T @ Pa[j] @ Ga[d])
                    else:
                        r = (Ga[d].T @ P0[j] @ Gb[d] + Gb[d].T @ P0[j] @ Ga[d] + H[d].T @ P0[j] @ M0
                             + M0.T @ P0[j] @ H[d] + Ga[d].T @ Pb[j] @ M0 + M0.T @ Pb[j] @ Ga[d]
                             + Gb[d].T @ Pa[j] @ M0 + M0.T @ Pa[j] @ Gb[d])
                    rhs.append(r)
                self.P2[(a, b)] = lsqr_terms(Mt, self.cons, self.modes, rhs, self.V)
        self.seconds = time.perf_counter() - t0

    def P_at(self, u: np.ndarray) -> list[np.ndarray]:
        out = []
        for k in range(self.modes):
            P = self.P0[k].copy()
            for a, Pa in self.P1.items():
                P += u[a] * Pa[k]
            for (a, b), Pab in self.P2.items():
                P += u[a] * u[b] * Pab[k]
            out.append(0.5 * (P + P.T))
        return out

    def margin(self, u: np.ndarray, Mu: list[np.ndarray]) -> float:
        P = self.P_at(u)
        L = []
        for p in P:
            try:
                L.append(np.linalg.inv(np.linalg.cholesky(p)))
            except np.linalg.LinAlgError:
                return -np.inf
        worst = np.inf
        for i, j, d in self.cons:
            S = P[i] - Mu[d].T @ P[j] @ Mu[d]
            T = L[i] @ S @ L[i].T
            worst = min(worst, float(np.linalg.eigvalsh(0.5 * (T + T.T))[0]))
        return worst


FINE = (0.1, 0.125, 0.15, 0.175, 0.2, 0.25, 0.3, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7)


def study(spec, design, name: str, second: bool, fine: bool = False) -> list[str]:
    lines = []

    def say(s: str) -> None:
        print(s, flush=True)
        lines.append(s)

    t0 = time.perf_counter()
    loop, box, M, slopes, W, how, k1, found = nominal_setup(spec, design)
    der = Derivatives(loop, W, second)
    Mt = der.M0
    m = len(Mt)
    c0 = max(float(np.linalg.norm(A, 2)) for A in Mt)
    say(f"**{name}**: dim {loop.dim}, delays {loop.delays}, {len(der.moving)} moving parameters; "
        f"candidate contraction {c0:.4f} (P = W'W: margin {1 - c0 ** 2:.4f}); k_unstable {found['k']:.3g}; "
        f"setup and derivatives {time.perf_counter() - t0:.1f} s")
    # nominal SDPs
    nominal = {}
    for kind in () if fine else ("common", "last", "next"):
        P, t, dt = nominal_sdp(Mt, constraints(kind, m), n_modes(kind, m))
        nominal[kind] = P
        cond = max(float(np.linalg.cond(p)) for p in P)
        say(f"  nominal SDP `{kind}`: margin t = {t:.4f} (contraction <= {np.sqrt(max(1 - t, 0)):.4f}), "
            f"{len(constraints(kind, m))} + {n_modes(kind, m)} LMI blocks, Clarabel {dt:.1f} s; "
            f"max cond P_j {cond:.3g}")
    eye = [np.eye(loop.dim)]
    fams = []
    order = 2 if second else 1
    q = "quadratic" if second else "affine"

    def add(*args):
        f = Family(*args)
        fams.append(f)
        say(f"  family `{f.name}`: terms {f.seconds:.1f} s")

    add(f"common P=I, {q} (study_pdlf baseline)", "common", eye, der, order, False)
    if fine:
        for kind in ("last", "next"):
            add(f"{kind}: P_j = I, switched {q} terms", kind, eye * m, der, order, False)
    else:
        add("common SDP P, constant", "common", nominal["common"], der, 0, False)
        add(f"common SDP P, {q}", "common", nominal["common"], der, order, False)
    for kind in () if fine else ("last", "next"):
        add(f"{kind}: SDP P_j, constant", kind, nominal[kind], der, 0, False)
        add(f"{kind}: P_j = I, switched {q} terms", kind, eye * m, der, order, False)
        if second:
            add(f"{kind}: SDP P_j, affine", kind, nominal[kind], der, 1, False)
        add(f"{kind}: SDP P_j, {q}", kind, nominal[kind], der, order, False)
        add(f"{kind}: SDP P_j, {q}, S-weighted", kind, nominal[kind], der, order, True)
    moving = np.array(der.moving)
    rng = np.random.default_rng(SEED)
    signs = [np.sign(rng.standard_normal(len(moving))) for _ in range(VERTICES)]
    dirs = [found["direction"][moving], -found["direction"][moving]] + signs
    table = {f.name: [] for f in fams}
    t1 = time.perf_counter()
    ks = FINE if fine else KS
    for k in ks:
        worst = {f.name: np.inf for f in fams}
        for s in dirs:
            u = np.zeros(der.m)
            u[moving] = k * s
            Mu = der.at(u)
            for f in fams:
                worst[f.name] = min(worst[f.name], f.margin(u, Mu))
        for f in fams:
            table[f.name].append(worst[f.name])
    say(f"  sampling {len(dirs)} points x {len(ks)} k: {time.perf_counter() - t1:.1f} s")
    say("")
    say("| family | reach | " + " | ".join(f"k={k}" for k in ks) + " |")
    say("|---|---|" + "---|" * len(ks))
    for f in fams:
        vals = table[f.name]
        reach = 0.0
        for k, v in zip(ks, vals):
            if v > 0:
                reach = k
            else:
                break
        say(f"| {f.name} | {reach} | " + " | ".join("-inf" if v == -np.inf else f"{v:.3g}" for v in vals) + " |")
    say(f"(total {time.perf_counter() - t0:.1f} s)")
    say("")
    return lines


def pointwise(spec, design, name: str, kinds: list[str]) -> None:
    """The best margin of each kind at single parameter points at 1 sigma (the search's direction, one random
    vertex): what a function re-solved at every point could have, with no interpolation in ``u``."""
    from maglevctl.certify import robust_balls, robust_loop, robust_proof

    loop = robust_loop.build_loop(spec, design, sorted(design.remote.A_star))
    M = robust_loop.deployed_loops(loop, loop.box.base)
    W, how, k1 = robust_balls._lyapunov_candidate(loop, design, M, robust_balls._slopes_float(loop))
    found = robust_loop._search_unstable(loop, robust_proof._largest_k(spec, loop.box))
    der = Derivatives(loop, W, False)
    moving = np.array(der.moving)
    rng = np.random.default_rng(SEED)
    signs = [np.sign(rng.standard_normal(len(moving))) for _ in range(VERTICES)]
    for label, s in (("direction", found["direction"][moving]), ("vertex 0", signs[0])):
        u = np.zeros(der.m)
        u[moving] = s
        Mu = der.at(u)
        m = len(Mu)
        for kind in kinds:
            P, t, dt = nominal_sdp(Mu, constraints(kind, m), n_modes(kind, m))
            print(f"**{name}** pointwise at 1 sigma, {label}: `{kind}` margin t = {t:.4g}, Clarabel {dt:.1f} s",
                  flush=True)


def main(argv: list[str]) -> None:
    from maglevctl.io.design_h5 import read_design
    from maglevctl.io.specs import load_spec_file

    second, fine = True, False
    if argv[:1] == ["--fine"]:
        fine, argv = True, argv[1:]
    if argv[:1] == ["--affine"]:
        second, argv = False, argv[1:]
    spec = load_spec_file(SPEC).spec
    if argv[:1] == ["--pointwise"]:
        for path in argv[1:] or DEFAULT:
            pointwise(spec, read_design(path), Path(path).name, ["common", "next"])
        return
    for path in argv or DEFAULT:
        study(spec, read_design(path), Path(path).name, second, fine)


if __name__ == "__main__":
    main(sys.argv[1:])
