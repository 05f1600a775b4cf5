"""design-remote through the CLI: the bare form, bad inputs, and the design.h5 contract."""

from __future__ import annotations

import json

import h5py
import pytest
from typer.testing import CliRunner

from maglevctl.cli.main import app
from tests.conftest import PLANTS


def test_contract_of_remote_groups(paper_design):
    with h5py.File(paper_design, "r") as f:
        assert f["remote/F"].shape == (3, 21)
        assert f["remote/X"].shape == (21, 21)
        assert list(f["remote/delays"][()]) == [1, 2, 3]
        assert int(f["remote/N"][()]) == 4
        for d in ("1", "2", "3"):
            assert f[f"remote/A_star/{d}"].shape == (21, 21)
            assert f[f"remote/B_star/{d}"].shape == (21, 3)
            assert f[f"kalman/L/{d}"].shape == (21, 3)
        assert float(f["remote/theta"][()]) > 0


def test_bare_form_designs_local_first(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, ["design-remote", str(PLANTS / "triple_maglev.yaml"), "--no-per-delay", "--json",
                                      "--tradeoff", "3"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["output"] == "design.h5" and (tmp_path / "design.h5").exists()
    assert summary["gate_check"] == "passed"  # verify's default gate, run before writing
    assert summary["F_shape"] == [3, 21]
    assert all(r < 1 for r in summary["spectral_radius"].values())
    # The Pareto table of the deployable design: 3 rates evenly spaced from the written one to 0.98 theta_max,
    # the first one the written design's own point (it met every requirement on the design set).
    import numpy as np

    from maglevctl.remote.stage import TRADEOFF_GAMMA_RELAX

    dep = summary["deployable"]
    rows = summary["tradeoff"]
    np.testing.assert_allclose([r["theta"] for r in rows], np.linspace(summary["theta_used"],
                                                                       0.98 * summary["theta_max"], 3), rtol=1e-12)
    first = rows[0]
    assert first["gamma_m"] is not None and first["amplitude_margin"] > 0
    assert first["gamma_m"] <= TRADEOFF_GAMMA_RELAX * dep["gamma_required_m"]
    for r in rows:
        assert r["gamma_m"] is None or (r["gain_norm"] > 0 and 0 <= r["robust_share"] <= 1)


def test_design_from_another_spec_is_refused(paper_design, tmp_path):
    other = tmp_path / "plant.yaml"
    other.write_text((PLANTS / "triple_maglev.yaml").read_text().replace("R: 5.0", "R: 5.1"))
    result = CliRunner().invoke(app, ["design-remote", str(other), str(paper_design), "-o", str(tmp_path / "o.h5")])
    assert result.exit_code == 2
    assert "made from another plant spec" in result.stderr
    assert not (tmp_path / "o.h5").exists()


def test_delay_at_or_above_N_is_bad_input(tmp_path):
    bad = tmp_path / "plant.yaml"
    bad.write_text((PLANTS / "triple_maglev.yaml").read_text().replace("delays: [1, 2, 3]", "delays: [1, 2, 4]")
                   .replace("probabilities: [0.0821, 0.723, 0.1949]", "probabilities: [0.0821, 0.723, 0.1949]"))
    result = CliRunner().invoke(app, ["design-remote", str(bad), "-o", str(tmp_path / "o.h5")])
    assert result.exit_code == 2
    assert result.stderr.strip() == "Error: network.delays[2]: delay 4 outside 1..N-1 = 1..3"


def test_design_without_local_is_refused(tmp_path):
    junk = tmp_path / "d.h5"
    with h5py.File(junk, "w") as f:
        f["x"] = 1
    # In place, the foreign file is protected; to another output it is unreadable as a design.
    result = CliRunner().invoke(app, ["design-remote", str(PLANTS / "triple_maglev.yaml"), str(junk)])
    assert result.exit_code == 2
    assert result.stderr.strip() == f"Error: {junk}: exists and was not written by maglevctl; refusing to overwrite it (use --force)"
    result = CliRunner().invoke(app, ["design-remote", str(PLANTS / "triple_maglev.yaml"), str(junk),
                                      "-o", str(tmp_path / "out.h5")])
    assert result.exit_code == 2
    assert result.stderr.strip() == f"Error: {junk}: not a maglevctl design file (no format_version)"
    assert not (tmp_path / "out.h5").exists()


def test_unknown_solver(tmp_path):
    result = CliRunner().invoke(app, ["design-remote", str(PLANTS / "triple_maglev.yaml"), "--solver", "MOSEKX"])
    assert result.exit_code == 2
    assert result.stderr.strip() == "Error: --solver: unknown solver 'MOSEKX' (choose auto, IPM, CVXOPT, CLARABEL or SCS)"


def test_a_design_that_fails_verifys_gate_is_named_and_not_written(paper_design, tmp_path, monkeypatch):
    """design-remote runs verify's own default gate before writing; a failing check stops it (exit 1)."""
    from maglevctl.certify import stage as certify_stage

    real = certify_stage.verify_design
    seen = []

    def strict(design, sha, plant, required, **kw):
        got = real(design, sha, plant, required, **kw)
        seen.append((tuple(required), kw))
        # the same verdict with 'robust_sampled' failed: what verify would print for an unstable scenario plant
        cert = json.loads(json.dumps(got.certificate))
        for c in cert["checks"]:
            if c["name"] == "robust_sampled":
                c["passed"] = False
                c["numbers"]["reason"] = "scenario K1[maglev1]+3sigma diverges"
        return certify_stage.Verification(cert, False, ["robust_sampled"])

    monkeypatch.setattr(certify_stage, "verify_design", strict)
    out = tmp_path / "o.h5"
    result = CliRunner().invoke(app, ["design-remote", str(PLANTS / "triple_maglev.yaml"), str(paper_design),
                                      "-o", str(out), "--no-per-delay"])
    assert result.exit_code == 1, result.output
    # the default gate's checks, without the informational ones (they decide nothing before writing)
    assert seen == [(certify_stage.DEFAULT_REQUIRED, {"informational": False})]
    assert result.stderr.strip().splitlines()[-1] == (  # after the solver's progress lines
        "Error: the design fails verify's default gate (robust_sampled: scenario K1[maglev1]+3sigma diverges); nothing "
        "written. Re-run with --no-gate-check to write it anyway (verify will refuse it), or change the spec "
        "(docs/remote-design.md: what each requirement costs)")
    assert not out.exists()


@pytest.mark.slow
def test_an_unattainable_attenuation_bound_is_named_with_what_would_do(tmp_path):
    """The rig asked for an offset of 0.4 x local-only: infeasible even at theta = 0; the message names the
    binding requirement and the factor that works (each found by a solve whose answer is checked)."""
    spec = tmp_path / "plant.yaml"
    spec.write_text((PLANTS / "triple_maglev.yaml").read_text().replace(
        "  integral: false\n", "  integral: false\n  attenuation_ratio: 0.4\n"))
    out = tmp_path / "d.h5"
    result = CliRunner().invoke(app, ["design-remote", str(spec), "-o", str(out), "--no-per-delay"])
    assert result.exit_code == 2, result.output
    line = result.stderr.strip().splitlines()[-1]
    assert line.startswith("Error: no remote gain meets remote_design's requirements (attenuation gamma <= 0.401 mm")
    assert ("the attenuation bound binds (without it a gain exists), 2 x it (0.802 mm (attenuation ratio 0.8)) "
            "is attainable: relax remote_design.attenuation_ratio") in line
    assert not out.exists()
