"""Shared fixtures: the reference plants, loaded once per session."""

from __future__ import annotations

import os

# Before numpy is imported: single-threaded BLAS (see maglevctl/cli/main.py).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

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
