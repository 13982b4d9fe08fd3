"""Provides the request dependencies: a store per request, the settings, the orchestrator, the token check."""

from __future__ import annotations

import queue
import secrets
from collections.abc import Callable, Coroutine, Iterator
from pathlib import Path as FilePath
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Path, Request, Response
from fastapi.routing import APIRoute

from server import pg
from server.db import Connection, connect
from server.orchestrator import Orchestrator
from server.schemas import ID_MAX, BadInput, parse_json
from server.settings import ServerSettings
from server.store import Store


class ConnectionPool:
    """Hands each request its own connection and keeps idle ones for the next request.

    Args:
        path: the database file.
        size: idle SQLite connections kept (PostgreSQL's are server.pg.Pool's, POOL_SIZE at most).
        max_bytes: the database's size limit (SQLite's max_page_count, set on every connection handed
            out, so a changed limit holds from the next request on); None: SQLite's own.
        url: a PostgreSQL URL to connect to instead of the file (`path` then only places videos).
    """

    def __init__(
        self, path: FilePath, size: int = 16, max_bytes: int | None = None, url: str | None = None
    ) -> None:
        self.path = path
        self.url = url
        self.max_bytes = max_bytes if url is None else None
        self._idle: queue.LifoQueue[Connection] = queue.LifoQueue(maxsize=size)

    def acquire(self) -> Connection:
        """Return an idle connection, or a new one."""
        if self.url is not None:  # a handle on the process's bounded pool (server.pg.Pool): no I/O here
            return pg.PgConnection(self.url)
        try:
            conn = self._idle.get_nowait()
        except queue.Empty:
            conn = connect(self.path)
        if self.max_bytes is not None:
            page_size = conn.execute("PRAGMA page_size").fetchone()[0]
            conn.execute(f"PRAGMA max_page_count = {max(self.max_bytes // page_size, 1):d}")
        return conn

    def give_back(self, conn: Connection) -> None:
        """Keep a connection for reuse, or close it when enough are idle (or when it broke)."""
        if self.url is not None:
            conn.close()  # gives back what it holds
            return
        if conn.in_transaction:
            conn.execute("ROLLBACK")
        try:
            self._idle.put_nowait(conn)
        except queue.Full:
            conn.close()

    def close(self) -> None:
        """Close every idle connection."""
        if self.url is not None:
            pg.pool(self.url).close_idle()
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


def token_refusal(authorization: str, expected: str | None) -> tuple[int, str] | None:
    """Why a request's Authorization header does not carry the bearer token, or None when it does.

    Returns:
        (401, message) when the token is missing, (403, message) when it is wrong; None when no token
        is configured or the right one is given.
    """
    if not expected:
        return None
    scheme, _, given = authorization.partition(" ")
    if scheme.lower() != "bearer" or not given.strip():
        return 401, "authorization: a bearer token is required"
    if not secrets.compare_digest(given.strip().encode(), expected.encode()):
        return 403, "authorization: the bearer token is wrong"
    return None


def require_token(request: Request) -> None:
    """Refuse the request unless it carries the configured bearer token (when one is set).

    Raises:
        HTTPException: 401 when the token is missing, 403 when it is wrong.
    """
    refusal = token_refusal(request.headers.get("authorization", ""), request.app.state.settings.token)
    if refusal is None:
        return
    status, detail = refusal
    raise HTTPException(status, detail, {"WWW-Authenticate": "Bearer"} if status == 401 else None)


def bounded_path_ids(request: Request) -> None:
    """Refuse a path id outside SQLite's integers (an OverflowError otherwise), naming the parameter.

    Routers install it for every route, so an id is checked even where its parameter is a plain int.
    """
    for name, value in request.path_params.items():
        digits = isinstance(value, str) and value.lstrip("-").isdigit()
        if name.endswith("_id") and digits and not 1 <= int(value) <= ID_MAX:
            raise HTTPException(422, f"path.{name}: {value} is outside 1..{ID_MAX}")


def document_limits(openapi: dict[str, Any], settings: ServerSettings) -> dict[str, Any]:
    """State in an OpenAPI document the bounds that are not in the routes' signatures: bounded_path_ids's
    on every integer `*_id` path parameter, and the server's longest video (`max_video_s`)."""
    for path, ops in openapi.get("paths", {}).items():
        for op in ops.values():
            for param in op.get("parameters", []):
                schema = param.get("schema", {})
                if path.endswith("/video") and param["name"] == "duration":
                    for option in schema.get("anyOf", [schema]):
                        if option.get("type") == "number":
                            option["maximum"] = settings.max_video_s
                is_id = param.get("in") == "path" and param["name"].endswith("_id")
                if is_id and schema.get("type") == "integer":
                    schema.setdefault("minimum", 1)
                    schema.setdefault("maximum", ID_MAX)
    return openapi


def _is_json(content_type: str | None) -> bool:
    kind = (content_type or "application/json").split(";")[0].strip().lower()
    return kind == "application/json" or kind.endswith("+json")


class StrictJsonRoute(APIRoute):
    """A route whose JSON body is parsed strictly before FastAPI validates it (schemas.parse_json):
    UTF-8 only, no NaN or Infinity, integers within 64 bits, bounded nesting. What it refuses is a 422
    naming the field, never a 400 or 500."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()
        if self.body_field is None:
            return handler

        async def strict(request: Request) -> Response:
            if _is_json(request.headers.get("content-type")):
                raw = await request.body()
                if raw:
                    try:
                        # FastAPI reads the parsed body from Request.json()'s cache; without it, it
                        # parses the same (already checked) bytes again.
                        request._json = parse_json(raw, ints=False)  # models bound their ints
                    except BadInput as exc:
                        raise HTTPException(422, str(exc)) from None
            return await handler(request)

        return strict


SettingsDep = Annotated[ServerSettings, Depends(get_settings)]
OrchestratorDep = Annotated[Orchestrator, Depends(get_orchestrator)]
StoreDep = Annotated[Store, Depends(get_store)]
TokenDep = Depends(require_token)
RunId = Annotated[int, Path(ge=1, le=ID_MAX, description="a run's id")]
IndividualId = Annotated[int, Path(ge=1, le=ID_MAX, description="an individual's id")]
JobId = Annotated[int, Path(ge=1, le=ID_MAX, description="a job's id")]
