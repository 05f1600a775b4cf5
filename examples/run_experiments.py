"""Run the five experiments of DESIGN.md 7 end to end and print what the model predicts.

Usage::

    python examples/run_experiments.py [OUTDIR] [--remote-method lqr|lmi]

Writes design files, traces.h5 per scenario and PNG plots to OUTDIR
(default ``experiments_out``).  The remote level is designed here by
``maglevctl.core.sim_remote.remote_for_simulation`` (the certified gridded-LMI
gain with ``--remote-method lmi``, about 1.5 min with the integrator; the fast
LQR stand-in by default) until ``maglevctl design-remote`` writes it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from maglevctl.artefacts.design_h5 import write_design
from maglevctl.cli.simulate import simulate_command
from maglevctl.core.sim_remote import remote_for_simulation
from maglevctl.spec import load_spec_file
from maglevctl.workflow import run_design_local

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir", nargs="?", default="experiments_out", type=Path)
    ap.add_argument("--remote-method", default="lqr", choices=["lqr", "lmi"])
    ap.add_argument("--duration", type=float, default=None)
    args = ap.parse_args()
    out: Path = args.outdir
    out.mkdir(parents=True, exist_ok=True)
    single, triple = ROOT / "plants" / "single_maglev.yaml", ROOT / "plants" / "triple_maglev.yaml"
    write_design(out / "single.h5", run_design_local(load_spec_file(single)).design)
    loaded = load_spec_file(triple)
    local = run_design_local(loaded).design
    cl = local.local_closed_loop
    designs = {}
    for integral in (False, True):
        remote, kalman = remote_for_simulation(loaded.spec, cl["A0"], cl["B0"], cl["C0"], integral, args.remote_method)
        designs[integral] = out / f"triple_remote{'_integral' if integral else ''}.h5"
        write_design(designs[integral], dataclasses.replace(local, remote=remote, kalman=kalman))
    runs = [("single", single, out / "single.h5"), ("local-only", triple, designs[False]),
            ("local-only-integral", triple, designs[False]), ("hierarchical", triple, designs[False]),
            ("hierarchical-integral", triple, designs[True])]
    report = {}
    for name, plant, design in runs:
        s = simulate_command(plant, design, name, out / f"{name}.h5", args.duration, 0, 0, None, "nonlinear",
                             None, True, out / "plots")
        report[name] = {k: s[k] for k in ("stays_up", "fall_time_s", "peak_position_error_m",
                                          "final_position_error_m", "agrees_with_paper", "notes")}
        final = s["final_position_error_m"]
        outcome = f"stays up, final z {final * 1e3:.4f} mm" if s["stays_up"] else f"falls at {s['fall_time_s']:.3f} s"
        print(f"{name}: {outcome}, {'agrees with' if s['agrees_with_paper'] else 'DISAGREES with'} the paper")
    (out / "experiments.json").write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
