"""The dashboard's worker indicator and replay requests in a real browser (Debian's `chromium`, driven
by Playwright), and `voxevo serve --workers 1` replaying with no worker started beside it.

Each test has its own database holding a finished run of the real evolution on a 4x4x4 grid, its
fitness faked (a hash of the genome: no physics). With no worker connected, the header says so and the
individual page's "Record the replay" says that its job waits for a worker and that none is connected;
once a worker is heard from, that the job waits for it; once another claims the job, the header counts
both and the page names the worker recording it. Then a
real `voxevo serve --workers 1` process records the replay that the page asks for (its own worker
simulates it), and stops its worker when it stops.

Skips only when chromium is absent and this is not CI (in CI, CI=true, it must run).
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest
from browser import chromium  # skips this module where chromium is absent
from playwright import sync_api

from server.local import LocalServer, free_port

CHROMIUM = chromium()

ROOT = Path(__file__).resolve().parents[2]
CONFIG = {
    "population": 6,
    "generations": 1,
    "grid": {"x": 4, "y": 4, "z": 4},
    "seed": 3,
    "task": {"sim_time": 0.3, "settle_time": 0.1},
}
LOOPBACK = "127.0.0.1"
# The replay and video nobody recorded yet answer 404, which the browser logs as "Failed to load resource".
EXPECTED_FAILURES = ("/trajectory", "/video")
REPLAY_S = 240  # the longest the page waits for serve's own worker (a cold Numba cache compiles first)


def fake_fitness(genome: dict) -> float:
    """A deterministic stand-in for the physics: a hash of the genome in [0, 0.05)."""
    digest = hashlib.sha256(json.dumps(genome, sort_keys=True).encode()).digest()
    return int.from_bytes(digest[:4], "big") / 2**32 * 0.05


def finished_run(db: Path) -> int:
    """Runs CONFIG to its end on `db` with fake fitnesses (no worker); returns the champion's id."""
    server = LocalServer(db, evolution="evolution")
    server.start()
    try:
        with httpx.Client(base_url=server.url, timeout=60.0) as client:
            run_id = client.post("/runs", json={"config": CONFIG}).json()["id"]
            while jobs := client.post("/jobs/claim", json={"worker_id": "fake", "limit": 64}).json()["data"]:
                reports = [
                    {"job_id": j["id"], "lease_token": j["lease_token"], "status": "ok",
                     "fitness": fake_fitness(j["payload"]["genome"])}
                    for j in jobs
                ]
                assert client.post("/jobs/report", json={"worker_id": "fake", "reports": reports}).status_code == 200
            assert client.get(f"/runs/{run_id}").json()["status"] == "done"
            return client.get(f"/runs/{run_id}/best", params={"k": 1}).json()["data"][0]["id"]
    finally:
        server.stop()


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        # WebGL without a GPU: ANGLE on SwiftShader, Chromium's software rasterizer
        args = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=args)
        yield browser
        browser.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    foreign: list[str] = []
    problems: list[str] = []

    def only_loopback(route):
        if urlsplit(route.request.url).hostname == LOOPBACK:
            route.continue_()
        else:
            foreign.append(route.request.url)
            route.abort()

    def on_console(message):
        if message.type != "error":
            return
        where = urlsplit(message.location.get("url", "")).path
        if not (message.text.startswith("Failed to load resource") and where.endswith(EXPECTED_FAILURES)):
            problems.append(f"console error: {message.text} ({message.location.get('url')})")

    context.route("**/*", only_loopback)
    page = context.new_page()
    page.on("console", on_console)
    page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
    yield page
    context.close()
    assert foreign == [], f"requests left {LOOPBACK}: {foreign}"
    assert problems == []


