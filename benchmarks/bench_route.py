"""The route of one design-remote call through the package's modules (issue "Architecture II").

Usage (from the repository root)::

    .venv/bin/python benchmarks/bench_route.py [SPEC] [--integral] [--json route.json]

Runs ``maglevctl.api.design_remote`` on SPEC (default plants/single_maglev.yaml) under a profile hook
and reports how the call moves between maglevctl's modules. Definitions (this script's, written down
so that two runs can be compared):

* an *edge* is a call from a function of one maglevctl module into a function of another; each distinct
  (caller function, callee function) pair is taken once, at its first occurrence, so that a loop that
  calls the same function a thousand times is one edge;
* the *route* is the sequence of callee modules of those edges, in the order they first occur;
* a *climb* is an edge whose callee sits in a higher layer than its caller (the layers of the import-linter
  contract in pyproject.toml; modules of one layer, e.g. certify | remote, are on the same level);
* a *return* is an edge into a module that the route had already entered and left before (an entry of a
  module seen earlier, other than the module it was called from);
* *entries* counts, per module, the route's edges into it;
* returns into the domain layer (lattice, linalg, the spec model: a library of helpers) are also counted
  apart from the others.

Nothing here is a test; the numbers are recorded in benchmarks/README.md with the command.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _layers() -> list[list[str]]:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    for c in data["tool"]["importlinter"]["contracts"]:
        if c["type"] == "layers":
            return [[m.strip() for m in layer.split("|")] for layer in c["layers"]]
    raise SystemExit("no layers contract in pyproject.toml")


def _level(module: str, layers: list[list[str]]) -> int | None:
    """0 for the top layer; None for a module outside every layer (maglevctl itself, _version)."""
    for i, layer in enumerate(layers):
        if any(module == m or module.startswith(m + ".") for m in layer):
            return i
    return None


def trace(spec_path: Path, integral: bool) -> list[tuple[str, str, str, str]]:
    """(caller module, caller function, callee module, callee function) of every first-seen edge."""
    from maglevctl import api
    from maglevctl.io.specs import load_spec_file

    loaded = load_spec_file(spec_path)
    seen: set[tuple[str, str, str, str]] = set()
    edges: list[tuple[str, str, str, str]] = []

    def hook(frame, event, arg):  # noqa: ARG001 (the profile hook's signature)
        if event != "call":
            return
        callee = frame.f_globals.get("__name__", "")
        caller_frame = frame.f_back
        if caller_frame is None or not callee.startswith("maglevctl"):
            return
        caller = caller_frame.f_globals.get("__name__", "")
        if not caller.startswith("maglevctl") or caller == callee:
            return
        key = (caller, caller_frame.f_code.co_qualname, callee, frame.f_code.co_qualname)
        if key not in seen:
            seen.add(key)
            edges.append(key)

    design_local = getattr(api, "design_local")
    design_remote = getattr(api, "design_remote")
    local = design_local(loaded)
    sys.setprofile(hook)
    try:
        design_remote(loaded, local, integral=integral)
    finally:
        sys.setprofile(None)
    return edges


def summarise(edges: list[tuple[str, str, str, str]]) -> dict:
    layers = _layers()
    climbs = []
    returns = []
    entered: list[str] = []
    for caller, cf, callee, ef in edges:
        lc, le = _level(caller, layers), _level(callee, layers)
        if lc is not None and le is not None and le < lc:
            climbs.append(f"{caller}.{cf} -> {callee}.{ef}")
        if callee in entered and callee != caller and entered[-1] != callee:
            returns.append(f"{caller}.{cf} -> {callee}.{ef}")
        entered.append(callee)
    entries = Counter(e[2] for e in edges)
    # returns into the domain layer's leaf helpers (lattice, linalg, the spec model) are calls to a
    # library, not the route doubling back: counted apart
    upper = [r for r in returns if not r.split(" -> ")[1].startswith("maglevctl.domain")]
    return {"edges": len(edges), "climbs": len(climbs), "returns": len(returns), "returns_above_domain": len(upper),
            "modules": len(entries), "entries": dict(entries.most_common()),
            "climb_edges": climbs, "return_edges": returns, "return_edges_above_domain": upper}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="?", default=str(ROOT / "plants" / "single_maglev.yaml"))
    ap.add_argument("--integral", action="store_true")
    ap.add_argument("--json", default="")
    args = ap.parse_args()
    s = summarise(trace(Path(args.spec), args.integral))
    print(f"{args.spec}: {s['edges']} first-seen cross-module edges over {s['modules']} modules; "
          f"{s['climbs']} climbs up the layers, {s['returns']} returns to a module already left "
          f"({s['returns_above_domain']} outside the domain layer's helpers)")
    for m, k in list(s["entries"].items())[:12]:
        print(f"  entered {k:3d} x  {m}")
    for c in s["climb_edges"]:
        print(f"  climb:  {c}")
    if args.json:
        Path(args.json).write_text(json.dumps(s, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
