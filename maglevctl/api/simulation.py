"""``simulate`` in the API: the paper's experiments and the runtime scenarios on a design, and Monte Carlo.

:func:`simulate` runs a scenario on a spec and a design held in memory (the CLI's ``simulate`` is
:func:`maglevctl.api.commands.simulate`, which adds the traces file and the plots).  Every argument and
resource limit is checked before the simulation allocates anything.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from maglevctl.domain.design import Design
from maglevctl.io.specs import spec_of_design
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.limits import DURATION_S, RUNS, check_memory, check_value
from maglevctl.domain.spec import LoadedSpec, PlantSpec
from maglevctl.io.inputs import require_input_file
from maglevctl.network.delays import delay_model
from maglevctl.network.events import bus_simulator
from maglevctl.simulate.engine import (DEFAULT_CHUNK, MonteCarloResult, check_delay_trace, check_monte_carlo_spreads,
                                       monte_carlo)
from maglevctl.simulate.scenarios import Scenario, ScenarioResult, build_scenario, run_scenario

#: The largest --seed: it is stored in the traces file as a 64-bit signed integer.
MAX_SEED = 2**63 - 1

#: The largest delay-trace file: one small integer per remote period, so even
#: an hour at 1 kHz is a few hundred kB.
MAX_DELAY_TRACE_BYTES = 64 * 1024 * 1024


def read_delay_trace(path: str | Path) -> list[int]:
    """Delays from a text file: integers separated by whitespace or commas, '#' comments."""
    path = Path(path)
    require_input_file(path, "delay trace file")
    if path.stat().st_size > MAX_DELAY_TRACE_BYTES:
        raise InputFileError(f"{path}: delay trace of {path.stat().st_size} bytes exceeds "
                             f"{MAX_DELAY_TRACE_BYTES} bytes (one delay per remote period)")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such delay trace file") from None
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{path}: not a UTF-8 text delay trace ({exc.reason} at byte {exc.start})") from None
    out = []
    for lineno, line in enumerate(text.splitlines(), 1):
        for tok in line.split("#", 1)[0].replace(",", " ").split():
            try:
                out.append(int(tok))
            except ValueError:
                raise InputFileError(f"{path}: line {lineno}: '{tok}' is not an integer delay") from None
    return out


def delay_sampler(delays: str, spec: PlantSpec, remote: Any, has_trace: bool) -> Any:
    """The delay source of ``--delays``: None for the design's i.i.d. draws, the bus event simulation for 'bus'."""
    if delays == "design":
        return None
    if delays != "bus":
        raise InputFileError(f"--delays must be 'design' or 'bus', got '{delays}'")
    if has_trace:
        raise InputFileError("--delays bus and --delay-trace both choose the delays: give one")
    if spec.network.profibus is None:
        raise InputFileError("--delays bus: the plant spec has no network.profibus section")
    if remote is None:
        raise InputFileError("--delays bus: the scenario has no remote level and no network delays")

    # The closed form knows every delay the event simulation can produce:
    # refuse before simulating when the design has no model for one of them.
    model = delay_model(spec.network.profibus, spec.sampling.T0)
    missing = sorted(set(model.delays) - set(remote.delays))
    if missing:
        raise InputFileError(f"--delays bus: the bus model gives delay {missing[0]} (units of T0), not in the "
                             f"design's delay set {list(remote.delays)}")
    return bus_simulator(spec.network.profibus, spec.sampling.T0, spec.sampling.N)


#: Bytes per double, and the factor for temporaries (a step's intermediate
#: arrays, the copy h5py makes while writing) on top of the arrays that live
#: through a run.
_DOUBLE = 8
_TEMPORARIES = 2.0


