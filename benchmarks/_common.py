"""Helpers the benchmark scripts share: the CPU clock of a run and the deployable search's inputs."""

from __future__ import annotations

import resource
from pathlib import Path
from typing import Any


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and its (waited-for) children: forked workers count."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


class _Captured(Exception):
    pass


def deployable_inputs(spec_path: Path, integral: bool) -> tuple[tuple[Any, ...], dict[str, Any]]:
    """The positional and keyword arguments ``run_design_remote`` hands ``design_deployable`` for the spec
    (its local design made first), captured by stopping the stage at that call."""
    from maglevctl.io.specs import load_spec_file
    from maglevctl.local.stage import run_design_local
    from maglevctl.remote import stage as st

    loaded = load_spec_file(spec_path)
    base = run_design_local(loaded).design
    captured: dict[str, Any] = {}

    def capture(*a: Any, **kw: Any) -> None:
        captured.update(args=a, kw=kw)
        raise _Captured

    real = st.design_deployable
    st.design_deployable = capture
    try:
        st.run_design_remote(loaded.spec, base, integral=integral, per_delay=False)
    except _Captured:
        pass
    finally:
        st.design_deployable = real
    return captured["args"], captured["kw"]
