"""Opens SQLite connections, runs write transactions and applies the numbered migrations."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, TypeAlias

from server import pg

if TYPE_CHECKING:
    from server.pg import PgConnection

BUSY_TIMEOUT_S = 15.0  # a writer waits this long for the write lock before "database is locked"
MIGRATIONS = Path(__file__).parent / "migrations"


Connection: TypeAlias = "sqlite3.Connection | PgConnection"  # the store runs on either


def connect(path: str | Path) -> Connection:
    """Open a connection with our pragmas: WAL, NORMAL sync, foreign keys, a busy timeout, Row rows;
    or, for a postgresql:// URL, a PostgreSQL connection (server.pg.connect).

    Args:
        path: the database file (its folder is created when missing), or a PostgreSQL URL.

    Returns:
        A connection in autocommit mode (`isolation_level=None`): callers issue `BEGIN` themselves.

    Raises:
        DatabaseUrlError: a PostgreSQL URL that is malformed or where no server answers.
    """
    if pg.is_url(path):
        return pg.connect(str(path))
    if str(path) != ":memory:":
        Path(path).parent.mkdir(parents=True, exist_ok=True)
    conn = sqlite3.connect(str(path), isolation_level=None, timeout=BUSY_TIMEOUT_S, check_same_thread=False)
    conn.row_factory = sqlite3.Row
    _set_wal(conn)
    conn.execute("PRAGMA synchronous=NORMAL")
    conn.execute("PRAGMA foreign_keys=ON")
    # Short contention (another request's write transaction) waits instead of failing. The write
    # transactions are short: breeding, the one slow step, runs outside them (Store.breed).
    conn.execute(f"PRAGMA busy_timeout={int(BUSY_TIMEOUT_S * 1000):d}")
    return conn


def _set_wal(conn: sqlite3.Connection) -> None:
    """Switch to WAL. Two connections opening a fresh file at once may both try the switch, and SQLite
    answers the loser "database is locked" at once, without waiting in its busy handler: retry it
    for up to BUSY_TIMEOUT_S, as any other write waits."""
    deadline = time.monotonic() + BUSY_TIMEOUT_S
    while True:
        try:
            conn.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.02)


class DatabaseFileError(ValueError):
    """A database path that is not a usable SQLite file; the message names the path and the problem."""


class DatabaseUrlError(DatabaseFileError):
    """A PostgreSQL database that cannot be used: a malformed URL, a server that does not answer, a
    refused login; the message names the URL (without its password) and the cause in one line."""


SQLITE_MAGIC = b"SQLite format 3\x00"


def check_database_file(path: str | Path) -> None:
    """Refuse a path that is not an SQLite database, before any connection writes to it.

    A missing or empty file is fine (it becomes a new database). Otherwise the 100-byte header must
    be SQLite's, and the file must hold the pages its header counts (a truncated copy does not).

    Raises:
        DatabaseFileError: the path is a directory, is not an SQLite file, or is truncated.
    """
    if pg.is_url(path):
        return
    path = Path(path)
    if str(path) == ":memory:" or not path.exists():
        return
    if path.is_dir():
        raise DatabaseFileError(f"{path}: is a directory, not an SQLite database file")
    try:
        with path.open("rb") as f:
            header = f.read(100)
        size = path.stat().st_size
    except OSError as exc:
        raise DatabaseFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if size == 0:
        return
    if len(header) < 100 or not header.startswith(SQLITE_MAGIC):
        raise DatabaseFileError(f"{path}: not an SQLite database (no SQLite header)")
    page_size = int.from_bytes(header[16:18], "big")
    page_size = 65536 if page_size == 1 else page_size
    pages = int.from_bytes(header[28:32], "big")
    # the header's page count is valid when its version-valid-for number equals the change counter
    if pages and header[92:96] == header[24:28] and size < pages * page_size:
        raise DatabaseFileError(f"{path}: truncated SQLite database ({size:,} bytes; its header counts "
                                f"{pages:,} pages of {page_size:,} bytes = {pages * page_size:,})")


@contextmanager
def transaction(conn: Connection, concurrent: bool = False) -> Iterator[Connection]:
    """Run the block in `BEGIN IMMEDIATE` ... `COMMIT`, or `ROLLBACK` when it raises.

    `IMMEDIATE` takes the write lock up front, so two writers never read the same state and then
    both act on it. On PostgreSQL the write lock is an advisory lock (server.pg), which a
    `concurrent` transaction (a claim, whose rows are taken FOR UPDATE SKIP LOCKED) takes shared.
    """
    if not isinstance(conn, sqlite3.Connection):
        with conn.transaction(concurrent):
            yield conn
        return
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield conn
    except BaseException:
        # SQLite may have rolled the transaction back itself (SQLITE_FULL, SQLITE_IOERR, SQLITE_NOMEM
        # can): a second ROLLBACK would raise and hide the error that ended it
        if conn.in_transaction:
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


def check_writable(conn: Connection) -> None:
    """Refuse a database this process cannot write (a read-only or immutable file, a read-only
    mount, a read-only PostgreSQL): a write in a transaction that is rolled back, so nothing changes.

    Raises:
        DatabaseFileError: the database cannot be written; the message says why (SQLite's words).
    """
    if not isinstance(conn, sqlite3.Connection):
        cause = pg.check_writable(conn)
        if cause is not None:
            raise DatabaseFileError(f"the database cannot be written ({cause}); give a writable database")
        return
    try:
        conn.execute("BEGIN IMMEDIATE")
        try:
            version = conn.execute("PRAGMA user_version").fetchone()[0]
            conn.execute(f"PRAGMA user_version = {int(version):d}")
        finally:
            conn.execute("ROLLBACK")
    except sqlite3.OperationalError as exc:
        raise DatabaseFileError(f"the database cannot be written ({exc}); give a writable file") from None


class SchemaVersionError(DatabaseFileError):
    """A database whose schema is newer than this voxevo's migrations: it was written by a later
    version, and this one must not write to it."""


def migrate(conn: Connection) -> int:
    """Apply every migration newer than `PRAGMA user_version`, each in its own transaction.

    Each migration reads the version again under the write lock (`BEGIN IMMEDIATE`), so two
    processes opening a fresh database at the same instant do not both apply it: the second waits
    for the lock, then finds the migration done.

    Returns:
        The schema version after migrating.

    Raises:
        SchemaVersionError: the database's schema is newer than the newest migration here.
    """
    if not isinstance(conn, sqlite3.Connection):
        return pg.migrate(conn, SchemaVersionError)  # server/migrations/postgresql, the same numbers
    files = migration_files()
    newest = files[-1][0] if files else 0
    version = conn.execute("PRAGMA user_version").fetchone()[0]
    if version > newest:
        raise SchemaVersionError(f"its schema is version {version}, newer than this voxevo's {newest}: it was "
                                 "written by a later voxevo; upgrade voxevo, or give another database")
    for number, sql in files:
        if number <= version:
            continue
        with transaction(conn):
            version = conn.execute("PRAGMA user_version").fetchone()[0]  # under the write lock
            if number <= version:
                continue  # another connection applied it while this one waited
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


def schema_sql(conn: Connection) -> str:
    """Return the schema as text, one statement per entry of `sqlite_schema`, sorted by name (or
    PostgreSQL's, server.pg.schema_sql)."""
    if not isinstance(conn, sqlite3.Connection):
        return pg.schema_sql(conn)
    rows = conn.execute(
        "SELECT type, name, sql FROM sqlite_schema WHERE sql IS NOT NULL ORDER BY type, name"
    ).fetchall()
    return "".join(f"{row['sql']};\n\n" for row in rows)
