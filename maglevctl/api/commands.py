"""The commands' work on files: what each CLI command does but parse and print.

Each function reads the command's input files, refuses outputs the output policy forbids (before
anything is computed), runs the stage through :mod:`maglevctl.api.stages` (or
:mod:`maglevctl.api.simulation`), writes the outputs and returns the command's JSON summary
(:mod:`maglevctl.api.summaries`): the document ``--json`` prints and ``pipeline`` writes.  The CLI
(:mod:`maglevctl.cli`) calls one of them per command and prints the summary; ``pipeline``
(:func:`maglevctl.api.pipeline.pipeline`) is composed of them.

What a command would print while it runs (a replaced file, the rate search's progress, the Monte
Carlo's progress bar) is handed to the caller's callbacks: ``note`` (one line for stderr),
``on_step`` and ``on_estimate`` (design-remote), ``progress`` (simulate); without them nothing is
printed.
"""

from __future__ import annotations

import shlex
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from maglevctl._version import __version__
from maglevctl.api import stages
from maglevctl.api.headlines import check_headline
from maglevctl.api.stages import Identification
from maglevctl.api.simulation import Progress, check_simulate_options, simulate as simulate_design
from maglevctl.api.summaries import (
    check_summary,
    identify_summary,
    local_summary,
    monte_carlo_summary,
    remote_summary,
    scenario_summary,
)
from maglevctl.certify import stage as certify_stage
from maglevctl.certify.files import FileVerdict, reverify_files
from maglevctl.certify.stage import DEFAULT_REQUIRED
from maglevctl.domain.design import Design
from maglevctl.domain.errors import DesignError, InputFileError, OutputError, SpecError, VerificationFailed
from maglevctl.domain.parallel import default_workers, fork_map
from maglevctl.domain.threads import small_dense_blas
from maglevctl.domain.spec import LoadedSpec, PlantSpec
from maglevctl.io.specs import load_spec, load_spec_file, parse_spec
from maglevctl.domain.text import shown
from maglevctl.export.gate import design_problem, reuse_verification
from maglevctl.export.render import TARGETS, generate
from maglevctl.io.certificate import CHECK_NAMES, with_array_hashes, write_certificate
from maglevctl.io.design_h5 import design_array_digests, read_design, write_design
from maglevctl.identify.fit import QFit
from maglevctl.io.atomic import atomic_path, atomic_write_text
from maglevctl.io.inputs import require_input_file
from maglevctl.io.junit import write_junit_with
from maglevctl.io.output import PLANT_SPEC, PNG_METADATA, artefact_kind, guard_directory, guard_not_inputs, guard_output, guard_outputs
from maglevctl.io.plots import plot_additive_sensitivity, plot_loop_bode, pyplot
from maglevctl.io.spec_edit import set_actuator_q
from maglevctl.io.traces import plot_monte_carlo, plot_scenario, write_traces
from maglevctl.local.design import (
    actuator_discrete_model,
    design_local_controllers,
    local_loop_of,
    to_local_controller,
)
from maglevctl.local.period import period_sweep
from maglevctl.local.stage import LocalStage
from maglevctl.plant.generator import PolygonOptions, polygon_plant, render_plant_yaml
from maglevctl.report.paper import margin_tables
from maglevctl.report.reproduction import PAPER_VALUES

#: A callback for one line the caller may show (on stderr, in the CLI).
Note = Callable[[str], None]


def _loaded(plant: Path, loaded: LoadedSpec | None) -> LoadedSpec:
    return loaded if loaded is not None else load_spec_file(plant)


def write_design_output(path: Path, design: Design, note: Note | None = None) -> None:
    """Write a design file (atomically); ``note`` is told when it replaced an earlier one."""
    existed = path.exists()
    write_design(path, design)
    if existed and note is not None:
        note(f"note: replaced the earlier {shown(path)}")


