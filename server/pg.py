"""Provides the PostgreSQL side of the store: connections that run the store's named queries, write
transactions, the numbered migrations of server/migrations/postgresql and the schema as text.

A PgConnection borrows a real connection from the process's bounded pool (Pool, POOL_SIZE per
database) for each statement, or from a transaction's BEGIN to its end, and never holds one while a
request waits: a claim's long poll holds none. A connection held per request instead made 500 waiting
workers ask PostgreSQL for 500 connections (683 requests refused at max_connections 300).

A PgConnection answers the few calls the store makes of an sqlite3.Connection (`execute` with named
`:params`, `fetchone`/`fetchall` rows indexed by position or name, `in_transaction`, `close`), so the
store's parts run unchanged on either. Parameters are bound on the server, and a statement run a fifth
time on a connection is prepared (psycopg's prepare_threshold): 1.5 times the claims and reports per
second of binding on the client. The queries whose SQL differs between the dialects (and one whose
NULL parameter needs a declared type) have their PostgreSQL text in server/store/postgresql.sql,
under the same names.

Write transactions keep SQLite's semantics, one writer at a time (a transaction-scoped advisory lock),
with one exception: claims run beside each other (the lock taken shared, their rows taken `FOR UPDATE
SKIP LOCKED`), so many workers claiming at once do not queue behind one another.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import psycopg

SCHEMES = ("postgresql://", "postgres://")
MIGRATIONS = Path(__file__).parent / "migrations" / "postgresql"
VERSION_TABLE = "voxevo_schema"  # one row: the last migration applied (SQLite's PRAGMA user_version)
WRITE_LOCK = 0x766F78657666  # the advisory lock every write transaction takes ("voxevo" in hex, shortened)
CONNECT_TIMEOUT_S = 5
_PARAM = re.compile(r"(?<![:\w]):([A-Za-z_]\w*)")


def is_url(target: object) -> bool:
    """Whether a `--db` value names a PostgreSQL database (a postgresql:// or postgres:// URL)."""
    return isinstance(target, str) and target.startswith(SCHEMES)


def redact(url: str) -> str:
    """The URL with its password (if any) replaced by `***`, for messages and logs."""
    return re.sub(r"^(\w+://[^/@:]*:)[^/@]*@", r"\1***@", url)


class Row:
    """One result row, indexed by position or by column name like sqlite3.Row (`dict(row)` works)."""

    __slots__ = ("_index", "_values")

    def __init__(self, index: dict[str, int], values: Sequence[Any]) -> None:
        self._index = index
        self._values = values

    def __getitem__(self, key: int | str) -> Any:
        return self._values[key if isinstance(key, int) else self._index[key]]

    def keys(self) -> list[str]:
        """The column names, in order."""
        return list(self._index)

    def __iter__(self) -> Iterator[Any]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"Row({dict(zip(self._index, self._values, strict=True))!r})"


def _row_factory(cursor: Any) -> Any:
    names = [column.name for column in cursor.description or ()]
    index = {name: i for i, name in reversed(list(enumerate(names)))}  # a repeated name: the first one
    return lambda values: Row(index, values)


@cache
def translate(sql: str) -> str:
    """The SQL with SQLite's `:name` parameters as psycopg's `%(name)s` (and a literal `%` doubled)."""
    return _PARAM.sub(r"%(\1)s", sql.replace("%", "%%"))


POOL_SIZE = 40  # connections open to one database at most (a server's request threads number 40)
POOL_WAIT_S = 30.0  # how long a statement waits for one of them before it is answered 503


class _Rows:
    """A statement's rows, read to the end before its connection went back to the pool."""

    def __init__(self, rows: list[Any]) -> None:
        self._rows = rows

    def fetchone(self) -> Any:
        return self._rows[0] if self._rows else None

    def fetchall(self) -> list[Any]:
        return self._rows

    def __iter__(self) -> Iterator[Any]:
        return iter(self._rows)


class Pool:
    """At most POOL_SIZE psycopg connections to one database, shared by every PgConnection on it.

    A PgConnection holds one only for a statement, or for a transaction from BEGIN to COMMIT, never
    while a request waits (a claim's long poll holds none), so hundreds of waiting workers need no
    more connections than there are request threads (PostgreSQL's max_connections is 100 by default).
    """

    def __init__(self, url: str, size: int = POOL_SIZE) -> None:
        self.url = url
        self._idle: list[Any] = []
        self._lock = threading.Lock()
        self._slots = threading.BoundedSemaphore(size)

    def get(self) -> psycopg.Connection:
        """An idle connection or a new one (waiting for a free slot).

        Raises:
            DatabaseUrlError: no slot came free within POOL_WAIT_S, or PostgreSQL cannot be reached.
        """
        from server.db import DatabaseUrlError

        if not self._slots.acquire(timeout=POOL_WAIT_S):
            raise DatabaseUrlError(f"{redact(self.url)}: all {POOL_SIZE} connections to PostgreSQL stayed "
                                   f"busy for {POOL_WAIT_S:g} s")
        with self._lock:
            raw = self._idle.pop() if self._idle else None
        if raw is not None:
            return raw
        try:
            return _open(self.url)
        except BaseException:
            self._slots.release()
            raise

    def put(self, raw: psycopg.Connection) -> None:
        """Take a connection back; a broken one is closed, and the idle ones with it (an outage)."""
        import psycopg

        status = raw.info.transaction_status
        if raw.closed or status == psycopg.pq.TransactionStatus.UNKNOWN:
            raw.close()
            self.close_idle()
        elif status != psycopg.pq.TransactionStatus.IDLE:
            raw.close()  # a transaction left open: not to be reused
        else:
            with self._lock:
                self._idle.append(raw)
        self._slots.release()

    def close_idle(self) -> None:
        """Close every idle connection."""
        with self._lock:
            idle, self._idle = self._idle, []
        for raw in idle:
            raw.close()


_POOLS: dict[str, Pool] = {}
_POOLS_LOCK = threading.Lock()


def pool(url: str) -> Pool:
    """The process's pool of connections to one database URL."""
    with _POOLS_LOCK:
        return _POOLS.setdefault(url, Pool(url))


class PgConnection:
    """What the store runs its SQL on (see the module docstring): a connection of the pool borrowed
    for each statement, or held from a transaction's BEGIN to its COMMIT or ROLLBACK.

    Args:
        url: the database URL (messages name it, without its password).
    """

    def __init__(self, url: str) -> None:
        self.url = url
        self._pool = pool(url)
        self._held: psycopg.Connection | None = None

    def execute(self, sql: str, params: dict[str, Any] | None = None) -> _Rows:
        """Run one statement; "BEGIN" opens a read-only snapshot (SQLite's deferred read transaction)
        that holds its connection until "COMMIT" or "ROLLBACK".

        Returns:
            Its rows (fetchone, fetchall).
        """
        if sql == "BEGIN":
            self._hold().execute("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY")
            return _Rows([])
        if sql in ("COMMIT", "ROLLBACK") and self._held is not None:
            try:
                self._held.execute(sql)
            finally:
                self._release()
            return _Rows([])
        with self.held() as raw:
            cursor = raw.execute(translate(sql) if params else sql, params or None)
            return _Rows(cursor.fetchall() if cursor.description is not None else [])

    @contextmanager
    def held(self) -> Iterator[psycopg.Connection]:
        """The connection for a block: the one this transaction holds, or one borrowed for the block."""
        if self._held is not None:
            yield self._held
            return
        raw = self._pool.get()
        try:
            yield raw
        finally:
            self._pool.put(raw)

    def _hold(self) -> psycopg.Connection:
        if self._held is None:
            self._held = self._pool.get()
        return self._held

    def _release(self) -> None:
        raw, self._held = self._held, None
        if raw is not None:
            self._pool.put(raw)

    @property
    def in_transaction(self) -> bool:
        """Whether a transaction is open (or failed and not rolled back yet)."""
        return self._held is not None

    @contextmanager
    def transaction(self, concurrent: bool = False) -> Iterator[PgConnection]:
        """A write transaction: the write lock (shared for a claim), the block, COMMIT; ROLLBACK on error."""
        raw = self._hold()
        try:
            raw.execute("BEGIN")
            lock = "pg_advisory_xact_lock_shared" if concurrent else "pg_advisory_xact_lock"
            raw.execute(f"SELECT {lock}({WRITE_LOCK:d})")
            yield self
            raw.execute("COMMIT")
        except BaseException:
            if not raw.closed and raw.info.transaction_status != _idle_status():
                try:
                    raw.execute("ROLLBACK")
                except Exception:  # the connection is lost: the pool closes it
                    pass
            raise
        finally:
            self._release()

    def close(self) -> None:
        """Give back what this connection holds (a transaction left open is rolled back)."""
        if self._held is not None:
            self.execute("ROLLBACK")


def _idle_status() -> Any:
    import psycopg

    return psycopg.pq.TransactionStatus.IDLE


def _cause(exc: BaseException) -> str:
    """psycopg's message on one line, without its "connection failed:" prefix."""
    text = "; ".join(line.strip() for line in str(exc).strip().splitlines() if line.strip())
    return re.sub(r"^connection failed:\s*", "", text) or type(exc).__name__


def _open(url: str) -> psycopg.Connection:
    """A new psycopg connection in autocommit mode with sqlite3.Row-like rows.

    Raises:
        DatabaseUrlError: no PostgreSQL answers there, or it refuses us.
    """
    import psycopg

    from server.db import DatabaseUrlError

    try:
        return psycopg.connect(url, autocommit=True, connect_timeout=CONNECT_TIMEOUT_S, row_factory=_row_factory)
    except psycopg.Error as exc:
        raise DatabaseUrlError(f"{redact(url)}: cannot connect to PostgreSQL ({_cause(exc)})") from None


def connect(url: str) -> PgConnection:
    """A connection to the database at `url` (its pool's; the first one opened here, so that a bad URL
    or an unreachable server is said at once).

    Raises:
        DatabaseUrlError: the URL is malformed, or no PostgreSQL answers there, or it refuses us.
    """
    import psycopg
    from psycopg.conninfo import conninfo_to_dict

    from server.db import DatabaseUrlError

    try:
        port = str(conninfo_to_dict(url).get("port") or "5432")
    except psycopg.ProgrammingError as exc:
        raise DatabaseUrlError(f"{redact(url)}: not a valid PostgreSQL URL ({_cause(exc)})") from None
    if not all(part.isdigit() for part in port.split(",")):
        raise DatabaseUrlError(f"{redact(url)}: not a valid PostgreSQL URL (port {port!r} is not a number)")
    conn = PgConnection(url)
    with conn.held():
        pass
    return conn


def is_unreachable(exc: BaseException) -> bool:
    """Whether an exception says the PostgreSQL server cannot be reached now (it is down, restarting,
    or the network to it is): not a fault of the request, and over once the server is back."""
    from server.db import DatabaseUrlError

    if isinstance(exc, DatabaseUrlError):
        return True
    import psycopg

    return isinstance(exc, psycopg.OperationalError)


def migration_files() -> list[tuple[int, str]]:
    """Return the packaged PostgreSQL migrations as `(number, sql)`, in order."""
    found = []
    for entry in MIGRATIONS.iterdir():
        if entry.name.endswith(".sql") and entry.name[:4].isdigit():
            found.append((int(entry.name[:4]), entry.read_text(encoding="utf-8")))
    return sorted(found)


def schema_version(conn: PgConnection) -> int:
    """The last migration applied (0 for an empty database)."""
    exists = conn.execute("SELECT to_regclass(:t) IS NOT NULL", {"t": VERSION_TABLE}).fetchone()[0]
    if not exists:
        return 0
    row = conn.execute(f"SELECT max(version) FROM {VERSION_TABLE}").fetchone()
    return int(row[0] or 0)


def migrate(conn: PgConnection, newer_error: type[Exception]) -> int:
    """Apply every migration newer than the recorded version, each in its own transaction under the
    write lock (so two servers opening a fresh database at once apply each migration once).

    Returns:
        The schema version after migrating.

    Raises:
        newer_error: the database's schema is newer than the newest migration here.
    """
    files = migration_files()
    newest = files[-1][0] if files else 0
    version = schema_version(conn)
    if version > newest:
        raise newer_error(f"its schema is version {version}, newer than this voxevo's {newest}: it was "
                          "written by a later voxevo; upgrade voxevo, or give another database")
    for number, sql in files:
        if number <= version:
            continue
        with conn.transaction(), conn.held() as raw:
            raw.execute(f"CREATE TABLE IF NOT EXISTS {VERSION_TABLE} (version BIGINT NOT NULL)")
            version = schema_version(conn)  # under the write lock
            if number <= version:
                continue  # another connection applied it while this one waited
            raw.execute(sql.encode())  # a script: several statements
            raw.execute(f"DELETE FROM {VERSION_TABLE}")
            raw.execute(f"INSERT INTO {VERSION_TABLE} (version) VALUES ({number:d})")
        version = number
    return version


def check_writable(conn: PgConnection) -> str | None:
    """Why this connection cannot write the database (a read-only server or transaction, no privilege),
    or None: a write in a transaction that is rolled back, so nothing changes."""
    import psycopg

    try:
        with conn.held() as raw, _rolled_back(raw):
            if raw.execute("SHOW transaction_read_only").fetchone()[0] == "on":  # type: ignore[index]
                return "the server is read-only: a standby, or default_transaction_read_only is on"
            raw.execute(f"CREATE TABLE IF NOT EXISTS {VERSION_TABLE} (version BIGINT NOT NULL)")
    except psycopg.Error as exc:
        return _cause(exc)
    return None


@contextmanager
def _rolled_back(raw: psycopg.Connection) -> Iterator[None]:
    raw.execute("BEGIN")
    try:
        yield
    finally:
        raw.execute("ROLLBACK")


_COLUMNS = """
SELECT c.relname, a.attname, format_type(a.atttypid, a.atttypmod), a.attnotnull,
       pg_get_expr(d.adbin, d.adrelid), a.attidentity
  FROM pg_attribute a JOIN pg_class c ON c.oid = a.attrelid JOIN pg_namespace n ON n.oid = c.relnamespace
  LEFT JOIN pg_attrdef d ON d.adrelid = a.attrelid AND d.adnum = a.attnum
 WHERE n.nspname = current_schema() AND c.relkind = 'r' AND a.attnum > 0 AND NOT a.attisdropped
   AND c.relname != 'voxevo_schema'
 ORDER BY c.relname, a.attnum
"""
_CONSTRAINTS = """
SELECT c.relname, k.conname, pg_get_constraintdef(k.oid)
  FROM pg_constraint k JOIN pg_class c ON c.oid = k.conrelid JOIN pg_namespace n ON n.oid = c.relnamespace
 WHERE n.nspname = current_schema() AND c.relname != 'voxevo_schema'
 ORDER BY c.relname, k.conname
"""
_INDEXES = """
SELECT indexname, indexdef FROM pg_indexes
 WHERE schemaname = current_schema() AND tablename != 'voxevo_schema' ORDER BY indexname
"""


def schema_sql(conn: PgConnection) -> str:
    """Return the schema as text: each table's columns in order and its constraints by name, then every
    index by name (what the golden file tests/golden/schema.postgresql.sql holds)."""
    tables: dict[str, list[str]] = {}
    for table, column, kind, not_null, default, identity in conn.execute(_COLUMNS).fetchall():
        spec = f"{column} {kind}" + (" NOT NULL" if not_null else "")
        spec += f" DEFAULT {default}" if default is not None else ""
        spec += " GENERATED BY DEFAULT AS IDENTITY" if identity == "d" else ""
        tables.setdefault(table, []).append(spec)
    for table, name, definition in conn.execute(_CONSTRAINTS).fetchall():
        tables[table].append(f"CONSTRAINT {name} {definition}")
    text = "".join(f"CREATE TABLE {t} (\n    " + ",\n    ".join(lines) + "\n);\n\n" for t, lines in tables.items())
    return text + "".join(f"{row[1]};\n\n" for row in conn.execute(_INDEXES).fetchall())
