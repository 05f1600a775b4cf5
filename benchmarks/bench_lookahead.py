"""The deployable search with and without its parallel look-ahead, in one process.

Run from the repository root::

    .venv/bin/python benchmarks/bench_lookahead.py [SPEC] [--integral] [--repeat K]

Builds the inputs of :func:`maglevctl.remote.deployable.design_deployable` the way
``design-remote`` does (``run_design_remote`` with the search stopped at that call),
then runs the search ``K`` times each way, alternating: ``lookahead=False`` (one
probe at a time, the serial search) and ``lookahead=True`` (the next probe and a
guess of the one after solved side by side in forked workers, where the load average
leaves a core free, or always with ``--force``).  Prints wall and
CPU seconds (this process and its reaped workers) of each, their ratios, the
load average, and whether the two give the same result bit for bit (F, X, theta,
the probes).  Nothing is written into the tests.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._common import cpu_seconds, deployable_inputs  # noqa: E402 (after the path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("spec", nargs="?", default=str(ROOT / "plants" / "triple_maglev.yaml"))
    ap.add_argument("--integral", action="store_true")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--force", action="store_true",
                    help="look ahead whatever the load average (the library does so only with a core to spare)")
    args = ap.parse_args()

    from maglevctl.domain.threads import blas_threads
    from maglevctl.remote import deployable as dp

    if args.force:
        dp.spare_workers = lambda workers=None: workers or os.cpu_count() or 1
    inputs, kw = deployable_inputs(Path(args.spec), integral=args.integral)

    results = {False: [], True: []}
    times = {False: [], True: []}
    with blas_threads():
        for _ in range(args.repeat):
            for look in (False, True):
                w0, c0 = time.perf_counter(), cpu_seconds()
                res = dp.design_deployable(*inputs, **kw, lookahead=look)
                times[look].append((time.perf_counter() - w0, cpu_seconds() - c0))
                results[look].append(res)
    a, b = results[False][0], results[True][0]
    same = all(np.array_equal(r.F, a.F) and np.array_equal(r.X, a.X) and r.theta == a.theta
               and r.steps == a.steps for r in results[False] + results[True])
    print(f"{args.spec} {'integral' if args.integral else 'plain'}: theta {a.theta:g} 1/s, {a.n_solves} probes, "
          f"{a.rounds} rounds; load average {os.getloadavg()[0]:.2f}")
    for look in (False, True):
        w = [t[0] for t in times[look]]
        c = [t[1] for t in times[look]]
        print(f"  lookahead={look!s:<5}  wall {min(w):6.1f} s (min of {len(w)})  CPU {min(c):6.1f} s")
    wr = min(t[0] for t in times[True]) / min(t[0] for t in times[False])
    cr = min(t[1] for t in times[True]) / min(t[1] for t in times[False])
    print(f"  ratio lookahead / serial: wall {wr:.2f}, CPU {cr:.2f}; bit-identical results: {same}")
    _ = b


if __name__ == "__main__":
    main()
