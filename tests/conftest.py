"""Shared test configuration: headless matplotlib, paths to the repository's data."""

from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

REPO = Path(__file__).resolve().parents[1]
# The field tables are copied into raw/catalog (see raw/catalog/PROVENANCE.md); tests use that copy.


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO
