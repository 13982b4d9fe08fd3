"""GET /workers: the workers this server process heard from (claims and heartbeats), read-only."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for

from server import orchestrator as orchestrator_module
from server.app import create_app
from server.orchestrator import WorkerRegistry


@pytest.fixture
def client(tmp_path):
    with TestClient(create_app(settings_for(tmp_path, lease_s=30.0))) as c:
        yield c


def claim(client: TestClient, worker_id: str, limit: int = 2) -> list[dict]:
    answer = client.post("/jobs/claim", json={"worker_id": worker_id, "limit": limit})
    assert answer.status_code == 200, answer.text
    return answer.json()["data"]


def test_no_worker_is_connected_before_one_claims(client):
    answer = client.get("/workers")
    assert answer.status_code == 200
    assert answer.json() == {"data": [], "count": 0, "within_s": 30.0}


def test_claims_and_heartbeats_list_workers_with_the_jobs_they_hold(client):
    assert client.post("/runs", json={"config_yaml": "population: 4\ngenerations: 1\n"}).status_code == 201
    held = claim(client, "w-busy", limit=3)
    assert len(held) == 3
    assert claim(client, "w-idle", limit=1)  # the last job
    assert claim(client, "w-idle", limit=1) == []  # the queue is empty: it holds nothing now
    leases = [{"job_id": j["id"], "lease_token": j["lease_token"]} for j in held[:2]]
    beat = client.post("/jobs/heartbeat", json={"worker_id": "w-busy", "leases": leases})
    assert beat.status_code == 200 and sorted(beat.json()["held"]) == sorted(j["id"] for j in held[:2])

    workers = client.get("/workers").json()
    assert workers["count"] == 2
    assert [w["worker_id"] for w in workers["data"]] == ["w-busy", "w-idle"]  # most recently heard first
    busy, idle = workers["data"]
    assert sorted(busy["job_ids"]) == sorted(j["id"] for j in held[:2])  # what its heartbeat kept
    assert idle["job_ids"] == []
    assert 0 <= busy["seen_s"] <= idle["seen_s"] < 30 and busy["connected_s"] >= busy["seen_s"]


def test_reading_the_workers_changes_nothing(client):
    claim(client, "w")
    first = client.get("/workers").json()
    second = client.get("/workers").json()
    assert first["count"] == second["count"] == 1
    assert second["data"][0]["seen_s"] >= first["data"][0]["seen_s"]  # a read is not a sign of life


def test_a_bad_request_is_refused_with_its_code(client):
    assert client.post("/workers").status_code == 405
    assert client.get("/workers/w").status_code == 404


def test_the_openapi_schema_documents_the_route(client):
    spec = client.get("/openapi.json").json()
    ok = spec["paths"]["/workers"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]
    assert ok == {"$ref": "#/components/schemas/WorkersPublic"}
    fields = spec["components"]["schemas"]["WorkerPublic"]["properties"]
    assert set(fields) == {"worker_id", "seen_s", "connected_s", "job_ids"}
    assert "heartbeat" in fields["seen_s"]["description"]


class Clock:
    """A stand-in for time.monotonic that the test moves."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock(monkeypatch):
    fake = Clock()
    monkeypatch.setattr(orchestrator_module.time, "monotonic", fake)
    return fake


def test_a_silent_worker_drops_out_after_the_window_and_comes_back_as_new(clock):
    registry = WorkerRegistry()
    assert registry.active("a", within_s=10) == 1
    registry.holds("a", [7])
    clock.now += 4
    assert registry.active("b", within_s=10) == 2
    registry.holds("ghost", [1])  # never heard from: not added
    seen, count = registry.snapshot(within_s=10, limit=10)
    assert count == 2 and [(w.worker_id, w.seen_s, w.job_ids) for w in seen] == [("b", 0, ()), ("a", 4, (7,))]
    clock.now += 7  # a: 11 s silent, b: 7 s
    seen, count = registry.snapshot(within_s=10, limit=10)
    assert count == 1 and seen[0].worker_id == "b"
    assert registry.active("a", within_s=10) == 2  # back: connected anew, holding nothing yet
    a = next(w for w in registry.snapshot(within_s=10, limit=10)[0] if w.worker_id == "a")
    assert a.connected_s == 0 and a.job_ids == ()


def test_the_snapshot_lists_at_most_its_limit_and_counts_all(clock):
    registry = WorkerRegistry()
    for i in range(5):
        registry.active(f"w{i}", within_s=60)
        clock.now += 1
    seen, count = registry.snapshot(within_s=60, limit=3)
    assert count == 5 and [w.worker_id for w in seen] == ["w4", "w3", "w2"]
