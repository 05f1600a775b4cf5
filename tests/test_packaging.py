"""Packaging: every subpackage is shipped, and the only templates are the top-level ones."""

from __future__ import annotations

import tomllib

import pytest

from tests.conftest import ROOT


def test_pyproject_lists_every_subpackage():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "maglevctl").rglob("__init__.py")}
    assert on_disk | {"maglevctl.templates"} == listed


def _tracked_files() -> list[str]:
    import subprocess

    return subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()


def test_templates_live_only_at_the_top_level():
    stray = [f for f in _tracked_files() if f.endswith(".j2") and not f.startswith("templates/")]
    assert stray == []
    from maglevctl.export.render import template_dir

    assert template_dir().resolve() == (ROOT / "templates").resolve()


@pytest.mark.slow
def test_installed_wheel_renders_from_its_own_templates(tmp_path, paper_design):
    """Build the wheel, unpack it elsewhere, and render C headers from the unpacked package alone."""
    import subprocess
    import sys
    import zipfile

    import shutil

    # Build from a copy of the tracked files: setuptools writes build/ into the tree it builds.
    src = tmp_path / "src"
    for f in _tracked_files():
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(tmp_path / "dist"), str(src)], check=True, capture_output=True)
    wheel = next((tmp_path / "dist").glob("maglevctl-*.whl"))
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        assert "maglevctl/templates/c_local.h.j2" in z.namelist()
        z.extractall(site)
    code = (
        "import sys; from pathlib import Path\n"
        "from maglevctl.export.render import template_dir, render, GateResult\n"
        "from maglevctl.io.design_h5 import read_design\n"
        f"assert template_dir() == Path({str(site)!r}).resolve() / 'maglevctl' / 'templates', template_dir()\n"
        f"d = read_design({str(paper_design)!r})\n"
        "res = render(d, 'c', '0' * 64, GateResult(False, None, None, 'UNCERTIFIED: test'), uncertified=True)\n"
        "assert any(n.endswith('_local.h') for n in res.files)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env={"PYTHONPATH": str(site), "PATH": ""},
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