def check(plant: Path, loaded: LoadedSpec | None = None) -> dict[str, Any]:
    """``check``: the JSON summary of the spec's model (``pipeline`` writes it as check.json).

    ``loaded`` (a LoadedSpec) may stand in for ``plant`` when the caller already loaded it.
    """
    return check_summary(_loaded(plant, loaded))


def local_plot_paths(spec: PlantSpec, directory: Path) -> list[Path]:
    """The PNG files :func:`write_local_plots` writes."""
    return [directory / f"{a.name}_{kind}.png" for a in spec.actuators for kind in ("additive_sensitivity", "loop_bode")]


def write_local_plots(spec: PlantSpec, stage: LocalStage, directory: Path) -> None:
    """Per actuator: |K/(1+KG)| at T0 and N*T0 on one figure, and the loop-gain Bode plot."""
    slow_T = spec.sampling.N * spec.sampling.T0
    slow = design_local_controllers(spec, T0=slow_T)

    def plots(i: int) -> None:
        act, fast = spec.actuators[i], stage.syntheses[i]
        G_fast = actuator_discrete_model(spec, i)
        G_slow = actuator_discrete_model(spec, i, slow_T)
        plot_additive_sensitivity(act.name, [
            (f"designed at T0 = {spec.sampling.T0 * 1e3:g} ms", fast.controller, G_fast),
            (f"designed at N T0 = {slow_T * 1e3:g} ms", slow[i].controller, G_slow),
        ], directory / f"{act.name}_additive_sensitivity.png")
        plot_loop_bode(act.name, fast.controller, G_fast, directory / f"{act.name}_loop_bode.png")

    # matplotlib is most of this: the actuators' figures are drawn in forked workers
    fork_map(plots, range(len(spec.actuators)), default_workers())


def design_local(plant: Path, output: Path, plots: Path | None = None, force: bool = False,
                 loaded: LoadedSpec | None = None, note: Note | None = None) -> dict[str, Any]:
    """``design-local``: design, write the design file (and the plots); returns the JSON summary.

    Every output path is checked before anything is computed.
    """
    loaded = _loaded(plant, loaded)
    plot_files = [] if plots is None else local_plot_paths(loaded.spec, plots)
    guard_not_inputs([output, *plot_files], [("plant spec", plant)])
    guard_output(output, force=force, what="design file")
    if plots is not None:
        guard_directory(plots, "--plots directory")
        guard_outputs(local_plot_paths(loaded.spec, plots), force=force, what="plot")
    stage = stages.design_local(loaded)
    write_design_output(output, stage.design, note)
    if plots is not None:
        write_local_plots(loaded.spec, stage, plots)
    summary = local_summary(loaded.spec, stage)
    summary["output"] = str(output)
    return summary


def base_design(plant: Path, design: Path | None, loaded: LoadedSpec) -> Design:
    """The design design-remote extends: ``design`` (made from this very spec), or the local level designed now."""
    if design is None:
        return stages.design_local(loaded).design
    base = read_design(design)
    if base.plant_sha256 != loaded.sha256:
        raise InputFileError(
            f"{design}: made from another plant spec (sha256 {base.plant_sha256[:12]}..., "
            f"{plant} is {loaded.sha256[:12]}...); re-run design-local with {plant}"
        )
    return base


