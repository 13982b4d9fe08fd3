"""Opens SQLite connections, runs write transactions and applies the numbered migrations."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

BUSY_TIMEOUT_S = 15.0  # a writer waits this long for the write lock before "database is locked"
MIGRATIONS = Path(__file__).parent / "migrations"


def connect(path: str | Path) -> sqlite3.Connection:
    """Open a connection with our pragmas: WAL, NORMAL sync, foreign keys, a busy timeout, Row rows.

    Args:
        path: the database file; its folder is created when missing.

    Returns:
        A connection in autocommit mode (`isolation_level=None`): callers issue `BEGIN` themselves.
    """
    if str(path) != ":memory:":
        Path(path).parent.mkdir(parents=True, exist_ok=True)
    conn = sqlite3.connect(str(path), isolation_level=None, timeout=BUSY_TIMEOUT_S, check_same_thread=False)
    conn.row_factory = sqlite3.Row
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA synchronous=NORMAL")
    conn.execute("PRAGMA foreign_keys=ON")
    # Short contention (another request's write transaction) waits instead of failing. The write
    # transactions are short: breeding, the one slow step, runs outside them (Store.breed).
    conn.execute(f"PRAGMA busy_timeout={int(BUSY_TIMEOUT_S * 1000):d}")
    return conn


@contextmanager
def transaction(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """Run the block in `BEGIN IMMEDIATE` ... `COMMIT`, or `ROLLBACK` when it raises.

    `IMMEDIATE` takes the write lock up front, so two writers never read the same state and then
    both act on it.
    """
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield conn
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    conn.execute("COMMIT")


def migration_files() -> list[tuple[int, str]]:
    """Return the packaged migrations as `(number, sql)`, in order."""
    found = []
    for entry in MIGRATIONS.iterdir():
        name = entry.name
        if name.endswith(".sql") and name[:4].isdigit():
            found.append((int(name[:4]), entry.read_text(encoding="utf-8")))
    return sorted(found)


def migrate(conn: sqlite3.Connection) -> int:
    """Apply every migration newer than `PRAGMA user_version`, each in its own transaction.

    Returns:
        The schema version after migrating.
    """
    version = conn.execute("PRAGMA user_version").fetchone()[0]
    for number, sql in migration_files():
        if number <= version:
            continue
        with transaction(conn):
            for statement in _statements(sql):
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {number:d}")
        version = number
    return version


def _statements(sql: str) -> list[str]:
    """Split a migration file into statements (our migrations hold no `;` inside literals)."""
    return [part.strip() for part in sql.split(";") if part.strip() and not _only_comments(part)]


def _only_comments(part: str) -> bool:
    return all(not line.strip() or line.strip().startswith("--") for line in part.splitlines())


def schema_sql(conn: sqlite3.Connection) -> str:
    """Return the schema as text, one statement per entry of `sqlite_schema`, sorted by name."""
    rows = conn.execute(
        "SELECT type, name, sql FROM sqlite_schema WHERE sql IS NOT NULL ORDER BY type, name"
    ).fetchall()
    return "".join(f"{row['sql']};\n\n" for row in rows)
