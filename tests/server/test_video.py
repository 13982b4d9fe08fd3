"""Video and plot endpoints with TestClient: POST requests a render, GET reads it (202 while a render job
is open, then 200 with the upload), fitness.png."""

from __future__ import annotations

import sqlite3

import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for

from server.app import create_app
from server.db import MIGRATIONS, connect, migrate, migration_files

FAKE_MP4 = b"\x00\x00\x00\x18ftypisom" + bytes(64)  # enough of an MP4 for the server's check
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def client(tmp_path):
    with TestClient(create_app(settings_for(tmp_path, video_retry_after_s=3.0))) as c:
        yield c


def _finished_run(client: TestClient) -> int:
    """A two-generation run of the physics-free evolution, evaluated to the end."""
    run_id = client.post("/runs", json={"config": {"population": 4, "generations": 2}}).json()["id"]
    while jobs := client.post("/jobs/claim", json={"worker_id": "w", "limit": 16}).json()["data"]:
        reports = [
            {
                "job_id": j["id"],
                "lease_token": j["lease_token"],
                "status": "ok",
                "fitness": float(sum(j["payload"]["genome"]["w"])),
            }
            for j in jobs
        ]
        client.post("/jobs/report", json={"worker_id": "w", "reports": reports})
    assert client.get(f"/runs/{run_id}").json()["status"] == "done"
    return run_id


def _claim_render(client: TestClient) -> dict:
    jobs = client.post("/jobs/claim", json={"worker_id": "r", "limit": 4}).json()["data"]
    assert len(jobs) == 1 and jobs[0]["payload"]["kind"] == "render"
    return jobs[0]


def test_video_is_pending_until_a_worker_uploads_it_then_served_from_the_cache(client, tmp_path):
    run_id = _finished_run(client)
    best = client.get(f"/runs/{run_id}/best", params={"k": 1}).json()["data"][0]
    url = f"/individuals/{best['id']}/video"
    params = {"width": 160, "height": 120, "fps": 10, "duration": 1.0}
    unasked = client.get(url, params=params)  # reading writes nothing: it says how to ask
    assert unasked.status_code == 404 and "request it with POST" in unasked.json()["detail"]
    assert client.post("/jobs/claim", json={"worker_id": "r", "limit": 4}).json()["data"] == []
    first = client.post(url, params=params)
    assert first.status_code == 202 and first.headers["retry-after"] == "3"
    assert first.json()["status"] == "pending"
    assert client.post(url, params=params).json()["job_id"] == first.json()["job_id"]  # one job only
    assert client.get(url, params=params).status_code == 202
    assert client.get(f"/runs/{run_id}").json()["status"] == "done"  # a render does not reopen a run

    job = _claim_render(client)
    render = job["payload"]["render"]
    assert (render["width"], render["height"], render["fps"], render["duration"]) == (160, 120, 10, 1.0)
    assert render["stored_fitness"] == best["fitness"] and job["individual_id"] == best["id"]
    upload = f"/jobs/{job['id']}/video"
    lease = {"worker_id": "r", "lease_token": job["lease_token"], "fitness": best["fitness"]}
    assert client.post(upload, params=lease | {"worker_id": "other"}, content=FAKE_MP4).status_code == 409
    assert client.post(upload, params=lease, content=b"not a video").status_code == 422
    ack = client.post(upload, params=lease, content=FAKE_MP4, headers={"content-type": "video/mp4"})
    assert ack.status_code == 200, ack.text
    assert ack.json()["status"] == "ready" and ack.json()["bytes"] == len(FAKE_MP4)

    served = client.get(url, params=params)
    assert served.status_code == 200 and served.headers["content-type"] == "video/mp4"
    assert served.content == FAKE_MP4
    cached = list((tmp_path / "voxevo-videos").iterdir())
    assert [p.read_bytes() for p in cached] == [FAKE_MP4]
    assert client.post("/jobs/claim", json={"worker_id": "r", "limit": 4}).json()["data"] == []

    assert client.post(url, params=params).json()["status"] == "ready"

    cached[0].unlink()  # a lost cache file is rendered again when asked
    lost = client.get(url, params=params)
    assert lost.status_code == 404 and "cached file is gone" in lost.json()["detail"]
    assert client.post(url, params=params).status_code == 202


def test_a_render_that_keeps_failing_answers_409_until_asked_again(client):
    run_id = _finished_run(client)
    ind = client.get(f"/runs/{run_id}/best").json()["data"][0]["id"]
    url = f"/individuals/{ind}/video"
    assert client.post(url).status_code == 202
    for _ in range(3):  # max_attempts
        job = _claim_render(client)
        report = {
            "job_id": job["id"],
            "lease_token": job["lease_token"],
            "status": "failed",
            "reason": "boom",
        }
        client.post("/jobs/report", json={"worker_id": "r", "reports": [report]})
    failed = client.get(url)
    assert failed.status_code == 409 and "boom" in failed.json()["detail"]
    assert "POST" in failed.json()["detail"]
    assert client.post(url).status_code == 202
    assert client.get(url).status_code == 202


def test_video_requests_are_checked(client):
    run_id = _finished_run(client)
    ind = client.get(f"/runs/{run_id}/best").json()["data"][0]["id"]
    for send in (client.get, client.post):
        assert send("/individuals/999999/video").status_code == 404
        assert send(f"/individuals/{ind}/video", params={"width": 161}).status_code == 422
        assert send(f"/individuals/{ind}/video", params={"duration": 3600}).status_code == 422


def test_fitness_png_is_a_png(client):
    run_id = _finished_run(client)
    answer = client.get(f"/runs/{run_id}/fitness.png")
    assert answer.status_code == 200 and answer.headers["content-type"] == "image/png"
    assert answer.content.startswith(PNG_MAGIC)
    assert client.get("/runs/999/fitness.png").status_code == 404


def test_migration_0002_keeps_the_queued_jobs_of_a_0001_database(tmp_path):
    path = tmp_path / "old.sqlite"
    conn = connect(path)
    conn.executescript((MIGRATIONS / "0001_initial.sql").read_text())
    conn.execute("PRAGMA user_version = 1")
    conn.execute(
        "INSERT INTO run (config_json, seed, generations, created_at, updated_at) VALUES ('{}', 1, 1, 0, 0)"
    )
    conn.execute(
        "INSERT INTO individual (run_id, local_id, born, genome_json, created_at) VALUES (1, 0, 0, '{}', 0)"
    )
    conn.execute(
        "INSERT INTO job (run_id, individual_id, kind, created_at, updated_at) "
        "VALUES (1, 1, 'evaluate', 0, 0)"
    )
    assert migrate(conn) == migration_files()[-1][0]  # 0002 and every later migration
    assert [tuple(r) for r in conn.execute("SELECT id, kind, status FROM job")] == [(1, "evaluate", "queued")]
    conn.execute(
        "INSERT INTO job (run_id, individual_id, kind, created_at, updated_at) VALUES (1, 1, 'render', 0, 0)"
    )
    with pytest.raises(sqlite3.IntegrityError):
        conn.execute(
            "INSERT INTO job (run_id, individual_id, kind, created_at, updated_at) "
            "VALUES (1, 1, 'paint', 0, 0)"
        )
    conn.close()
