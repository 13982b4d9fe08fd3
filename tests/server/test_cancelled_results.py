"""Results for a cancelled run are refused (409, or a refused batch entry naming the run), close their
jobs, and cost other runs nothing; a worker drops them cleanly (issue 25, item 6)."""

from __future__ import annotations

import logging
import threading

import httpx
import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for

from server.app import create_app
from server.local import LocalServer
from worker.main import WorkerLoop, WorkerOptions
from worker.runner import fake_evaluator

RUN = {"config": {"population": 2, "generations": 0, "reevaluate_best": False}}


@pytest.fixture
def client(tmp_path, new_db):
    """The service on a fresh database, on SQLite and on PostgreSQL (tests/postgres.py)."""
    with TestClient(create_app(settings_for(tmp_path, db=new_db()))) as c:
        yield c


def _claim(client, worker: str) -> list[dict]:
    return client.post("/jobs/claim", json={"worker_id": worker, "limit": 8}).json()["data"]


def _entry(job: dict, fitness: float, status: str = "ok") -> dict:
    return {"job_id": job["id"], "lease_token": job["lease_token"], "status": status, "fitness": fitness}


def test_a_batch_report_refuses_the_cancelled_runs_entries_and_stores_the_others(client):
    for _ in range(2):
        assert client.post("/runs", json=RUN).status_code == 201
    first, second = _claim(client, "w"), _claim(client, "w")  # one claim per run
    assert {j["run_id"] for j in first} == {1} and {j["run_id"] for j in second} == {2}
    assert client.post("/runs/1/cancel").json()["status"] == "cancelled"
    reports = [
        _entry(first[0], 1e3),
        _entry(second[0], 0.25),
        _entry(first[1], 0.0, "failed"),
        _entry(second[1], 0.5),
    ]
    answers = client.post("/jobs/report", json={"worker_id": "w", "reports": reports}).json()["data"]
    assert [a["accepted"] for a in answers] == [False, True, False, True]
    assert answers[0]["detail"] == f"job {first[0]['id']}: run 1 was cancelled; its result is not stored"
    cancelled = client.get("/runs/1").json()
    assert cancelled["progress"]["best_fitness"] is None  # nothing of the refused results was stored
    assert cancelled["progress"]["jobs_leased"] == 0 and cancelled["progress"]["evaluations_done"] == 0
    other = client.get("/runs/2").json()
    assert other["status"] == "done" and other["progress"]["best_fitness"] == 0.5
    assert other["progress"]["evaluations_done"] == 2
    # the same report again (an answer lost on the way): the refusal stands, run 2's entries are taken once
    again = client.post("/jobs/report", json={"worker_id": "w", "reports": reports}).json()["data"]
    assert [a["accepted"] for a in again] == [False, True, False, True]
    assert client.get("/runs/2").json()["progress"]["evaluations_done"] == 2


def test_a_single_result_or_failure_for_a_cancelled_run_is_a_409_naming_the_run(client):
    client.post("/runs", json=RUN)
    jobs = _claim(client, "w")
    client.post("/runs/1/cancel")
    lease = {"worker_id": "w", "lease_token": jobs[0]["lease_token"]}
    answer = client.post(f"/jobs/{jobs[0]['id']}/result", json=lease | {"status": "ok", "fitness": 1.0})
    assert answer.status_code == 409
    assert answer.json() == {"detail": f"job {jobs[0]['id']}: run 1 was cancelled; its result is not stored"}
    failure = client.post(f"/jobs/{jobs[1]['id']}/failure", json=lease | {"error": "boom"})
    assert failure.status_code == 409 and "run 1 was cancelled" in failure.json()["detail"]
    assert client.get("/runs/1").json()["progress"]["jobs_leased"] == 0  # both jobs closed


def test_an_expired_lease_of_a_cancelled_run_is_closed_not_queued_again(tmp_path, new_db):
    with TestClient(create_app(settings_for(tmp_path, db=new_db(), lease_s=0.05, sweep_s=0.02))) as c:
        c.post("/runs", json=RUN)
        _claim(c, "gone")
        c.post("/runs/1/cancel")
        for _ in range(100):
            progress = c.get("/runs/1").json()["progress"]
            if progress["jobs_leased"] == 0:
                break
            threading.Event().wait(0.02)
        assert (progress["jobs_leased"], progress["jobs_queued"]) == (0, 0)


def test_a_worker_drops_a_cancelled_runs_results_cleanly(tmp_path, caplog):
    server = LocalServer(tmp_path / "w.sqlite", evolution="server.noop_evolution", lease_s=5.0, sweep_s=0.1)
    server.start()
    try:
        httpx.post(server.url + "/runs", json=RUN)
        fake = fake_evaluator()

        def cancelled_meanwhile(config, genomes, dt_scale):
            assert httpx.post(server.url + "/runs/1/cancel").status_code == 200
            return fake(config, genomes, dt_scale)

        caplog.set_level(logging.INFO, logger="voxevo.worker")
        loop = WorkerLoop(WorkerOptions(server.url, batch=2, max_batches=1), evaluator=cancelled_meanwhile)
        assert loop.run() == 1
        run = httpx.get(server.url + "/runs/1").json()
    finally:
        server.stop()
    said = [(r.levelno, r.getMessage()) for r in caplog.records if r.name == "voxevo.worker"]
    assert said == [(logging.INFO, "2 results dropped: job 1: run 1 was cancelled; its result is not stored")]
    assert run["status"] == "cancelled" and run["progress"]["jobs_leased"] == 0