def design_remote(
    plant: Path, design: Path | None, output: Path | None, *, integral: bool | None = None,
    solver: str | None = None, per_delay: bool = True, tradeoff: int = 0, force: bool = False,
    loaded: LoadedSpec | None = None, policy: str | None = None, objective: str | None = None,
    certificate: str | None = None, gate_check: bool = True, note: Note | None = None,
    on_step: Callable[[Any], None] | None = None, on_estimate: Callable[[Any], None] | None = None,
) -> dict[str, Any]:
    """``design-remote``: design, check against verify's gate, write; returns the JSON summary.

    ``design`` None: the local level is designed first.  The output defaults to ``design`` (extended
    in place) or design.h5.  ``gate_check``: run verify's default gate before writing
    (:func:`maglevctl.api.stages.gate_preflight`); ``pipeline`` runs verify itself right after, with
    its rollback, and skips it.  ``tradeoff``: also tabulate that many rates
    (:func:`maglevctl.api.stages.tradeoff`).
    """
    stages.check_remote_choices(policy, objective, certificate)
    solver = stages.solver_choice(solver)
    loaded = _loaded(plant, loaded)
    out = output if output is not None else (design if design is not None else Path("design.h5"))
    # The input design may be extended in place (the default: design-local's file gains /remote and /kalman).
    guard_not_inputs([out], [("plant spec", plant)])
    guard_output(out, force=force, what="design file")
    base = base_design(plant, design, loaded)
    stage = stages.design_remote(loaded, base, integral=integral, solver=solver, per_delay=per_delay,
                                 policy=policy, objective=objective, certificate=certificate,
                                 on_step=on_step, on_estimate=on_estimate)
    # A decay-rate design (remote_design.deployable false, theta_design, another policy's objective) carries
    # no attenuation or amplitude certificate, so verify's default gate refuses it by construction
    # (export.gate.design_problem, codegen's own test of that): the user asked for it, and the summary says
    # so instead of refusing to write it.
    certifiable = design_problem(stage.design) is None
    if gate_check and certifiable:
        stages.gate_preflight(loaded, stage)
    write_design_output(out, stage.design, note)
    summary = remote_summary(loaded.spec, stage)
    if not certifiable:
        summary["gate_check"] = ("not run: a decay-rate design, which verify's default gate refuses (it needs the "
                                 "deployable design's attenuation and amplitude certificates)")
    else:
        summary["gate_check"] = "passed" if gate_check else "not run (--no-gate-check)"
    if tradeoff:
        summary["tradeoff"] = stages.tradeoff(loaded, stage, tradeoff)
    summary["output"] = str(out)
    return summary


def compare(plant: Path, design: Path | None, *, integral: bool | None = None, solver: str | None = None,
            policy: str | None = None, objective: str | None = None,
            certificate: str | None = None) -> dict[str, Any]:
    """``design-remote --compare``: every policy/objective designed and measured; writes nothing.

    ``policy``, ``objective``, ``certificate`` are only checked (the comparison designs every row).
    Returns ``{"plant": name, "rows": [...]}``.
    """
    stages.check_remote_choices(policy, objective, certificate)
    loaded = load_spec_file(plant)
    base = base_design(plant, design, loaded)
    return {"plant": loaded.spec.name,
            "rows": stages.compare_policies(loaded, base, integral=integral, solver=solver)}


def default_certificate_path(design: Path) -> Path:
    """``<design stem>.certificate.json`` beside the design: two designs in one folder never share one."""
    return design.with_name(f"{design.stem}.certificate.json")


def parse_required(require: str | None) -> tuple[str, ...]:
    """The gating checks of ``--require`` (comma-separated; default: the certify stage's DEFAULT_REQUIRED)."""
    if require is None:
        return tuple(DEFAULT_REQUIRED)
    required = tuple(x.strip() for x in require.split(",") if x.strip())
    unknown = [x for x in required if x not in CHECK_NAMES]
    if unknown or not required:
        raise InputFileError(f"--require: unknown check(s) {unknown or [require]}; names: {', '.join(CHECK_NAMES)}")
    return required


