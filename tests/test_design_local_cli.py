"""design-local through the CLI, and the design.h5 round trip."""

from __future__ import annotations

import hashlib
import json

import numpy as np
from typer.testing import CliRunner

from maglevctl.cli.main import app
from tests.conftest import PLANTS


def test_design_local_writes_contract_and_round_trips(tmp_path):
    import h5py

    from maglevctl.io.design_h5 import read_design, write_design
    from maglevctl.io.specs import load_spec_file

    out = tmp_path / "design.h5"
    result = CliRunner().invoke(app, ["design-local", str(PLANTS / "triple_maglev.yaml"), "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert [r["actuator"] for r in summary["actuators"]] == ["maglev1", "maglev2", "maglev3"]
    assert all(r["gain"] < 0 for r in summary["actuators"])  # K1 < 0 on this rig (docs/method.md §3)
    with h5py.File(out, "r") as f:
        assert f.attrs["plant_sha256"] == load_spec_file(PLANTS / "triple_maglev.yaml").sha256
        for name in ("maglev1", "maglev2", "maglev3"):
            g = f[f"local/{name}"]
            assert g["A"].shape == (3, 3) and g["B"].shape == (3, 1) and g["C"].shape == (1, 3)
            assert {"gamma", "T0", "weights"} <= set(g.attrs)
    design = read_design(out)
    again = tmp_path / "again.h5"
    write_design(again, design)
    back = read_design(again)
    for a, b in zip(design.local, back.local):
        for key in "ABCD":
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    # Byte-reproducible: writing the same design twice gives the same bytes.
    assert hashlib.sha256(out.read_bytes()).digest() == hashlib.sha256(again.read_bytes()).digest()


def test_design_local_is_byte_reproducible(tmp_path):
    outs = [tmp_path / f"d{i}.h5" for i in range(2)]
    for o in outs:
        assert CliRunner().invoke(app, ["design-local", str(PLANTS / "triple_maglev.yaml"), "-o", str(o)]).exit_code == 0
    assert outs[0].read_bytes() == outs[1].read_bytes()


def test_design_local_refuses_to_overwrite_foreign_file(tmp_path):
    out = tmp_path / "design.h5"
    out.write_text("my notes\n")
    result = CliRunner().invoke(app, ["design-local", str(PLANTS / "triple_maglev.yaml"), "-o", str(out)])
    assert result.exit_code == 2
    assert result.stderr.strip() == f"Error: {out}: exists and was not written by maglevctl; refusing to overwrite it (use --force)"
    assert out.read_text() == "my notes\n"


def test_bad_spec_leaves_no_artefact(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text((PLANTS / "triple_maglev.yaml").read_text().replace("R: 4.6", "R: -4.6"))
    out = tmp_path / "design.h5"
    result = CliRunner().invoke(app, ["design-local", str(bad), "-o", str(out)])
    assert result.exit_code == 2
    assert result.stderr.strip() == "Error: actuators[0].R: must be > 0"
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]


def test_text_output_reports_local_only_verdict(tmp_path):
    result = CliRunner().invoke(app, ["design-local", str(PLANTS / "triple_maglev.yaml"), "-o", str(tmp_path / "d.h5"),
                                      "--plots", str(tmp_path / "plots")])
    assert result.exit_code == 0
    assert "local-only platform loop: spectral radius" in result.stdout
    assert "static offset under the spec's load" in result.stdout
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == sorted(
        f"maglev{i}_{kind}.png" for i in (1, 2, 3) for kind in ("additive_sensitivity", "loop_bode"))


def test_local_only_offset_matches_simulation(triple_spec):
    """Static offset of the local loop under the coin equals a long fast-rate simulation."""
    import control

    from maglevctl.plant.model import load_generalised_force, platform_matrices, zoh_disturbance
    from maglevctl.local.design import design_local_controllers, local_only_analysis, to_local_controller

    ctr = [to_local_controller(a.name, d, triple_spec) for a, d in zip(triple_spec.actuators,
                                                                      design_local_controllers(triple_spec))]
    a = local_only_analysis(triple_spec, ctr)
    m = platform_matrices(triple_spec)
    Ed = zoh_disturbance(m.A, m.E, triple_spec.sampling.T0)
    E0 = np.vstack([Ed, np.zeros((a.loop.A0.shape[0] - Ed.shape[0], 3))])
    w = load_generalised_force(triple_spec)
    chi = np.zeros(a.loop.A0.shape[0])
    for _ in range(4000):  # 20 s at 5 ms, far beyond the 1/21.6 s time constant
        chi = a.loop.A0 @ chi + E0 @ w
    np.testing.assert_allclose(a.load_offset_y, a.loop.C0 @ chi, rtol=1e-9)
    assert control  # imported for the model helpers above
