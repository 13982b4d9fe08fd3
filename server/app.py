"""Provides create_app, the FastAPI factory: routes, database, orchestrator and the lease sweeper."""

from __future__ import annotations

import json
import logging
import re
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server import package_version, pg
from server.api import api_router
from server.api.deps import ConnectionPool, document_limits, token_refusal
from server.db import Connection
from server.errors import add_handlers
from server.evo import Evolution
from server.orchestrator import Orchestrator
from server.settings import ServerSettings
from server.storage import StorageState, is_full_error
from server.store import Store
from server.ui import install as install_dashboard

log = logging.getLogger("voxevo.server")


UPLOAD_PATH = re.compile(r"^/jobs/\d+/(video|trajectory)$")  # uploads have a limit of their own


SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})  # they write nothing, so need no token


class BodyLimit:
    """Guards every request before the app reads its body.

    A writing request (any method but GET, HEAD, OPTIONS) without the bearer token, when the server has
    one, is refused (401/403) before a byte of its body is read. A body over the limit is refused with
    413: at once when its Content-Length says so, and after at most `limit` bytes when it has none
    (chunked): the rest is never read and the connection is closed. A body within the limit is handed
    to the app as it came.
    """

    def __init__(
        self, app: ASGIApp, max_bytes: int, upload_max_bytes: int | None = None, token: str | None = None
    ) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.upload_max_bytes = upload_max_bytes or max_bytes
        self.token = token

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope["headers"])
        if self.token and scope["method"] not in SAFE_METHODS:
            refusal = token_refusal(headers.get(b"authorization", b"").decode("latin-1"), self.token)
            if refusal is not None:
                await _refuse(send, refusal[1], refusal[0])
                return
        limit = self.upload_max_bytes if UPLOAD_PATH.match(scope.get("path", "")) else self.max_bytes
        length = headers.get(b"content-length")
        if length is not None:
            if length.isdigit() and int(length) > limit:
                await _refuse(send, f"body: {int(length)} bytes is over the limit {limit}")
                return
            await self.app(scope, receive, send)  # the HTTP server stops reading at Content-Length
            return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away: the app hears so
                break
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            if size > limit:
                await _refuse(send, f"body: over the limit {limit} bytes (sent without Content-Length)")
                return
            if not message.get("more_body", False):
                message = {"type": "http.request", "body": b"".join(chunks), "more_body": False}
                break
        await self.app(scope, _replay(message, receive), send)


def _replay(first: Message, receive: Receive) -> Receive:
    """A receive that hands over the message read ahead (the whole body), then the client's."""
    pending = [first]

    async def replay() -> Message:
        if pending:
            return pending.pop()
        return await receive()

    return replay


