"""The same design on every kernel: design-remote on corpus platforms under emulated CPUs.

Usage (from the repository root)::

    .venv/bin/python benchmarks/bench_kernels.py [--only NAME[,NAME...]] [--json rows.json]

For each platform of benchmarks/bench_corpus.py's corpus (default: the rig and
its edited variants, the cheapest), design-remote runs with and without the
remote integrator, in a fresh process per kernel setting:

- ``default``: this machine's own kernels;
- ``haswell``: ``OPENBLAS_CORETYPE=Haswell``, ``NUMBA_CPU_NAME=haswell`` and
  NumPy's AVX-512 paths off (``NPY_DISABLE_CPU_FEATURES``), an AVX2 machine;
- ``sandybridge``: ``OPENBLAS_CORETYPE=Sandybridge`` (AVX, no FMA);
- ``2 threads``: ``MAGLEVCTL_BLAS_THREADS=2``.

Printed per platform and variant: theta_max, theta and ||F||_2 as
design-remote prints them (theta to 0.01 1/s, ||F|| to 3 significant
digits) under each setting, and whether every setting printed the same
digits.  The time of each run is given as its ratio to the default setting's
run of the same case (the baseline, in the same invocation).  Exit code 1 if
any case disagrees.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_corpus import CORPUS, EXE  # noqa: E402

AVX512 = ("AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR AVX512VL AVX512BW "
          "AVX512DQ")

SETTINGS = {
    "default": {},
    "haswell": {"OPENBLAS_CORETYPE": "Haswell", "NUMBA_CPU_NAME": "haswell", "NPY_DISABLE_CPU_FEATURES": AVX512},
    "sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "2 threads": {"MAGLEVCTL_BLAS_THREADS": "2"},
}

DEFAULT_CASES = ("rig", "rig-R+25%", "rig-L-25%", "rig-K1+25%", "rig-mass+20%", "rig-N3", "rig-N5")


def printed(summary: dict) -> tuple[str, str, str]:
    """theta_max, theta, ||F|| to the digits design-remote prints."""
    return (f"{summary['theta_max']:.2f}", f"{summary['theta_used']:.2f}", f"{summary['gain_norm']:.3g}")


def design(spec: Path, local: Path, integral: bool, env: dict, folder: Path) -> tuple[tuple, float]:
    out = folder / f"r{int(integral)}.h5"
    args = [*EXE, "design-remote", str(spec), str(local), "-o", str(out), "--json", "--no-per-delay",
            "--no-gate-check", "--force", "--integral" if integral else "--no-integral"]
    t0 = time.perf_counter()
    done = subprocess.run(args, capture_output=True, text=True, env={**os.environ, **env})
    wall = time.perf_counter() - t0
    if done.returncode:
        return ("exit", str(done.returncode), done.stderr.strip().splitlines()[-1][:60]), wall
    return printed(json.loads(done.stdout)), wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="comma-separated corpus names")
    ap.add_argument("--json", default="", help="write the rows to this file")
    args = ap.parse_args()
    names = [n for n in args.only.split(",") if n] or list(DEFAULT_CASES)
    rows, agree = [], True
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            spec = CORPUS[name](folder)
            local = folder / "local.h5"
            subprocess.run([*EXE, "design-local", str(spec), "-o", str(local)], check=True, capture_output=True)
            for integral in (False, True):
                got, walls = {}, {}
                for label, env in SETTINGS.items():
                    got[label], walls[label] = design(spec, local, integral, env, folder)
                same = len(set(got.values())) == 1
                agree &= same
                base = walls["default"]
                rows.append({"name": name, "integral": integral, "printed": got, "same": same,
                             "ratio": {k: round(v / base, 2) for k, v in walls.items()}})
                cells = "  ".join(f"{k}: {'/'.join(v)} ({walls[k] / base:.2f}x)" for k, v in got.items())
                print(f"{name:14s} {'integral' if integral else 'plain   '} {'same' if same else 'DIFFER'}  {cells}",
                      flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main())
