"""Fixtures for the server tests."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from server.store import Store

warnings.filterwarnings("ignore", message=".*httpx2.*")


@pytest.fixture
def store(tmp_path: Path):
    """A migrated store on a tmp_path database."""
    s = Store.open(tmp_path / "store.sqlite")
    yield s
    s.close()
