"""Maps store and orchestrator errors to HTTP answers whose message names the offending field."""

from __future__ import annotations

import re
import sqlite3
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from server import pg
from server.db import DatabaseUrlError
from server.evo import EvolutionUnavailable
from server.orchestrator import ConfigRefused
from server.schemas import ErrorOut
from server.storage import DatabaseFull, is_full_error
from server.store import LeaseLost, NotFound, RunCancelled

_MEANING = {
    401: "a bearer token is required (the server has one)",
    403: "the bearer token is wrong",
    404: "no such id",
    409: "the run, job or individual is in the wrong state (or the lease was lost); nothing was written",
    413: "the body is over the server's limit; it was not read to the end",
    415: "the content type is not accepted",
    422: "a field is invalid: `detail` names it",
    501: "not available in this installation",
    503: "the server cannot take this now (the database's disk or size limit is full, or PostgreSQL cannot "
         "be reached): retry after Retry-After",
}


def responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI entries for the error answers a route can give, each an ErrorOut."""
    return {code: {"model": ErrorOut, "description": _MEANING[code]} for code in codes}


def format_validation(errors: Sequence[Any], prefix: str | None = None) -> str:
    """One line per pydantic error, each starting with the field's dotted path."""
    lines = []
    for err in errors:
        loc = [str(part) for part in err.get("loc", ())]
        if prefix and (not loc or loc[0] != prefix):
            loc.insert(0, prefix)
        msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
        lines.append(f"{'.'.join(loc)}: {msg}")
    return "; ".join(lines)


def _answer(status: int, detail: str, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse({"detail": detail}, status_code=status, headers=headers)


async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
    return _answer(422, format_validation(exc.errors()))


async def _not_found(_: Request, exc: NotFound) -> JSONResponse:
    return _answer(404, str(exc))


async def _lease_lost(_: Request, exc: LeaseLost) -> JSONResponse:
    return _answer(409, str(exc))


async def _run_cancelled(_: Request, exc: RunCancelled) -> JSONResponse:
    return _answer(409, str(exc))


async def _config(_: Request, exc: ConfigRefused) -> JSONResponse:
    return _answer(422, str(exc))


async def _unavailable(_: Request, exc: EvolutionUnavailable) -> JSONResponse:
    return _answer(503, f"evolution: {exc}")


async def _database(request: Request, exc: sqlite3.OperationalError) -> JSONResponse:
    """A write refused for lack of room: 503 with Retry-After and the cause; anything else stays a 500."""
    state = request.app.state
    if not is_full_error(exc, state.settings.db.parent):
        raise exc
    conn = None
    try:
        conn = state.pool.acquire()  # to measure the room left under the database's limit
        cause = state.storage.note_full(exc, conn)
    finally:
        if conn is not None:
            state.pool.give_back(conn)
    return _full(request, cause)


async def _unreachable(request: Request, exc: Exception) -> JSONResponse:
    """PostgreSQL cannot be reached (down, restarting): 503 with Retry-After; nothing was written."""
    if not pg.is_unreachable(exc):
        raise exc
    return _full(request, f"PostgreSQL cannot be reached now ({str(exc).splitlines()[0]})")


async def _refused_full(request: Request, exc: DatabaseFull) -> JSONResponse:
    return _full(request, str(exc))


def _full(request: Request, cause: str) -> JSONResponse:
    retry = request.app.state.settings.full_retry_after_s
    return _answer(503, f"database: {cause}; retry after {retry} s", {"Retry-After": str(retry)})


async def _http(request: Request, exc: StarletteHTTPException) -> Response:
    """Starlette's answers, with a 405's Allow header listing every method of the path (Starlette
    names only those of the first route that matched it)."""
    if exc.status_code != 405:
        return await http_exception_handler(request, exc)
    allowed = sorted(
        method.upper()
        for pattern, methods in _path_methods(request.app)
        if pattern.fullmatch(request.url.path)
        for method in methods
    )
    return _answer(405, f"method: {request.method} is not allowed here", {"Allow": ", ".join(allowed)})


def _path_methods(app: FastAPI) -> list[tuple[re.Pattern, list[str]]]:
    """(path pattern, methods) of every documented path, built once per app."""
    if not hasattr(app.state, "path_methods"):
        app.state.path_methods = [
            (re.compile(re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(path))), list(ops))
            for path, ops in app.openapi()["paths"].items()
        ]
    return app.state.path_methods


def add_handlers(app: FastAPI) -> None:
    """Install the handlers on an app."""
    app.add_exception_handler(StarletteHTTPException, _http)
    app.add_exception_handler(RequestValidationError, _validation)
    app.add_exception_handler(NotFound, _not_found)
    app.add_exception_handler(LeaseLost, _lease_lost)
    app.add_exception_handler(RunCancelled, _run_cancelled)
    app.add_exception_handler(ConfigRefused, _config)
    app.add_exception_handler(EvolutionUnavailable, _unavailable)
    app.add_exception_handler(sqlite3.OperationalError, _database)
    app.add_exception_handler(DatabaseFull, _refused_full)
    app.add_exception_handler(DatabaseUrlError, _unreachable)  # a new connection to PostgreSQL refused
    if app.state.settings.database_url:  # psycopg is imported only for a PostgreSQL store
        import psycopg

        app.add_exception_handler(psycopg.OperationalError, _unreachable)
