"""Shared fixtures: the reference plants, loaded once per session."""

from __future__ import annotations

import os

# Before numpy is imported: single-threaded BLAS for the tests that call numerical functions below the
# stage entry points (the stages limit it themselves: maglevctl/domain/threads.py, tests/test_threads.py).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PLANTS = ROOT / "plants"


#: Seconds each of the slowest test files took on the 2-core machine (``pytest -n 2 --dist loadfile
#: --durations=0``, session 11, setup included).  ``make test`` hands whole files to two workers in the
#: order of collection (``--no-loadscope-reorder``): the slowest first, so that the last file to finish
#: is a short one (longest-processing-time-first scheduling).  Only the order depends on these numbers;
#: a file not listed keeps its place after them.
FILE_SECONDS = {
    "test_hardening_battery.py": 232, "test_scale_pipeline.py": 144, "test_corpus.py": 95,
    "test_report.py": 76, "test_policies.py": 68, "test_symmetry.py": 62, "test_embedded_qemu.py": 61,
    "test_api.py": 58, "test_pipeline_rollback.py": 55, "test_hardening_input.py": 42,
    "test_design_remote_cli.py": 42, "test_ci.py": 40, "test_verify.py": 37, "test_hostile_battery.py": 29,
    "test_kernel.py": 27, "test_bus_cli.py": 25, "test_codegen.py": 24, "test_codegen_gate.py": 22,
    "test_verify_deployed.py": 20, "test_json_outputs.py": 19, "test_precommit.py": 19, "test_identify.py": 18,
}


def pytest_collection_modifyitems(config, items):  # noqa: ARG001 (pytest's hook signature)
    """The slowest files first (FILE_SECONDS), each file's tests in their own order."""
    rank = {name: -sec for name, sec in FILE_SECONDS.items()}
    order = {id(item): k for k, item in enumerate(items)}
    items.sort(key=lambda item: (rank.get(Path(str(item.fspath)).name, 0), order[id(item)]))


def load_example(name: str):
    """Import ``examples/<name>.py`` as module ``name`` (registered in sys.modules, so dataclasses and
    pickling inside it resolve)."""
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def triple_spec():
    from maglevctl.io.specs import load_spec

    return load_spec(PLANTS / "triple_maglev.yaml")


@pytest.fixture(scope="session")
def single_spec():
    from maglevctl.io.specs import load_spec

    return load_spec(PLANTS / "single_maglev.yaml")


@pytest.fixture(scope="session")
def printed_spec():
    from maglevctl.io.specs import load_spec

    return load_spec(PLANTS / "triple_maglev_paper_printed.yaml")


def shared_artefact(tmp_path_factory, key: str, build) -> Path:
    """A folder ``build(folder)`` fills once per test run, shared by the pytest-xdist workers.

    ``make test`` runs two workers; a session fixture alone is built once per worker that needs
    it.  Here the first worker to ask builds into the run's common temporary folder under a file
    lock, and the others wait for it and read the same files (the build is deterministic, so it
    does not matter which worker made it).  Without xdist it is an ordinary session folder.
    """
    import fcntl

    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        folder = tmp_path_factory.mktemp(key)
        build(folder)
        return folder
    root = tmp_path_factory.getbasetemp().parent
    folder = root / f"shared-{key}"
    with open(root / f"shared-{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not (folder / ".built").exists():
                if folder.exists():  # a build that failed in another worker: start again
                    import shutil

                    shutil.rmtree(folder)
                folder.mkdir()
                build(folder)
                (folder / ".built").write_text("")
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return folder


def _paper_design(tmp_path_factory, integral: bool, policy: str | None = None) -> Path:
    """The paper's hierarchical design, built once per test run (design-local + design-remote);
    ``policy="buffered"``: under the buffered delay policy (one lifted pair at d_max)."""
    name = "design_integral.h5" if integral else "design.h5"

    def build(folder: Path) -> None:
        from maglevctl.io.design_h5 import write_design
        from maglevctl.io.specs import load_spec_file
        from maglevctl.local.stage import run_design_local
        from maglevctl.remote.stage import run_design_remote

        loaded = load_spec_file(PLANTS / "triple_maglev.yaml")
        local = run_design_local(loaded).design
        stage = run_design_remote(loaded.spec, local, integral=integral, per_delay=False, policy=policy)
        write_design(folder / name, stage.design)

    key = f"{'paper' if policy is None else policy}-{'integral' if integral else 'plain'}"
    return shared_artefact(tmp_path_factory, key, build) / name


@pytest.fixture(scope="session")
def paper_design(rig_build) -> Path:
    """design.h5 of the paper's rig without remote integral action: the one the rig's pipeline build wrote
    (design-local + design-remote with the spec's defaults), its certificate beside it
    (``design.certificate.json``). Read-only: copy before changing."""
    return rig_build / "design.h5"


@pytest.fixture(scope="session")
def paper_design_integral(rig_build) -> Path:
    """design_integral.h5 of the paper's rig, with remote integral action, from the rig's pipeline build,
    its certificate beside it (``design_integral.certificate.json``). Read-only: copy before changing."""
    return rig_build / "design_integral.h5"


@pytest.fixture(scope="session")
def buffered_design(tmp_path_factory) -> Path:
    """design.h5 of the rig, buffered policy, no remote integrator (read-only)."""
    return _paper_design(tmp_path_factory, integral=False, policy="buffered")


@pytest.fixture(scope="session")
def buffered_design_integral(tmp_path_factory) -> Path:
    """design.h5 of the rig, buffered policy, with the remote integrator (read-only)."""
    return _paper_design(tmp_path_factory, integral=True, policy="buffered")


@pytest.fixture(scope="session")
def rig_build(tmp_path_factory):
    """The rig's build directory, as `make demo` makes it (Makefile, target demo), once per test run;
    ``pipeline --json``'s document beside it (``rig_build.parent / "pipeline.json"``). Read-only: copy
    before changing."""

    def build(folder: Path) -> None:
        from typer.testing import CliRunner

        from maglevctl.cli.main import app

        out = folder / "build"
        (out / "single").mkdir(parents=True)
        runner = CliRunner()
        got = runner.invoke(app, ["design-local", str(PLANTS / "single_maglev.yaml"), "-o",
                                  str(out / "single" / "design.h5"), "--json"])
        assert got.exit_code == 0, got.output
        (out / "single" / "design_local.json").write_text(got.stdout)
        got = runner.invoke(app, ["simulate", str(PLANTS / "single_maglev.yaml"), str(out / "single" / "design.h5"),
                                  "--scenario", "single", "-o", str(out / "traces" / "single.h5"),
                                  "--plots", str(out / "plots" / "single")])
        assert got.exit_code == 0, got.output
        got = runner.invoke(app, ["pipeline", str(PLANTS / "triple_maglev.yaml"), "-o", str(out), "--json"])
        assert got.exit_code == 0, got.output
        (folder / "pipeline.json").write_text(got.stdout)

    out = shared_artefact(tmp_path_factory, "rig-build", build) / "build"
    before = _tree_digest(out)
    yield out
    # Read-only for every test (paper_design and paper_design_integral are its design files): a test that
    # wrote into it would change what the others read.
    assert _tree_digest(out) == before, "a test changed the shared rig build (copy it before changing it)"


def _tree_digest(root: Path) -> dict[str, str]:
    import hashlib

    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}
