"""Shared fixtures of the library tests."""
from __future__ import annotations

import pytest

from datapaths import require_data, shared_data_dir  # noqa: F401  (re-exported for fixtures)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return require_data()
