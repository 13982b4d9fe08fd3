"""Maps store and orchestrator errors to HTTP answers whose message names the offending field."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from server.evo import EvolutionUnavailable
from server.orchestrator import ConfigRefused
from server.store import LeaseLost, NotFound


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
