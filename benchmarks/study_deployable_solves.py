"""The deployable search's BlockSDP solves, captured from a design-remote run and replayed under variants.

Usage (from the repository root)::

    # capture: every solve_at_rate call of one design-remote run (search, scenario rounds, Pareto table)
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/study_deployable_solves.py capture SPEC DESIGN.h5 OUT_DIR \
        [--integral] [--tradeoff 6]
    # replay: the same problems with the solver's start X = x I at other x, or with the amplitude rows
    # added only where the solution violates them (a cutting-plane loop), against the solver as it is
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/study_deployable_solves.py replay 'OUT_DIR/*.pkl' \
        [--x-start 1e-3,1e-4] [--lazy-amplitude] [--profile]

A study, not a benchmark of the product: it prints per problem the interior-point iterations, the
verdict (the solve's status and whether the independent check passes) and CPU seconds of each variant,
then the totals; ``--profile`` prints cProfile's top functions of the first problem's solve.  The
verdict of each variant is compared with the solver's own: a variant that changes a verdict would
change which rates the search probes.  Nothing here is written into the tests; the numbers are in
benchmarks/README.md ("Session 14").
"""

from __future__ import annotations

import argparse
import cProfile
import glob
import itertools
import os
import pickle
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import maglevctl.remote.deployable as dp  # noqa: E402 (after the path)
from maglevctl.remote.lmi_ipm import BlockSDP  # noqa: E402


def capture(args: argparse.Namespace) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    real = dp.solve_at_rate
    count = itertools.count()

    def recorded(models, D, theta, T, req, decide=False, stop_infeasible=False):
        got = real(models, D, theta, T, req, decide=decide, stop_infeasible=stop_infeasible)
        with open(out / f"solve.{os.getpid()}.{next(count):03d}.pkl", "wb") as f:
            pickle.dump({"models": list(models), "D": D, "theta": theta, "T": T, "req": req, "decide": decide,
                         "stop_infeasible": stop_infeasible}, f)
        return got

    dp.solve_at_rate = recorded  # the search and the Pareto table both look it up on the module
    from maglevctl.cli.entry import main

    sys.argv = ["maglevctl", "design-remote", args.spec, args.design, "-o", str(out / "design.h5"), "--force",
                "--no-gate-check", "--integral" if args.integral else "--no-integral", "--tradeoff", str(args.tradeoff)]
    main()


def _blocks(p: dict) -> tuple[int, int, list]:
    models = p["models"]
    n = models[0].n_xi
    m = next(iter(models[0].B.values())).shape[1]
    return n, m, dp._blocks(models, p["D"], p["theta"], p["T"], p["req"])


def _solve(p: dict, n: int, m: int, blocks: list, x_start: float = 1.0) -> tuple:
    sdp = BlockSDP(n, m, blocks, x_start=x_start)
    t0 = time.process_time()
    res = sdp.solve(abstol=dp.SEARCH_ABSTOL, reltol=dp.SEARCH_RELTOL, decide=p["decide"],
                    stop_infeasible=p["stop_infeasible"])
    return res, time.process_time() - t0


def _checked(p: dict, res) -> bool:
    D = p["D"]
    X = res.X * np.outer(D, D)
    M = res.M * D[None, :]
    F = np.linalg.solve(X.T, M.T).T
    return bool(res.t > 0 and dp.passes(dp.check_design(p["models"], F, 0.5 * (X + X.T), p["theta"], p["T"],
                                                        p["req"], D)))


def _min_eig(block, res) -> float:
    S = block.C.copy()
    for P, Q in block.x_terms:
        S = S + P @ res.X @ Q.T + Q @ res.X @ P.T
    for P, Q in block.m_terms:
        S = S + P @ res.M @ Q.T + Q @ res.M.T @ P.T
    return float(np.linalg.eigvalsh(S)[0])


def _lazy(p: dict, n: int, m: int, blocks: list) -> tuple:
    """The amplitude rows (the (n + 1)-blocks) added only where a solution has less slack than its margin t."""
    rows = [i for i, b in enumerate(blocks) if b.size == n + 1 and b.margin]
    others = [i for i in range(len(blocks)) if i not in rows]
    active: list[int] = []
    its, secs, rounds = 0, 0.0, 0
    while True:
        rounds += 1
        res, dt = _solve(p, n, m, [blocks[i] for i in others + active])
        its, secs = its + res.iterations, secs + dt
        bad = [] if res.t <= 0 else [i for i in rows if i not in active and _min_eig(blocks[i], res) < res.t]
        if not bad:
            return res, its, secs, rounds, len(active), len(rows)
        active += bad


def replay(args: argparse.Namespace) -> None:
    files = sorted(glob.glob(args.pattern))
    starts = [float(v) for v in args.x_start.split(",")] if args.x_start else []
    names = ["as is"] + [f"x_start {x:g}" for x in starts] + (["lazy rows"] if args.lazy_amplitude else [])
    total_it = dict.fromkeys(names, 0)
    total_s = dict.fromkeys(names, 0.0)
    changed = dict.fromkeys(names, 0)
    for k, f in enumerate(files):
        p = pickle.load(open(f, "rb"))
        n, m, blocks = _blocks(p)
        if args.profile and k == 0:
            prof = cProfile.Profile()
            prof.enable()
        base, dt = _solve(p, n, m, blocks)
        if args.profile and k == 0:
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(12)
        ok0 = _checked(p, base)
        row = [("as is", base.iterations, dt, base.status, ok0, "")]
        for x in starts:
            res, dt = _solve(p, n, m, blocks, x)
            row.append((f"x_start {x:g}", res.iterations, dt, res.status, _checked(p, res), ""))
        if args.lazy_amplitude:
            res, its, secs, rounds, act, nrows = _lazy(p, n, m, blocks)
            row.append(("lazy rows", its, secs, res.status, _checked(p, res), f" ({rounds} solves, {act}/{nrows} rows)"))
        for name, it, dt, status, ok, note in row:
            total_it[name] += it
            total_s[name] += dt
            changed[name] += ok != ok0
        print(f"{Path(f).name}: {len(p['models'])} plants, {len(blocks)} blocks, theta {p['theta']:g}, "
              + ("decide" if p["decide"] else "to the tolerances") + " | "
              + " | ".join(f"{name}: {it} it {status} check {'pass' if ok else 'fail'} {dt:.2f} s{note}"
                           for name, it, dt, status, ok, note in row), flush=True)
    print("iterations", total_it)
    print("CPU seconds", {k: round(v, 1) for k, v in total_s.items()})
    print("verdicts changed", changed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("spec")
    c.add_argument("design")
    c.add_argument("out")
    c.add_argument("--integral", action="store_true")
    c.add_argument("--tradeoff", type=int, default=6)
    r = sub.add_parser("replay")
    r.add_argument("pattern")
    r.add_argument("--x-start", default="")
    r.add_argument("--lazy-amplitude", action="store_true")
    r.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    capture(args) if args.cmd == "capture" else replay(args)


if __name__ == "__main__":
    main()
