"""Shared fixtures: the reference plants, loaded once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PLANTS = ROOT / "plants"


@pytest.fixture(scope="session")
def triple_spec():
    from maglevctl.spec import load_spec

    return load_spec(PLANTS / "triple_maglev.yaml")


@pytest.fixture(scope="session")
def single_spec():
    from maglevctl.spec import load_spec

    return load_spec(PLANTS / "single_maglev.yaml")


@pytest.fixture(scope="session")
def printed_spec():
    from maglevctl.spec import load_spec

    return load_spec(PLANTS / "triple_maglev_paper_printed.yaml")
