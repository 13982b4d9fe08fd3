"""REST API tests with TestClient: a run end to end, refused inputs write nothing, tokens, leases."""

from __future__ import annotations

import subprocess
import sys

import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for, snapshot

from server.app import create_app

TOKEN = "s3cret-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
def client(tmp_path, new_db):
    """The service on a fresh database, on SQLite and on PostgreSQL (tests/postgres.py)."""
    with TestClient(create_app(settings_for(tmp_path, db=new_db()))) as c:
        yield c


def _db(client: TestClient):
    return client.app.state.settings.database


def _drain(client: TestClient, fitness=lambda job: sum(job["payload"]["genome"]["w"]), headers=None) -> int:
    """Claim and report everything queued; returns how many jobs were reported."""
    done = 0
    while True:
        jobs = client.post("/jobs/claim", json={"worker_id": "w", "limit": 8}, headers=headers).json()["data"]
        if not jobs:
            return done
        reports = [
            {"job_id": j["id"], "lease_token": j["lease_token"], "status": "ok", "fitness": fitness(j)}
            for j in jobs
        ]
        answer = client.post("/jobs/report", json={"worker_id": "w", "reports": reports}, headers=headers)
        assert all(a["accepted"] for a in answer.json()["data"])
        done += len(jobs)


def test_run_from_yaml_to_done_with_best_lineage_and_generations(client):
    yaml_text = "population: 5\ngenerations: 2\n"
    created = client.post("/runs", content=yaml_text, headers={"content-type": "application/yaml"})
    assert created.status_code == 201, created.text
    run = created.json()
    assert run["status"] == "running" and run["config"]["population"] == 5
    assert run["progress"]["evaluations_total"] == 15
    _drain(client)
    run = client.get(f"/runs/{run['id']}").json()
    assert run["status"] == "done"
    p = run["progress"]
    assert p["evaluations_done"] == p["evaluations_total"] == 15 and p["generation"] == 2
    best = client.get(f"/runs/{run['id']}/best", params={"k": 3}).json()["data"]
    assert len(best) == 3 and best[0]["fitness"] >= best[1]["fitness"] >= best[2]["fitness"]
    assert best[0]["fitness"] == p["best_fitness"] and best[0]["fitness_half"] is not None
    lineage = client.get(f"/individuals/{best[0]['id']}/lineage").json()["data"]
    assert lineage[0]["id"] == best[0]["id"] and lineage[-1]["born"] == 0
    assert [n["depth"] for n in lineage] == list(range(len(lineage)))
    gens = client.get(f"/runs/{run['id']}/generations").json()["data"]
    assert [g["generation"] for g in gens] == [0, 1, 2]
    assert all(g["evaluated"] == g["candidates"] and g["selected"] == 5 for g in gens)
    # each individual is new in one generation only: the New column sums to the run's evaluations
    assert gens[0]["new"] == 5 and sum(g["new"] for g in gens) == p["evaluations_done"]
    assert all(g["new"] < g["candidates"] for g in gens[1:])  # survivors carried over are not new
    assert run["fitness_unit"] == "voxel lengths"  # the default task, locomotion
    one = client.get(f"/individuals/{best[0]['id']}").json()
    assert one["genome"] == {"w": one["genome"]["w"]}
    assert client.get(f"/individuals/{best[0]['id']}/scene.vxa").status_code == 501  # stand-in has no scenes
    assert client.get("/runs").json()["count"] == 1


def test_openapi_and_health(client):
    assert client.get("/health").json()["status"] == "ok"
    paths = client.get("/openapi.json").json()["paths"]
    for path in (
        "/runs",
        "/runs/{run_id}/best",
        "/jobs/claim",
        "/jobs/{job_id}/result",
        "/jobs/heartbeat",
        "/individuals/{individual_id}/lineage",
        "/individuals/{individual_id}/scene.vxa",
    ):
        assert path in paths


BAD_RUNS = [
    (
        "malformed YAML",
        {"content": "population: [1, 2", "headers": {"content-type": "application/yaml"}},
        422,
        "invalid YAML",
    ),
    ("unknown config field", {"json": {"config": {"populaton": 4}}}, 422, "populaton"),
    ("unknown body field", {"json": {"config": {}, "colour": "red"}}, 422, "body.colour"),
    ("negative population", {"json": {"config": {"population": -3}}}, 422, "population"),
    ("population over limit", {"json": {"config": {"population": 10**6}}}, 422, "config.population"),
    ("huge grid axis", {"json": {"config": {"grid": {"x": 500, "y": 4, "z": 4}}}}, 422, "config.grid.x"),
    ("huge body", {"json": {"config": {"grid": {"x": 64, "y": 64, "z": 64}}}}, 422, "config.grid"),
    ("both configs", {"json": {"config": {}, "config_yaml": "seed: 1"}}, 422, "exactly one"),
    ("not JSON", {"content": b"{nope", "headers": {"content-type": "application/json"}}, 422, "invalid JSON"),
    (
        "too large",
        {"content": "a: " + "x" * 300_000, "headers": {"content-type": "application/yaml"}},
        413,
        "body",
    ),
]


