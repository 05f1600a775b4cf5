"""``maglevctl schema``: print the plant spec's JSON schema."""

from __future__ import annotations

from maglevctl import api
from maglevctl.cli._common import echo_json, run


def schema() -> None:
    """Print the JSON schema of the plant spec (fields, types, units, bounds)."""

    def body() -> None:
        echo_json(api.spec_schema())

    run(body)
