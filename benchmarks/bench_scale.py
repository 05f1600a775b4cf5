"""Design-remote and verify at scale: n maglevs at N = 4, and N = 2..8 on the paper's rig.

Run from the repository root::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_scale.py [--n 3,4,6,8,12] [--N 2,4,6,8]
        [--timeout 1800] [--json results.json] [--plot benchmarks/plots/scale_time.png]

Each case runs in its own fresh process (``--case``): new-plant (or the
paper's rig with its rate ratio changed and delays 1..N-1, uniform), then
design-local, design-remote and verify (with its exact rational Lyapunov
check) through the CLI code.  Reported per case: lifted state dimension,
wall time per stage, the common-gain SDP solve time inside design-remote,
peak resident memory of the case's process, and the certified theta.  A case
that exceeds ``--timeout`` seconds is killed and reported as such.

The plot is wall time of design-remote + verify against the lifted state
dimension (log-log) for the cases that finished, with the least-squares
exponent of ``time ~ dim^k``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parent.parent
PAPER_RIG = ROOT / "plants" / "triple_maglev.yaml"
#: Default case lists of the scale issue.
DEFAULT_NS = "3,4,6,8,12"
DEFAULT_RATE_RATIOS = "2,4,6,8"
#: Rate ratio of the n sweep.
SWEEP_N = 4
#: Relative parameter jitter of the "jittered" sweep (--jittered): enough to
#: break the polygon's symmetry, so the LMI is solved whole.
JITTER = 0.02
#: Per-case wall-clock limit [s].
DEFAULT_TIMEOUT_S = 1800.0
KIB_PER_MIB = 1024.0


def _cpu_s() -> float:
    """User + system CPU of this process (all threads) and its finished children [s]."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


#: CPU seconds of each stage of the current case (the machine is shared: CPU
#: time is the load-independent figure, wall time what a user waits).
CPU: dict[str, float] = {}


def _invoke(args: list[str]) -> tuple[float, str]:
    from typer.testing import CliRunner

    from maglevctl.cli.main import app

    t0, c0 = time.perf_counter(), _cpu_s()
    result = CliRunner().invoke(app, args)
    dt = time.perf_counter() - t0
    CPU[args[0]] = _cpu_s() - c0
    if result.exit_code != 0:
        raise RuntimeError(f"{args[0]} exited {result.exit_code}: {result.output.strip().splitlines()[-1:]}")
    return dt, result.stdout


def _paper_rig_at(N: int, path: Path) -> None:
    import yaml

    data = yaml.safe_load(PAPER_RIG.read_text())
    data["sampling"]["N"] = N
    data["network"] = {"delays": list(range(1, N))}
    # The rig's design rate (25 1/s at N = 4) is not comparable across N: design at backoff * theta_max.
    data.get("remote_design", {}).pop("theta_design", None)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def run_case(kind: str, value: int) -> dict[str, object]:
    """One case in this process: ``kind`` is ``"n"`` (generated, N = 4) or ``"N"`` (paper's rig)."""
    with tempfile.TemporaryDirectory(prefix="bench_scale_") as tmp:
        d = Path(tmp)
        plant, design, cert = d / "plant.yaml", d / "design.h5", d / "certificate.json"
        if kind in ("n", "j"):
            jitter = ["--jitter", str(JITTER), "--seed", "1"] if kind == "j" else []
            t_gen, _ = _invoke(["new-plant", "--actuators", str(value), "--N", str(SWEEP_N), *jitter, "-o", str(plant)])
        else:
            t0 = time.perf_counter()
            _paper_rig_at(value, plant)
            t_gen = time.perf_counter() - t0
        t_local, _ = _invoke(["design-local", str(plant), "-o", str(design)])
        t_remote, out = _invoke(["design-remote", str(plant), str(design), "--json"])
        remote = json.loads(out)
        t_verify, _ = _invoke(["verify", str(design), "-o", str(cert)])
        passed = json.loads(cert.read_text())["verdict"]["passed"]
        import h5py

        with h5py.File(design, "r") as f:
            F = f["remote/F"][()]
            n_act, dim = F.shape
            N = int(f["remote/N"][()])
    return {
        "case": f"{kind}={value}", "n": n_act, "N": N, "lifted_dim": dim,
        "t_generate_s": t_gen, "t_local_s": t_local, "t_remote_s": t_remote,
        "t_remote_common_sdp_s": remote["solve_time_s"], "n_solves": remote["n_solves"],
        "solver": remote["solver"], "t_verify_s": t_verify,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / KIB_PER_MIB,
        "theta_certified": remote["theta_certified"], "theta_max": remote["theta_max"], "verified": passed,
        "cpu_local_s": CPU["design-local"], "cpu_remote_s": CPU["design-remote"], "cpu_verify_s": CPU["verify"],
        "t_pipeline_s": t_local + t_remote + t_verify,
        "cpu_pipeline_s": CPU["design-local"] + CPU["design-remote"] + CPU["verify"],
        "load_average": os.getloadavg()[0],
    }


