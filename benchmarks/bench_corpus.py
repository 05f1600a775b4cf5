"""The corpus of platforms a user would bring, each through the default ``pipeline`` (issue "any platform").

Usage (from the repository root)::

    .venv/bin/python benchmarks/bench_corpus.py [--only NAME[,NAME...]] [--json rows.json]

Each platform is written into a temporary folder (``new-plant`` polygons,
regular and jittered; the rig edited: R, L, K1 +-25 %, the mass +-20 %, N =
3, 5, 6 with their delay sets; plants/triple_maglev_profibus.yaml), then
``maglevctl pipeline SPEC -o OUT`` runs in its own process.  Printed per
platform: the exit code, whether every verify of the run passed, whether
the C headers were written, and the wall time, with the ratio to the rig's
own pipeline run in the same invocation (the baseline).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
RIG = ROOT / "plants" / "triple_maglev.yaml"
EXE = [sys.executable, "-m", "maglevctl"]


def _rig_edit(edit) -> callable:
    def make(folder: Path) -> Path:
        spec = yaml.safe_load(RIG.read_text())
        edit(spec)
        out = folder / "spec.yaml"
        out.write_text(yaml.safe_dump(spec, sort_keys=False))
        return out

    return make


def _scale_actuators(key: str, factor: float):
    def edit(spec: dict) -> None:
        for a in spec["actuators"]:
            a[key] = a[key] * factor

    return edit


def _scale_mass(factor: float):
    def edit(spec: dict) -> None:
        spec["platform"]["mass"] = spec["platform"]["mass"] * factor

    return edit


def _rate_ratio(N: int, probabilities: list[float] | None):
    def edit(spec: dict) -> None:
        spec["sampling"]["N"] = N
        spec["network"]["delays"] = list(range(1, N))
        if probabilities is None:
            spec["network"].pop("probabilities", None)
        else:
            spec["network"]["probabilities"] = probabilities

    return edit


def _polygon(n: int, jitter: float = 0.0):
    def make(folder: Path) -> Path:
        out = folder / "spec.yaml"
        args = [*EXE, "new-plant", "-n", str(n), "-o", str(out)]
        if jitter:
            args += ["--jitter", str(jitter), "--seed", "1"]
        subprocess.run(args, check=True, capture_output=True)
        return out

    return make


def _copy(path: Path):
    def make(folder: Path) -> Path:
        return path

    return make


CORPUS = {
    "rig": _copy(RIG),
    **{f"polygon{n}": _polygon(n) for n in range(3, 9)},
    **{f"polygon{n}-jitter": _polygon(n, 0.02) for n in range(3, 9)},
    **{f"rig-{k}{'+' if f > 1 else '-'}25%": _rig_edit(_scale_actuators(k, f)) for k in ("R", "L", "K1")
       for f in (1.25, 0.75)},
    "rig-mass+20%": _rig_edit(_scale_mass(1.2)),
    "rig-mass-20%": _rig_edit(_scale_mass(0.8)),
    "rig-N3": _rig_edit(_rate_ratio(3, None)),
    "rig-N5": _rig_edit(_rate_ratio(5, [0.1, 0.4, 0.3, 0.2])),
    "rig-N6": _rig_edit(_rate_ratio(6, None)),
    "profibus": _copy(ROOT / "plants" / "triple_maglev_profibus.yaml"),
}


def run_one(name: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        spec = CORPUS[name](folder)
        out = folder / "out"
        t0 = time.perf_counter()
        done = subprocess.run([*EXE, "pipeline", str(spec), "-o", str(out)], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        headers = sorted(p.name for p in out.glob("codegen/**/*.h")) if out.exists() else []
        err = done.stderr.strip().splitlines()
        return {"name": name, "exit": done.returncode, "wall_s": round(wall, 1),
                "verify_fail": done.stdout.count(" FAIL "), "headers": len(headers),
                "error": err[-1] if done.returncode and err else ""}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="comma-separated corpus names (default: all)")
    ap.add_argument("--json", default="", help="write the rows to this file")
    args = ap.parse_args()
    names = [n for n in args.only.split(",") if n] or list(CORPUS)
    if "rig" not in names:
        names = ["rig", *names]
    rows = []
    for name in names:
        row = run_one(name)
        rows.append(row)
        base = rows[0]["wall_s"]
        print(f"{name:18s} exit {row['exit']}  headers {row['headers']:2d}  {row['wall_s']:7.1f} s "
              f"({row['wall_s'] / base:4.2f}x rig)  {row['error']}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0 if all(r["exit"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
