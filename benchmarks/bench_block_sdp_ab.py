"""BlockSDP (the deployable design's interior-point solver) against an earlier revision of itself, in one process.

Run from the repository root::

    .venv/bin/python benchmarks/bench_block_sdp_ab.py [--base REV] [--repeat K]

Loads ``maglevctl/remote/lmi_ipm.py`` as it was at ``REV`` (default f1a903b,
before the perf branch) next to the current one, builds the deployable LMI
blocks of the rig's integral design (the nominal plant plus 0, 1, 2 scenario
plants of its check set, at rates the search probes) and solves each problem
with both, alternating, ``K`` times.  Prints the CPU seconds of each (this
process only: the solves are serial), the ratio, the load average, and
whether the two return the same (X, M, t, iterations) bit for bit.  Nothing
is written into the tests.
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
    args = ap.parse_args()

    from maglevctl.domain.threads import blas_threads
    from maglevctl.remote import deployable as dp
    from maglevctl.remote import lmi_ipm as new

    old = _old_module(args.base)
    inputs, kw = deployable_inputs(ROOT / "plants" / "triple_maglev.yaml", integral=True)
    nominal, checks, T, req = inputs[:4]
    D = kw["D"]
    cases = [([nominal], 16.125), ([nominal, checks[5]], 24.25), ([nominal, checks[5], checks[40]], 11.375)]
    tot = {"base": 0.0, "new": 0.0}
    same_all = True
    print(f"BlockSDP at {args.base} vs now, rig integral deployable blocks; load average {os.getloadavg()[0]:.2f}")
    with blas_threads():
        for models, theta in cases:
            blocks = dp._blocks(models, D, theta, T, req)
            n, m = models[0].n_xi, next(iter(models[0].B.values())).shape[1]
            cpu = {"base": [], "new": []}
            res = {}
            for _ in range(args.repeat):
                for tag, mod in (("base", old), ("new", new)):
                    sdp = mod.BlockSDP(n, m, blocks, x_start=1.0)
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
            print(f"  {len(models)} plant(s), {len(blocks)} blocks, theta {theta:g}: {a.status}, {a.iterations} "
                  f"iterations; CPU base {cb:.2f} s, now {cn:.2f} s, ratio {cn / cb:.2f}; bit-identical {same}")
    print(f"  all: CPU base {tot['base']:.2f} s, now {tot['new']:.2f} s, ratio {tot['new'] / tot['base']:.2f}; "
          f"bit-identical {same_all}; load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