def verify(design: Path, output: Path | None, plant: Path | None, require: str | None = None,
           force: bool = False, loaded: LoadedSpec | None = None, junit: Path | None = None,
           share_with_gate: bool = False) -> dict[str, Any]:
    """``verify``: check, write the certificate; returns the summary (it does not raise on a failed check).

    The summary has ``certificate`` (the document written), ``output``, ``passed``, ``failed`` and
    ``required``; :func:`raise_if_failed` turns a failed one into the exit code.  ``loaded`` (a
    LoadedSpec) may stand in for ``plant`` when the caller already loaded it.  ``junit``: also write the
    checks as JUnit XML there (:mod:`maglevctl.io.junit`).  ``share_with_gate``: hand the run to
    codegen's gate in this process (:func:`maglevctl.export.gate.reuse_verification`, which takes it
    only when it provably is the gate's own re-run), as ``pipeline`` does.
    """
    required = parse_required(require)
    require_input_file(design, "design file")  # before naming its certificate after it
    out = output if output is not None else default_certificate_path(design)
    guard_not_inputs([out, junit], [("design file", design), ("plant spec", plant)])
    guard_output(out, force=force, what="certificate")
    if junit is not None:
        if Path(junit).absolute() == Path(out).absolute():
            raise OutputError(f"--junit {junit}: is the certificate's path; give the JUnit report its own file")
        guard_output(junit, force=force, what="JUnit report")
    d = read_design(design)
    if loaded is None and plant is not None:
        loaded = load_spec_file(plant)
    total, each = design_array_digests(design)
    result = certify_stage.verify_design(d, total, loaded, required)
    cert = with_array_hashes(result.certificate, each)
    if share_with_gate:
        reuse_verification(d, total, loaded, cert)
    if junit is None:
        write_certificate(out, cert)
    else:
        write_junit_with(junit, cert, lambda: write_certificate(out, cert),
                         describe=lambda c: check_headline(c).splitlines()[0])
    return {"certificate": cert, "output": str(out), "design": str(design),
            "junit": None if junit is None else str(junit),
            "passed": result.passed, "failed": list(result.failed),
            # the design's own gate (a policy, objective or certificate may change the default one)
            "required": [c["name"] for c in cert["checks"] if c["required"]]}


def raise_if_failed(result: dict[str, Any]) -> None:
    """VerificationFailed (exit 1) naming the failed required checks of a :func:`verify` summary."""
    if not result["passed"]:
        raise VerificationFailed(f"verification failed: {', '.join(result['failed'])} ({result['design']})")


def codegen(design: Path, target: str, output: Path, certificate: Path | None = None,
            force: bool = False, uncertified: bool = False) -> dict[str, Any]:
    """``codegen``: the gate (:mod:`maglevctl.export.gate`), render, write; returns the JSON summary.

    ``force`` replaces files maglevctl did not write; ``uncertified`` writes despite a failed gate.
    """
    if target not in TARGETS:
        raise InputFileError(f"--target: unknown target {target!r}; expected one of {', '.join(TARGETS)}")
    result = generate(design, target, output, certificate=certificate, force=force, uncertified=uncertified)
    return {
        "output": str(output),
        "target": target,
        "files": list(result.files),
        "certified": result.gate.certified,
        "gate": result.gate.note,
        "certificate": None if result.gate.certificate_path is None else str(result.gate.certificate_path),
        "design_sha256": result.design_sha256,
        "prefix": result.prefix,
        "float_safety": result.float_safety.as_dict(),
    }


