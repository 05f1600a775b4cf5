"""The only place YAML plant specs are read.

:func:`load_spec` returns a validated :class:`~maglevctl.domain.spec.model.PlantSpec`
or raises :class:`~maglevctl.domain.errors.SpecError` with one line naming the field
path (``actuators[1].R: must be > 0``) or the YAML line that is malformed.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
import numpy as np
from pydantic import ValidationError

from maglevctl.domain.errors import SpecError
from maglevctl.domain.spec.model import PlantSpec
from maglevctl.domain.text import number
from maglevctl.domain.limits import SPEC_KB, check_file_size

#: A cross-field message of the form "field: problem" or "field[2]: problem".
_PATH_PREFIX = re.compile(r"^([A-Za-z_][\w.]*(?:\[\d+\])*(?:\.[A-Za-z_]\w*(?:\[\d+\])*)*): (.*)$", re.S)


@dataclass(frozen=True)
class LoadedSpec:
    """A validated spec with where it came from.

    ``text`` is the exact file content; ``sha256`` its hash, recorded in every
    artefact made from it.
    """

    spec: PlantSpec
    path: Path
    text: str
    sha256: str


def sha256_text(text: str) -> str:
    """sha256 of a spec's UTF-8 bytes, hex."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def load_spec(path: str | Path) -> PlantSpec:
    """Load and validate a plant spec file.  See :func:`load_spec_file`."""
    return load_spec_file(path).spec


def load_spec_file(path: str | Path) -> LoadedSpec:
    """Load, validate and hash a plant spec YAML file.

    Raises
    ------
    SpecError
        Missing file, malformed YAML (with its line), or invalid content.
    """
    from maglevctl.io.inputs import input_problem

    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise SpecError(f"{path}: no such file")
    problem = input_problem(path, "plant spec")
    if problem is not None:  # a folder, a FIFO, /dev/zero: never opened (reading some never ends)
        raise SpecError(problem)
    check_file_size(path, SPEC_KB, "plant spec")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise SpecError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: is a directory, not a plant spec") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    spec = parse_spec(text, base_dir=path.parent, source=str(path))
    return LoadedSpec(spec=spec, path=path, text=text, sha256=sha256_text(text))


def parse_spec(text: str, base_dir: Path | None = None, source: str = "<spec>") -> PlantSpec:
    """Validate a spec given as YAML text (``base_dir`` resolves CSV model files)."""
    if len(text) > SPEC_KB.value() * 1024:
        raise SpecError(f"{source}: plant spec of {len(text) / 1024:.4g} kB exceeds the limit of "
                        f"{number(SPEC_KB.value())} kB; raise it with 'maglevctl {SPEC_KB.option} VALUE <command>' "
                        f"or {SPEC_KB.env}")
    try:
        data = _load_yaml(text, source)
    except SpecError:
        raise
    except RecursionError:
        raise SpecError(f"{source}: YAML nested too deeply to read (a plant spec is a few levels deep)") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise SpecError(f"{source}: malformed YAML{where}: {exc.problem or exc.context}") from None
    except yaml.YAMLError as exc:
        raise SpecError(f"{source}: malformed YAML: {exc}") from None
    if not isinstance(data, dict):
        raise SpecError(f"{source}: a plant spec is a YAML mapping (got {type(data).__name__})")
    return validate_spec(data, base_dir=base_dir)


#: Nodes a spec may have once its YAML aliases are expanded.  The rig's spec
#: has about 200; an explicit 66-state model inline about 5000.  An "alias
#: bomb" (nine aliases of nine aliases of ...) reaches billions from a few
#: hundred bytes, and validation would walk every one of them.
MAX_SPEC_NODES = 200_000


