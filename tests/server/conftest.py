"""Fixtures for the server tests."""

from __future__ import annotations

import warnings

import pytest

from server.store import Store

warnings.filterwarnings("ignore", message=".*httpx2.*")


@pytest.fixture
def store(new_db):
    """A migrated store on a fresh database: SQLite in tmp_path, and PostgreSQL (tests/postgres.py)."""
    s = Store.open(new_db("store"))
    yield s
    s.close()
