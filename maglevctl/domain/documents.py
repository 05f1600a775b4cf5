"""The stamp on every JSON document maglevctl prints or writes: its version and the documents' schema."""

from __future__ import annotations

from typing import Any

from maglevctl._version import __version__

#: Version of the JSON documents the commands print and pipeline writes (docs/outputs.md):
#: 2 added ``maglevctl_version`` / ``schema`` to each, errors as objects under ``--json``, and
#: complex numbers as ``[re, im]`` pairs everywhere.  Bumped when a document's shape changes.
JSON_SCHEMA_VERSION = 2


def stamped(payload: Any) -> Any:
    """``payload`` (a JSON object) with ``maglevctl_version`` and ``schema`` added; other values as they are."""
    if not isinstance(payload, dict):
        return payload
    return {**payload, "maglevctl_version": __version__, "schema": JSON_SCHEMA_VERSION}
