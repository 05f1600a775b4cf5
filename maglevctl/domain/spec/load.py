"""Plant spec text to a schema-valid :class:`~maglevctl.domain.spec.model.PlantSpec`: the YAML reading and
the schema, nothing that needs a model.

:func:`read_spec_mapping` reads the YAML (size, aliases, duplicate keys) and :func:`validate_schema`
validates it, each raising :class:`~maglevctl.domain.errors.SpecError` with one line naming the field
path (``actuators[1].R: must be > 0``) or the YAML line that is malformed.  Loading a file, resolving an
explicit model's CSV files and checking that the spec's models can be built are
:mod:`maglevctl.io.specs`'s, a layer up (they need the plant and bus models).
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from maglevctl.domain.errors import SpecError
from maglevctl.domain.spec.model import PlantSpec
from maglevctl.domain.text import number
from maglevctl.domain.limits import SPEC_KB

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


def read_spec_mapping(text: str, source: str = "<spec>") -> dict[str, Any]:
    """A spec's YAML text as a mapping: the size limit, alias expansion, duplicate keys, one line per problem.

    Raises
    ------
    SpecError
        Too large, malformed YAML (with its line), or not a mapping.
    """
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
    return data


def validate_schema(data: dict[str, Any]) -> PlantSpec:
    """The schema alone (pydantic): the spec's fields and their cross-field rules; raise :class:`SpecError`
    naming the first bad field.  Resolving an explicit model's files and checking that the models can be
    built is :func:`maglevctl.io.specs.validate_spec`'s, a layer up."""
    try:
        return PlantSpec.model_validate(data)
    except ValidationError as exc:
        raise _spec_error(exc) from None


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


