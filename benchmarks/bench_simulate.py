"""Monte Carlo throughput against python-control's forced_response.

Throughput is counted in fast-rate (T0) platform steps per second, summed
over runs.  The reference is ``control.forced_response`` on the same linear
local-only closed loop (chi+ = A0 chi + B0 r plus the load input), one run per
call, in one process.  Ours: :func:`maglevctl.simulate.engine.monte_carlo`
batched over runs, with the linear plant (same loop, plus noise and
saturation), with the nonlinear plant (RK4 substeps, parameter spreads), and
the hierarchical loop on the linear plant (the certified remote level of
``design-remote``: Kalman filter, delays, freeze/sync timing), for scale.

Usage: ``python benchmarks/bench_simulate.py [--runs 512] [--duration 2]``
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path

import control
import numpy as np

from maglevctl.simulate.engine import Experiment, monte_carlo, rk4_substeps
from maglevctl.io.specs import load_spec_file
from maglevctl.local.stage import run_design_local
from maglevctl.remote.stage import run_design_remote

ROOT = Path(__file__).resolve().parent.parent


def _timed(fn, repeats: int) -> tuple[float, float]:
    """Best wall and best CPU time [s] of ``repeats`` calls (the machine is shared: the best is the
    least disturbed, and CPU time is what the call itself used)."""
    walls, cpus = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=512)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--reference-runs", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--numpy-runs", type=int, default=128, help="runs of the numpy reference engine")
    args = ap.parse_args()
    loaded = load_spec_file(ROOT / "plants" / "triple_maglev.yaml")
    spec = loaded.spec
    design = run_design_local(loaded).design
    n_steps = int(round(args.duration / spec.sampling.T0))

    cl = design.local_closed_loop
    sys = control.ss(cl["A0"], cl["B0"], np.eye(cl["A0"].shape[0]), 0, spec.sampling.T0)
    u = np.zeros((3, n_steps))
    rng = np.random.default_rng(0)

    def reference() -> None:
        for _ in range(args.reference_runs):
            control.forced_response(sys, U=u + 0.01 * rng.standard_normal(u.shape))

    wall, cpu = _timed(reference, args.repeats)
    ref = {"wall": args.reference_runs * n_steps / wall, "cpu": args.reference_runs * n_steps / cpu}
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; best of {args.repeats}")
    print("| what | steps/s (wall) | ratio (wall) | steps/s (CPU) | ratio (CPU) |")
    print("|---|---|---|---|---|")
    print(f"| control.forced_response, linear local loop (1 run/call) | {ref['wall']:,.0f} | 1 | {ref['cpu']:,.0f} | 1 |")

    hier = run_design_remote(spec, design, per_delay=False).design
    for label, model, remote, engine, runs in (
            ("linear plant, local only", "linear", None, "numba", args.runs),
            ("nonlinear plant, local only (RK4, spreads)", "nonlinear", None, "numba", args.runs),
            ("nonlinear plant, local only, numpy engine", "nonlinear", None, "numpy", args.numpy_runs),
            ("linear plant, hierarchical", "linear", hier, "numba", args.runs),
            ("nonlinear plant, hierarchical (RK4, spreads)", "nonlinear", hier, "numba", args.runs)):
        exp = Experiment(spec=spec, local=design.local, remote=None if remote is None else remote.remote,
                         kalman=None if remote is None else remote.kalman, duration=args.duration,
                         plant_model=model, uncertainty=model == "nonlinear", substeps=rk4_substeps(spec))
        # warm-up: numba compiles (or loads its cache) once per process; not part of the throughput
        monte_carlo(replace(exp, duration=10 * spec.sampling.T0), 2, seed=0, engine=engine)
        wall, cpu = _timed(lambda: monte_carlo(exp, runs, seed=0, engine=engine), args.repeats)
        rate = {"wall": runs * n_steps / wall, "cpu": runs * n_steps / cpu}
        print(f"| monte_carlo, {label}, {runs} runs | {rate['wall']:,.0f} | {rate['wall'] / ref['wall']:.1f}x "
              f"| {rate['cpu']:,.0f} | {rate['cpu'] / ref['cpu']:.1f}x |", flush=True)


if __name__ == "__main__":
    main()
