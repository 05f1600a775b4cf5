"""Resource limits: how large an input may be and how much a run may allocate.

Every limit has a default sized for this project's work (a plant spec is a
few kilobytes, a log a few megabytes, the paper's experiments a few seconds
of simulated time) with a wide margin, and is raised by an environment
variable (or the matching global option, ``maglevctl --max-memory-mb 8000
simulate ...``, which sets it).  A request above a limit is refused before
anything is read or allocated, with one line that names the limit, the
estimate and how to raise it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from maglevctl.domain.errors import LimitError
from maglevctl.domain.text import number


@dataclass(frozen=True)
class Limit:
    """One limit: its environment variable, default, unit and the option that sets it."""

    env: str
    default: float
    unit: str
    option: str

    def value(self) -> float:
        """The limit in force (the environment's value, else the default)."""
        text = os.environ.get(self.env)
        if text is None or not text.strip():
            return self.default
        try:
            value = float(text)
        except ValueError:
            raise LimitError(f"{self.env}={text!r}: not a number") from None
        if not value > 0:
            raise LimitError(f"{self.env}={text!r}: must be > 0")
        return value


#: A plant spec: the rig's is 4 kB; 1 MB leaves room for explicit inline
#: models of large platforms, and keeps YAML parsing (about 1 s per MB in
#: pure Python) short.
SPEC_KB = Limit("MAGLEVCTL_MAX_SPEC_KB", 1024.0, "kB", "--max-spec-kb")

#: A measurement log for identify: minutes of samples at kHz rates are a few MB.
LOG_MB = Limit("MAGLEVCTL_MAX_LOG_MB", 256.0, "MB", "--max-log-mb")

#: Memory a simulation may allocate for its arrays (estimated before allocating).
MEMORY_MB = Limit("MAGLEVCTL_MAX_MEMORY_MB", 2048.0, "MB", "--max-memory-mb")

#: Simulated time of one run; the paper's experiments are 5 s.
DURATION_S = Limit("MAGLEVCTL_MAX_DURATION_S", 3600.0, "s", "--max-duration-s")

#: Monte Carlo runs of one command.
RUNS = Limit("MAGLEVCTL_MAX_RUNS", 1_000_000.0, "runs", "--max-runs")

#: Estimated time of one design-remote (:func:`design_time_estimate`): the rig's is seconds, a
#: 12-maglev platform's minutes; an hour refuses only what would run far longer than anything here.
DESIGN_S = Limit("MAGLEVCTL_MAX_DESIGN_S", 3600.0, "s", "--max-design-s")

ALL: tuple[Limit, ...] = (SPEC_KB, LOG_MB, MEMORY_MB, DURATION_S, RUNS, DESIGN_S)

#: One margin solve of the decay-rate LMI with 3 delays took 2.0 s CPU at 46 lifted states and
#: 10.5 s at 66 (benchmarks/README.md, bench_ipm): t = c * delays * states^p with p = 4.6.
SOLVE_EXPONENT = 4.6
SOLVE_SECONDS_AT_46 = 2.0 / 3.0

#: Solves of one design, in units of one common-LMI solve over every delay: about 12 for the
#: decay-rate search, 6 per delay alone (at 1/|D| of the cost each), and the deployable search's
#: ~10 solves over up to 4 scenario plants of ~3 blocks per delay.  The sum reproduces the rig's
#: measured 7.7 s (21 states, 3 delays: estimated 7.6 s).
SOLVES_DECAY = 12
SOLVES_PER_DELAY_ALONE = 6
SOLVES_DEPLOYABLE = 10 * 4 * 3


@dataclass(frozen=True)
class DesignEstimate:
    """Size and time of one design-remote, estimated before any solve."""

    states: int
    delays: int
    seconds: float

    def describe(self) -> str:
        return (f"{self.states} lifted states, {self.delays} delay(s): about {self.seconds:.2g} s of solves "
                "(an order of magnitude, from the measured cost of one solve)")


def design_time_estimate(states: int, delays: int, deployable: bool) -> DesignEstimate:
    """Order-of-magnitude time of design-remote for ``states`` lifted states and ``delays`` delays."""
    one = SOLVE_SECONDS_AT_46 * delays * (states / 46.0) ** SOLVE_EXPONENT
    solves = SOLVES_DECAY + SOLVES_PER_DELAY_ALONE + (SOLVES_DEPLOYABLE if deployable else 0)
    return DesignEstimate(states=states, delays=delays, seconds=one * solves)


def check_design_estimate(estimate: DesignEstimate) -> None:
    """Refuse a design whose estimated time exceeds :data:`DESIGN_S`."""
    cap = DESIGN_S.value()
    if estimate.seconds > cap:
        raise LimitError(f"design-remote: {estimate.describe()}, above the limit of {number(cap)} s; fewer delays "
                         f"(network.policy: buffered) or a smaller N shrink it, or {_raise_hint(DESIGN_S)}")


def _raise_hint(limit: Limit) -> str:
    return f"raise it with 'maglevctl {limit.option} VALUE <command>' or {limit.env}"


def check_file_size(path: os.PathLike[str] | str, limit: Limit, what: str) -> None:
    """Refuse a file larger than ``limit`` (given in kB or MB) before reading it."""
    scale = 1024.0 if limit.unit == "kB" else 1024.0 * 1024.0
    try:
        size = os.stat(path).st_size
    except OSError:
        return  # the reader reports a missing file in its own words
    cap = limit.value()
    if size > cap * scale:
        raise LimitError(f"{path}: {what} of {size / scale:.4g} {limit.unit} exceeds the limit of {number(cap)} "
                         f"{limit.unit}; {_raise_hint(limit)}")


def check_value(value: float, limit: Limit, what: str) -> None:
    """Refuse a requested quantity (duration, runs) above ``limit``."""
    cap = limit.value()
    if value > cap:
        shown_value = str(value) if isinstance(value, int) else f"{value:g}"  # a count as given, a time in %g
        raise LimitError(f"{what} {shown_value} {limit.unit} exceeds the limit of {number(cap)} {limit.unit}; "
                         f"{_raise_hint(limit)}")


def check_memory(estimate_bytes: float, what: str) -> None:
    """Refuse a computation whose estimated allocation exceeds :data:`MEMORY_MB`."""
    cap = MEMORY_MB.value()
    need = estimate_bytes / (1024.0 * 1024.0)
    if need > cap:
        raise LimitError(f"{what} needs about {need:.4g} MB of memory, above the limit of {number(cap)} MB; shorten "
                         f"it or {_raise_hint(MEMORY_MB)}")
