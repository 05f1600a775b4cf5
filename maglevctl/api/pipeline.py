"""``pipeline``: every stage on one plant spec, artefacts under one directory, composed of API calls.

Each stage is the function its own command runs (:mod:`maglevctl.api.commands`); this module only
chooses the paths, the order and the summary, and tells the caller what each stage returned (the CLI
prints it with the command's own printer).  The run is all or nothing: every output is checked against
the output policy before any stage runs, and if a stage fails (an infeasible integral design, a failed
verification, Ctrl-C) what the run wrote is removed and the earlier artefacts are put back
(:class:`maglevctl.io.transaction.OutputTransaction`).

Each design is verified once: verify's run is handed to codegen's gate
(:func:`maglevctl.export.gate.reuse_verification`) when it provably had the gate's inputs (the same
arrays, the same spec, the same checks), so the gate does not re-run the same checks; otherwise the
gate re-runs them itself.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from maglevctl.api import commands
from maglevctl.domain.documents import stamped
from maglevctl.domain.errors import DesignError
from maglevctl.io.specs import load_spec_file
from maglevctl.io.atomic import atomic_write_text
from maglevctl.io.output import guard_directory, guard_output
from maglevctl.io.transaction import OutputTransaction
from maglevctl import report

#: The two remote variants: (tag, integral action, design file stem).
VARIANTS = (("plain", False, "design"), ("integral", True, "design_integral"))

#: The simulated experiment of each variant.
SCENARIOS = {"plain": "hierarchical", "integral": "hierarchical-integral"}

#: Code generation targets, each into codegen/<variant>/<target>/.
TARGETS = ("c", "labview")

#: Certified gains tabulated per remote design for the review's trade-off
#: table (design-remote --tradeoff; one LMI solve each).
PIPELINE_TRADEOFF_POINTS = 6

#: The paper's Experiment 2 (local integral controllers alone), simulated for
#: the review's reproduction section on platforms (not on a single maglev).
EXPERIMENT_2 = "local-only-integral"

#: ``on_stage(kind, payload)``: ``("say", line)`` for a stage's heading, or the stage's kind
#: (``check``, ``design_local``, ``design_remote``, ``verify``, ``codegen``, ``simulate``) with the
#: summary its command returned.
OnStage = Callable[[str, Any], None]


def planned_outputs(out: Path, integral: bool) -> list[Path]:
    """Every file or folder under ``out`` the pipeline writes (the transaction's paths)."""
    tags = [t for t, i, _ in VARIANTS if integral or not i]
    paths = [out / "check.json", out / "plots" / "local", out / "design_local.json"]
    for tag, _i, stem in VARIANTS:
        if tag in tags:
            paths += [out / f"{stem}.h5", out / f"{stem}.certificate.json", out / "codegen" / tag,
                      out / "traces" / f"{SCENARIOS[tag]}.h5", out / "plots" / SCENARIOS[tag],
                      out / f"{stem.replace('design', 'design_remote')}.json"]
    paths += [out / "traces" / f"{EXPERIMENT_2}.h5", out / "plots" / EXPERIMENT_2, out / "report.html"]
    return paths


def write_stage_summary(path: Path, summary: dict[str, Any]) -> None:
    """A stage's JSON summary as an artefact the report reads: sorted keys, no NaN, nothing run-dependent."""
    # Solve times vary between runs and the output path is the caller's: the file must be reproducible.
    # maglevctl_version is also the output policy's marker (a rerun replaces the file).
    payload = stamped({k: v for k, v in summary.items() if k not in ("output", "solve_time_s")})
    atomic_write_text(path, json.dumps(payload, indent=2, sort_keys=True, allow_nan=False) + "\n")


def _preflight(out: Path, paths: list[Path], force: bool) -> None:
    """Refuse before any stage runs: an output folder that is a file, or any foreign file in the way."""
    guard_directory(out, "pipeline output directory")
    for p in paths:
        if p.is_dir():
            for f in sorted(p.rglob("*")):
                if f.is_file() or f.is_symlink():
                    guard_output(f, force=force)
        elif p.suffix:
            guard_output(p, force=force)
        elif p.exists():
            guard_directory(p)


def pipeline(plant: Path, out: Path, integral: bool = True, force: bool = False,
             on_stage: OnStage | None = None, note: commands.Note | None = None) -> dict[str, Any]:
    """Run every stage through the commands' API functions; returns the JSON summary.

    ``on_stage`` is told each stage's heading and summary as the run goes (nothing when None);
    ``note`` is told the one-line notes a command gives (design-local replacing an earlier design).
    """

    def say(text: str) -> None:
        if on_stage is not None:
            on_stage("say", text)

    def show(kind: str, summary: dict[str, Any]) -> None:
        if on_stage is not None:
            on_stage(kind, summary)

    loaded = load_spec_file(plant)
    paths = planned_outputs(out, integral)
    _preflight(out, paths, force)
    variants = [(t, i, out / f"{stem}.h5") for t, i, stem in VARIANTS if integral or not i]
    stages: dict[str, Any] = {}
    with OutputTransaction(out, paths):
        say(f"== check {plant}")
        stages["check"] = commands.check(plant, loaded=loaded)
        show("check", stages["check"])
        atomic_write_text(out / "check.json", json.dumps(stamped(stages["check"]), indent=2, sort_keys=True,
                                                         allow_nan=False) + "\n")

        say("== design-local")
        local_path = out / "design.h5"
        stages["design_local"] = commands.design_local(plant, local_path, out / "plots" / "local", force=True,
                                                       loaded=loaded, note=note)
        show("design_local", stages["design_local"])
        write_stage_summary(out / "design_local.json", stages["design_local"])

        # Both remote designs before anything downstream: the integral stage is
        # the one that can be infeasible (theta_design above its certified rate).
        for tag, with_integral, path in variants:
            say(f"== design-remote ({'with' if with_integral else 'without'} integral action) -> {path.name}")
            try:
                stages[f"design_remote_{tag}"] = commands.design_remote(
                    plant, local_path, path, integral=with_integral, force=True, loaded=loaded,
                    tradeoff=PIPELINE_TRADEOFF_POINTS,
                    gate_check=False)  # verify runs next, on the written file, with the rollback
            except DesignError as exc:
                hint = " (pipeline --no-integral skips this stage)" if with_integral else ""
                raise type(exc)(f"design-remote {'with' if with_integral else 'without'} integral action: "
                                f"{exc}{hint}") from exc
            show("design_remote", stages[f"design_remote_{tag}"])
            write_stage_summary(path.with_name(path.stem.replace("design", "design_remote") + ".json"),
                                stages[f"design_remote_{tag}"])

        for tag, _i, path in variants:
            say(f"== verify {path.name}")
            # the gate of the codegen below takes this run when it provably is its own (module docstring)
            result = commands.verify(path, None, None, force=True, loaded=loaded, share_with_gate=True)
            stages[f"verify_{tag}"] = {k: v for k, v in result.items() if k != "certificate"}
            stages[f"verify_{tag}"]["checks"] = {c["name"]: c["passed"] for c in result["certificate"]["checks"]}
            show("verify", result)
            commands.raise_if_failed(result)
            for target in TARGETS:
                say(f"== codegen --target {target} ({tag})")
                stages[f"codegen_{tag}_{target}"] = commands.codegen(path, target, out / "codegen" / tag / target,
                                                                     force=True)
                show("codegen", stages[f"codegen_{tag}_{target}"])

        for tag, _i, path in variants:
            scenario = SCENARIOS[tag]
            say(f"== simulate --scenario {scenario}")
            stages[f"simulate_{tag}"] = commands.simulate(
                plant, path, scenario, out / "traces" / f"{scenario}.h5", plots=out / "plots" / scenario,
                force=True, loaded=loaded)
            show("simulate", stages[f"simulate_{tag}"])
        if loaded.spec.platform.kind != "single":
            say(f"== simulate --scenario {EXPERIMENT_2} (the paper's Experiment 2, for the report)")
            stages["simulate_experiment_3"] = commands.simulate(
                plant, local_path, EXPERIMENT_2, out / "traces" / f"{EXPERIMENT_2}.h5",
                plots=out / "plots" / EXPERIMENT_2, force=True, loaded=loaded)
            show("simulate", stages["simulate_experiment_3"])

        say("== report")
        say(f"   wrote {report.write_report(out, out / 'report.html')}")
    rows = [_row(tag, stages) for tag, _i, _p in variants]
    return {"plant": loaded.spec.name, "plant_sha256": loaded.sha256, "output": str(out), "integral": integral,
            "summary": rows, "stages": stages}


def _row(tag: str, stages: dict[str, Any]) -> dict[str, Any]:
    """One line of the summary table: what a reader wants to know about a variant."""
    remote = stages[f"design_remote_{tag}"]
    sim = stages[f"simulate_{tag}"]
    offsets = remote.get("static_load_offset_m") or {}
    hier = offsets.get("hierarchical") or {}
    subject = sim["variants"][0]
    return {
        "variant": tag,
        "theta_max_per_s": remote["theta_max"],
        "theta_used_per_s": remote["theta_used"],
        "gain_norm": remote["gain_norm"],
        "verified": stages[f"verify_{tag}"]["passed"],
        "certified_codegen": all(stages[f"codegen_{tag}_{t}"]["certified"] for t in TARGETS),
        "predicted_offset_m": subject.get("predicted_offset_m"),
        "predicted_offset_per_delay_m": hier,
        "final_offset_m": subject["final_position_error_m"],
        "stays_up": subject["stays_up"],
        "fall_time_s": subject["fall_time_s"],
        "agrees_with_paper": sim.get("agrees_with_paper"),
    }
