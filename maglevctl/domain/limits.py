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

ALL: tuple[Limit, ...] = (SPEC_KB, LOG_MB, MEMORY_MB, DURATION_S, RUNS)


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