async def _refuse(send: Send, detail: str, status: int = 413) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if status == 401:
        headers.append((b"www-authenticate", b"Bearer"))
    if status == 413:
        headers.append((b"connection", b"close"))  # the rest of the body is not read
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class Sweeper:
    """A daemon thread that requeues expired leases every `sweep_s` seconds.

    It starts by giving every lease a grace period of one lease period from then (the server was
    not listening before, however long start-up took), so the first sweep cannot expire the lease
    of a worker that kept working while the server was down. While the database is full it expires
    nothing (no heartbeat could be written, so a silent lease says nothing about its worker) and
    looks for room instead; when room is back, every lease gets the same grace and every run's
    pending breeding is done (Orchestrator.resume).
    """

    def __init__(
        self, pool: ConnectionPool, orchestrator: Orchestrator, every_s: float, storage: StorageState
    ) -> None:
        self._pool = pool
        self._orchestrator = orchestrator
        self._storage = storage
        self._every_s = every_s
        self._unreachable = False  # PostgreSQL could not be reached at the last pass
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="voxevo-sweeper", daemon=True)

    def start(self) -> None:
        """Grant the start-up grace, then start sweeping."""
        conn = self._pool.acquire()
        try:
            self._orchestrator.grant_grace(Store(conn))
        finally:
            self._pool.give_back(conn)
        self._thread.start()

    def stop(self) -> None:
        """Stop and wait for the thread."""
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _loop(self) -> None:
        while not self._stop.wait(self._every_s):
            try:
                conn = self._pool.acquire()
            except Exception as exc:  # PostgreSQL down: no connection; the next pass retries
                self._failed(exc, None)
                continue
            try:
                if self._unreachable:  # PostgreSQL is back: no heartbeat could land meanwhile
                    log.warning("PostgreSQL can be reached again; every lease gets one more lease period")
                    self._unreachable = False
                    self._orchestrator.resume(Store(conn), after="PostgreSQL was unreachable")
                self._sweep(Store(conn))
            except Exception as exc:  # keep sweeping; the next pass retries
                self._failed(exc, conn)
            finally:
                self._pool.give_back(conn)

    def _failed(self, exc: Exception, conn: Connection | None) -> None:
        """A sweep that failed: the database full, PostgreSQL unreachable (one line per outage), or a bug."""
        if is_full_error(exc, self._pool.path.parent):
            self._storage.note_full(exc, conn)
        elif self._pool.url is not None and pg.is_unreachable(exc):
            if not self._unreachable:
                log.error("PostgreSQL cannot be reached (%s); expiring no lease until it is back, retrying "
                          "every %.1f s", str(exc).splitlines()[0], self._every_s)
            self._unreachable = True
        else:
            log.exception("lease sweep failed")

    def _sweep(self, store: Store) -> None:
        if not self._storage.full:
            self._orchestrator.sweep(store)
        elif self._storage.check_recovered(store.conn):
            self._orchestrator.resume(store, after="the database was full")


def create_app(settings: ServerSettings | None = None, evolution: Evolution | None = None) -> FastAPI:
    """Build the service.

    Args:
        settings: how to run; defaults to ServerSettings() (environment variables).
        evolution: what to breed with (server.evo.Evolution); default the one the settings name
            (the `evolution` package), resolved on first use.

    Returns:
        The FastAPI app. The database is migrated here; starting the app (its lifespan) resumes every
        unfinished run and starts the lease sweeper.
    """
    settings = settings or ServerSettings()
    max_bytes = None if settings.max_db_mb is None else int(settings.max_db_mb * 2**20)
    pool = ConnectionPool(settings.db, max_bytes=max_bytes, url=settings.database_url)
    storage = StorageState(settings.db, "" if max_bytes is None else f" (max_db_mb = {settings.max_db_mb:g})")
    orchestrator = Orchestrator(settings, evolution)
    store = Store.open(settings.database)
    store.close()

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        conn = pool.acquire()
        try:
            orchestrator.resume(Store(conn))
        finally:
            pool.give_back(conn)
        sweeper = Sweeper(pool, orchestrator, min(settings.sweep_s, settings.lease_s / 2), storage)
        sweeper.start()
        yield
        sweeper.stop()
        pool.close()

    app = FastAPI(
        title="voxevo",
        version=package_version(),
        lifespan=lifespan,
        description="Evolve voxel soft robots: runs, individuals, lineage and the evaluation job queue.",
    )
    app.state.settings = settings
    app.state.pool = pool
    app.state.storage = storage  # whether the database is full (server.storage, server.errors)
    app.state.orchestrator = orchestrator
    app.include_router(api_router)
    install_dashboard(app)  # the HTML pages, /static and /docs from local assets (server/ui)
    plain_openapi = app.openapi
    app.openapi = lambda: document_limits(plain_openapi(), settings)  # type: ignore[method-assign]
    add_handlers(app)
    app.add_middleware(
        BodyLimit,
        max_bytes=settings.max_body_bytes,
        upload_max_bytes=settings.max_video_bytes,
        token=settings.token,
    )
    return app
