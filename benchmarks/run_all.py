"""Every benchmark, one process each, on this machine: ``make bench``.

Runs, from the repository root and in this order:

a. ``benchmarks/bench_remote.py``: design-remote on the paper's rig against
   the straightforward cvxpy script; ``benchmarks/bench_deployable.py``: the
   robust default (deployable) design-remote, and one of its solves against
   the same LMI blocks in cvxpy + Clarabel;
b. ``benchmarks/bench_scale.py``: design-remote + verify for n = 3, 4, 6, 8,
   12 at N = 4 (regular polygons, symmetry split), for jittered polygons of
   n = 3, 4, 6, 8 (full LMI), and for N = 2, 4, 6, 8 on the paper's rig (each
   case in its own process), with the log-log plot in ``benchmarks/plots/``;
c. ``benchmarks/bench_ipm.py``: one interior-point solve of the full LMI on
   jittered n = 6, 8, 12 with its CPU breakdown, and the svec Schur assembly
   against the former vec one;
   ``benchmarks/bench_simulate.py``: Monte Carlo throughput against
   ``control.forced_response`` and the numpy engine (wall and CPU);
d. ``benchmarks/bench_startup.py``: start-up time of ``maglevctl --help``.

Each prints its own table; nothing is written to the tests.  Extra
arguments are passed to bench_scale (e.g. ``--n 3,4,6 --timeout 600``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PLOT = ROOT / "benchmarks" / "plots" / "scale_time.png"


def _run(label: str, args: list[str]) -> int:
    print(f"\n==== {label}: {' '.join(args)}", flush=True)
    env = dict(os.environ, OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"))
    t0 = time.perf_counter()
    code = subprocess.run([sys.executable, *args], cwd=ROOT, env=env).returncode
    print(f"==== {label}: exit {code}, {time.perf_counter() - t0:.1f} s", flush=True)
    return code


def main(argv: list[str]) -> int:
    codes = [
        _run("remote vs straightforward", ["-m", "benchmarks.bench_remote"]),
        _run("deployable design-remote vs straightforward", ["-m", "benchmarks.bench_deployable"]),
        _run("scale", ["benchmarks/bench_scale.py", "--plot", str(PLOT), "--jittered", "3,4,6,8,12", *argv]),
    ]
    codes.append(_run("interior-point solve at scale", ["benchmarks/bench_ipm.py", "--n", "6,8,12", "--vec"]))
    if (ROOT / "benchmarks" / "bench_simulate.py").exists():
        codes.append(_run("simulate throughput", ["benchmarks/bench_simulate.py"]))
    codes.append(_run("start-up", ["benchmarks/bench_startup.py"]))
    return max(codes)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