def _load_yaml(text: str, source: str) -> Any:
    """YAML text to Python data, refusing alias expansions beyond :data:`MAX_SPEC_NODES` nodes.

    The document is composed to nodes first (aliases are shared nodes, so
    this is as cheap as the text), its expanded size is counted with one
    visit per distinct node, and only then is it constructed.
    """
    loader = _strict_loader(text, source)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        size = _expanded_size(node, source)
        if size > MAX_SPEC_NODES:
            raise SpecError(f"{source}: YAML aliases expand the spec to more than {MAX_SPEC_NODES:,} nodes (an "
                            "alias bomb?); write the values out instead of repeating aliases")
        return loader.construct_document(node)
    finally:
        loader.dispose()


def _strict_loader(text: str, source: str) -> Any:
    """A SafeLoader that refuses a mapping with the same key twice (naming the key and both lines).

    PyYAML keeps the last of two equal keys silently, so ``mass:`` written
    twice would design with the second value.  Keys brought in by a merge
    (``<<: *base``) may be overridden, as YAML allows; only keys written in
    the mapping itself must be distinct.
    """
    class _StrictLoader(yaml.SafeLoader):
        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            if isinstance(node, yaml.MappingNode):
                seen: dict[Any, Any] = {}
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge" or not isinstance(key_node, yaml.ScalarNode):
                        continue
                    key = self.construct_object(key_node, deep=False)
                    if not isinstance(key, str):
                        # "1:", "~:", "on:" are keys YAML reads as a number, null or boolean.
                        raise SpecError(f"{source}: key {key_node.value!r} at line {_where(key_node.start_mark)} "
                                        f"is read as {_YAML_TYPES.get(type(key), type(key).__name__)}, not text; every "
                                        "key of a spec is a field name")
                    try:
                        first = seen.setdefault(key, key_node.start_mark)
                    except TypeError:  # an unhashable key: construct_mapping reports it
                        continue
                    if first is not key_node.start_mark:
                        raise SpecError(f"{source}: duplicate key {key_node.value!r} at lines {_where(first)} and "
                                        f"{_where(key_node.start_mark)} (YAML would keep only the second value); "
                                        "write it once")
            return super().construct_mapping(node, deep=deep)

    return _StrictLoader(text)


#: How YAML's non-text scalars are named in messages.
_YAML_TYPES = {int: "a number", float: "a number", bool: "a boolean (yes/no/on/off/true/false)", type(None): "null"}


def _where(mark: Any) -> str:
    """A YAML mark as ``line`` (1-based)."""
    return str(mark.line + 1)


