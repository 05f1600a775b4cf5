"""The layers of docs/method.md ("Layers"), enforced by import-linter's contracts in pyproject.toml.

`lint-imports` runs here, so in `make test` and in `.ci/run`.  That the contracts can fail is shown on a
copy of the package with one forbidden import injected (certify importing design-remote); that there is
no import circle is read from grimp's graph (the graph import-linter checks), with function-body imports
counted as imports.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
#: import-linter's `lint-imports` command, run by this interpreter (the one the test extras installed it in).
LINT_IMPORTS = [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
                                      "sys.exit(lint_imports_command())"]


def _lint(cwd: Path, pythonpath: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = None if pythonpath is None else {**os.environ, "PYTHONPATH": str(pythonpath)}
    return subprocess.run([*LINT_IMPORTS, "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=120)


def test_the_import_contracts_hold():
    res = _lint(ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "0 broken" in res.stdout


def test_a_forbidden_import_from_certify_to_remote_breaks_the_contracts(tmp_path):
    shutil.copytree(ROOT / "maglevctl", tmp_path / "maglevctl", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    gates = tmp_path / "maglevctl" / "certify" / "gates.py"
    gates.write_text(gates.read_text() + "\nfrom maglevctl.remote import policies  # noqa: E402,F401\n")
    res = _lint(tmp_path, pythonpath=tmp_path)
    assert res.returncode == 1, res.stdout + res.stderr
    # the copy was analysed (not the installed package): the injected import is what breaks them
    assert "maglevctl.certify.gates -> maglevctl.remote.policies" in res.stdout
    assert "verify imports nothing from design-remote BROKEN" in res.stdout


def _cycles(nodes: list[str], succ) -> list[list[str]]:
    """Strongly connected components with more than one member (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in succ(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in nodes:
        if v not in index:
            visit(v)
    return out


def test_no_import_circle_between_modules_or_packages():
    """No module imports itself through others; no package either, with no exception: no contract
    ignores an import (the spec loading's checks that imported upward from domain now live in io)."""
    graph = grimp.build_graph("maglevctl", cache_dir=None)
    modules = sorted(graph.modules)
    assert _cycles(modules, lambda m: sorted(graph.find_modules_directly_imported_by(m))) == []
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    assert [c["name"] for c in config if c.get("ignore_imports")] == []

    def package(m: str) -> str:
        return ".".join(m.split(".")[:2])

    edges: dict[str, set[str]] = {}
    for m in modules:
        for i in graph.find_modules_directly_imported_by(m):
            if package(i) != package(m):
                edges.setdefault(package(m), set()).add(package(i))
    assert _cycles(sorted({package(m) for m in modules}), lambda p: sorted(edges.get(p, ()))) == []


def _private_imports_across_packages(root: Path) -> list[str]:
    """``from maglevctl.X... import _name`` where X is not the importing module's own package (``maglevctl.X``)."""
    import ast

    found = []
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        own = ".".join(module.split(".")[:2])
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if not isinstance(node, ast.ImportFrom) or node.level or not (node.module or "").startswith("maglevctl"):
                continue
            target = ".".join(node.module.split(".")[:2])
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__") and target != own:
                    found.append(f"{module}:{node.lineno}: from {node.module} import {alias.name}")
    return found


def test_no_module_imports_a_private_name_from_another_package():
    """A package's underscore names are its own: another package imports only what it made public."""
    assert _private_imports_across_packages(ROOT / "maglevctl") == []


def test_the_private_name_check_finds_an_injected_import(tmp_path):
    shutil.copytree(ROOT / "maglevctl", tmp_path / "maglevctl", ignore=shutil.ignore_patterns("__pycache__"))
    stages = tmp_path / "maglevctl" / "api" / "stages.py"
    stages.write_text(stages.read_text() + "\nfrom maglevctl.export.gate import _field  # noqa: E402,F401\n")
    (found,) = _private_imports_across_packages(tmp_path / "maglevctl")
    assert found.startswith("maglevctl.api.stages:") and found.endswith("from maglevctl.export.gate import _field")


#: What the CLI may import besides the API: itself, the version, the errors it raises for bad usage, the
#: text formatting and the JSON stamp it prints with, and the certificate's serialiser (``verify --json``).
CLI_MAY_IMPORT = ("maglevctl.api", "maglevctl.cli", "maglevctl._version", "maglevctl.domain.errors",
                  "maglevctl.domain.text", "maglevctl.domain.format", "maglevctl.domain.documents",
                  "maglevctl.io.certificate")


def test_the_cli_reaches_the_library_only_through_the_api():
    """The CLI translates: every stage, file and summary is behind maglevctl.api (type-only imports aside)."""
    import ast

    found = []
    for path in sorted((ROOT / "maglevctl" / "cli").glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                       and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
                       for n in ast.walk(node)}
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").startswith("maglevctl"):
                names = [node.module] if node.module != "maglevctl" else [f"maglevctl.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names if a.name.startswith("maglevctl")]
            else:
                continue
            found += [f"{path.name}:{node.lineno}: {n}" for n in names
                      if not any(n == ok or n.startswith(ok + ".") for ok in CLI_MAY_IMPORT)]
    assert found == []
