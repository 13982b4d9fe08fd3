"""/docs (Swagger UI) carries the pages' Content-Security-Policy, with its inline start-up script allowed
by its hash, and still works under it; /redoc, not served (it needs a CDN), leads there (issue 25, item 6)."""

from __future__ import annotations

import base64
import hashlib
import re
import shutil

import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for

from server.app import create_app
from server.local import LocalServer

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _hash(script: str) -> str:
    return f"'sha256-{base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()}'"


def _directives(csp: str) -> dict[str, list[str]]:
    return {d.split()[0]: d.split()[1:] for d in (part.strip() for part in csp.split(";")) if d}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with TestClient(create_app(settings_for(tmp_path_factory.mktemp("docs")))) as c:
        yield c


@pytest.mark.parametrize("path", ["/docs", "/docs/oauth2-redirect"])
def test_the_docs_pages_allow_this_server_and_their_own_inline_scripts_only(client, path):
    page = client.get(path)
    assert page.status_code == 200 and page.headers["x-content-type-options"] == "nosniff"
    csp = _directives(page.headers["content-security-policy"])
    assert csp["default-src"] == ["'self'"] and csp["object-src"] == ["'none'"]
    assert csp["frame-ancestors"] == ["'none'"] and csp["connect-src"] == ["'self'"]
    inline = re.findall(r"<script>(.*?)</script>", page.text, re.DOTALL)
    assert inline and csp["script-src"] == ["'self'"] + [_hash(s) for s in inline]
    assert "'unsafe-inline'" not in page.headers["content-security-policy"]
    # everything the page loads comes from this server, and is there
    assets = re.findall(r'(?:src|href)="([^"]+)"', page.text)
    assert all(a.startswith("/static/") for a in assets)
    for asset in assets:
        assert client.get(asset).status_code == 200, asset


def test_the_dashboards_csp_is_the_same_policy(client):
    docs = _directives(client.get("/docs").headers["content-security-policy"])
    runs = _directives(client.get("/").headers["content-security-policy"])
    assert {k: v for k, v in docs.items() if k != "script-src"} == {
        k: v for k, v in runs.items() if k != "script-src"
    }


def test_redoc_leads_to_docs(client):
    answer = client.get("/redoc", follow_redirects=False)
    assert (answer.status_code, answer.headers["location"]) == (307, "/docs")
    assert "content-security-policy" in client.get("/redoc").headers  # followed: /docs itself


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_swagger_ui_renders_and_tries_a_request_under_its_csp(tmp_path):
    from playwright import sync_api

    server = LocalServer(tmp_path / "d.sqlite", evolution="server.noop_evolution")
    server.start()
    problems: list[str] = []
    try:
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True)
            page = browser.new_page()
            page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda exc: problems.append(str(exc)))
            page.goto(server.url + "/docs")
            sync_api.expect(page.locator(".swagger-ui .info .title")).to_contain_text("voxevo", timeout=15_000)
            health = page.locator("#operations-health-health_health_get")  # GET /health
            health.locator(".opblock-summary").click()
            health.locator(".try-out__btn").click()  # "Try it out", then "Execute": a fetch under connect-src
            health.locator(".execute").click()
            response = health.locator(".live-responses-table tbody .response-col_status")
            sync_api.expect(response.first).to_have_text("200", timeout=15_000)
            browser.close()
    finally:
        server.stop()
    assert problems == []  # a CSP refusal is a console error ("Refused to ...")
