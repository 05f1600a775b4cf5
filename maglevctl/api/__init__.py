"""The Python API: the library under both front ends (notebooks and scripts, and the CLI).

::

    import maglevctl as mc
    spec = mc.load_spec("plants/triple_maglev.yaml")
    local = mc.design_local(spec)          # local.controllers["maglev1"]: control.StateSpace, dt = T0
    remote = mc.design_remote(spec, local) # remote.F, remote.theta_max, remote.lifted[d] -> (A*, B*)
    cert = mc.verify(spec, remote)         # cert.passed, cert.checks["lyapunov_exact"].passed
    mc.codegen(remote, cert, target="c", out="generated/")

Two levels, the second built on the first:

- the stage functions on specs and stage results in memory, importable from here:
  :func:`load_spec`, :func:`design_local`, :func:`design_remote` (with :func:`tradeoff`,
  :func:`compare_policies`, :func:`gate_preflight` for its ``--tradeoff``, ``--compare`` and
  ``--gate-check``), :func:`verify`, :func:`codegen`, :func:`simulate`, :func:`bus`,
  :func:`identify`, :func:`report`, :func:`spec_schema` and :func:`design_sha256`
  (:mod:`maglevctl.api.stages`, :mod:`maglevctl.api.simulation`);
- the commands' work on files, :mod:`maglevctl.api.commands` (read the inputs, refuse outputs the
  output policy forbids, run the stage, write, return the command's JSON summary) and
  :func:`maglevctl.api.pipeline.pipeline`, composed of them.

Every CLI command is one call into this package between parsing its arguments and printing.
Errors are :class:`maglevctl.MaglevError` subclasses, which also derive from the matching builtin
(``ValueError``, ...).  Names are imported on first use, so importing the package (and the CLI's
start-up) stays cheap.
"""

from __future__ import annotations

from typing import Any

#: Public name -> the submodule of this package that defines it.
_NAMES = {
    **{name: "stages" for name in (
        "SpecLike", "load_spec", "design_local", "design_remote", "tradeoff", "compare_policies",
        "gate_preflight", "check_remote_choices", "solver_choice", "design_sha256", "verify", "codegen",
        "Identification", "identify", "report", "bus", "spec_schema")},
    **{name: "simulation" for name in ("Simulation", "simulate")},
}

__all__ = sorted(_NAMES)


def __getattr__(name: str) -> Any:
    # lazy: stages and simulation import the whole library (numpy, scipy, control, h5py: 2.6 s), which
    # ``import maglevctl``, ``maglevctl --help`` and a usage error must not pay
    module = _NAMES.get(name)
    if module == "stages":
        from maglevctl.api import stages

        return getattr(stages, name)
    if module == "simulation":
        from maglevctl.api import simulation

        return getattr(simulation, name)
    raise AttributeError(f"module 'maglevctl.api' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*__all__, "commands", "pipeline", "stages", "simulation", "summaries", "headlines"})
