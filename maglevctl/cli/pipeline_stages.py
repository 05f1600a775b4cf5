"""The stages ``maglevctl pipeline`` runs, in order, each through the same code as its command."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from maglevctl.artefacts.atomic import atomic_write_text


def run_pipeline(plant: Path, out: Path, echo: Callable[[str], None]) -> None:
    """Run every stage that exists on ``plant``, writing under ``out``."""
    from maglevctl.artefacts.design_h5 import write_design
    from maglevctl.cli._common import guard_design_output
    from maglevctl.cli.design_local import local_summary, print_local_summary, write_local_plots
    from maglevctl.core.analysis import summarise
    from maglevctl.spec import load_spec_file
    from maglevctl.workflow import run_design_local

    out.mkdir(parents=True, exist_ok=True)
    loaded = load_spec_file(plant)
    echo(f"== check {plant}")
    s = summarise(loaded.spec)
    atomic_write_text(out / "check.json", json.dumps({
        "name": s.name, "n_states": s.n_states, "controllable": s.controllable, "observable": s.observable,
        "unstable_poles": [float(p.real) for p in s.unstable_poles], "plant_sha256": loaded.sha256,
    }, indent=2, sort_keys=True) + "\n")
    echo(f"   {s.n_actuators} actuators, {s.n_states} states, {len(s.unstable_poles)} unstable open-loop poles")

    echo("== design-local")
    design_path = out / "design.h5"
    guard_design_output(design_path)
    stage = run_design_local(loaded)
    write_design(design_path, stage.design)
    write_local_plots(loaded.spec, stage, out / "plots" / "local")
    summary = local_summary(loaded.spec, stage)
    summary["output"] = str(design_path)
    print_local_summary(summary)
