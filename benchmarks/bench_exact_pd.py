"""The exact positive-definiteness tests verify runs on a design: the ball-arithmetic congruence against
fraction-free elimination alone, on the same matrices, in one process.

Run from the repository root::

    .venv/bin/python benchmarks/bench_exact_pd.py SPEC DESIGN.h5

verify's checks run once on DESIGN with every call of
:func:`maglevctl.certify.exact.is_positive_definite_exact` recorded (its matrix); then each recorded
matrix is decided twice: as verify decides it now (the congruence first, elimination only when it
cannot decide) and by elimination alone (the baseline, the congruence disabled).  Printed: the number
of matrices, their sizes, both totals and their ratio, and whether every verdict agrees.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main() -> None:
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    from maglevctl.certify import exact
    from maglevctl.certify.stage import DEFAULT_REQUIRED, verify_design
    from maglevctl.io.specs import load_spec_file
    from maglevctl.io.design_h5 import design_arrays_sha256, read_design

    spec_path, design_path = Path(sys.argv[1]), Path(sys.argv[2])
    design, sha = read_design(design_path), design_arrays_sha256(design_path)
    loaded = load_spec_file(spec_path)
    real = exact.is_positive_definite_exact
    seen: list = []

    def recording(S):
        seen.append(S)
        return real(S)

    exact.is_positive_definite_exact = recording
    try:
        verify_design(design, sha, loaded, DEFAULT_REQUIRED)
    finally:
        exact.is_positive_definite_exact = real

    t = time.perf_counter()
    now = [real(S).positive_definite for S in seen]
    t_now = time.perf_counter() - t
    congruence = exact._congruence_proves_pd
    exact._congruence_proves_pd = lambda S: False
    try:
        t = time.perf_counter()
        base = [real(S).positive_definite for S in seen]
        t_base = time.perf_counter() - t
    finally:
        exact._congruence_proves_pd = congruence
    sizes = sorted({S.nrows() for S in seen})
    print(f"{design_path}: {len(seen)} matrices, sizes {sizes[0]}..{sizes[-1]}")
    print(f"  elimination alone (baseline): {t_base:8.2f} s")
    print(f"  congruence, else elimination: {t_now:8.2f} s   ratio {t_now / t_base:.3f}")
    print(f"  the same verdicts: {now == base} ({sum(now)} positive definite)")


if __name__ == "__main__":
    main()