def simulate(
    plant: Path, design_path: Path, scenario: str, output: Path, duration: float | None = None, seed: int = 0,
    runs: int = 0, scheduler: str | None = None, plant_model: str = "nonlinear", delay_trace: Path | None = None,
    noise: bool = True, plots: Path | None = None, delays: str = "design", force: bool = False,
    loaded: LoadedSpec | None = None, progress: Progress | None = None,
) -> dict[str, Any]:
    """``simulate``: run the scenario (:func:`maglevctl.api.simulation.simulate`), write the traces and plots.

    ``delays`` is 'design' (i.i.d. draws from the design's probabilities) or 'bus' (the event
    simulation of the spec's ``network.profibus``).  Every argument, output path and resource limit is
    checked before the simulation allocates anything.  Returns the JSON summary.
    """
    check_simulate_options(duration, seed, runs, scheduler, plant_model)
    plot_files = [] if plots is None else [plots / f"{scenario}.png"] + (
        [plots / f"{scenario}_monte_carlo.png"] if runs > 0 else [])
    guard_not_inputs([output, *plot_files],
                     [("plant spec", plant), ("design file", design_path), ("delay trace", delay_trace)])
    guard_output(output, force=force, what="traces file")
    if plots is not None:
        guard_directory(plots, "--plots directory")
        guard_output(plots / f"{scenario}.png", force=force, what="plot")
        if runs > 0:
            guard_output(plots / f"{scenario}_monte_carlo.png", force=force, what="plot")
    loaded = _loaded(plant, loaded)
    sim = simulate_design(loaded, read_design(design_path), scenario, duration=duration, seed=seed, runs=runs,
                          scheduler=scheduler, plant_model=plant_model, delay_trace=delay_trace, noise=noise,
                          delays=delays, progress=progress)
    result, mc = sim.result, sim.monte_carlo
    write_traces(output, result, plant_sha256=loaded.sha256, seed=seed, plant_model=plant_model, monte_carlo=mc)
    summary = scenario_summary(result, seed, plant_model)
    summary["delays"] = delays
    summary["output"] = str(output)
    if mc is not None:
        summary["monte_carlo"] = monte_carlo_summary(mc, scheduler, plant_model)
    if plots is not None:
        plot_scenario(result, plots / f"{scenario}.png")
        summary["plots"] = [str(plots / f"{scenario}.png")]
        if mc is not None:
            plot_monte_carlo(mc, f"{sim.spec.name}: {scenario}", plots / f"{scenario}_monte_carlo.png")
            summary["plots"].append(str(plots / f"{scenario}_monte_carlo.png"))
    return summary


def write_identify_plot(path: Path, fit: QFit, actuator: str) -> None:
    """Write the fit and its residuals as a PNG (matplotlib Agg), atomically."""
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.0, 7.0), layout="constrained")
    ax1.plot(fit.velocity * 1e3, fit.voltage * 1e3, ".", ms=1.5, alpha=0.4, label="samples", rasterized=True)
    vx = np.linspace(fit.velocity.min(), fit.velocity.max(), 2)
    ax1.plot(vx * 1e3, (fit.Q * vx + (fit.offset or 0.0)) * 1e3, "r-", label=f"Q = {fit.Q:.5g} V s/m")
    ax1.set_xlabel("dz/dt (Savitzky-Golay) [mm/s]")
    ax1.set_ylabel("open-circuit voltage [mV]")
    ax1.set_title(f"{actuator}: motional EMF fit, 95% CI [{fit.ci95[0]:.5g}, {fit.ci95[1]:.5g}]")
    ax1.legend(loc="upper left")
    ax2.plot(fit.time, fit.residuals * 1e3, lw=0.5)
    ax2.axhline(0.0, color="k", lw=0.5)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("residual [mV]")
    ax2.set_title(f"residuals: RMS {fit.residual_rms * 1e3:.3g} mV" + ("  (warnings: see report)" if fit.warnings else ""))
    with atomic_path(path, suffix=".png") as tmp:
        # The maglevctl marker instead of matplotlib's version: reproducible, and recognised as ours.
        fig.savefig(tmp, format="png", dpi=100, metadata=PNG_METADATA)
    plt.close(fig)


@dataclass(frozen=True)
class IdentifyRun:
    """What :func:`identify` did: the fit (:class:`maglevctl.api.stages.Identification`) and the spec edit.

    ``written`` is None, or the edit of ``--write``: ``path``, ``backup``, and the ``old`` and ``new`` text
    of the actuator's Q.
    """

    found: Identification
    written: dict[str, str] | None

    @property
    def summary(self) -> dict[str, Any]:
        """The JSON document ``identify --json`` prints (:func:`maglevctl.api.summaries.identify_summary`)."""
        return identify_summary(self.found, self.written)


