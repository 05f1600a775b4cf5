"""One interior-point solve of the common-gain LMI on jittered platforms, with a CPU breakdown.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ipm.py [--n 6,8,12] [--theta 45] [--vec]

For each n: ``new-plant -n n --jitter 0.02 --seed 1`` (N = 4, 3 delays),
design-local, the lifted pairs (no integrator), balanced as the search does,
then ``MarginSDP.solve`` at one theta.  Printed: lifted dimension, Schur
size nv, iterations, CPU seconds of the solve and of its Schur assembly and
Cholesky factorisations, and the eigendecomposition fallbacks.  ``--vec``
also times the former vec-coordinate assembly (``_schur_vec``) in the same
process, the baseline of the svec one.  CPU time (all threads) is reported
because the machine is shared; wall time alongside.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def _timed(acc: dict, key: str, f):
    def g(*a, **k):
        c = time.process_time()
        try:
            return f(*a, **k)
        finally:
            acc[key] = acc.get(key, 0.0) + time.process_time() - c
            acc["n_" + key] = acc.get("n_" + key, 0) + 1
    return g


def case(n: int, theta: float, vec: bool) -> None:
    from typer.testing import CliRunner

    from maglevctl.cli.main import app
    from maglevctl.io.specs import load_spec_file
    from maglevctl.io.design_h5 import read_design
    from maglevctl.local.design import local_loop_of
    from maglevctl.remote import lmi, lmi_ipm
    from maglevctl.remote.family import lift_design

    with tempfile.TemporaryDirectory(prefix="bench_ipm_") as tmp:
        plant, local = Path(tmp) / "p.yaml", Path(tmp) / "l.h5"
        for args in (["new-plant", "-n", str(n), "--jitter", "0.02", "--seed", "1", "-o", str(plant)],
                     ["design-local", str(plant), "-o", str(local)]):
            r = CliRunner().invoke(app, args)
            if r.exit_code:
                sys.exit(f"{args[0]} failed: {r.output}")
        spec = load_spec_file(plant).spec
        fam = lift_design(spec, local_loop_of(spec, read_design(local)))
    ds = sorted(fam.A_star)
    A = [fam.A_star[d] for d in ds]
    B = [fam.B_star[d] for d in ds]
    D = lmi._balance(A, B)
    prob = lmi_ipm.MarginSDP([(1 / D)[:, None] * a * D[None, :] for a in A], [(1 / D)[:, None] * b for b in B])
    acc: dict = {}
    prob._schur = _timed(acc, "schur", prob._schur)
    saved = lmi_ipm.cho_factor, lmi_ipm.eigh
    lmi_ipm.cho_factor = _timed(acc, "cholesky", lmi_ipm.cho_factor)
    lmi_ipm.eigh = _timed(acc, "eigh", lmi_ipm.eigh)
    lam = float(np.exp(-2 * theta * spec.remote_period))
    lmi_ipm.MarginSDP(prob.A_list[:1], prob.B_list[:1]).solve(0.5)  # warm-up: compile / load the kernel
    acc.clear()
    w, c = time.perf_counter(), time.process_time()
    res = prob.solve(lam)
    cpu, wall = time.process_time() - c, time.perf_counter() - w
    lmi_ipm.cho_factor, lmi_ipm.eigh = saved
    line = (f"| {n} | {prob.n} | {prob.nv} | {res.iterations} | {res.status} | {cpu:.2f} | {wall:.2f} | "
            f"{acc.get('schur', 0):.2f} | {acc.get('cholesky', 0):.2f} ({acc.get('n_cholesky', 0)}) | "
            f"{acc.get('n_eigh', 0)} |")
    if vec:
        rng = np.random.default_rng(0)
        G = [rng.standard_normal((2 * prob.n, 2 * prob.n)) for _ in range(prob.p)]
        Vs = [g @ g.T + 2 * prob.n * np.eye(2 * prob.n) for g in G]
        Vs += [np.eye(prob.n) * 2.0, np.array([[1.5]])]
        times = {}
        for name in ("_schur_vec", "_schur"):
            f = getattr(lmi_ipm.MarginSDP, name)
            best = float("inf")
            for _ in range(3):
                c = time.process_time()
                f(prob, Vs, lam)
                best = min(best, time.process_time() - c)
            times[name] = best
        line += f" {1e3 * times['_schur_vec']:.0f} → {1e3 * times['_schur']:.0f} ms |"
    print(line, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="6,8,12")
    ap.add_argument("--theta", type=float, default=45.0)
    ap.add_argument("--vec", action="store_true", help="also time the former vec-coordinate Schur assembly")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("| n | lifted dim | nv | iterations | status | CPU s | wall s | Schur CPU s | Cholesky CPU s (calls) "
          "| eigh fallbacks |" + (" Schur per iteration, vec → svec (CPU) |" if args.vec else ""))
    print("|---|---|---|---|---|---|---|---|---|---|" + ("---|" if args.vec else ""))
    for n in (int(v) for v in args.n.split(",") if v.strip()):
        case(n, args.theta, args.vec)


if __name__ == "__main__":
    main()
