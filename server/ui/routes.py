"""Routes for the dashboard's pages and its static files, and /docs served from local Swagger UI assets.

The pages are HTML shells; their scripts (server/static/js) read the JSON API and draw everything in
the browser. Nothing is loaded from another host: three.js and Swagger UI are vendored under
server/static/vendor, and every page carries a Content-Security-Policy that allows this server only.
"""

from __future__ import annotations

import base64
import hashlib
import html
import re
from functools import cache
from pathlib import Path
from string import Template
from typing import Annotated

from fastapi import APIRouter, Depends, FastAPI, Request
from fastapi import Path as PathParam
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles

from server.api.deps import StoreDep, bounded_path_ids
from server.schemas import ID_MAX
from server.store import NotFound

STATIC = Path(__file__).resolve().parent.parent / "static"
SWAGGER = "/static/vendor/swagger-ui"
# FastAPI's own /docs and /redoc pages load their scripts from a CDN; these paths are replaced or dropped.
CDN_DOC_PATHS = frozenset({"/docs", "/docs/oauth2-redirect", "/redoc"})
IMPORT_MAP = re.compile(r'<script type="importmap">(.*?)</script>', re.DOTALL)
INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.DOTALL)  # Swagger UI's start-up scripts

router = APIRouter(include_in_schema=False, dependencies=[Depends(bounded_path_ids)])
RunId = Annotated[int, PathParam(ge=1, le=ID_MAX)]
IndividualId = Annotated[int, PathParam(ge=1, le=ID_MAX)]


def install(app: FastAPI) -> None:
    """Add the dashboard to the app: its pages, /static, and /docs from the vendored Swagger UI."""
    app.router.routes[:] = [r for r in app.router.routes if getattr(r, "path", None) not in CDN_DOC_PATHS]
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    app.include_router(router)


def content_security_policy(inline_scripts: list[str]) -> str:
    """The Content-Security-Policy of every page: this server only, plus the page's own inline scripts
    (an import map, Swagger UI's start-up) allowed by their SHA-256 hashes."""
    hashes = "".join(
        f" 'sha256-{base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()}'"
        for script in inline_scripts
    )
    return (
        f"default-src 'self'; script-src 'self'{hashes}; style-src 'self'; img-src 'self' data: blob:; "
        "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'"
    )


@cache
def _layout() -> tuple[Template, str]:
    """The page layout and its Content-Security-Policy (the inline import map allowed by its hash)."""
    text = (STATIC / "layout.html").read_text(encoding="utf-8")
    return Template(text), content_security_policy(IMPORT_MAP.findall(text)[:1])


def _with_csp(page: HTMLResponse) -> HTMLResponse:
    """A Swagger UI page with the CSP that allows its inline scripts, and no MIME sniffing."""
    text = bytes(page.body).decode("utf-8")
    page.headers["Content-Security-Policy"] = content_security_policy(INLINE_SCRIPT.findall(text))
    page.headers["X-Content-Type-Options"] = "nosniff"
    return page


@cache
def _fragment(name: str) -> str:
    return (STATIC / name).read_text(encoding="utf-8")


def _page(title: str, body: str, script: str | None, status: int = 200) -> HTMLResponse:
    layout, csp = _layout()
    tag = f'<script type="module" src="{script}"></script>' if script else ""
    text = layout.substitute(title=html.escape(title), main=body, script=tag)
    headers = {"Cache-Control": "no-cache", "Content-Security-Policy": csp}
    headers["X-Content-Type-Options"] = "nosniff"
    return HTMLResponse(text, status_code=status, headers=headers)


def _missing(what: str) -> HTMLResponse:
    body = f'<section class="card"><h1>Not found</h1><p>{html.escape(what)}</p>'
    return _page("not found", body + '<p><a href="/">All runs</a></p></section>', None, status=404)


@router.get("/", response_class=HTMLResponse)
def runs_page() -> HTMLResponse:
    """Every run with its status, progress, best fitness and a small fitness curve, updated live."""
    return _page("runs", _fragment("runs.html"), "/static/js/runs.js")


@router.get("/ui/runs/{run_id}", response_class=HTMLResponse)
def run_page(run_id: RunId, store: StoreDep) -> HTMLResponse:
    """One run: fitness over generations, its best designs, generation statistics, config, controls."""
    try:
        run = store.get_run(run_id)
    except NotFound:
        return _missing(f"There is no run {run_id}.")
    return _page(f"run {run.id} {run.name}".strip(), _fragment("run.html"), "/static/js/run.js")


@router.get("/ui/individuals/{individual_id}", response_class=HTMLResponse)
def individual_page(individual_id: IndividualId, store: StoreDep) -> HTMLResponse:
    """One individual: metrics, fragility, lineage, downloads and its 3D replay."""
    try:
        store.get_individual(individual_id)
    except NotFound:
        return _missing(f"There is no individual {individual_id}.")
    return _page(f"individual {individual_id}", _fragment("individual.html"), "/static/js/individual.js")


@router.get("/docs", response_class=HTMLResponse)
def swagger_ui(request: Request) -> HTMLResponse:
    """The OpenAPI document in Swagger UI, from the vendored assets (no CDN, no validator badge), under
    the pages' CSP."""
    return _with_csp(get_swagger_ui_html(
        openapi_url=request.app.openapi_url,
        title=f"{request.app.title} API",
        oauth2_redirect_url="/docs/oauth2-redirect",
        swagger_js_url=f"{SWAGGER}/swagger-ui-bundle.js",
        swagger_css_url=f"{SWAGGER}/swagger-ui.css",
        swagger_favicon_url=f"{SWAGGER}/favicon-32x32.png",
        swagger_ui_parameters={"validatorUrl": None},
    ))


@router.get("/docs/oauth2-redirect", response_class=HTMLResponse)
def swagger_ui_redirect() -> Response:
    """Swagger UI's OAuth2 redirect page, under the pages' CSP."""
    return _with_csp(get_swagger_ui_oauth2_redirect_html())


@router.get("/redoc")
def redoc() -> RedirectResponse:
    """ReDoc is not served (it loads from a CDN): its address leads to the same reference in /docs."""
    return RedirectResponse("/docs", status_code=307)
