"""Platforms a user would bring, through the default route: spec -> design-remote -> verify -> codegen.

The corpus is benchmarks/bench_corpus.py's (regular and jittered new-plant
polygons, the rig with R, L, K1 +-25 % and the mass +-20 %, the rig at
N = 3, 5, 6, the Profibus spec).  What each case must show comes from
verify, not from the design code: design-remote runs verify's default gate
before it writes (exit 0 only if every required check passes), verify run
on the written file must pass it again (exit 0), and codegen must write
certified headers.

The suite runs the cases of ``IN_SUITE`` (the 10-minute budget of
``make test``); ``MAGLEVCTL_CORPUS=full`` runs every case, and
``benchmarks/bench_corpus.py`` runs the whole ``pipeline`` on each with
its time (benchmarks/README.md has the measured table).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from maglevctl.cli.main import app

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_corpus import CORPUS  # noqa: E402

#: The cheapest case that still covers a generated polygon (an edited rig is covered by the integral route).
IN_SUITE = ("polygon3",)

#: Edited rigs whose integral design needed more constraint-generation rounds than the old default 3
#: allowed (4 rounds left 1-4 failing check plants, and verify refused the written design): the default
#: route with --integral must converge and pass the gate.  The suite runs the first.
INTEGRAL_CASES = ("rig-R-25%", "rig-L-25%", "rig-K1+25%")

#: Platforms on which a requirement is unattainable (docs/remote-design.md, "Platforms beyond the
#: rig"): design-remote must refuse them with the binding requirement named, exit 2, nothing written.
UNATTAINABLE = {"rig-N6": "the attenuation bound binds (without it a gain exists), 1.25 x it"}

FULL = os.environ.get("MAGLEVCTL_CORPUS", "") == "full"


def _cli(args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in CORPUS if n != "rig"])
def test_the_default_route_passes_the_gate(name, tmp_path):
    if not FULL and name not in IN_SUITE:
        pytest.skip(f"{name}: in the full corpus only (MAGLEVCTL_CORPUS=full; benchmarks/bench_corpus.py)")
    spec = CORPUS[name](tmp_path)
    design = tmp_path / "design.h5"
    made = _cli(["design-remote", spec, "-o", design, "--no-per-delay", "--json"])
    if name in UNATTAINABLE:
        assert made.exit_code == 2, made.output
        assert UNATTAINABLE[name] in json.loads(made.stderr.strip().splitlines()[-1])["error"]["message"]
        assert not design.exists()
        return
    assert made.exit_code == 0, made.output
    assert json.loads(made.stdout)["gate_check"] == "passed"
    checked = _cli(["verify", design, "--plant", spec, "-o", tmp_path / "certificate.json"])
    assert checked.exit_code == 0, checked.output
    code = _cli(["codegen", design, "--target", "c", "-o", tmp_path / "c", "--certificate",
                 tmp_path / "certificate.json"])
    assert code.exit_code == 0, code.output
    headers = sorted(p.name for p in (tmp_path / "c").glob("*.h"))
    assert headers and all("UNCERTIFIED" not in (tmp_path / "c" / h).read_text() for h in headers)


@pytest.mark.slow
@pytest.mark.parametrize("name", INTEGRAL_CASES)
def test_the_integral_route_of_edited_rigs_converges_and_passes_the_gate(name, tmp_path):
    if not FULL and name != INTEGRAL_CASES[0]:
        pytest.skip(f"{name}: in the full corpus only (MAGLEVCTL_CORPUS=full)")
    spec = CORPUS[name](tmp_path)
    design = tmp_path / "design.h5"
    made = _cli(["design-remote", spec, "-o", design, "--integral", "--no-per-delay", "--json"])
    assert made.exit_code == 0, made.output
    out = json.loads(made.stdout)
    assert out["gate_check"] == "passed"
    assert out["deployable"]["failing_scenarios"] == []
    checked = _cli(["verify", design, "--plant", spec])
    assert checked.exit_code == 0, checked.output
