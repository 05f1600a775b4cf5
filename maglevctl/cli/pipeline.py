"""``maglevctl pipeline``: every stage on one plant spec, artefacts under one directory.

Each stage is the same function its own command runs (``check_command``,
``design_local_command``, ...) and prints through the same formatter; this
module only chooses the paths, the order and the summary.  The run is all
or nothing: every output is checked against the output policy before any
stage runs, and if a stage fails (an infeasible integral design, a failed
verification, Ctrl-C) what the run wrote is removed and the earlier
artefacts are put back (:class:`maglevctl.io.transaction.OutputTransaction`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from maglevctl.cli._common import FORCE_HELP, echo_json, run, stamped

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


def pipeline(
    plant: Path = typer.Argument(..., help="Plant spec (YAML)."),
    output: Path = typer.Option(Path("build"), "-o", "--output", "--out",
                                help="Directory for all artefacts and plots."),
    integral: bool = typer.Option(True, "--integral/--no-integral",
                                  help="Also run the stages with remote integral action."),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary instead of text."),
) -> None:
    """Run the whole toolchain: check, design-local, design-remote, verify, codegen, simulate, report.

    Artefacts: OUTPUT/check.json, OUTPUT/design.h5 and design.certificate.json
    (and design_integral.*), the stage summaries OUTPUT/design_local.json and
    OUTPUT/design_remote*.json, OUTPUT/codegen/, OUTPUT/traces/, OUTPUT/plots/
    and the design review OUTPUT/report.html.  Ends with a summary table
    (rates, verdicts, offsets, stays up).
    """

    def body() -> None:
        summary = pipeline_command(plant, output, integral=integral, force=force, quiet=json_out)
        if json_out:
            echo_json(summary)
        else:
            print_pipeline_summary(summary)

    run(body)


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
    from maglevctl.io.atomic import atomic_write_text

    # Solve times vary between runs and the output path is the caller's: the file must be reproducible.
    # maglevctl_version is also the output policy's marker (a rerun replaces the file).
    payload = stamped({k: v for k, v in summary.items() if k not in ("output", "solve_time_s")})
    atomic_write_text(path, json.dumps(payload, indent=2, sort_keys=True, allow_nan=False) + "\n")


def _preflight(out: Path, paths: list[Path], force: bool) -> None:
    """Refuse before any stage runs: an output folder that is a file, or any foreign file in the way."""
    from maglevctl.io.output import guard_directory, guard_output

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


def pipeline_command(plant: Path, out: Path, integral: bool = True, force: bool = False,
                     quiet: bool = False) -> dict[str, Any]:
    """Run every stage through the commands' own functions; returns the JSON summary.

    ``quiet`` suppresses the per-stage printouts (``--json``: stdout carries only the summary).
    """
    from maglevctl.cli.check import check_command, print_check
    from maglevctl.cli.codegen import codegen_command, print_codegen
    from maglevctl.cli.design_local import design_local_command, print_local_summary
    from maglevctl.cli.design_remote import design_remote_command, print_remote_summary
    from maglevctl.cli.simulate import print_summary, simulate_command
    from maglevctl.cli.verify import print_verify, raise_if_failed, verify_command
    from maglevctl.domain.errors import DesignError
    from maglevctl.domain.spec import load_spec_file
    from maglevctl.io.atomic import atomic_write_text
    from maglevctl.io.transaction import OutputTransaction

    def say(text: str) -> None:
        if not quiet:
            typer.echo(text)

    def show(printer: Any, summary: dict[str, Any]) -> None:
        if not quiet:
            printer(summary)

    loaded = load_spec_file(plant)
    paths = planned_outputs(out, integral)
    _preflight(out, paths, force)
    variants = [(t, i, out / f"{stem}.h5") for t, i, stem in VARIANTS if integral or not i]
    stages: dict[str, Any] = {}
    with OutputTransaction(out, paths):
        say(f"== check {plant}")
        stages["check"] = check_command(plant, loaded=loaded)
        show(print_check, stages["check"])
        atomic_write_text(out / "check.json", json.dumps(stamped(stages["check"]), indent=2, sort_keys=True,
                                                         allow_nan=False) + "\n")

        say("== design-local")
        local_path = out / "design.h5"
        stages["design_local"] = design_local_command(plant, local_path, out / "plots" / "local", force=True,
                                                      loaded=loaded)
        show(print_local_summary, stages["design_local"])
        write_stage_summary(out / "design_local.json", stages["design_local"])

        # Both remote designs before anything downstream: the integral stage is
        # the one that can be infeasible (theta_design above its certified rate).
        for tag, with_integral, path in variants:
            say(f"== design-remote ({'with' if with_integral else 'without'} integral action) -> {path.name}")
            try:
                stages[f"design_remote_{tag}"] = design_remote_command(
                    plant, local_path, path, integral=with_integral, progress=False, force=True, loaded=loaded,
                    note_replaced=False, tradeoff=PIPELINE_TRADEOFF_POINTS,
                    gate_check=False)  # verify runs next, on the written file, with the rollback
            except DesignError as exc:
                hint = " (pipeline --no-integral skips this stage)" if with_integral else ""
                raise type(exc)(f"design-remote {'with' if with_integral else 'without'} integral action: "
                                f"{exc}{hint}") from exc
            show(print_remote_summary, stages[f"design_remote_{tag}"])
            write_stage_summary(path.with_name(path.stem.replace("design", "design_remote") + ".json"),
                                stages[f"design_remote_{tag}"])

        for tag, _i, path in variants:
            say(f"== verify {path.name}")
            result = verify_command(path, None, None, force=True, loaded=loaded)
            stages[f"verify_{tag}"] = {k: v for k, v in result.items() if k != "certificate"}
            stages[f"verify_{tag}"]["checks"] = {c["name"]: c["passed"] for c in result["certificate"]["checks"]}
            show(print_verify, result)
            raise_if_failed(result)
            for target in TARGETS:
                say(f"== codegen --target {target} ({tag})")
                stages[f"codegen_{tag}_{target}"] = codegen_command(path, target, out / "codegen" / tag / target,
                                                                    force=True)
                show(print_codegen, stages[f"codegen_{tag}_{target}"])

        for tag, _i, path in variants:
            scenario = SCENARIOS[tag]
            say(f"== simulate --scenario {scenario}")
            stages[f"simulate_{tag}"] = simulate_command(
                plant, path, scenario, out / "traces" / f"{scenario}.h5", None, 0, 0, None, "nonlinear", None,
                True, out / "plots" / scenario, force=True, loaded=loaded)
            show(print_summary, stages[f"simulate_{tag}"])
        if loaded.spec.platform.kind != "single":
            say(f"== simulate --scenario {EXPERIMENT_2} (the paper's Experiment 2, for the report)")
            stages["simulate_experiment_3"] = simulate_command(
                plant, local_path, EXPERIMENT_2, out / "traces" / f"{EXPERIMENT_2}.h5", None, 0, 0, None,
                "nonlinear", None, True, out / "plots" / EXPERIMENT_2, force=True, loaded=loaded)
            show(print_summary, stages["simulate_experiment_3"])

        say("== report")
        from maglevctl.report import write_report

        say(f"   wrote {write_report(out, out / 'report.html')}")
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


def print_pipeline_summary(s: dict[str, Any]) -> None:
    """The closing table of ``pipeline``."""
    from maglevctl.cli.format import fmt, fmt_mm

    typer.echo(f"== summary for {s['plant']} in {s['output']}")
    head = (f"  {'variant':<9} {'theta_max':>9} {'theta':>7} {'||F||':>8} {'verify':>6} {'codegen':>9} "
            f"{'offset (linear)':>15} {'offset (sim)':>12}  stays up")
    typer.echo(head)
    typer.echo(f"  {'':<9} {'[1/s]':>9} {'[1/s]':>7}")
    for r in s["summary"]:
        up = "yes" if r["stays_up"] else f"no, falls at {fmt(r['fall_time_s'], 2)} s"
        typer.echo(f"  {r['variant']:<9} {fmt(r['theta_max_per_s'], 2):>9} {fmt(r['theta_used_per_s'], 2):>7} "
                   f"{fmt(r['gain_norm'], 3, 'g'):>8} {'PASS' if r['verified'] else 'FAIL':>6} "
                   f"{'certified' if r['certified_codegen'] else 'NOT':>9} {fmt_mm(r['predicted_offset_m']):>15} "
                   f"{fmt_mm(r['final_offset_m']):>12}  {up}")
    if not s["integral"]:
        typer.echo("  (integral stage skipped: --no-integral)")