def _spawn(kind: str, value: int, timeout: float) -> dict[str, object]:
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, __file__, "--case", kind, str(value)], cwd=ROOT,
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"case": f"{kind}={value}", "error": f"timeout after {timeout:.0f} s"}
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return {"case": f"{kind}={value}", "error": f"exit {proc.returncode}: {last}",
                "wall_s": time.perf_counter() - t0}
    return json.loads(proc.stdout.strip().splitlines()[-1])


HEADER = (f"{'case':<6} {'n':>3} {'N':>2} {'dim':>4} {'local s':>8} {'remote s':>9} {'(SDP s)':>8} "
          f"{'solves':>6} {'verify s':>9} {'total s':>8} {'cpu s':>8} {'load':>5} {'peak MiB':>9} {'theta_max':>10} "
          f"{'theta_cert':>10} {'pass':>5}")


def format_row(r: dict[str, object]) -> str:
    if "error" in r:
        return f"{r['case']:<6} {r['error']}"
    return (f"{r['case']:<6} {r['n']:>3} {r['N']:>2} {r['lifted_dim']:>4} {r['t_local_s']:>8.2f} "
            f"{r['t_remote_s']:>9.2f} {r['t_remote_common_sdp_s']:>8.2f} {r['n_solves']:>6} "
            f"{r['t_verify_s']:>9.2f} {r['t_pipeline_s']:>8.1f} {r['cpu_pipeline_s']:>8.1f} {r['load_average']:>5.1f} "
            f"{r['peak_rss_mib']:>9.0f} {r['theta_max']:>10.3f} {r['theta_certified']:>10.3f} "
            f"{'yes' if r['verified'] else 'NO':>5}")


def fit_exponent(rows: list[dict[str, object]], prefix: str = "n=", key: str | None = None) -> float | None:
    """Least-squares k in time ~ dim^k over the finished cases of one sweep.

    ``key``: a row's time to fit (e.g. ``"cpu_pipeline_s"``); default remote + verify wall time.
    """
    import numpy as np

    pts = [(r["lifted_dim"], r[key] if key else r["t_remote_s"] + r["t_verify_s"]) for r in rows
           if "error" not in r and str(r["case"]).startswith(prefix) and (key is None or key in r)]
    if len(pts) < 2:
        return None
    x, y = np.log(np.array(pts, dtype=float)).T
    return float(np.polyfit(x, y, 1)[0])


def plot(rows: list[dict[str, object]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for prefix, label, marker in (("n=", "n sweep at N = 4 (regular polygons: symmetry split)", "o"),
                                  ("j=", "n sweep at N = 4, jittered (full LMI)", "^"),
                                  ("N=", "N sweep, paper's rig (full LMI)", "s")):
        pts = sorted((r["lifted_dim"], r["t_remote_s"] + r["t_verify_s"]) for r in rows
                     if "error" not in r and str(r["case"]).startswith(prefix))
        if pts:
            ax.loglog(*zip(*pts), marker=marker, linestyle="-", label=label)
    k = fit_exponent(rows)
    kj = fit_exponent(rows, "j=")
    ax.set_xlabel("lifted state dimension")
    ax.set_ylabel("design-remote + verify wall time [s]")
    fits = [f"{name}: ~dim^{v:.1f}" for name, v in (("split", k), ("full", kj)) if v is not None]
    ax.set_title("remote design + verify at scale" + (f" ({', '.join(fits)})" if fits else ""), fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", nargs=2, metavar=("KIND", "VALUE"), help=argparse.SUPPRESS)
    ap.add_argument("--n", default=DEFAULT_NS, help="Actuator counts of the N = 4 sweep (comma-separated; '' for none).")
    ap.add_argument("--N", dest="rate_ratios", default=DEFAULT_RATE_RATIOS,
                    help="Rate ratios of the paper's-rig sweep (comma-separated; '' for none).")
    ap.add_argument("--jittered", default="",
                    help="Actuator counts of a sweep of jittered polygons (no symmetry: the full LMI), e.g. 3,4,6,8.")
    ap.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help="Per-case limit [s].")
    ap.add_argument("--json", type=Path, help="Also write the rows as JSON here.")
    ap.add_argument("--plot", type=Path, help="Write the log-log plot (PNG) here.")
    args = ap.parse_args(argv)
    if args.case:
        print(json.dumps(run_case(args.case[0], int(args.case[1]))))
        return
    cases = [("n", int(v)) for v in args.n.split(",") if v.strip()]
    cases += [("N", int(v)) for v in args.rate_ratios.split(",") if v.strip()]
    cases += [("j", int(v)) for v in args.jittered.split(",") if v.strip()]
    print(HEADER, flush=True)
    rows = []
    for kind, value in cases:
        rows.append(_spawn(kind, value, args.timeout))
        print(format_row(rows[-1]), flush=True)
        if args.json:
            args.json.write_text(json.dumps(rows, indent=2) + "\n")
    for prefix, what in (("n=", "n sweep, symmetry split"), ("j=", "jittered n sweep, full LMI")):
        k = fit_exponent(rows, prefix)
        kc = fit_exponent(rows, prefix, "cpu_pipeline_s")
        if k is not None:
            print(f"fitted exponent ({what}: remote + verify wall time ~ dim^k): {k:.2f}; "
                  f"local + remote + verify CPU time ~ dim^{kc:.2f}")
    if args.plot:
        plot(rows, args.plot)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main(sys.argv[1:])