def identify(log: Path, plant: Path, actuator: str, *, position_units: str | None = None, offset: bool = False,
             window: int | None = None, plot: Path | None = None, write: bool = False,
             force: bool = False) -> IdentifyRun:
    """``identify``: fit Q (:func:`maglevctl.api.stages.identify`), write the plot, set Q in the spec.

    The plot path is checked before the log is read.  ``write``: the actuator's Q (and its standard
    error) is set in the plant spec in place, a backup kept, and only if the edited spec validates.

    Raises
    ------
    maglevctl.DesignError
        ``write`` with a negative fitted Q (the signs of K3 or of the voltage channel are wrong).
    maglevctl.SpecError
        The edited spec would not validate (nothing written).
    """
    if plot is not None:
        guard_not_inputs([plot], [("log", log), ("plant spec", plant)])
        guard_output(plot, force=force, what="plot")
    found = stages.identify(log, plant, actuator, position_units=position_units, offset=offset, window=window)
    fit = found.fit
    if plot is not None:
        write_identify_plot(plot, fit, actuator)
    written: dict[str, str] | None = None
    if write:
        if fit.Q < 0:
            raise DesignError(
                f"fitted Q is negative ({fit.Q:.6g} V s/m): check the signs of K3 and of the "
                "voltage channel; plant spec not written"
            )

        def validate(edited: Path) -> None:
            try:
                load_spec(edited)
            except SpecError as exc:
                raise SpecError(f"{plant}: the edited spec would not validate ({exc}); not written") from exc

        edit = set_actuator_q(plant, actuator, fit.Q, fit.stderr, validate=validate)
        written = {"path": str(edit.path), "backup": str(edit.backup), "old": edit.old_text, "new": edit.new_text}
    return IdentifyRun(found, written)


def analyze_local_only(plant: Path, design_path: Path | None) -> dict[str, Any]:
    """``analyze local-only``: destabilising margins of the local-only loop, the design's controllers or the
    spec's (designed now), beside the paper's where its reference values are present; JSON-ready."""
    spec = load_spec_file(plant).spec
    if design_path is not None:
        d = read_design(design_path)
        local_loop_of(spec, d)  # the design's controllers match the spec's actuators
        own = d.local
    else:
        own = tuple(to_local_controller(a.name, s, spec)
                    for a, s in zip(spec.actuators, design_local_controllers(spec)))
    reference = PAPER_VALUES.parent if PAPER_VALUES.parent.is_dir() else None
    tables = small_dense_blas(margin_tables)(spec, own, reference)
    return {"plant": spec.name, "load_kg": None if spec.disturbances.load is None else spec.disturbances.load.mass,
            "tables": [{"controllers": t.controllers, "spectral_radius": t.rho_nominal,
                        "margins": [{"candidate": m.candidate, "kind": m.kind, "direction": m.direction,
                                     "value": m.value, "text": m.text} for m in t.margins]} for t in tables]}


def analyze_period(plant: Path, periods: list[float], runs: int, seed: int) -> dict[str, Any]:
    """``analyze period``: the local design and the local-only loop at each period [s] (and the share of
    ``runs`` Monte Carlo draws of the spec's uncertainty that stays stable); JSON-ready."""
    spec = load_spec_file(plant).spec
    rows = small_dense_blas(period_sweep)(spec, periods, runs, seed)
    return {"plant": spec.name, "runs": runs, "seed": seed,
            "periods": [{"T0": r.T0, "designed": r.designed, "nominal_stable": r.nominal_stable,
                         "spectral_radius": r.spectral_radius, "additive_margin": r.additive_margin,
                         "monte_carlo_stable_share": r.mc_share, "note": r.note} for r in rows]}


def _items(text: str, option: str, kind: str) -> list[str]:
    """The comma-separated items of an option's value; an empty item ('1,,2', '1,2,') is refused, not skipped."""
    parts = [part.strip() for part in text.split(",")]
    if any(not part for part in parts):
        raise SpecError(f"empty item in {text!r} (expected comma-separated {kind})", path=option)
    return parts


