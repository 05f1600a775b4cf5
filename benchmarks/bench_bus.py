"""Cost of ``simulate --delays bus``: the fieldbus event simulation against the i.i.d. delay draws.

Run from the repository root::

    .venv/bin/python benchmarks/bench_bus.py [--repeats 5] [--runs 32]

Reported, each as the median of the repeats and as a ratio to the baseline
measured in the same process:

* the delay draws of one 5 s run (250 remote periods) on the rig of
  plants/triple_maglev_profibus.yaml: ``BusSimulator.draw`` against
  ``Generator.choice`` with the model's probabilities;
* a batch of ``--runs`` hierarchical runs of 5 s (linear plant, noise on)
  through ``run_batch``, with the bus sampler against without it (the design
  is built once, design-local and design-remote without the per-delay report).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "plants" / "triple_maglev_profibus.yaml"
PERIODS = 250  # 5 s at T = 20 ms


def _median_time(fn, repeats: int) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main(argv: list[str]) -> None:
    import numpy as np

    from maglevctl.io.specs import load_spec_file
    from maglevctl.local.stage import run_design_local
    from maglevctl.network.delays import delay_model
    from maglevctl.network.events import bus_simulator
    from maglevctl.remote.stage import run_design_remote
    from maglevctl.simulate.engine import Experiment, run_batch

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--runs", type=int, default=32)
    args = ap.parse_args(argv)

    loaded = load_spec_file(SPEC)
    spec = loaded.spec
    pb = spec.network.profibus
    model = delay_model(pb, spec.sampling.T0)
    sim = bus_simulator(pb, spec.sampling.T0, spec.sampling.N)
    probs = np.array(model.probabilities)

    def iid() -> None:
        for i in range(100):
            np.random.default_rng(i).choice(len(probs), size=PERIODS, p=probs)

    def bus() -> None:
        for i in range(100):
            sim.draw(np.random.default_rng(i), PERIODS)

    t_iid = _median_time(iid, args.repeats) / 100
    t_bus = _median_time(bus, args.repeats) / 100
    print(f"{'delay draws of one 5 s run':<40} {'median ms':>10} {'ratio':>7}")
    print(f"{'  i.i.d. (Generator.choice)':<40} {t_iid * 1e3:>10.3f} {1.0:>7.2f}")
    print(f"{'  bus event simulation':<40} {t_bus * 1e3:>10.3f} {t_bus / t_iid:>7.2f}")

    local = run_design_local(loaded).design
    d = run_design_remote(spec, local, per_delay=False).design
    exp = Experiment(spec=spec, local=d.local, remote=d.remote, kalman=d.kalman, duration=PERIODS * 0.02,
                     plant_model="linear")
    runs = list(range(args.runs))
    base = _median_time(lambda: run_batch(exp, runs, 0), args.repeats)
    with_bus = _median_time(lambda: run_batch(Experiment(**{**exp.__dict__, "delay_sampler": sim}), runs, 0),
                            args.repeats)
    print(f"{f'run_batch, {args.runs} runs of 5 s (linear plant)':<40} {'median s':>10} {'ratio':>7}")
    print(f"{'  i.i.d. delays':<40} {base:>10.3f} {1.0:>7.2f}")
    print(f"{'  --delays bus':<40} {with_bus:>10.3f} {with_bus / base:>7.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
