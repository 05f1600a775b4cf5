"""The Python API (maglevctl.api): the documented example runs, and the API and the CLI make the same bytes."""

from __future__ import annotations

import control
import numpy as np
import pytest

from tests.conftest import load_example


@pytest.fixture(scope="module")
def api_run(tmp_path_factory):
    """The README's API example (examples/python_api.py), run once: its stages, the headers it wrote and
    what it printed."""
    import contextlib
    import io

    module = load_example("python_api")
    out = tmp_path_factory.mktemp("api")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        stages = module.design_and_generate(out / "c")
    cert = stages["certificate"]
    assert cert.passed, cert.failed  # the default gate, the deployed-design checks included
    return (stages["spec"], stages["local"], stages["remote"], cert, stages["codegen"], out, printed.getvalue())


def test_local_controllers_are_statespace_at_T0(api_run):
    spec, local, *_ = api_run
    assert list(local.controllers) == [a.name for a in spec.spec.actuators]
    for name, K in local.controllers.items():
        assert isinstance(K, control.StateSpace)
        assert K.dt == spec.spec.sampling.T0
        c = next(c for c in local.design.local if c.name == name)
        # The StateSpace is the stored realisation, not a re-synthesis.
        np.testing.assert_array_equal(K.A, c.A)
        np.testing.assert_array_equal(K.D, c.D)


def test_remote_lifted_pairs_and_gain_shapes(api_run):
    spec, _local, remote, *_ = api_run
    n = spec.spec.n_actuators
    assert sorted(remote.lifted) == sorted(spec.spec.network.delays)
    for d, (A, B) in remote.lifted.items():
        assert A.shape[0] == A.shape[1] == B.shape[0]
        assert B.shape[1] == n
    assert remote.F.shape[0] == n
    assert remote.theta_max > 0


def test_verify_result_has_named_checks(api_run):
    cert = api_run[3]
    assert cert.passed
    assert cert.checks["lyapunov_exact"].passed
    assert set(cert.failed) == set()


def test_errors_are_package_classes_that_subclass_builtins(tmp_path):
    import maglevctl as mc

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    with pytest.raises(mc.SpecError) as info:
        mc.load_spec(bad)
    assert isinstance(info.value, ValueError)
    assert isinstance(info.value, mc.MaglevError)


def test_codegen_refuses_a_certificate_of_another_design(api_run, tmp_path):
    import dataclasses

    import maglevctl as mc

    _spec, _local, remote, cert, *_ = api_run
    r = remote.design.remote
    other = dataclasses.replace(remote.design, remote=dataclasses.replace(r, F=r.F * 1.001))
    with pytest.raises(mc.GateError, match="not this design"):
        mc.codegen(other, cert, target="c", out=tmp_path / "x")
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_design_sha256_is_that_of_the_written_file(api_run, tmp_path):
    """The API hashes the design without writing it: the digests of the file write_design writes."""
    import maglevctl as mc
    from maglevctl.io.design_h5 import design_array_digests, design_digests, write_design

    _, local, remote, *_ = api_run
    for stage in (local, remote):
        path = tmp_path / "design.h5"
        write_design(path, stage.design)
        total, each = design_array_digests(path)
        assert mc.design_sha256(stage) == total
        assert design_digests(stage.design) == (total, each)


def test_api_and_cli_write_the_same_headers(api_run, rig_build):
    """Round trip through the CLI: the same spec gives byte-identical C headers. The CLI's side is the
    rig's `maglevctl pipeline` build (conftest.py's rig_build: check, design-local, design-remote, verify,
    codegen with the spec's defaults), its plain variant's C folder."""
    *_, result, out, _printed = api_run
    cli = rig_build / "codegen" / "plain" / "c"
    assert sorted(p.name for p in cli.iterdir()) == sorted(result.files)
    for name, data in result.files.items():
        assert (cli / name).read_bytes() == data, name


def test_example_script_runs(api_run):
    """examples/python_api.py (the fixture's run): every stage printed, the default design carries every
    certificate the default gate asks for, so the example gets to codegen and writes the C headers."""
    *_, result, out, printed = api_run
    assert "verdict: PASS" in printed, printed
    assert "remote gain F: 3 x" in printed and "local-only spectral radius at T0" in printed, printed
    assert result is not None and sorted(p.name for p in (out / "c").iterdir()) == sorted(result.files)
    assert any(p.suffix == ".h" for p in (out / "c").iterdir())
