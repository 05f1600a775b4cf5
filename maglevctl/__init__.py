"""maglevctl: hierarchical dual-rate control design for maglev platforms.

The Python API is the pipeline's stage functions (:mod:`maglevctl.api`, the library the CLI calls)::

    import maglevctl as mc
    spec = mc.load_spec("plants/triple_maglev.yaml")
    local = mc.design_local(spec)
    remote = mc.design_remote(spec, local)
    cert = mc.verify(spec, remote)
    mc.codegen(remote, cert, target="c", out="generated/")

Names are imported on first use, so ``import maglevctl`` (and the CLI's
start-up) stays cheap.
"""

from __future__ import annotations

from typing import Any

from maglevctl._version import __version__

_API = ("load_spec", "design_local", "design_remote", "design_sha256", "verify", "codegen", "simulate", "bus",
        "identify", "report")
_ERRORS = ("MaglevError", "SpecError", "InputFileError", "DesignError", "InfeasibleError", "ArgumentError",
           "VerificationFailed", "GateError")

__all__ = ["__version__", *_API, *_ERRORS]


def __getattr__(name: str) -> Any:
    if name in _API:
        from maglevctl import api

        return getattr(api, name)
    if name in _ERRORS:
        from maglevctl.domain import errors

        return getattr(errors, name)
    raise AttributeError(f"module 'maglevctl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
