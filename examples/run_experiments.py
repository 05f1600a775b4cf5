"""Run the five experiments of docs/method.md §7 end to end and print what the model predicts.

Usage::

    python examples/run_experiments.py [OUTDIR] [--duration S] [--designs PLAIN INTEGRAL]

Writes design files (the single maglev's is single_design.h5), traces <scenario>.h5, PNG plots and experiments.json
to OUTDIR (default ``experiments_out``).  The designs are the ones
``maglevctl design-local`` and ``maglevctl design-remote`` write (certified
gridded-LMI remote gains, with and without the remote integrator, the
spec's default deployable design); the whole script takes about 30 s.
``--designs`` takes the two remote design files of plants/triple_maglev.yaml
instead of designing them (design-remote's output for that spec, without and
with ``--integral``; the tests pass the ones their session already built).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from maglevctl.api.commands import simulate as simulate_command
from maglevctl.io.design_h5 import write_design
from maglevctl.io.specs import load_spec_file
from maglevctl.local.stage import run_design_local
from maglevctl.remote.stage import run_design_remote

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir", nargs="?", default="experiments_out", type=Path)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--designs", nargs=2, type=Path, default=None, metavar=("PLAIN", "INTEGRAL"),
                    help="remote design files of plants/triple_maglev.yaml to use instead of designing them")
    args = ap.parse_args(argv)
    out: Path = args.outdir
    out.mkdir(parents=True, exist_ok=True)
    single, triple = ROOT / "plants" / "single_maglev.yaml", ROOT / "plants" / "triple_maglev.yaml"
    write_design(out / "single_design.h5", run_design_local(load_spec_file(single)).design)
    designs = {}
    if args.designs is not None:
        designs = {False: args.designs[0], True: args.designs[1]}
    else:
        loaded = load_spec_file(triple)
        local = run_design_local(loaded).design
        for integral in (False, True):
            designs[integral] = out / f"triple_remote{'_integral' if integral else ''}.h5"
            write_design(designs[integral],
                         run_design_remote(loaded.spec, local, integral=integral, per_delay=False).design)
    runs = [("single", single, out / "single_design.h5"), ("local-only", triple, designs[False]),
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
    return report


if __name__ == "__main__":
    main()
