"""Provides StorageState: whether the database can take writes (disk or database full), in one log line per change.

SQLite answers SQLITE_FULL ("database or disk is full") when the filesystem holding the database has no
room left, or when the database reached its page limit (`max_db_mb`, PRAGMA max_page_count). Neither is
a bug of the request: the server answers 503 with Retry-After and the cause (server.errors), writes one
log line when the database fills and one when it takes writes again, and holds leases while it is full
(no heartbeat could land, so a silent lease says nothing about its worker).
"""

from __future__ import annotations

import logging
import os
import sqlite3
import threading
import time
from pathlib import Path

log = logging.getLogger("voxevo.server")

SQLITE_FULL = 13  # primary result codes (the extended code's low byte)
SQLITE_IOERR = 10
RECOVER_BYTES = 1 << 20  # room that must come back, beyond what there was when a write failed
UNLIMITED_PAGES = 4_294_967_294  # SQLite's default max_page_count


def is_full_error(exc: BaseException, folder: Path | None = None) -> bool:
    """Whether an exception is SQLite's "database or disk is full", or an I/O error on a full disk.

    Args:
        exc: what a database call raised.
        folder: the database's folder; an I/O error counts as full only when its filesystem has less
            than RECOVER_BYTES free.
    """
    if not isinstance(exc, sqlite3.Error):
        return False
    code = (getattr(exc, "sqlite_errorcode", None) or 0) & 0xFF
    if code == SQLITE_FULL:
        return True
    return code == SQLITE_IOERR and folder is not None and disk_free(folder) < RECOVER_BYTES


def disk_free(folder: Path) -> int:
    """Bytes an unprivileged writer may still use on the filesystem holding `folder`."""
    try:
        stat = os.statvfs(folder)
    except OSError:
        return 0
    return stat.f_bavail * stat.f_frsize


def page_room(conn: sqlite3.Connection) -> int:
    """Bytes the database may still grow by under this connection's max_page_count."""
    page_size = conn.execute("PRAGMA page_size").fetchone()[0]
    limit = conn.execute("PRAGMA max_page_count").fetchone()[0]
    pages = conn.execute("PRAGMA page_count").fetchone()[0]
    return max(limit - pages, 0) * page_size


class DatabaseFull(Exception):
    """The database takes no writes now (its disk or its size limit is full); the message is the cause."""


class StorageState:
    """Whether the database is full, why, and since when; logs one line per change of state.

    Args:
        db: the database file.
        limit_note: how the database's own size limit is set (named in a "database full" cause).
    """

    def __init__(self, db: Path, limit_note: str = "") -> None:
        self.db = Path(db)
        self.limit_note = limit_note
        self._lock = threading.Lock()
        self.full = False
        self.cause = ""
        self.since = 0.0
        self.refused = 0  # requests answered 503 while full
        self._room_at_failure = 0

    def room(self, conn: sqlite3.Connection | None) -> tuple[int, int]:
        """(free bytes on the disk, bytes the database may still grow by) as measured now."""
        pages = page_room(conn) if conn is not None else UNLIMITED_PAGES * 4096
        return disk_free(self.db.parent), pages

    def note_full(self, exc: BaseException, conn: sqlite3.Connection | None) -> str:
        """Record a write refused for lack of room; the first one of a spell is logged with its cause.

        Returns:
            The cause, in words (what a 503 says).
        """
        with self._lock:
            self.refused += 1
            if self.full:
                return self.cause
            disk, pages = self.room(conn)
            self.full, self.since = True, time.monotonic()
            self._room_at_failure = min(disk, pages)
            self.cause = self._cause(exc, disk, pages)
            self.refused = 1
        log.error("%s; writing requests answer 503 until room returns (reads go on)", self.cause)
        return self.cause

    def _cause(self, exc: BaseException, disk: int, pages: int) -> str:
        if pages < RECOVER_BYTES and pages <= disk:
            return f"database full: {self.db} reached its size limit{self.limit_note}"
        if disk < pages:
            return f"disk full: the filesystem holding {self.db} has {disk:,} bytes free"
        return f"database or disk full: {self.db} ({exc})"

    def refuse_if_full(self) -> None:
        """Refuse, while the database is full, a request that would only make work it cannot store
        (a claim: its results could not be reported).

        Raises:
            DatabaseFull: the database is full; the message names the cause.
        """
        with self._lock:
            if not self.full:
                return
            self.refused += 1
            cause = self.cause
        raise DatabaseFull(cause)

    def check_recovered(self, conn: sqlite3.Connection) -> bool:
        """While full: whether room came back (RECOVER_BYTES more than when the write failed, on the
        disk and under the database's limit); logs the recovery once.

        Returns:
            True when this call found the database writable again (the caller then re-grants leases).
        """
        with self._lock:
            if not self.full:
                return False
            disk, pages = self.room(conn)
            if min(disk, pages) < self._room_at_failure + RECOVER_BYTES:
                return False
            self.full = False
            spell, refused = time.monotonic() - self.since, self.refused
        log.warning(
            "the database takes writes again after %.1f s full (%d requests answered 503)", spell, refused
        )
        return True