def estimate_memory(spec: PlantSpec, scenario: Scenario, duration: float, runs: int) -> float:
    """Bytes a simulation allocates (refused above the memory limit before anything is allocated).

    Per variant, the kept traces: states ``(n_steps + 1) x n_x`` with
    ``n_x = n + 6 +`` the local controllers' orders, outputs, controls,
    references and noise ``n_steps x n`` each, delays per remote period; for a
    Monte Carlo, one batch of :data:`maglevctl.simulate.engine.DEFAULT_CHUNK`
    runs of noise and delays (the outcomes are three numbers per run).
    """
    n = spec.n_actuators
    n_steps = int(math.ceil(duration / spec.sampling.T0))
    n_periods = -(-n_steps // spec.sampling.N)
    per_variant = 0.0
    for v in scenario.variants:
        n_x = n + 6 + sum(int(c.order) for c in v.local)
        per_variant += (n_steps + 1) * (n_x + 1) + 4 * n_steps * n + n_periods
    batch = min(runs, DEFAULT_CHUNK) * (n_steps * n + n_periods) + 3 * runs if runs > 0 else 0
    estimate = _DOUBLE * _TEMPORARIES * (per_variant + batch)
    check_memory(estimate, f"simulating {duration:g} s ({n_steps} steps of T0"
                           f"{f', {runs} Monte Carlo runs' if runs else ''})")
    return estimate


#: What :func:`simulate` calls around a Monte Carlo: ``progress(runs, label)`` gives a context manager
#: whose value has ``update(n)`` (``typer.progressbar`` is one), called as runs finish.
Progress = Callable[[int, str], AbstractContextManager[Any]]


class _Silent:
    """No progress shown (the API's default)."""

    def update(self, _n: int) -> None:
        return None


def _no_progress(_runs: int, _label: str) -> AbstractContextManager[Any]:
    return nullcontext(_Silent())


def _monte_carlo(exp: Any, runs: int, seed: int, scheduler: str | None, plant_model: str,
                 progress: Progress) -> MonteCarloResult:
    mc_exp = replace(exp, uncertainty=plant_model == "nonlinear")
    if mc_exp.uncertainty:
        check_monte_carlo_spreads(exp.spec)  # before any run: the geometry and T0 cannot move per run
    label = f"Monte Carlo ({runs} runs{' on ' + scheduler if scheduler else ''})"
    with progress(runs, label) as bar:
        if scheduler is None:
            return monte_carlo(mc_exp, runs, seed, progress=bar.update)
        from maglevctl.simulate.dask_cluster import monte_carlo_dask  # lazy: dask.distributed, 0.4 s, for --scheduler only

        return monte_carlo_dask(mc_exp, runs, seed, scheduler, progress=bar.update)


def check_simulate_options(duration: float | None, seed: int, runs: int, scheduler: str | None,
                           plant_model: str) -> None:
    """Refuse what ``simulate`` cannot run, before any file is touched (InputFileError naming the option)."""
    if plant_model not in ("nonlinear", "linear"):
        raise InputFileError(f"--plant must be 'nonlinear' or 'linear', got '{plant_model}'")
    if runs < 0:
        raise InputFileError(f"--runs must be >= 0, got {runs}")
    if seed < 0:
        raise InputFileError(f"--seed must be an integer >= 0, got {seed}")
    if seed > MAX_SEED:
        raise InputFileError(f"--seed must be at most {MAX_SEED} (2**63 - 1, stored in the traces file), got {seed}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputFileError(f"--duration must be > 0 [s], got {duration}")
    if duration is not None:
        check_value(duration, DURATION_S, "--duration")
    check_value(runs, RUNS, "--runs")
    if scheduler is not None and runs == 0:
        raise InputFileError("--scheduler runs the Monte Carlo: give --runs K as well")


@dataclass(frozen=True)
class Simulation:
    """What :func:`simulate` ran.

    Attributes
    ----------
    result : ScenarioResult
        Every variant of the scenario (run 0 of the seed), with the verdict against the paper.
    monte_carlo : MonteCarloResult or None
        The Monte Carlo over delays, noise and parameter spreads, when ``runs > 0``.
    spec : PlantSpec
        The spec simulated (the design's own copy, checked against the one given).
    scenario : Scenario
    """

    result: ScenarioResult
    monte_carlo: MonteCarloResult | None
    spec: PlantSpec
    scenario: Scenario


def simulate(spec: LoadedSpec | None, design: Design, scenario: str, *, duration: float | None = None,
             seed: int = 0, runs: int = 0, scheduler: str | None = None, plant_model: str = "nonlinear",
             delay_trace: Path | Sequence[int] | None = None, noise: bool = True, delays: str = "design",
             progress: Progress | None = None) -> Simulation:
    """``simulate``: scenario ``scenario`` on ``design``, and a Monte Carlo of ``runs`` runs.

    Parameters
    ----------
    spec : LoadedSpec or None
        The spec the design was made from (its hash must match the design's); None: the design's copy.
    design : Design
    scenario : str
        The paper's experiment or a runtime scenario (:func:`maglevctl.simulate.scenarios.build_scenario`).
    duration, seed, runs, scheduler, plant_model, noise, delays
        As ``--duration`` (default: load time + 4 s, longer where a scenario needs it), ``--seed``,
        ``--runs``, ``--scheduler`` (a Dask address), ``--plant``, ``--noise/--no-noise`` and ``--delays``.
    delay_trace : path, delays or None
        As ``--delay-trace``: a text file of delays, or the delays (units of T0), used cyclically.
    progress : optional
        Shows the Monte Carlo's progress (:data:`Progress`).

    Raises
    ------
    maglevctl.InputFileError
        An option out of range, or a delay source the scenario or the design cannot take.
    maglevctl.LimitError
        The simulation would allocate more than the memory limit.
    """
    check_simulate_options(duration, seed, runs, scheduler, plant_model)
    plant = spec_of_design(design, spec)
    sc = build_scenario(scenario, plant, design)
    load = plant.disturbances.load
    dur = duration if duration is not None else max((load.time if load is not None else 1.0) + 4.0,
                                                    sc.min_duration or 0.0)
    check_value(dur, DURATION_S, "the simulated duration")
    estimate_memory(plant, sc, dur, runs)
    trace = None
    if delay_trace is not None:
        subject_remote = sc.variants[0].remote
        trace = read_delay_trace(delay_trace) if isinstance(delay_trace, (str, Path)) else list(delay_trace)
        if subject_remote is None:
            raise InputFileError(f"--delay-trace: scenario '{scenario}' has no remote level and no network delays")
        trace = list(check_delay_trace(trace, subject_remote))
    sampler = delay_sampler(delays, plant, sc.variants[0].remote, delay_trace is not None)
    result = run_scenario(sc, plant, dur, seed=seed, plant_model=plant_model, noise=noise, delay_trace=trace,
                          delay_sampler=sampler)
    mc = None
    if runs > 0:
        mc = _monte_carlo(result.variants[0].experiment, runs, seed, scheduler, plant_model,
                          progress if progress is not None else _no_progress)
    return Simulation(result, mc, plant, sc)