def _expanded_size(root: Any, source: str) -> int:
    """Nodes of the document with every alias expanded (iterative, memoised per node; cycles refused)."""
    def children(node: Any) -> list[Any]:
        if isinstance(node, yaml.SequenceNode):
            return list(node.value)
        if isinstance(node, yaml.MappingNode):
            return [n for pair in node.value for n in pair]
        return []

    size: dict[int, int] = {}
    active: set[int] = set()
    stack: list[tuple[Any, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            active.discard(key)
            total = 1
            for c in children(node):
                total += size[id(c)]
                if total > MAX_SPEC_NODES:
                    break  # the caller refuses; no need to count further
            size[key] = min(total, MAX_SPEC_NODES + 1)
            continue
        if key in size:
            continue
        if key in active:
            mark = node.start_mark
            raise SpecError(f"{source}: recursive YAML alias at line {mark.line + 1}; a plant spec cannot refer "
                            "to itself")
        active.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in children(node) if id(c) not in size)
    return size[id(root)]


def validate_spec(data: dict[str, Any], base_dir: Path | None = None) -> PlantSpec:
    """Validate a spec mapping; raise :class:`SpecError` naming the first bad field."""
    try:
        spec = PlantSpec.model_validate(data)
    except ValidationError as exc:
        raise _spec_error(exc) from None
    if spec.platform.linear_model is not None:
        spec = _resolve_linear_model(spec, base_dir)
    _check_bus_model(spec)
    _check_model_range(spec)
    return spec


#: e^x overflows a double above x = 709.78: a mode whose lam T0 exceeds this
#: has no ZOH discretisation e^{A T0} in floating point (a margin below it).
_MAX_EXPONENT = 700.0


def _check_model_range(spec: PlantSpec) -> None:
    """The linear models every stage builds must be finite, and discretisable at T0.

    Each value may be valid alone (``platform.mass: 1e-308``, ``sampling.T0:
    1e300``) and still overflow the models built from them; refused here,
    naming the model, instead of a linear-algebra error inside a design stage.
    """
    from maglevctl.plant.model import local_design_mass, platform_matrices, single_maglev_matrices

    T0 = spec.sampling.T0

    def discretisable(A: Any, where: str) -> None:
        lam = np.linalg.eigvals(A)
        if not np.all(np.isfinite(lam)):
            raise SpecError("its linear model has non-finite poles (the values are beyond double precision's "
                            "range together)", path=where)
        growth = float(np.max(lam.real)) * T0
        if growth > _MAX_EXPONENT:
            raise SpecError(f"its open-loop model grows by e^{growth:.3g} over one sampling period T0 = {T0:g} s, "
                            "beyond double precision: no discrete model exists", path=where)

    with np.errstate(all="ignore"):
        mass = local_design_mass(spec)
        for i, a in enumerate(spec.actuators):
            mats = single_maglev_matrices(a.R, a.L, a.K1, a.K2, a.K3, a.Q, mass)
            if not all(np.all(np.isfinite(M)) for M in mats):
                raise SpecError("its single-maglev model overflows double precision (R, L, K1, K2, K3, Q and the "
                                "design mass are out of range together)", path=f"actuators[{i}]")
            discretisable(mats[0], f"actuators[{i}]")
        m = platform_matrices(spec)
        if not all(np.all(np.isfinite(M)) for M in (m.A, m.B, m.C)):
            raise SpecError("its linear model overflows double precision (the mass, inertia, positions and "
                            "actuator values are out of range together)", path="platform")
        discretisable(m.A, "platform")


#: A master cycle (plus spread) above this many remote periods N T0 cannot
#: give delays within 1..N-1 (the delay from FREEZE includes the whole
#: master cycle); the closed-form model would count bus cycles up to it.
_CYCLE_PERIODS_BEYOND = 1.0


def _check_bus_model(spec: PlantSpec) -> None:
    """A spec without measured delays designs with its Profibus model's delays: they must fit 1..N-1.

    The same check as the design stages (maglevctl.network.grid.design_grid),
    made on loading so that ``check`` refuses such a spec too.
    """
    net = spec.network
    if net.delays is not None or net.profibus is None:
        return
    from maglevctl.network.grid import design_grid

    master = net.profibus.master
    period = spec.sampling.N * spec.sampling.T0
    if master.cycle + master.spread > (1.0 + _CYCLE_PERIODS_BEYOND) * period:
        raise SpecError(f"{master.cycle + master.spread:g} s (cycle + spread) exceeds the remote period N T0 = "
                        f"{period:g} s: every delay would lie beyond 1..N-1", path="network.profibus.master.cycle")
    design_grid(spec)


def _format_loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("float", "int", "str", "DiscreteTF", "list[list[float]]") or "[" in str(part) or "function-" in str(part):
            # pydantic's union-member tags are not field names
            continue
        else:
            out += f".{part}" if out else str(part)
    return out


def _num(value: Any) -> str:
    return number(value) if isinstance(value, (int, float)) else str(value)


_MESSAGES = {
    "greater_than": lambda ctx: f"must be > {_num(ctx['gt'])}",
    "greater_than_equal": lambda ctx: f"must be >= {_num(ctx['ge'])}",
    "less_than": lambda ctx: f"must be < {_num(ctx['lt'])}",
    "less_than_equal": lambda ctx: f"must be <= {_num(ctx['le'])}",
    "finite_number": lambda ctx: "must be a finite number (not NaN or infinity)",
    "extra_forbidden": lambda ctx: "unknown key",
    "missing": lambda ctx: "required field missing",
    "too_short": lambda ctx: f"must have at least {ctx.get('min_length')} item(s)",
    "string_too_short": lambda ctx: "must not be empty",
}


def _spec_error(exc: Any) -> SpecError:
    errors = exc.errors(include_url=False)
    # Prefer the error of the union member that got furthest (a real
    # DiscreteTF problem rather than "not a float").
    first = _pick_error(errors)
    path = _format_loc(tuple(first["loc"]))
    kind = first["type"]
    if kind in _MESSAGES:
        message = _MESSAGES[kind](first.get("ctx") or {})
    elif kind in ("float_parsing", "float_type", "int_parsing", "int_type", "int_from_float", "bool_parsing",
                  "bool_type", "string_type", "list_type", "dict_type", "model_type", "tuple_type",
                  "model_attributes_type"):
        message = f"wrong type: {first['msg'].lower()} (got {_describe(first.get('input'))})"
    else:
        message = str(first["msg"])
        message = message.removeprefix("Value error, ")
        match = _PATH_PREFIX.match(message)
        if match:
            sub, message = match.groups()
            path = f"{path}.{sub}" if path else sub
    if len(errors) > 1:
        message += f" (and {len(errors) - 1} more problem(s))"
    return SpecError(message, path=path or "spec")


def _pick_error(errors: list[dict[str, Any]]) -> dict[str, Any]:
    # Errors inside a union are reported once per member; the longest
    # location is the member the input was meant for.
    value_errors = [e for e in errors if e["type"] == "value_error"]
    if value_errors:
        return value_errors[0]
    return max(errors, key=lambda e: (len(e["loc"]), -errors.index(e)))


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _resolve_linear_model(spec: PlantSpec, base_dir: Path | None) -> PlantSpec:
    """Replace CSV file names of an explicit model by their matrices, checking shapes."""
    lm = spec.platform.linear_model
    assert lm is not None
    n = spec.n_actuators
    nx = n + 6 if spec.platform.kind == "rigid" else 3
    expected = {"A": (nx, nx), "B": (nx, n), "C": (n, nx)}
    resolved: dict[str, list[list[float]]] = {}
    for key, shape in expected.items():
        field = f"platform.linear_model.{key}"
        value = getattr(lm, key)
        if isinstance(value, str):
            from maglevctl.io.inputs import input_problem

            csv = (base_dir or Path(".")) / value
            if not csv.exists() and not csv.is_symlink():
                raise SpecError(f"file {csv} not found", path=field)
            problem = input_problem(csv, "comma-separated matrix file")
            if problem is not None:
                raise SpecError(problem, path=field)
            # A model's CSV is part of the spec: the spec's size limit bounds it too.
            check_file_size(csv, SPEC_KB, "explicit model file")
            try:
                matrix = np.loadtxt(csv, delimiter=",", ndmin=2)
            except FileNotFoundError:
                raise SpecError(f"file {csv} not found", path=field) from None
            except ValueError as exc:
                raise SpecError(f"cannot read {csv} as comma-separated numbers ({exc})", path=field) from None
        else:
            rows = {len(r) for r in value}
            if len(rows) > 1:
                raise SpecError("rows have different lengths", path=field)
            if not value or not value[0]:
                raise SpecError(f"empty matrix, expected {shape[0]}x{shape[1]}", path=field)
            matrix = np.array(value, dtype=float).reshape(len(value), -1)
        if matrix.shape != shape:
            raise SpecError(f"shape {matrix.shape[0]}x{matrix.shape[1]}, expected {shape[0]}x{shape[1]}", path=field)
        if not np.all(np.isfinite(matrix)):
            raise SpecError("must be finite (NaN or infinity found)", path=field)
        resolved[key] = matrix.tolist()
    new_lm = lm.model_copy(update=resolved)
    platform = spec.platform.model_copy(update={"linear_model": new_lm})
    return spec.model_copy(update={"platform": platform})
