"""BlockSDP (the deployable design's interior-point solver) against an earlier revision of itself, in one process.

Run from the repository root::

    .venv/bin/python benchmarks/bench_block_sdp_ab.py [--base REV] [--repeat K] [--spec SPEC --theta R]

Loads ``maglevctl/remote/lmi_ipm.py`` as it was at ``REV`` (default f1a903b,
before the perf branch) next to the current one, builds the deployable LMI
blocks of the rig's integral design (the nominal plant plus 0, 1, 2 scenario
plants of its check set, at rates the search probes) and solves each problem
with both, alternating, ``K`` times.  Prints the CPU seconds of each (this
process only: the solves are serial), the ratio, the load average, and
whether the two return the same (X, M, t, iterations) bit for bit.  Nothing
is written into the tests.

A revision whose ``LMIBlock`` has no ``multiplicity`` (before session 10) is
given every block with a multiplicity as that many copies: the problem the
deployable search posed at that revision.  With ``--spec`` the problems are
SPEC's integral design on the nominal plant plus 0, 1, 2 check plants at the
rate ``--theta`` (default: the search's lower end).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._common import deployable_inputs  # noqa: E402 (after the path)


def _old_module(rev: str):
    src = subprocess.run(["git", "show", f"{rev}:maglevctl/remote/lmi_ipm.py"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    folder = Path(tempfile.mkdtemp())
    path = folder / "lmi_ipm_base.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("lmi_ipm_base", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["lmi_ipm_base"] = mod
    spec.loader.exec_module(mod)
    return mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", default="f1a903b")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--spec", default=None, help="another spec (default: the rig, at the rig's probed rates)")
    ap.add_argument("--theta", type=float, default=None, help="the rate with --spec [1/s]")
    args = ap.parse_args()

    from maglevctl.domain.threads import blas_threads
    from maglevctl.remote import deployable as dp
    from maglevctl.remote import lmi_ipm as new

    from dataclasses import fields, replace

    old = _old_module(args.base)
    old_knows_multiplicity = "multiplicity" in {f.name for f in fields(old.LMIBlock)}
    spec = ROOT / "plants" / "triple_maglev.yaml" if args.spec is None else Path(args.spec)
    inputs, kw = deployable_inputs(spec, integral=True)
    nominal, checks, T, req = inputs[:4]
    D = kw["D"]
    if args.spec is None:
        cases = [([nominal], 16.125), ([nominal, checks[5]], 24.25), ([nominal, checks[5], checks[40]], 11.375)]
    else:
        theta = float(kw.get("theta_lo", 0.0)) if args.theta is None else args.theta
        cases = [([nominal], theta), ([nominal, checks[5]], theta), ([nominal, checks[5], checks[40]], theta)]
    tot = {"base": 0.0, "new": 0.0}
    same_all = True
    print(f"BlockSDP at {args.base} vs now, {spec.name} integral deployable blocks; load average {os.getloadavg()[0]:.2f}")
    with blas_threads():
        for models, theta in cases:
            blocks = dp._blocks(models, D, theta, T, req)
            copies = blocks if old_knows_multiplicity else [
                replace(b, multiplicity=1) for b in blocks for _ in range(getattr(b, "multiplicity", 1))]
            n, m = models[0].n_xi, next(iter(models[0].B.values())).shape[1]
            cpu = {"base": [], "new": []}
            res = {}
            for _ in range(args.repeat):
                for tag, mod, given in (("base", old, copies), ("new", new, blocks)):
                    sdp = mod.BlockSDP(n, m, given, x_start=1.0)
                    c0 = time.process_time()
                    res[tag] = sdp.solve(abstol=dp.SEARCH_ABSTOL, reltol=dp.SEARCH_RELTOL, decide=True)
                    cpu[tag].append(time.process_time() - c0)
            a, b = res["base"], res["new"]
            same = (np.array_equal(a.X, b.X) and np.array_equal(a.M, b.M) and a.t == b.t
                    and a.iterations == b.iterations and a.status == b.status)
            same_all &= same
            cb, cn = min(cpu["base"]), min(cpu["new"])
            tot["base"] += cb
            tot["new"] += cn
            print(f"  {len(models)} plant(s), {len(copies)} -> {len(blocks)} blocks, theta {theta:g}: {a.status} / "
                  f"{b.status}, {a.iterations} / {b.iterations} iterations, t {a.t:.9g} / {b.t:.9g}; CPU base {cb:.2f} s, "
                  f"now {cn:.2f} s, ratio {cn / cb:.2f}; bit-identical {same}")
    print(f"  all: CPU base {tot['base']:.2f} s, now {tot['new']:.2f} s, ratio {tot['new'] / tot['base']:.2f}; "
          f"bit-identical {same_all}; load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
