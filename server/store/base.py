"""Provides the store's shared base: one connection, the named queries of every part, JSON helpers, errors."""

from __future__ import annotations

import json
import re
import sqlite3
from functools import cache
from pathlib import Path
from typing import Any, Self

from server import pg
from server.db import Connection, DatabaseFileError, check_writable, connect, migrate

PARTS = ("runs", "queue", "renders")  # each part's named queries are in <part>.sql beside its module
DIALECT_OVERRIDES = {"postgresql": "postgresql.sql"}  # a dialect's own text of the queries that differ


class LeaseLost(Exception):
    """The worker no longer holds the lease it reports on; nothing was written."""


class NotFound(Exception):
    """No row with that id."""


class RunCancelled(Exception):
    """A result or failure for a job of a cancelled run: not stored (the job is closed)."""


def parse_queries(text: str) -> dict[str, str]:
    """Parse named queries in procrastinate's format ("-- name --", a description, the statement)."""
    parts = re.split(r"^-- (\w+) --$", text, flags=re.MULTILINE)
    return {name: body.strip().rstrip(";") for name, body in zip(parts[1::2], parts[2::2], strict=True)}


@cache
def queries(dialect: str = "sqlite") -> dict[str, str]:
    """Every part's named queries as {name: statement}, in a dialect ("sqlite" or "postgresql": the
    same queries, those that differ replaced by the dialect's text in server/store/<dialect>.sql).

    Raises:
        ValueError: two parts define a query of the same name, or a dialect's file names one no part
            defines.
    """
    found: dict[str, str] = {}
    for part in PARTS:
        named = parse_queries((Path(__file__).parent / f"{part}.sql").read_text(encoding="utf-8"))
        twice = sorted(found.keys() & named.keys())
        if twice:
            raise ValueError(f"server/store/{part}.sql: queries also defined by another part: {twice}")
        found |= named
    if dialect in DIALECT_OVERRIDES:
        own = parse_queries((Path(__file__).parent / DIALECT_OVERRIDES[dialect]).read_text(encoding="utf-8"))
        unknown = sorted(own.keys() - found.keys())
        if unknown:
            raise ValueError(f"server/store/{DIALECT_OVERRIDES[dialect]}: queries no part defines: {unknown}")
        found |= own
    return found


def dialect_of(conn: Connection) -> str:
    """"sqlite" or "postgresql": which database a connection is on."""
    return "sqlite" if isinstance(conn, sqlite3.Connection) else "postgresql"


def loads(text: str | None) -> Any:
    """A JSON column's value, None for NULL."""
    return None if text is None else json.loads(text)


def dumps(value: Any) -> str:
    """The canonical JSON text of a value (compact, sorted keys), as stored."""
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


class StoreBase:
    """One connection and the runners of the named queries; the parts (runs, queue, renders) build on it."""

    def __init__(self, conn: Connection) -> None:
        self.conn = conn
        self.dialect = dialect_of(conn)
        self._q = queries(self.dialect)

    @classmethod
    def open(cls, path: str | Path) -> Self:
        """Connect to (and migrate) the database at `path`: an SQLite file, or a postgresql:// URL.

        Raises:
            DatabaseFileError: the database cannot be written, or (SchemaVersionError) its schema is
                newer than this voxevo's (the message names the path and both versions); nothing was
                written to it. DatabaseUrlError: no PostgreSQL answers at the URL, or it is malformed.
        """
        conn = connect(path)
        try:
            check_writable(conn)
            migrate(conn)
        except DatabaseFileError as exc:
            conn.close()
            name = pg.redact(str(path)) if pg.is_url(path) else path
            raise type(exc)(f"{name}: {exc}") from None
        return cls(conn)

    def close(self) -> None:
        """Close the connection."""
        self.conn.close()

    def _refresh_statistics(self) -> None:
        """After a generation's rows land (a new run, a bred generation): PostgreSQL plans from table
        statistics that autovacuum refreshes only a minute or more later, and until then its plans
        for the queue's queries assume empty tables (3 to 5 times slower claims and reports); SQLite
        needs none."""
        if self.dialect == "postgresql":
            self.conn.execute("ANALYZE run, individual, parent, candidate, job")

    def _exec(self, query: str, /, **params: Any) -> None:
        self.conn.execute(self._q[query], params)

    def _one(self, query: str, /, **params: Any) -> sqlite3.Row | None:
        return self.conn.execute(self._q[query], params).fetchone()

    def _all(self, query: str, /, **params: Any) -> list[sqlite3.Row]:
        return self.conn.execute(self._q[query], params).fetchall()

    def _scalar(self, query: str, /, **params: Any) -> Any:
        row = self._one(query, **params)
        return None if row is None else row[0]

    def _row(self, query: str, /, **params: Any) -> sqlite3.Row:
        """The one row a query must find (a row read inside the transaction that checked it exists)."""
        row = self._one(query, **params)
        if row is None:
            raise NotFound(f"{query}: no row for {params}")
        return row