def test_the_page_says_what_a_replay_waits_for_and_counts_the_workers(page, tmp_path):
    champion = finished_run(tmp_path / "voxevo.sqlite")
    server = LocalServer(tmp_path / "voxevo.sqlite", evolution="evolution")
    server.start()
    try:
        page.goto(server.url + "/")
        indicator = page.locator("header #workers")
        sync_api.expect(indicator).to_have_text("no worker connected")
        sync_api.expect(indicator).to_have_class("workers none")
        assert "voxevo worker --server" in indicator.get_attribute("title")

        page.goto(f"{server.url}/ui/individuals/{champion}")
        message = page.locator("#viewer-msg")
        sync_api.expect(message).to_contain_text("No worker is connected to this server now.")
        page.get_by_role("button", name="Record the replay").click()
        sync_api.expect(message).to_contain_text("is queued, but no worker is connected to this server")
        sync_api.expect(message.locator("code")).to_have_text(
            [f"voxevo worker --server {server.url}", "voxevo serve --workers 1"]
        )
        # The video's render waits the same way, and says so.
        video = page.locator("#video-item")
        video.get_by_role("button", name="Render MP4").click()
        sync_api.expect(video).to_contain_text(
            "is queued, but no worker is connected to this server, so nothing renders it yet", timeout=10_000
        )
        sync_api.expect(video.locator("code")).to_have_text(
            [f"voxevo worker --server {server.url}", "voxevo serve --workers 1"]
        )

        # A worker is heard from (a heartbeat holding nothing): the job waits for it to take it.
        beat = httpx.post(f"{server.url}/jobs/heartbeat", json={"worker_id": "idle-1", "leases": []})
        assert beat.status_code == 200, beat.text
        sync_api.expect(indicator).to_have_text("1 worker connected", timeout=10_000)
        sync_api.expect(indicator).to_have_class("workers")
        sync_api.expect(message).to_contain_text("is queued, waiting for the one connected worker to take it",
                                                 timeout=10_000)
        sync_api.expect(video).to_contain_text("MP4: job", timeout=10_000)
        sync_api.expect(video).to_contain_text("is queued, waiting for the one connected worker to take it")
        # Another claims the replay's job: the header counts both and the page names the one recording it.
        claimed = httpx.post(f"{server.url}/jobs/claim", json={"worker_id": "renderer-2", "limit": 1}).json()
        (job,) = claimed["data"]
        assert job["payload"]["render"]["format"] == "trajectory"
        sync_api.expect(indicator).to_have_text("2 workers connected", timeout=10_000)
        sync_api.expect(message).to_contain_text(
            f"worker renderer-2 is simulating it (job {job['id']})", timeout=10_000
        )
        tooltip = indicator.get_attribute("title").splitlines()
        assert tooltip[0].startswith("renderer-2: heard") and tooltip[0].endswith(f"holding job {job['id']}")
        assert tooltip[1].startswith("idle-1: heard") and tooltip[1].endswith("idle")
    finally:
        server.stop()


def test_serve_with_its_own_worker_records_the_replay_the_page_asks_for(page, tmp_path):
    db = tmp_path / "voxevo.sqlite"
    champion = finished_run(db)
    port = free_port()
    url = f"http://{LOOPBACK}:{port}"
    log = tmp_path / "serve.log"
    cmd = [sys.executable, "-m", "voxevo", "serve", "--db", str(db), "--port", str(port), "--workers", "1"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("VOXEVO_TOKEN", None)
    with log.open("w") as out:
        serve = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=out)
    try:
        wait_healthy(url, serve)
        page.goto(f"{url}/ui/individuals/{champion}")
        sync_api.expect(page.locator("header #workers")).to_have_text("1 worker connected", timeout=60_000)
        (worker,) = httpx.get(f"{url}/workers").json()["data"]
        page.get_by_role("button", name="Record the replay").click()
        sync_api.expect(page.locator("#player")).to_be_visible(timeout=REPLAY_S * 1000)
        sync_api.expect(page.locator("#viewer-msg")).to_be_hidden()
        assert page.evaluate("window.voxevoReplay.frames") > 1
    finally:
        serve.send_signal(signal.SIGTERM)
        code = serve.wait(60)
    assert code == 128 + signal.SIGTERM, log.read_text()  # stopped by SIGTERM, its worker first (as `up`)
    assert "1 worker beside it" in log.read_text()
    pid = int(worker["worker_id"].rsplit("-", 1)[1])  # worker ids are host-pid
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # serve stopped its worker


def wait_healthy(url: str, serve: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Waits until `voxevo serve` answers /health; fails the test if it exits or never answers."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert serve.poll() is None, "voxevo serve exited"
        try:
            if httpx.get(url + "/health", timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise AssertionError(f"voxevo serve did not answer in {timeout_s} s")
