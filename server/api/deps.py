"""Provides the request dependencies: a store per request, the settings, the orchestrator, the token check."""

from __future__ import annotations

import queue
import secrets
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

from fastapi import Depends, HTTPException, Request

from server.db import connect
from server.orchestrator import Orchestrator
from server.settings import ServerSettings
from server.store import Store


class ConnectionPool:
    """Hands each request its own connection and keeps idle ones for the next request."""

    def __init__(self, path: Path, size: int = 16) -> None:
        self.path = path
        self._idle: queue.LifoQueue[sqlite3.Connection] = queue.LifoQueue(maxsize=size)

    def acquire(self) -> sqlite3.Connection:
        """Return an idle connection, or a new one."""
        try:
            return self._idle.get_nowait()
        except queue.Empty:
            return connect(self.path)

    def give_back(self, conn: sqlite3.Connection) -> None:
        """Keep a connection for reuse, or close it when enough are idle."""
        if conn.in_transaction:
            conn.execute("ROLLBACK")
        try:
            self._idle.put_nowait(conn)
        except queue.Full:
            conn.close()

    def close(self) -> None:
        """Close every idle connection."""
        while True:
            try:
                self._idle.get_nowait().close()
            except queue.Empty:
                return


def get_settings(request: Request) -> ServerSettings:
    """The app's settings."""
    return request.app.state.settings


def get_orchestrator(request: Request) -> Orchestrator:
    """The app's orchestrator."""
    return request.app.state.orchestrator


def get_store(request: Request) -> Iterator[Store]:
    """A store on a connection of its own for the length of the request."""
    pool: ConnectionPool = request.app.state.pool
    conn = pool.acquire()
    try:
        yield Store(conn)
    finally:
        pool.give_back(conn)


def require_token(request: Request) -> None:
    """Refuse the request unless it carries the configured bearer token (when one is set).

    Raises:
        HTTPException: 401 when the token is missing, 403 when it is wrong.
    """
    expected = request.app.state.settings.token
    if not expected:
        return
    header = request.headers.get("authorization", "")
    scheme, _, given = header.partition(" ")
    if scheme.lower() != "bearer" or not given:
        raise HTTPException(401, "authorization: a bearer token is required", {"WWW-Authenticate": "Bearer"})
    if not secrets.compare_digest(given.strip().encode(), expected.encode()):
        raise HTTPException(403, "authorization: the bearer token is wrong")


SettingsDep = Annotated[ServerSettings, Depends(get_settings)]
OrchestratorDep = Annotated[Orchestrator, Depends(get_orchestrator)]
StoreDep = Annotated[Store, Depends(get_store)]
TokenDep = Depends(require_token)
