"""``maglevctl analyze``: destabilising margins of the local-only loop and the local period sweep."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest
from typer.testing import CliRunner

from maglevctl.cli.main import app
from tests.conftest import PLANTS


@pytest.fixture(scope="module")
def rig_controllers(triple_spec):
    from maglevctl.local.design import design_local_controllers, to_local_controller

    return tuple(to_local_controller(a.name, s, triple_spec)
                 for a, s in zip(triple_spec.actuators, design_local_controllers(triple_spec)))


def _rho_independent(spec, controllers, delay_steps: int = 0) -> float:
    """The loaded local-only loop from python-control's ZOH, with an optional whole-sample input delay
    built as explicit shift registers."""
    from maglevctl.local.closed_loop import local_closed_loop
    from maglevctl.plant.model import platform_matrices

    m = platform_matrices(spec)
    d = control.ss(m.A, m.B, m.C, 0).sample(spec.sampling.T0, method="zoh")
    A, B, C = d.A, d.B, d.C
    n, k = B.shape
    for _ in range(delay_steps):
        A = np.block([[A, B], [np.zeros((k, A.shape[0] + k))]])
        B = np.vstack([np.zeros((A.shape[0] - k, k)), np.eye(k)])
        C = np.hstack([C, np.zeros((C.shape[0], k))])
    loop = local_closed_loop(A, B, C, [(c.A, c.B, c.C, c.D) for c in controllers])
    return max(abs(np.linalg.eigvals(loop.A0)))


def test_delay_margin_discretisation_against_a_shift_register(triple_spec, rig_controllers):
    from maglevctl.local import margins
    from maglevctl.plant.model import platform_matrices

    spec = margins._loaded(triple_spec)
    m = platform_matrices(spec)
    ctrls = margins._ctrls(rig_controllers)
    T0 = spec.sampling.T0
    assert margins._rho(m.A, m.B, m.C, T0, ctrls) == pytest.approx(_rho_independent(spec, rig_controllers), rel=1e-9)
    assert margins._rho(m.A, m.B, m.C, T0, ctrls, delay=T0) == pytest.approx(
        _rho_independent(spec, rig_controllers, 1), rel=1e-9)


def test_parameter_margin_brackets_the_boundary(triple_spec, rig_controllers):
    """Just inside the reported K1 margin the loaded loop is stable, just beyond it unstable (checked on
    python-control's discretisation of the perturbed spec)."""
    from maglevctl.local import margins

    ms = margins.parameter_margins(triple_spec, rig_controllers)
    k1 = next(m for m in ms if m.candidate.startswith("K1") and m.direction == "down")
    assert k1.value is not None and -0.9 < k1.value < 0
    base = margins._loaded(triple_spec)
    factor = 1 + k1.value
    inside = margins._scaled(base, "actuator", "K1", factor * 1.01)
    beyond = margins._scaled(base, "actuator", "K1", factor * 0.99)
    assert _rho_independent(inside, rig_controllers) < 1 <= _rho_independent(beyond, rig_controllers)


def test_analyze_local_only_cli(tmp_path):
    got = CliRunner().invoke(app, ["analyze", "local-only", str(PLANTS / "triple_maglev.yaml"), "--json"])
    assert got.exit_code == 0, got.output
    doc = json.loads(got.stdout)
    assert [t["controllers"] for t in doc["tables"]] == ["without integral weight (W1 = 1)", "with the integral weight"]
    for t in doc["tables"]:
        cands = {m["candidate"] for m in t["margins"]}
        assert {"computation delay in the local loop", "sensor bandwidth (first-order lag)",
                "the printed model (14) instead of ours"} <= cands
        assert t["spectral_radius"] < 1


def test_analyze_period_sweep(triple_spec):
    from maglevctl.report import paper as pv

    got = CliRunner().invoke(app, ["analyze", "period", str(PLANTS / "triple_maglev.yaml"), "--periods", "5,20",
                                   "--runs", "3", "--json"])
    assert got.exit_code == 0, got.output
    rows = json.loads(got.stdout)["periods"]
    assert [r["T0"] for r in rows] == [0.005, 0.02]
    assert all(r["nominal_stable"] and 0 <= r["monte_carlo_stable_share"] <= 1 for r in rows)
    # the margin is the minimum over the maglevs of 1 / peak |K/(1+KG)|: at most maglev 1's (finer grid there)
    for r in rows:
        assert r["additive_margin"] <= pv.period_check(triple_spec, 0, r["T0"]).additive_margin * (1 + 1e-2)
    assert rows[1]["additive_margin"] < rows[0]["additive_margin"]


@pytest.mark.parametrize("args,needle", [
    (["analyze", "nonsense", str(PLANTS / "triple_maglev.yaml")], "unknown analysis"),
    (["analyze", "period", str(PLANTS / "triple_maglev.yaml"), "--periods", "5,x"], "--periods"),
    (["analyze", "period", str(PLANTS / "single_maglev.yaml")], "local_design"),
])
def test_analyze_bad_input_is_one_line(args, needle):
    got = CliRunner().invoke(app, args)
    assert got.exit_code == 2, got.output
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines
