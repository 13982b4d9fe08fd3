"""The dashboard in a real browser: headless Chromium (Debian's `chromium`) driven by Playwright.

A server on a loopback port over a temporary database holds a finished run and a running one, both of
the real evolution on a 4x4x4 grid with a fake fitness (a hash of the genome: no physics), and the
champion's replay trajectory, recorded by the worker's own code with the engine in-process (0.3 s
simulated). Every page must load with no request leaving 127.0.0.1 and no console error; the 3D
replay must draw the robot and move it between two moments; a running run's progress must update on
the page when the run advances; pause and resume need the token.

Skips only when chromium is absent and this is not CI (in CI, CI=true, it must run).
"""

from __future__ import annotations

import hashlib
import io
import json
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest
from browser import chromium  # skips this module where chromium is absent

CHROMIUM = chromium()
from PIL import Image
from playwright import sync_api

from server.local import LocalServer

TOKEN = "dash-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
CONFIG = {
    "population": 6,
    "generations": 3,
    "grid": {"x": 4, "y": 4, "z": 4},
    "seed": 3,
    "task": {"sim_time": 0.3, "settle_time": 0.1},
}
# A MAP-Elites run of the same size, its archive a 6 x 5 grid over fill and muscle fraction.
ELITES_CONFIG = CONFIG | {"algorithm": "map_elites", "newcomers": 2, "generations": 4,
                          "map_elites": {"descriptors": ["fill", "muscle_fraction"], "bins": [6, 5]}}
# archive.js's fitness colours (viridis at five stops), interpolated linearly in RGB as it does
FITNESS_STOPS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)
LOOPBACK = "127.0.0.1"
# The API answers 404 for a video nobody asked for (and for a replay nobody recorded: an archive
# elite's page), and 401 for a write without the token: the browser logs each as "Failed to load
# resource". Only these, on these paths, are expected.
EXPECTED_FAILURES = ("/video", "/trajectory", "/pause")


def fake_fitness(genome: dict) -> float:
    """A deterministic stand-in for the physics: a hash of the genome in [0, 0.05)."""
    digest = hashlib.sha256(json.dumps(genome, sort_keys=True).encode()).digest()
    return int.from_bytes(digest[:4], "big") / 2**32 * 0.05


def evaluate(client: httpx.Client, jobs: list[dict]) -> None:
    """Report every evaluation and robustness job with the fake fitness (half dt: off by 2% or 30%)."""
    reports = []
    for job in jobs:
        payload = job["payload"]
        fitness = fake_fitness(payload["genome"])
        if payload["dt_scale"] != 1.0:
            fitness *= 1.3 if fitness * 1000 % 2 < 1 else 1.02
        lease = {"job_id": job["id"], "lease_token": job["lease_token"]}
        reports.append(lease | {"status": "ok", "fitness": fitness})
    answer = client.post("/jobs/report", json={"worker_id": "test", "reports": reports})
    assert answer.status_code == 200, answer.text


def claim(client: httpx.Client, limit: int = 64) -> list[dict]:
    answer = client.post("/jobs/claim", json={"worker_id": "test", "limit": limit})
    assert answer.status_code == 200, answer.text
    return answer.json()["data"]


def advance(client: httpx.Client, run_id: int) -> int:
    """Evaluate the run's open generation until the next one is bred; returns the new generation."""
    start = client.get(f"/runs/{run_id}").json()["progress"]["generation"]
    while (run := client.get(f"/runs/{run_id}").json())["progress"]["generation"] == start:
        jobs = claim(client)
        assert jobs, f"run {run_id} has no job left in generation {start}"
        evaluate(client, jobs)
    return run["progress"]["generation"]


def finish(client: httpx.Client, run_id: int) -> None:
    while jobs := claim(client):
        evaluate(client, jobs)
    assert client.get(f"/runs/{run_id}").json()["status"] == "done"


def record_replay(client: httpx.Client, individual_id: int) -> dict:
    """Ask for the champion's trajectory and record it as a worker would (worker.render.trajectory_job)."""
    from worker.render import trajectory_job

    asked = client.post(f"/individuals/{individual_id}/trajectory")
    assert asked.status_code == 202, asked.text
    (job,) = claim(client, 1)
    spec = job["payload"]["render"]
    assert spec["format"] == "trajectory" and job["individual_id"] == individual_id
    info = trajectory_job(job["payload"]["config"], job["payload"]["genome"], spec)
    params = {"worker_id": "test", "lease_token": job["lease_token"], "fitness": info["fitness"]}
    done = client.post(f"/jobs/{job['id']}/trajectory", params=params, content=info["data"])
    assert done.status_code == 200, done.text
    return done.json()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    db = tmp_path_factory.mktemp("dash") / "voxevo.sqlite"
    # a long lease: record_replay simulates in this process, and a first run compiles the replay
    # kernels, which on a loaded machine takes longer than the default 60 s lease
    server = LocalServer(db, token=TOKEN, evolution="evolution", lease_s=900.0)
    server.start()
    client = httpx.Client(base_url=server.url, headers=AUTH, timeout=60.0)
    finished = client.post("/runs", json={"config": CONFIG, "name": "finished"}).json()["id"]
    finish(client, finished)
    champion = client.get(f"/runs/{finished}/best", params={"k": 1}).json()["data"][0]
    ack = record_replay(client, champion["id"])
    elites = client.post("/runs", json={"config": ELITES_CONFIG, "name": "elites"}).json()["id"]
    finish(client, elites)
    running = client.post("/runs", json={"config": CONFIG | {"generations": 6}, "name": "live"}).json()["id"]
    assert advance(client, running) == 1  # generation 0 evaluated: generation 1 is bred and waits
    assert client.get(f"/runs/{running}").json()["status"] == "running"
    yield {
        "url": server.url,
        "client": client,
        "finished": finished,
        "running": running,
        "champion": champion,
        "frames": ack["frames"],
        "elites": elites,
    }
    client.close()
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
def page(browser, service):
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    foreign: list[str] = []
    problems: list[str] = []

    def only_loopback(route):
        host = urlsplit(route.request.url).hostname
        if host == LOOPBACK:
            route.continue_()
        else:
            foreign.append(route.request.url)
            route.abort()

    def on_console(message):
        if message.type != "error":
            return
        where = urlsplit(message.location.get("url", "")).path
        expected = message.text.startswith("Failed to load resource") and where.endswith(EXPECTED_FAILURES)
        if not expected:
            problems.append(f"console error: {message.text} ({message.location.get('url')})")

    context.route("**/*", only_loopback)
    page = context.new_page()
    page.on("console", on_console)
    page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
    yield page
    context.close()
    assert foreign == [], f"requests left {LOOPBACK}: {foreign}"
    assert problems == []


def canvas_pixels(page, selector: str) -> np.ndarray:
    shot = page.locator(selector).screenshot()
    return np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"), dtype=np.int16)


def saturated(pixels: np.ndarray) -> int:
    """Pixels of a strong colour: the palette's cyan, blue, red and green (floor and sky are greys)."""
    return int(((pixels.max(axis=2) - pixels.min(axis=2)) > 90).sum())


def test_runs_page_lists_both_runs_with_progress_and_curves(page, service):
    page.goto(service["url"] + "/")
    finished = page.locator(f'tr[data-run="{service["finished"]}"]')
    running = page.locator(f'tr[data-run="{service["running"]}"]')
    sync_api.expect(finished.locator(".badge")).to_have_text("done")
    sync_api.expect(running.locator(".badge")).to_have_text("running")
    sync_api.expect(finished.locator(".progress-text")).to_contain_text("generation 3/3")
    assert finished.locator(".spark polyline").count() == 1
    best = service["champion"]
    sync_api.expect(finished.locator(f'a[href="/ui/individuals/{best["id"]}"]')).to_be_visible()


def test_running_run_progress_updates_live(page, service):
    client, run_id = service["client"], service["running"]
    page.goto(f"{service['url']}/ui/runs/{run_id}")
    generation = page.locator("#fact-generation dd")
    sync_api.expect(generation).to_have_text("1 / 6")
    before = page.locator("#progress-text").inner_text()
    assert advance(client, run_id) == 2  # the page must see this
    sync_api.expect(generation).to_have_text("2 / 6", timeout=10_000)
    sync_api.expect(page.locator("#progress-text")).not_to_have_text(before)
    assert page.locator("#best .design").count() > 0
    sync_api.expect(page.locator("#generations tbody tr")).to_have_count(3)  # a fetch of its own: waited for

    page.goto(service["url"] + "/")  # and on the runs page
    row = page.locator(f'tr[data-run="{run_id}"] .progress-text')
    sync_api.expect(row).to_contain_text("generation 2/6")
    assert advance(client, run_id) == 3
    sync_api.expect(row).to_contain_text("generation 3/6", timeout=10_000)


def test_pause_and_resume_need_the_token(page, service):
    page.goto(f"{service['url']}/ui/runs/{service['running']}")
    status = page.locator("#status .badge")
    sync_api.expect(status).to_have_text("running")
    page.click('[data-action="pause"]')
    sync_api.expect(page.locator("#action-error")).to_contain_text("token")
    sync_api.expect(status).to_have_text("running")
    page.fill("#token-input", TOKEN)
    page.click("#token-form button")
    page.click('[data-action="pause"]')
    sync_api.expect(status).to_have_text("paused")
    assert page.evaluate("sessionStorage.getItem('voxevo.token')") == TOKEN
    page.click('[data-action="resume"]')
    sync_api.expect(status).to_have_text("running")


def test_run_page_shows_fitness_designs_generations_and_config(page, service):
    page.goto(f"{service['url']}/ui/runs/{service['finished']}")
    sync_api.expect(page.locator("#status .badge")).to_have_text("done")
    sync_api.expect(page.locator("#chart svg polyline.best")).to_have_count(1)
    sync_api.expect(page.locator("#generations tbody tr")).to_have_count(4)
    first = page.locator("#best .design").first
    sync_api.expect(first).to_have_attribute("href", f"/ui/individuals/{service['champion']['id']}")
    page.wait_for_function("() => document.querySelector('#best canvas').dataset.individual !== undefined")
    page.wait_for_timeout(300)  # the thumbnail draws once the individual's grid has come
    assert saturated(canvas_pixels(page, "#best .design canvas >> nth=0")) > 200
    assert json.loads(page.locator("#config").text_content())["grid"] == CONFIG["grid"]


def test_fitness_carries_its_unit_and_the_generations_add_up(page, service):
    page.goto(service["url"] + "/")
    best = page.locator(f'tr[data-run="{service["finished"]}"] a[href^="/ui/individuals/"]')  # its best fitness
    sync_api.expect(best).to_contain_text("voxel lengths", timeout=20_000)  # the list loads every run's stats
    page.goto(f"{service['url']}/ui/runs/{service['finished']}")
    sync_api.expect(page.locator("#chart svg .y-label")).to_have_text("fitness (voxel lengths)")
    sync_api.expect(page.locator("#best .design .fit").first).to_contain_text("voxel lengths")
    sync_api.expect(page.locator("#generations-note")).to_contain_text("voxel lengths")
    run = service["client"].get(f"/runs/{service['finished']}").json()
    new = [int(r.inner_text()) for r in page.locator("#generations tbody tr td:nth-child(3)").all()]
    assert sum(new) == run["progress"]["evaluations_done"]  # the New column adds up to the total shown
    sync_api.expect(page.locator("#progress-text")).to_contain_text(f"{sum(new)} of")
    # the task and what its fitness measures, at the top of the page
    task = run["config"]["task"]
    sync_api.expect(page.locator("#fact-task")).to_contain_text(
        f"{task['kind']}: horizontal distance of the centre of mass at {task['sim_time']:g} s from where it was at "
        f"{task['settle_time']:g} s, in voxel lengths"
    )


def test_thumbnails_look_from_the_side_the_video_and_viewer_do(page, service):
    """The MP4 camera sits at azimuth -60 degrees (on the +x, -y side), elevation 25. A red cell at
    the top corner nearest that camera shows three faces; at the corner diagonally opposite, only its
    top. (The old thumbnail looked from +x, +y, where both corners show two faces.)"""
    page.goto(f"{service['url']}/ui/runs/{service['finished']}")
    red_pixels = page.evaluate("""async () => {
      const { drawVoxels, paletteOf } = await import("/static/js/common.js");
      const count = (cell) => {
        const grid = [0, 1].map(() => [0, 1].map(() => [1, 1]));
        grid[cell[0]][cell[1]][cell[2]] = 3;  // muscle_pos: red in the default palette
        const canvas = document.createElement("canvas");
        canvas.width = canvas.height = 240;
        drawVoxels(canvas, grid, paletteOf(null));
        const data = canvas.getContext("2d").getImageData(0, 0, 240, 240).data;
        let n = 0;
        for (let i = 0; i < data.length; i += 4) if (data[i] > 120 && data[i + 1] < 60 && data[i + 2] < 60) n++;
        return n;
      };
      return { near: count([1, 0, 1]), far: count([0, 1, 1]), top: count([1, 1, 1]) };
    }""")
    assert red_pixels["far"] > 0  # its top face shows
    assert red_pixels["near"] > 2 * red_pixels["far"]
    assert red_pixels["near"] > red_pixels["top"] > red_pixels["far"]  # (1, 1, 1): top and +x faces


def test_individual_page_replays_the_robot_in_3d(page, service):
    best = service["champion"]
    page.goto(f"{service['url']}/ui/individuals/{best['id']}")
    sync_api.expect(page.locator("#player")).to_be_visible(timeout=15_000)
    sync_api.expect(page.locator("#viewer-msg")).to_be_hidden()
    sync_api.expect(page.locator("#fragile .badge")).to_have_text(["fragile", "robust", "not checked"][
        [True, False, None].index(best["fragile"])
    ])
    assert page.locator("#downloads a[href$='/scene.vxa']").count() == 1
    assert page.locator("#legend li").count() >= 1
    page.evaluate("window.voxevoReplay.pause(); window.voxevoReplay.seek(0)")
    first = canvas_pixels(page, "#replay-canvas")
    page.evaluate(f"window.voxevoReplay.seek({service['frames'] - 1})")
    last = canvas_pixels(page, "#replay-canvas")
    assert saturated(first) > 500 and saturated(last) > 500  # the robot is drawn
    moved = (np.abs(first - last).max(axis=2) > 16).sum()
    assert moved > 100, f"only {moved} pixels changed between the first and the last frame"
    page.click("#play")  # plays: the scrubber follows the time
    page.wait_for_function("() => window.voxevoReplay.playing && window.voxevoReplay.frame > 0")
    page.click("#play")
    assert page.evaluate("window.voxevoReplay.playing") is False

    ancestors = page.locator("#ancestors li")
    assert ancestors.count() >= 1
    parent = page.locator("#ancestors li li a").first
    if best["parent_ids"]:
        parent.click()  # walk up the lineage: the parent's page lists the champion among its children
        page.wait_for_url(f"**/ui/individuals/{best['parent_ids'][0]}")
        sync_api.expect(page.locator(f'#children li[data-individual="{best["id"]}"]')).to_be_visible()


def test_docs_are_served_from_local_assets(page, service):
    page.goto(service["url"] + "/docs")
    sync_api.expect(page.locator(".swagger-ui .info .title")).to_contain_text("voxevo", timeout=15_000)
    assert page.locator(".opblock").count() > 10



def fitness_colour(fitness: float, lo: float, hi: float) -> np.ndarray:
    """The colour the heatmap must give a fitness: its place between the archive's lowest and highest
    fitness on the five stops (the top colour when all are equal)."""
    t = (fitness - lo) / (hi - lo) if hi > lo else 1.0
    pos = t * (len(FITNESS_STOPS) - 1)
    i = min(int(pos), len(FITNESS_STOPS) - 2)
    return np.round(FITNESS_STOPS[i] + (FITNESS_STOPS[i + 1] - FITNESS_STOPS[i]) * (pos - i))


def test_map_elites_archive_is_a_heatmap_whose_cells_open_their_designs(page, service):
    client, run_id = service["client"], service["elites"]
    archive = client.get(f"/runs/{run_id}/archive").json()
    assert archive["generation"] == ELITES_CONFIG["generations"] and archive["filled"] >= 3
    page.goto(f"{service['url']}/ui/runs/{run_id}")
    heat = page.locator("#archive svg")
    sync_api.expect(page.locator("#archive .elite")).to_have_count(archive["filled"])
    text = heat.text_content()
    for label in ("fill [0, 1]", "muscle_fraction [0, 1]", "fitness (voxel lengths)"):
        assert label in text
    sync_api.expect(page.locator("#archive-facts")).to_contain_text(
        f"{archive['filled']} of 30 cells filled")

    shot = canvas_pixels(page, "#archive svg")
    origin = heat.bounding_box()
    frame = page.locator("#archive .frame").bounding_box()

    def pixel_at(box_x: float, box_y: float) -> np.ndarray:
        return shot[int(box_y - origin["y"]), int(box_x - origin["x"])]

    fits = [c["fitness"] for c in archive["data"]]
    lo, hi = min(fits), max(fits)
    ranked = sorted(archive["data"], key=lambda c: c["fitness"])
    for cell in (ranked[0], ranked[len(ranked) // 2], ranked[-1]):  # lowest, a middle one, highest
        box = page.locator(f'#archive .elite[data-cell="{cell["cell"]}"] rect').bounding_box()
        i, j = cell["index"]  # across: the first descriptor; up: the second
        assert box["x"] == pytest.approx(frame["x"] + i * frame["width"] / 6, abs=1)
        assert box["y"] == pytest.approx(frame["y"] + (4 - j) * frame["height"] / 5, abs=1)
        got = pixel_at(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        want = fitness_colour(cell["fitness"], lo, hi)
        assert np.abs(got - want).max() <= 3, (cell, got, want)
    filled = {tuple(c["index"]) for c in archive["data"]}
    empty = next((i, j) for i in range(6) for j in range(5) if (i, j) not in filled)
    blank = pixel_at(frame["x"] + (empty[0] + 0.5) * frame["width"] / 6,
                     frame["y"] + (4 - empty[1] + 0.5) * frame["height"] / 5)
    assert blank.min() >= 250, f"empty cell {empty} is drawn: {blank}"  # the card's white

    best = ranked[-1]
    page.locator(f'#archive .elite[data-cell="{best["cell"]}"] rect').click()
    page.wait_for_url(f"**/ui/individuals/{best['individual_id']}")
    sync_api.expect(page.locator("#title")).to_have_text(f"Individual #{best['individual_id']}")


def test_other_algorithms_show_no_archive(page, service):
    page.goto(f"{service['url']}/ui/runs/{service['finished']}")
    sync_api.expect(page.locator("#status .badge")).to_have_text("done")
    sync_api.expect(page.locator("#generations tbody tr")).to_have_count(4)
    assert page.locator("#archive-card").is_hidden()