@pytest.mark.parametrize(
    ("kwargs", "status", "needle"), [b[1:] for b in BAD_RUNS], ids=[b[0] for b in BAD_RUNS]
)
def test_bad_run_is_refused_and_writes_nothing(client, kwargs, status, needle):
    before = snapshot(_db(client))
    answer = client.post("/runs", **kwargs)
    assert answer.status_code == status, answer.text
    assert needle in answer.json()["detail"]
    assert snapshot(_db(client)) == before


@pytest.mark.parametrize(
    "path",
    ["/runs/99", "/runs/99/best", "/runs/99/generations", "/individuals/99", "/individuals/99/lineage"],
)
def test_unknown_ids_are_404(client, path):
    answer = client.get(path)
    assert answer.status_code == 404 and "99 not found" in answer.json()["detail"]


def test_bad_claims_and_results_name_the_field(client):
    answer = client.post("/jobs/claim", json={"worker_id": "w", "limit": 0})
    assert answer.status_code == 422 and "limit" in answer.json()["detail"]
    answer = client.post("/jobs/1/result", json={"worker_id": "w", "lease_token": "t", "status": "ok"})
    assert answer.status_code == 422 and "fitness" in answer.json()["detail"]
    answer = client.post(
        "/jobs/1/result", json={"worker_id": "w", "lease_token": "t", "status": "ok", "fitness": 1.0}
    )
    assert answer.status_code == 404


def test_token_is_required_for_writes_and_workers(tmp_path, new_db):
    with TestClient(create_app(settings_for(tmp_path, db=new_db(), token=TOKEN))) as c:
        before = snapshot(_db(c))
        missing = c.post("/runs", json={"config": {}})
        wrong = c.post("/runs", json={"config": {}}, headers={"Authorization": "Bearer nope"})
        claim = c.post("/jobs/claim", json={"worker_id": "w"})
        assert (missing.status_code, wrong.status_code, claim.status_code) == (401, 403, 401)
        assert "token" in missing.json()["detail"] and "token" in wrong.json()["detail"]
        assert snapshot(_db(c)) == before
        assert c.get("/runs").status_code == 200  # reading needs no token
        assert (
            c.post("/runs", json={"config": {"population": 2, "generations": 0}}, headers=AUTH).status_code
            == 201
        )
        assert _drain(c, headers=AUTH) >= 2
        assert c.get("/runs/1").json()["status"] == "done"


def test_result_for_a_lost_lease_is_409_and_writes_nothing(tmp_path, new_db):
    with TestClient(create_app(settings_for(tmp_path, db=new_db(), lease_s=0.05, sweep_s=0.02))) as c:
        c.post("/runs", json={"config": {"population": 1, "generations": 0}})
        old = c.post("/jobs/claim", json={"worker_id": "slow"}).json()["data"][0]
        new = None
        for _ in range(100):  # the sweeper requeues the expired lease
            data = c.post("/jobs/claim", json={"worker_id": "fast"}).json()["data"]
            if data:
                new = data[0]
                break
            __import__("time").sleep(0.02)
        assert new is not None and new["id"] == old["id"]
        before = snapshot(_db(c))
        late = c.post(
            f"/jobs/{old['id']}/result",
            json={"worker_id": "slow", "lease_token": old["lease_token"], "status": "ok", "fitness": 9.0},
        )
        assert late.status_code == 409 and "no longer holds" in late.json()["detail"]
        after = snapshot(_db(c))
        # the sweeper may expire the fast worker's 50 ms lease meanwhile: what a requeue writes may change
        kept = (0, 1, 2, 3, 4, 5, 7, 8, 13, 15, 17)  # job's columns but status, worker, lease, error, expiries

        def unswept(rows: dict[str, list[tuple]]) -> dict[str, list[tuple]]:
            return rows | {"job": [tuple(r[i] for i in kept) for r in rows["job"]]}

        assert unswept(after) == unswept(before)


