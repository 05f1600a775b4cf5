"""The robust default design-remote on the paper's rig against a straightforward cvxpy script of the same LMIs.

Run from the repository root::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_deployable [--integral] [--skip-straightforward]

1. maglevctl: ``run_design_remote`` with the rig's defaults (deployable
   search with constraint generation over scenario plants; no per-delay
   report), wall and CPU time, and the deployable part alone.
2. The straightforward script: the same blocks (decay, bounded-real,
   invariant ellipsoid, amplitude rows; the final design set, the final
   theta) written as one cvxpy problem, ``maximise t`` with every block
   ``>= t I``, solved by Clarabel; one solve, timed against ours per solve
   (one of our solves vs one of its).  CPU times are printed too: on a shared
   machine the wall-clock ratio alone misleads.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def _cvxpy_solve(blocks, n: int, m: int) -> tuple[str, float, float]:
    import cvxpy as cp

    X = cp.Variable((n, n), symmetric=True)
    M = cp.Variable((m, n))
    t = cp.Variable()
    cons = []
    for b in blocks:
        S = b.C
        K = 0
        for P, Q in b.x_terms:
            K = K + P @ X @ Q.T
        for P, Q in b.m_terms:
            K = K + P @ M @ Q.T
        S = b.C + K + K.T
        if b.margin:
            S = S - t * np.eye(b.size)
        cons.append(0.5 * (S + S.T) >> 0)
    prob = cp.Problem(cp.Maximize(t), cons)
    c0, w0 = time.process_time(), time.perf_counter()
    try:
        prob.solve(solver="CLARABEL")
    except Exception as exc:  # a benchmark reports, it does not fail
        return f"error: {exc}", time.perf_counter() - w0, time.process_time() - c0
    return f"{prob.status}, t* = {t.value:.3e}", time.perf_counter() - w0, time.process_time() - c0


def main(argv: list[str]) -> None:
    from pathlib import Path

    from maglevctl.io.specs import load_spec_file
    from maglevctl.local.stage import run_design_local
    from maglevctl.remote import deployable as dp
    from maglevctl.remote.stage import run_design_remote

    integral = "--integral" in argv
    root = Path(__file__).resolve().parent.parent
    loaded = load_spec_file(root / "plants" / "triple_maglev.yaml")
    local = run_design_local(loaded).design
    c0, w0 = time.process_time(), time.perf_counter()
    stage = run_design_remote(loaded.spec, local, integral=integral, per_delay=False)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    dep = stage.deployable
    r = stage.design.remote
    print(f"maglevctl design-remote ({'with' if integral else 'without'} integral action, {r.F.shape[1]} states): "
          f"{wall:.2f} s wall, {cpu:.2f} s CPU; theta {r.theta:.2f} 1/s, ||F|| {np.linalg.norm(r.F, 2):.4g}, "
          f"gamma {dep.gamma * 1e3:.4g} mm, design set {[m.scenario.name for m in dep.models]}, {dep.rounds} rounds, "
          f"deployable search {dep.n_solves} solves in {dep.solve_time_s:.2f} s wall")
    if "--skip-straightforward" in argv:
        return
    T = loaded.spec.remote_period
    D = dp.state_scaling(dep.models[0], r.F)
    blocks = dp._blocks(dep.models, D, dep.theta, T, dep.requirements)
    n, m = r.F.shape[1], r.F.shape[0]
    from maglevctl.remote.lmi_ipm import BlockSDP

    c1, w1 = time.process_time(), time.perf_counter()
    ours = BlockSDP(n, m, blocks).solve(abstol=dp.SEARCH_ABSTOL, reltol=dp.SEARCH_RELTOL)
    ow, oc = time.perf_counter() - w1, time.process_time() - c1
    print(f"one solve at theta {dep.theta:.2f} on the final set ({len(blocks)} blocks): BlockSDP {ours.status}, "
          f"t* = {ours.t:.3e}, {ow:.2f} s wall, {oc:.2f} s CPU")
    status, sw, sc = _cvxpy_solve(blocks, n, m)
    print(f"straightforward cvxpy + Clarabel: {status}, {sw:.2f} s wall, {sc:.2f} s CPU; "
          f"ratio {sw / ow:.1f}x wall, {sc / max(oc, 1e-9):.1f}x CPU")


if __name__ == "__main__":
    main(sys.argv[1:])
