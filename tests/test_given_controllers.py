"""Local controllers given in the spec (local_design.controllers) instead of designed."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from maglevctl.cli.main import app
from tests.conftest import PLANTS

PRINTED_31 = {"gain": 10.845, "zeros": [-1.0, 0.878, 0.641], "poles": [-0.93, [0.54, 0.27], [0.54, -0.27]]}


def _single(tmp_path, controller: dict, key: str = "controllers", name: str = "plant.yaml"):
    doc = yaml.safe_load((PLANTS / "single_maglev.yaml").read_text())
    doc["local_design"][key] = [{"actuator": "maglev1", **controller}]
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    return path


def _design(path, out):
    got = CliRunner().invoke(app, ["design-local", str(path), "-o", str(out), "--json"])
    return got


def _tf_of(out):
    from maglevctl.io.design_h5 import read_design

    c = read_design(out).local[0]
    return control.ss2tf(control.ss(c.A, c.B, c.C, c.D, c.T0))


def test_zpk_tf_and_ss_give_the_same_controller(tmp_path):
    """The printed (31) as zpk with error y-r, as tf with the sign folded in, and as a state space:
    one transfer function, e = r - y -> v, with gain -10.845 (python-control builds the reference)."""
    num = -10.845 * np.real(np.poly([-1.0, 0.878, 0.641]))
    den = np.real(np.poly([-0.93, 0.54 + 0.27j, 0.54 - 0.27j]))
    ref = control.ss(control.tf(num, den, 0.005))
    forms = {
        "zpk": {"zpk": PRINTED_31, "error": "y-r"},
        "tf": {"tf": {"num": num.tolist(), "den": den.tolist()}},
        "ss": {"ss": {"A": ref.A.tolist(), "B": ref.B.tolist(), "C": ref.C.tolist(), "D": ref.D.tolist()}},
    }
    responses = {}
    z = np.exp(1j * np.array([0.01, 0.3, 2.0]))
    for label, c in forms.items():
        out = tmp_path / f"{label}.h5"
        got = _design(_single(tmp_path, c, name=f"{label}.yaml"), out)
        assert got.exit_code == 0, got.output
        summary = json.loads(got.stdout)
        assert summary["actuators"][0]["method"] == "given"
        assert summary["actuators"][0]["gain"] == pytest.approx(-10.845)
        tf = _tf_of(out)
        responses[label] = np.array([complex(tf(zz)) for zz in z])
    for label in ("tf", "ss"):
        assert responses[label] == pytest.approx(responses["zpk"], rel=1e-9)
    expected = np.array([complex(control.tf(num, den, 0.005)(zz)) for zz in z])
    assert responses["zpk"] == pytest.approx(expected, rel=1e-9)


def test_given_controller_weighted_norm_is_measured(tmp_path):
    """design-local reports the given controller's weighted norm (gamma) at or above the optimum."""
    got = _design(_single(tmp_path, {"zpk": PRINTED_31, "error": "y-r"}), tmp_path / "d.h5")
    a = json.loads(got.stdout)["actuators"][0]
    assert a["gamma"] == a["gamma_achieved"] >= a["gamma_opt"] * (1 - 1e-6)
    assert a["backoff"] == pytest.approx(a["gamma"] / a["gamma_opt"] - 1)


def test_wrong_sign_is_refused_in_one_line(tmp_path):
    """The printed gain with our convention (e = r - y) destabilises: exit 2, one line naming the actuator."""
    out = tmp_path / "d.h5"
    got = _design(_single(tmp_path, {"zpk": PRINTED_31}), out)
    assert got.exit_code == 2, got.output
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1 and "maglev1" in lines[0] and "sign convention" in lines[0]
    assert not out.exists()


@pytest.mark.parametrize("controller,field", [
    ({"zpk": PRINTED_31, "tf": {"num": [1.0], "den": [1.0]}}, "local_design.controllers[0]"),
    ({"zpk": {"gain": 1.0, "zeros": [[0.5, 0.1]], "poles": [0.2]}}, "local_design.controllers[0].zpk"),
    ({"ss": {"A": [[0.5]], "B": [[1.0], [1.0]], "C": [[1.0]], "D": [[0.0]]}}, "local_design.controllers[0].ss"),
])
def test_malformed_given_controller_names_its_field(tmp_path, controller, field):
    got = CliRunner().invoke(app, ["check", str(_single(tmp_path, controller))])
    assert got.exit_code == 2, got.output
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0], lines


def test_controller_for_an_unknown_actuator(tmp_path):
    doc = yaml.safe_load((PLANTS / "single_maglev.yaml").read_text())
    doc["local_design"]["controllers"] = [{"actuator": "maglev9", "zpk": PRINTED_31, "error": "y-r"}]
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(doc))
    got = CliRunner().invoke(app, ["check", str(path)])
    assert got.exit_code == 2
    assert "local_design.controllers[0].actuator" in got.stderr


def test_printed_controllers_spec_closes_the_platform(tmp_path):
    """plants/triple_maglev_printed_controllers.yaml: the printed (31) on every maglev; the local-only loop
    equals an independent closing of the same controllers with the platform model."""
    from maglevctl.io.specs import load_spec_file
    from maglevctl.io.design_h5 import read_design
    from maglevctl.local.closed_loop import local_closed_loop
    from maglevctl.plant.model import discretise, platform_matrices

    path = PLANTS / "triple_maglev_printed_controllers.yaml"
    out = tmp_path / "d.h5"
    got = _design(path, out)
    assert got.exit_code == 0, got.output
    summary = json.loads(got.stdout)
    spec = load_spec_file(path).spec
    m = platform_matrices(spec)
    sysd = discretise(control.ss(m.A, m.B, m.C, 0), spec.sampling.T0)
    num = -10.845 * np.real(np.poly([-1.0, 0.878, 0.641]))
    den = np.real(np.poly([-0.93, 0.54 + 0.27j, 0.54 - 0.27j]))
    K = control.ss(control.tf(num, den, spec.sampling.T0))
    loop = local_closed_loop(sysd.A, sysd.B, sysd.C, [(K.A, K.B, K.C, K.D)] * 3)
    rho = max(abs(np.linalg.eigvals(loop.A0)))
    assert summary["local_only"]["spectral_radius"] == pytest.approx(rho, rel=1e-9)
    assert [c.name for c in read_design(out).local] == ["maglev1", "maglev2", "maglev3"]
    # docs/method.md states maglev 1's figure: keep it what the build says.
    backoff = summary["actuators"][0]["backoff"]
    assert 0 < backoff < 0.01  # within MATLAB's default 1 % gamma tolerance
    from tests.conftest import PLANTS as _P

    method = (_P.parent / "docs" / "method.md").read_text()
    assert f"sits {backoff * 100:.1f} % above γ_opt" in method
