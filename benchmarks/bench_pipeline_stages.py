"""Where a ``pipeline`` run spends its time: wall and CPU seconds per stage, in one process.

Usage (from the repository root)::

    .venv/bin/python benchmarks/bench_pipeline_stages.py [SPEC] [--out DIR]

Runs :func:`maglevctl.cli.pipeline.pipeline_command` on SPEC (default: the
rig, plants/triple_maglev.yaml) with each stage's ``maglevctl.api.commands`` function wrapped
by a timer.  CPU seconds count this process and its forked workers (the
scenario plants, the per-delay searches), so on a loaded machine they say
more than the wall time.  Printed per stage: wall [s], CPU [s] and the
stage's share of the whole run's wall time (the ratio against the run, the
baseline in the same process).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._common import cpu_seconds  # noqa: E402 (after the path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("spec", nargs="?", default=str(ROOT / "plants" / "triple_maglev.yaml"))
    ap.add_argument("--out", default=None, help="output folder (default: a temporary one)")
    args = ap.parse_args()

    t_import, c_import = time.perf_counter(), cpu_seconds()
    import maglevctl.api.commands as commands
    import maglevctl.report as report
    from maglevctl.cli import pipeline

    wall: dict[str, float] = defaultdict(float)
    cpu: dict[str, float] = defaultdict(float)
    wall["imports"], cpu["imports"] = time.perf_counter() - t_import, cpu_seconds() - c_import

    def timed(name: str, fn):
        def wrapper(*a, **kw):
            t, c = time.perf_counter(), cpu_seconds()
            try:
                return fn(*a, **kw)
            finally:
                wall[name] += time.perf_counter() - t
                cpu[name] += cpu_seconds() - c

        return wrapper

    # the pipeline is composed of maglevctl.api.commands calls, looked up on the module at call time
    patches = [(commands, "check", "check"), (commands, "design_local", "design-local"),
               (commands, "design_remote", "design-remote"), (commands, "verify", "verify"),
               (commands, "codegen", "codegen"), (commands, "simulate", "simulate"),
               (report, "write_report", "report")]
    for mod, attr, name in patches:
        setattr(mod, attr, timed(name, getattr(mod, attr)))
    import maglevctl.api.stages as api_stages

    # api.stages.tradeoff calls the rate_tradeoff it imported from remote.stage: patched where it is looked up
    api_stages.rate_tradeoff = timed("design-remote: Pareto table", api_stages.rate_tradeoff)

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "build"
        t0, c0 = time.perf_counter(), cpu_seconds()
        pipeline.pipeline_command(Path(args.spec), out, integral=True, force=True, quiet=True)
        total, total_cpu = time.perf_counter() - t0, cpu_seconds() - c0
    print(f"pipeline {args.spec}: {total:.1f} s wall, {total_cpu:.1f} s CPU (imports before it: "
          f"{wall['imports']:.1f} s)")
    print(f"  {'stage':<30} {'wall [s]':>9} {'CPU [s]':>8} {'share':>6}")
    for name in ["check", "design-local", "design-remote", "design-remote: Pareto table", "verify", "codegen",
                 "simulate", "report"]:
        print(f"  {name:<30} {wall[name]:>9.1f} {cpu[name]:>8.1f} {wall[name] / total:>6.1%}")
    rest = total - sum(wall[n] for n in wall if n not in ("imports", "design-remote: Pareto table"))
    print(f"  {'(the rest: summaries, rollback)':<30} {rest:>9.1f}")


if __name__ == "__main__":
    main()
