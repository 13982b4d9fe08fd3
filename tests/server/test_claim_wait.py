"""Waiting claims: an empty queue holds a claim open until jobs are queued (or its wait is over)."""

from __future__ import annotations

import threading
import time

import httpx
import pytest

from server.local import LocalServer


@pytest.fixture
def server(tmp_path):
    srv = LocalServer(tmp_path / "voxevo.sqlite", evolution="server.noop_evolution", max_claim_wait_s=5.0)
    srv.start()
    yield srv
    srv.stop()


def _claim(url: str, wait_s: float, out: dict) -> None:
    t0 = time.monotonic()
    answer = httpx.post(f"{url}/jobs/claim", json={"worker_id": "w", "limit": 64, "wait_s": wait_s}, timeout=30)
    out.update(answer=answer.json(), status=answer.status_code, elapsed=time.monotonic() - t0, at=time.monotonic())


def _waiting(url: str, wait_s: float) -> tuple[threading.Thread, dict]:
    out: dict = {}
    thread = threading.Thread(target=_claim, args=(url, wait_s, out))
    thread.start()
    time.sleep(0.3)  # the claim is in and waiting
    return thread, out


def test_an_empty_queue_answers_after_the_wait_and_the_server_caps_it(server):
    out: dict = {}
    _claim(server.url, 0.6, out)
    assert out["status"] == 200 and out["answer"]["data"] == []
    assert 0.55 <= out["elapsed"] < 4.0
    _claim(server.url, 60.0, out)  # the server's max_claim_wait_s (5 s) applies
    assert out["answer"]["data"] == [] and 4.9 <= out["elapsed"] < 9.0


def test_a_waiting_claim_gets_a_new_runs_jobs_as_soon_as_they_are_queued(server):
    thread, out = _waiting(server.url, 20.0)
    t0 = time.monotonic()
    health = httpx.get(f"{server.url}/health", timeout=5)  # the wait holds up no other request
    assert health.status_code == 200 and time.monotonic() - t0 < 2.0
    submitted = time.monotonic()
    run = httpx.post(f"{server.url}/runs", json={"config_yaml": "population: 4\ngenerations: 1\n"}, timeout=10)
    assert run.status_code == 201
    thread.join(25)
    assert len(out["answer"]["data"]) == 4
    assert out["elapsed"] < 15.0 and out["at"] - submitted < 5.0  # woken by the run, not by the wait's end


def test_a_waiting_claim_gets_the_next_generation_when_the_last_result_is_in(server):
    run = httpx.post(f"{server.url}/runs", json={"config_yaml": "population: 3\ngenerations: 1\n"}, timeout=10)
    jobs = httpx.post(f"{server.url}/jobs/claim", json={"worker_id": "a", "limit": 8}, timeout=10).json()["data"]
    assert len(jobs) == 3
    thread, out = _waiting(server.url, 20.0)
    assert not out  # generation 1 is not bred before generation 0's results are in
    reports = [{"job_id": j["id"], "lease_token": j["lease_token"], "status": "ok", "fitness": 0.5} for j in jobs]
    reported = time.monotonic()
    assert httpx.post(f"{server.url}/jobs/report", json={"worker_id": "a", "reports": reports}, timeout=10).is_success
    thread.join(25)
    got = out["answer"]["data"]  # what breeding queued: the new best's re-evaluation goes first
    assert got and min(j["id"] for j in got) > max(j["id"] for j in jobs) and out["at"] - reported < 5.0
    assert {j["payload"]["kind"] for j in got} == {"robustness"} and got[0]["run_id"] == run.json()["id"]


def test_a_claim_whose_worker_went_away_while_waiting_leases_nothing(server):
    with pytest.raises(httpx.ReadTimeout):  # the worker gives up (or dies) while its claim waits
        httpx.post(f"{server.url}/jobs/claim", json={"worker_id": "gone", "limit": 8, "wait_s": 5.0}, timeout=0.5)
    time.sleep(0.2)
    run = httpx.post(f"{server.url}/runs", json={"config_yaml": "population: 3\ngenerations: 1\n"}, timeout=10)
    assert run.status_code == 201
    time.sleep(1.0)  # the abandoned claim has looked again by now (the queue signal moved)
    progress = httpx.get(f"{server.url}/runs/{run.json()['id']}", timeout=5).json()["progress"]
    assert progress["jobs_leased"] == 0
    got = []  # all still there for a live worker (in shares: the gone worker counts for a lease period)
    claim = {"worker_id": "w", "limit": 8}
    while jobs := httpx.post(f"{server.url}/jobs/claim", json=claim, timeout=10).json()["data"]:
        got += jobs
    assert len(got) == 3
