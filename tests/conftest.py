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
    from maglevctl.domain.spec import load_spec

    return load_spec(PLANTS / "triple_maglev.yaml")


@pytest.fixture(scope="session")
def single_spec():
    from maglevctl.domain.spec import load_spec

    return load_spec(PLANTS / "single_maglev.yaml")


@pytest.fixture(scope="session")
def printed_spec():
    from maglevctl.domain.spec import load_spec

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
        from maglevctl.domain.spec import load_spec_file
        from maglevctl.local.stage import run_design_local
        from maglevctl.remote.stage import run_design_remote

        loaded = load_spec_file(PLANTS / "triple_maglev.yaml")
        local = run_design_local(loaded).design
        stage = run_design_remote(loaded.spec, local, integral=integral, per_delay=False, policy=policy)
        write_design(folder / name, stage.design)

    key = f"{'paper' if policy is None else policy}-{'integral' if integral else 'plain'}"
    return shared_artefact(tmp_path_factory, key, build) / name


@pytest.fixture(scope="session")
def paper_design(tmp_path_factory) -> Path:
    """design.h5 of the paper's rig without remote integral action (read-only: copy before changing)."""
    return _paper_design(tmp_path_factory, integral=False)


@pytest.fixture(scope="session")
def paper_design_integral(tmp_path_factory) -> Path:
    """design.h5 of the paper's rig with remote integral action (read-only: copy before changing)."""
    return _paper_design(tmp_path_factory, integral=True)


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
