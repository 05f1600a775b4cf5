"""The whole pipeline from Python: spec -> local H-infinity -> remote LMI -> verify -> C headers.

Run from the repository root::

    python examples/python_api.py [OUT_DIR]

It prints each stage's headline numbers and writes the C headers under
OUT_DIR (default ``build/api/``).  A test runs it (tests/test_api.py).
"""

from __future__ import annotations

import sys
from pathlib import Path

import maglevctl as mc


def design_and_generate(out: Path) -> dict:
    """Every stage, printing its headline numbers; the stages' results by name (codegen None if refused)."""
    spec = mc.load_spec(Path(__file__).resolve().parents[1] / "plants" / "triple_maglev.yaml")

    local = mc.design_local(spec)
    for name, K in local.controllers.items():
        print(f"{name}: order {K.nstates} controller at dt = {K.dt * 1e3:g} ms, "
              f"DC gain {K.dcgain():.4g} V/V")
    print(f"local-only spectral radius at T0: {local.analysis.spectral_radius:.4f}")

    remote = mc.design_remote(spec, local)
    A, B = remote.lifted[2]
    print(f"remote gain F: {remote.F.shape[0]} x {remote.F.shape[1]}, theta_max {remote.theta_max:.2f} 1/s; "
          f"lifted pair at d = 2: A* {A.shape}, B* {B.shape}")

    cert = mc.verify(spec, remote)
    for name, check in sorted(cert.checks.items()):
        print(f"  {name:16s} {'pass' if check.passed else 'FAIL'}{'' if check.required else ' (informational)'}")
    print(f"verdict: {'PASS' if cert.passed else 'FAIL'}")
    result = None
    if cert.passed:
        result = mc.codegen(remote, cert, target="c", out=out)
        for name in sorted(result.files):
            print(f"wrote {out / name}")
    return {"spec": spec, "local": local, "remote": remote, "certificate": cert, "codegen": result}


def main(out: Path) -> int:
    return 0 if design_and_generate(out)["codegen"] is not None else 1


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("build/api")))
