"""Cost and outcome of verify's ``robust`` bracket against the sampled test ``robust_sampled``.

Run from the repository root::

    .venv/bin/python benchmarks/bench_robust.py [--spec SPEC] [design.h5 ...]

SPEC (default plants/triple_maglev.yaml) is the spec the designs were made from.
Without designs the rig's plain and integral designs are built first (design-local and
design-remote of plants/triple_maglev.yaml, about a minute each).  Per design, measured in this
process: the proven bracket ([k_proven, k_unstable], sub-boxes, the time of each stage: the
instability search, the Lyapunov candidate, the ball-arithmetic proof, the affine certificate), which certificate
proved k_proven (with the common function's k beside it), and its time as a ratio to
the sampled test (96 state-feedback plants) run on the same design.  The bracket is computed with
an empty cache, so the time is that of a first ``verify``.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "plants" / "triple_maglev.yaml"


def _designs(argv: list[str]):
    from maglevctl.io.design_h5 import read_design

    if argv:
        return [(Path(a).name, read_design(a)) for a in argv]
    from maglevctl.io.specs import load_spec_file
    from maglevctl.local.stage import run_design_local
    from maglevctl.remote.stage import run_design_remote

    loaded = load_spec_file(SPEC)
    local = run_design_local(loaded).design
    return [(name, run_design_remote(loaded.spec, local, integral=integral, per_delay=False).design)
            for name, integral in (("plain", False), ("integral", True))]


def main(argv: list[str]) -> None:
    from maglevctl.certify import deployed, robust_loop, robust_proof
    from maglevctl.io.specs import load_spec_file

    spec_path = SPEC
    if argv[:1] == ["--spec"]:
        spec_path, argv = Path(argv[1]), argv[2:]
    spec = load_spec_file(spec_path).spec
    rows = []
    for name, design in _designs(argv):
        # warm the imports and the runtime probe once, outside the timings
        robust_loop.build_loop(spec, design, sorted(design.remote.A_star))
        t0 = time.perf_counter()
        deployed.robust_check(spec, design)
        t_sampled = time.perf_counter() - t0
        robust_proof._CACHE.clear()
        t0 = time.perf_counter()
        m = robust_proof.robust_margin(spec, design)
        t_proof = time.perf_counter() - t0
        rows.append((name, m, t_proof, t_sampled))
    print("| design | k_proven [sigma] | certificate (common k) | k_unstable [sigma] | ratio | sub-boxes "
          "| search / candidate / proof / affine [s] | bracket [s] | robust_sampled [s] | bracket / sampled |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, m, t_proof, t_sampled in rows:
        st = m.stage_seconds
        ratio = "-" if m.ratio is None else f"{m.ratio:.3g}"
        print(f"| {name} | {m.k_proven:.3g} | {m.certificate} ({m.k_proven_common:.3g}) "
              f"| {m.k_unstable if m.k_unstable is None else f'{m.k_unstable:.3g}'} "
              f"| {ratio} | {m.sub_boxes} | {st['search']:.2f} / {st['candidate']:.2f} / {st['proof']:.2f} "
              f"/ {st.get('affine', 0.0):.2f} "
              f"| {t_proof:.2f} | {t_sampled:.2f} | {t_proof / t_sampled:.2f} |")
        print(f"|  unstable at | sequence {m.unstable_sequence}, growth {m.unstable_growth} | "
              + ", ".join(f"{k}={v:.3f}" for k, v in (m.unstable_factors or {}).items()) + " ||||||||")


if __name__ == "__main__":
    main(sys.argv[1:])
