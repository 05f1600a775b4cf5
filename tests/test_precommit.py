"""The pre-commit hook of .pre-commit-hooks.yaml, run by the real pre-commit in a temporary git repository.

The repository holds the rig's spec and a design of it (the session's
``paper_design``).  The hook is installed with ``pre-commit install`` from a
``repo: local`` configuration that copies the hook's definition from
.pre-commit-hooks.yaml field for field, with one substitution: ``language:
system`` instead of ``python`` (pre-commit would otherwise build an isolated
environment and install maglevctl's dependencies from the package index;
here maglevctl of this checkout is first on PATH).  Then ``git commit``:
the untampered design is committed, the same design with F tampered is
refused (and the commit is not made), and the hook wrote nothing.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent


def _git(repo: Path, *args: str, env: dict, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["git", *args], cwd=repo, env=env, capture_output=True, text=True, check=check)


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    if shutil.which("git") is None:
        pytest.fail("git is required")
    top = tmp_path_factory.mktemp("precommit")
    repo = top / "repo"
    repo.mkdir()
    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}",
               PRE_COMMIT_HOME=str(top / "cache"), HOME=str(top), GIT_CONFIG_NOSYSTEM="1",
               GIT_AUTHOR_NAME="t", GIT_AUTHOR_EMAIL="t@example.invalid",
               GIT_COMMITTER_NAME="t", GIT_COMMITTER_EMAIL="t@example.invalid")
    _git(repo, "init", "-q", "-b", "main", env=env)
    hook = dict(yaml.safe_load((ROOT / ".pre-commit-hooks.yaml").read_text())[0])
    assert hook["language"] == "python" and hook["entry"] == "maglevctl reverify"
    hook["language"] = "system"
    (repo / ".pre-commit-config.yaml").write_text(yaml.safe_dump({"repos": [{"repo": "local", "hooks": [hook]}]}))
    (repo / "plants").mkdir()
    shutil.copy(ROOT / "plants" / "triple_maglev.yaml", repo / "plants" / "triple_maglev.yaml")
    installed = subprocess.run([str(bin_dir / "pre-commit"), "install"], cwd=repo, env=env,
                               capture_output=True, text=True)
    assert installed.returncode == 0, installed.stdout + installed.stderr
    _git(repo, "add", ".", env=env)
    _git(repo, "commit", "-q", "-m", "spec", env=env)
    return repo, env


def _commit(repo: Path, env: dict, message: str) -> subprocess.CompletedProcess:
    _git(repo, "add", "-A", env=env)
    return _git(repo, "commit", "-m", message, env=env, check=False)


def test_an_untampered_design_is_committed_and_a_tampered_one_refused(repo, paper_design):
    repo, env = repo
    shutil.copy(paper_design, repo / "design.h5")
    ok = _commit(repo, env, "design")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "maglevctl verify (changed design files)" in ok.stderr and "Passed" in ok.stderr, ok.stderr
    head = _git(repo, "rev-parse", "HEAD", env=env).stdout
    with h5py.File(repo / "design.h5", "r+") as f:
        F = f["remote/F"][()]
        F[np.unravel_index(np.argmax(np.abs(F)), F.shape)] *= 5.0  # tests/test_verify.py: rho 0.82 > exp(-theta T)
        f["remote/F"][...] = F
    bad = _commit(repo, env, "tampered design")
    out = bad.stdout + bad.stderr
    assert bad.returncode != 0, out
    assert "FAIL  design.h5" in out and "spectral_radius" in out, out
    assert _git(repo, "rev-parse", "HEAD", env=env).stdout == head  # no commit was made
    # the hook wrote nothing: no certificate, nothing untracked
    assert _git(repo, "status", "--porcelain", "--untracked-files=all", env=env).stdout.split() == ["M", "design.h5"]


def test_a_design_whose_spec_is_not_found_is_refused(paper_design, tmp_path, monkeypatch):
    """reverify (the hook's entry) in a folder whose spec was edited after the design: no spec has the design's
    sha256, so the design is refused without running the checks; a file that is not a design is skipped."""
    from typer.testing import CliRunner

    from maglevctl.cli.main import app

    monkeypatch.chdir(tmp_path)  # not a git work tree: the specs under the working directory are the candidates
    (tmp_path / "plants").mkdir()
    (tmp_path / "plants" / "triple_maglev.yaml").write_text((ROOT / "plants" / "triple_maglev.yaml").read_text()
                                                             + "\n# edited\n")
    shutil.copy(paper_design, tmp_path / "design.h5")
    (tmp_path / "notes.h5").write_bytes(b"not hdf5")
    result = CliRunner().invoke(app, ["reverify", "design.h5", "notes.h5"])
    assert result.exit_code == 1, result.output
    assert "FAIL  design.h5: no plant spec among the 1 candidate(s)" in result.output
    assert "notes.h5" not in result.output.splitlines()[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["design.h5", "notes.h5", "plants"]  # nothing written
