"""Helpers for the server tests: settings on a tmp_path database and table snapshots."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from server.settings import ServerSettings

TABLES = ("run", "individual", "parent", "candidate", "job")


def settings_for(tmp_path: Path, **overrides) -> ServerSettings:
    """Settings on a fresh database, with the physics-free stand-in for evolution unless overridden."""
    # waiting claims held short: a fuzzed wait_s must not hold a test for seconds
    values = {"db": tmp_path / "voxevo.sqlite", "evolution": "server.noop_evolution", "sweep_s": 0.1,
              "max_claim_wait_s": 0.2}
    return ServerSettings(**(values | overrides))


def snapshot(db: Path) -> dict[str, list[tuple]]:
    """Every row of every table, to show a refused request wrote nothing."""
    conn = sqlite3.connect(db)
    try:
        return {t: conn.execute(f"SELECT * FROM {t} ORDER BY rowid").fetchall() for t in TABLES}
    finally:
        conn.close()