def test_repeated_failure_fails_the_individual_with_its_reason(tmp_path, new_db):
    with TestClient(create_app(settings_for(tmp_path, db=new_db(), max_attempts=2))) as c:
        c.post("/runs", json={"config": {"population": 2, "generations": 0, "reevaluate_best": False}})
        for _ in range(2):
            job = c.post("/jobs/claim", json={"worker_id": "w"}).json()["data"][0]
            ack = c.post(
                f"/jobs/{job['id']}/failure",
                json={"worker_id": "w", "lease_token": job["lease_token"], "error": "NaN in kernel"},
            )
            assert ack.status_code == 200
        assert ack.json()["status"] == "failed"
        ind = c.get(f"/individuals/{job['individual_id']}").json()
        assert ind["status"] == "failed" and ind["fitness"] is None and "NaN in kernel" in ind["error"]
        _drain(c, fitness=lambda j: 0.5)
        run = c.get("/runs/1").json()
        assert run["status"] == "done" and run["progress"]["jobs_failed"] == 1
        assert c.get("/runs/1/generations").json()["data"][0]["failed"] == 1
        assert [b["fitness"] for b in c.get("/runs/1/best").json()["data"]] == [0.5]


def test_pause_resume_cancel(client):
    client.post("/runs", json={"config": {"population": 2, "generations": 1}})
    assert client.post("/runs/1/pause").json()["status"] == "paused"
    assert client.post("/jobs/claim", json={"worker_id": "w"}).json()["data"] == []
    assert client.post("/runs/1/pause").status_code == 409
    assert client.post("/runs/1/resume").json()["status"] == "running"
    assert len(client.post("/jobs/claim", json={"worker_id": "w"}).json()["data"]) == 1
    cancelled = client.post("/runs/1/cancel").json()
    assert cancelled["status"] == "cancelled" and cancelled["progress"]["jobs_queued"] == 0
    assert "cancelled" in client.post("/runs/1/resume").json()["detail"]


def test_real_evolution_run_serves_grid_and_vxa_without_importing_numba(tmp_path):
    code = f"""
import sys, warnings
warnings.filterwarnings("ignore")
from fastapi.testclient import TestClient
from server.app import create_app
from server.settings import ServerSettings
from worker.runner import fake_fitness
s = ServerSettings(db={str(tmp_path / "real.sqlite")!r})
with TestClient(create_app(s)) as c:
    cfg = {{"population": 4, "generations": 1, "grid": {{"x": 4, "y": 4, "z": 4}}}}
    r = c.post("/runs", json={{"config": cfg}})
    assert r.status_code == 201, r.text
    while True:
        jobs = c.post("/jobs/claim", json={{"worker_id": "w", "limit": 8}}).json()["data"]
        if not jobs:
            break
        c.post("/jobs/report", json={{"worker_id": "w", "reports": [
            {{"job_id": j["id"], "lease_token": j["lease_token"], "status": "ok",
              "fitness": fake_fitness(j["payload"]["genome"])}} for j in jobs]}})
    assert c.get("/runs/1").json()["status"] == "done"
    best = c.get("/runs/1/best").json()["data"][0]["id"]
    assert len(c.get(f"/individuals/{{best}}").json()["grid"]) == 4
    assert not [m for m in sys.modules if m.split(".")[0] in ("numba", "engine")], "engine imported"
    vxa = c.get(f"/individuals/{{best}}/scene.vxa")
    assert vxa.status_code == 200 and "<VXA" in vxa.text, vxa.text
    assert "numba" not in sys.modules
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_non_loopback_bind_needs_token_or_flag(tmp_path):
    with pytest.raises(ValueError, match="insecure-public"):
        settings_for(tmp_path, host="0.0.0.0").check_bind()
    settings_for(tmp_path, host="0.0.0.0", token=TOKEN).check_bind()
    settings_for(tmp_path, host="0.0.0.0", insecure_public=True).check_bind()
    settings_for(tmp_path, host="::1").check_bind()


def test_restart_runs_a_breed_left_pending_by_a_crash(tmp_path, new_db):
    from server.store import Outcome, Store

    settings = settings_for(tmp_path, db=new_db())
    with TestClient(create_app(settings)) as c:
        c.post("/runs", json={"config": {"population": 3, "generations": 1, "reevaluate_best": False}})
    store = Store.open(settings.database)  # results written, then the server "crashed" before breeding
    token, jobs = store.claim("w", 10, lease_s=60)
    for j in jobs:
        store.complete(j.job.id, "w", token, Outcome("ok", 1.0))
    assert store.get_run(1).generation == 0
    with TestClient(create_app(settings)) as c:
        run = c.get("/runs/1").json()
        assert run["progress"]["generation"] == 1 and run["progress"]["jobs_queued"] == 3