def _number_list(text: str | None, option: str, cast: Callable[[str], Any], kind: str) -> tuple[Any, ...] | None:
    """The option's comma-separated ``kind`` ("integers", "numbers") as ``cast`` makes them; None if not given."""
    if text is None:
        return None
    parts = _items(text, option, kind)
    try:
        return tuple(cast(part) for part in parts)
    except ValueError:
        raise SpecError(f"expected comma-separated {kind} (got {text!r})", path=option) from None


def new_plant(output: Path, actuators: int, *, shape: str = "polygon", radius: float, mass: float | None = None,
              armature_fraction: float, rate_ratio: int, delays: str | None = None,
              probabilities: str | None = None, jitter: float = 0.0, seed: int = 0, name: str | None = None,
              force: bool = False) -> dict[str, Any]:
    """``new-plant``: write a valid plant spec for a regular polygon of ``actuators`` maglevs; its JSON summary.

    ``delays`` and ``probabilities`` are the options' comma-separated texts.  The header names the command
    line that reproduces the file; the exact text written is validated first (the same parser as every
    reader), and the same arguments always give byte-identical YAML.
    """
    if not force and artefact_kind(output) == PLANT_SPEC:
        # Stricter than other outputs: a generated spec is edited by hand afterwards.
        raise OutputError(f"{output}: exists (a plant spec written by new-plant, perhaps edited since); "
                          "refusing to overwrite it (use --force)")
    guard_output(output, force=force, what="plant spec")
    options = PolygonOptions(
        n=actuators, radius=radius, mass=mass, N=rate_ratio, delays=_number_list(delays, "--delays", int, "integers"),
        probabilities=_number_list(probabilities, "--probabilities", float, "numbers"), jitter=jitter, seed=seed,
        name=name, armature_fraction=armature_fraction, shape=shape,
    )
    data = polygon_plant(options)
    args = ["maglevctl", "new-plant", "--actuators", str(actuators), "--shape", shape, "--radius", repr(radius)]
    if mass is not None:
        args += ["--mass", repr(mass)]
    args += ["--armature-fraction", repr(armature_fraction), "--N", str(rate_ratio)]
    if delays is not None:
        args += ["--delays", delays]
    if probabilities is not None:
        args += ["--probabilities", probabilities]
    if jitter:
        args += ["--jitter", repr(jitter), "--seed", str(seed)]
    if name is not None:
        args += ["--name", name]
    header = (
        f"Generated by maglevctl {__version__}:\n  {shlex.join(args)} -o <file>\n"
        "Regular-polygon platform; per-maglev parameters from the paper's maglev 1 (its appendix).\n"
        "Inertia: uniform n-gon plate plus point masses at the vertices (maglevctl/plant/generator.py).\n"
        "SI units throughout."
    )
    text = render_plant_yaml(data, header)
    # Validate the exact text that is written (same path as every reader).
    parse_spec(text, source=str(output))
    atomic_write_text(output, text)
    return {"output": str(output), "n_actuators": actuators, "N": rate_ratio,
            "delays": data["network"]["delays"], "name": data["name"]}  # type: ignore[index]


def tracked_specs() -> list[Path]:
    """The YAML files git tracks (or, outside a git work tree, those under the working directory)."""
    try:
        proc = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard", "--",
                               "*.yaml", "*.yml"], capture_output=True, check=True)
        return [Path(p) for p in proc.stdout.decode("utf-8", "replace").split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        return sorted([*Path.cwd().rglob("*.yaml"), *Path.cwd().rglob("*.yml")])


def reverify(files: Sequence[Path], plant: Path | None = None) -> list[FileVerdict]:
    """``reverify``: verify's checks on each design file among ``files``, against its plant spec; no certificate.

    ``plant`` None: each design's spec is the tracked YAML file (:func:`tracked_specs`) whose sha256 it
    records.  One verdict per file (``passed``, ``failed`` or ``skipped`` for a file that is not a design).
    """
    return reverify_files(list(files), plant, [] if plant is not None else tracked_specs())
