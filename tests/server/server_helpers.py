"""Helpers for the server tests: settings on a tmp_path database and table snapshots."""

from __future__ import annotations

from pathlib import Path

from server.db import connect
from server.settings import ServerSettings

TABLES = ("run", "individual", "parent", "candidate", "job")


def settings_for(tmp_path: Path, **overrides) -> ServerSettings:
    """Settings on a fresh database, with the physics-free stand-in for evolution unless overridden."""
    # waiting claims held short: a fuzzed wait_s must not hold a test for seconds
    values = {"db": tmp_path / "voxevo.sqlite", "evolution": "server.noop_evolution", "sweep_s": 0.1,
              "max_claim_wait_s": 0.2}
    return ServerSettings(**(values | overrides))


def snapshot(db: Path | str) -> dict[str, list[tuple]]:
    """Every row of every table, to show a refused request wrote nothing (an SQLite file or a
    PostgreSQL URL)."""
    conn = connect(db)
    try:
        return {t: [tuple(r) for r in conn.execute(f"SELECT * FROM {t} ORDER BY 1, 2, 3").fetchall()]
                for t in TABLES}
    finally:
        conn.close()
