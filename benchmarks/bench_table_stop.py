"""The deployable Pareto table with its failing rates solved to optimality and stopped at the search's verdict.

Usage (from the repository root)::

    .venv/bin/python benchmarks/bench_table_stop.py [SPEC] [--plain] [--repeat K]

Runs design-remote on SPEC (default: the rig; with remote integral action
unless ``--plain``) once, then :func:`maglevctl.remote.stage.deployable_tradeoff`
(6 points) ``K`` times each way, alternating: with every rate solved to the
tolerances (``stop_infeasible`` forced off: the table before session 10) and
as the library runs it.  Prints each table's CPU seconds, the status and
iterations of its solves, and whether the two tables are the same.  Nothing
is written into the tests.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._common import cpu_seconds  # noqa: E402 (after the path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("spec", nargs="?", default=str(ROOT / "plants" / "triple_maglev.yaml"))
    ap.add_argument("--plain", action="store_true", help="without remote integral action")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()

    from maglevctl.io.specs import load_spec_file
    from maglevctl.local.stage import run_design_local
    from maglevctl.remote import deployable as dp
    from maglevctl.remote import lmi_ipm
    from maglevctl.remote import stage as st

    loaded = load_spec_file(args.spec)
    stage = st.run_design_remote(loaded, run_design_local(loaded).design, integral=not args.plain)
    log: list = []
    real_solve, real_at_rate = lmi_ipm.BlockSDP.solve, dp.solve_at_rate

    def solve(self, *a, **kw):
        res = real_solve(self, *a, **kw)
        log.append(f"{res.status} {res.iterations}")
        return res

    def to_optimality(*a, **kw):
        return real_at_rate(*a, **{**kw, "stop_infeasible": False})

    lmi_ipm.BlockSDP.solve = solve
    tables = {}
    try:
        for _ in range(args.repeat):
            for tag, at_rate in (("to optimality", to_optimality), ("now", real_at_rate)):
                dp.solve_at_rate = at_rate
                log.clear()
                c = cpu_seconds()
                rows = st.deployable_tradeoff(loaded.spec, stage, 6)
                print(f"  {tag:>13}: CPU {cpu_seconds() - c:6.2f} s; solves {', '.join(log)}; "
                      f"load average {os.getloadavg()[0]:.1f}")
                tables.setdefault(tag, repr(rows))
    finally:
        lmi_ipm.BlockSDP.solve, dp.solve_at_rate = real_solve, real_at_rate
    print(f"  the same table: {tables['to optimality'] == tables['now']}")


if __name__ == "__main__":
    main()
