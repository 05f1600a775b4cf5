"""``maglevctl --help`` and usage errors import no heavy library (the CLI's start-up, benchmarks/bench_startup.py).

The command modules import the library (``maglevctl.api.commands``: numpy, scipy, control, h5py,
matplotlib, ~2.6 s) inside the command bodies; everything the CLI imports at module top is cheap.  A
module on the ``--help`` path that imports one of these libraries at its top fails here, named by the
message (the maglevctl modules the command loaded).  Each command runs in a fresh interpreter.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Libraries ``maglevctl --help`` does not import (``python -X importtime -m maglevctl --help``: none of them).
HEAVY = ("cvxpy", "matplotlib", "control", "scipy", "numpy", "h5py", "jinja2", "distributed")

#: Run the CLI as the console script does, then print the names of the loaded modules.
_PROBE = r"""
import contextlib, io, json, sys
sys.argv = ["maglevctl", *json.loads(sys.argv[1])]
from maglevctl.cli.entry import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    try:
        main()
    except SystemExit:
        pass
print(json.dumps(sorted(sys.modules)))
"""


def _loaded(args: list[str]) -> list[str]:
    proc = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


@pytest.mark.parametrize("args", [["--help"], ["new-plant", "--help"], ["design-remote", "--help"],
                                  ["check"], ["verify", "--no-such-option"]],
                         ids=["help", "new-plant-help", "design-remote-help", "missing-argument", "unknown-option"])
def test_help_and_usage_errors_import_no_heavy_library(args):
    modules = _loaded(args)
    heavy = [name for name in HEAVY if name in modules]
    ours = [m for m in modules if m.startswith("maglevctl")]
    assert heavy == [], f"maglevctl {' '.join(args)} imported {heavy}; maglevctl modules loaded: {ours}"
    # the command modules were all loaded (registered), the library under maglevctl.api was not
    assert "maglevctl.cli.design_remote" in modules
    assert "maglevctl.api.commands" not in modules and "maglevctl.remote" not in modules


def test_the_probe_sees_a_heavy_import():
    """The check can fail: a command that runs (``schema``) imports the library, numpy included."""
    modules = _loaded(["schema"])
    assert "numpy" in modules and "maglevctl.api.stages" in modules
