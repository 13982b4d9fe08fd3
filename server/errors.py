"""Maps store and orchestrator errors to HTTP answers whose message names the offending field."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from server.evo import EvolutionUnavailable
from server.orchestrator import ConfigRefused
from server.schemas import ErrorOut
from server.store import LeaseLost, NotFound

_MEANING = {
    401: "a bearer token is required (the server has one)",
    403: "the bearer token is wrong",
    404: "no such id",
    409: "the run, job or individual is in the wrong state (or the lease was lost); nothing was written",
    413: "the body is over the server's limit; it was not read to the end",
    415: "the content type is not accepted",
    422: "a field is invalid: `detail` names it",
    501: "not available in this installation",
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


def _answer(status: int, detail: str) -> JSONResponse:
    return JSONResponse({"detail": detail}, status_code=status)


async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
    return _answer(422, format_validation(exc.errors()))


async def _not_found(_: Request, exc: NotFound) -> JSONResponse:
    return _answer(404, str(exc))


async def _lease_lost(_: Request, exc: LeaseLost) -> JSONResponse:
    return _answer(409, str(exc))


async def _config(_: Request, exc: ConfigRefused) -> JSONResponse:
    return _answer(422, str(exc))


async def _unavailable(_: Request, exc: EvolutionUnavailable) -> JSONResponse:
    return _answer(503, f"evolution: {exc}")


def add_handlers(app: FastAPI) -> None:
    """Install the handlers on an app."""
    app.add_exception_handler(RequestValidationError, _validation)
    app.add_exception_handler(NotFound, _not_found)
    app.add_exception_handler(LeaseLost, _lease_lost)
    app.add_exception_handler(ConfigRefused, _config)
    app.add_exception_handler(EvolutionUnavailable, _unavailable)
