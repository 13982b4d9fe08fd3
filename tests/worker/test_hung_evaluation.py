"""A hung evaluation ends at its wall-time limit from the body's cost: the job fails naming the limit, the
worker restarts its evaluator process, the batch's other jobs keep their results (issue 25, item 6)."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from functools import partial

import httpx
import pytest
from fastapi.testclient import TestClient
from hang_helpers import hanging_on

from server.app import create_app
from server.local import LocalServer
from server.settings import ServerSettings
from server.store import Store
from worker.evaluator import WallLimit, task_cost
from worker.main import WorkerLoop, WorkerOptions
from worker.runner import Task


@pytest.fixture
def server(tmp_path):
    s = LocalServer(tmp_path / "w.sqlite", evolution="server.noop_evolution", lease_s=0.6, sweep_s=0.1,
                    max_attempts=1)
    s.start()
    yield s
    s.stop()


def _run(url: str, population: int) -> list[dict]:
    body = {"config": {"population": population, "generations": 0, "reevaluate_best": False}}
    assert httpx.post(url + "/runs", json=body).status_code == 201
    return [httpx.get(f"{url}/individuals/{i}").json() for i in range(1, population + 1)]


def test_a_hung_evaluation_fails_at_its_limit_and_the_evaluator_is_restarted(server, tmp_path):
    individuals = _run(server.url, 4)
    marker = tmp_path / "marker.json"
    marker.write_text(json.dumps({"hang": [individuals[0]["genome"]], "crash": [individuals[3]["genome"]]}))
    options = WorkerOptions(server.url, batch=4, max_batches=1, eval_base_s=1.0)
    loop = WorkerLoop(options, factory=partial(hanging_on, str(marker)))
    start = time.monotonic()
    assert loop.run() == 1
    assert time.monotonic() - start < 60  # the hang lasts for ever: the limit ended it
    # halves: [1, 2, 3, 4] died (4 ends its child first), [1, 2] overran, 1 overran alone, [3, 4] died,
    # 4 died alone
    assert loop.evaluations.restarts == 5
    hung, crashed = (httpx.get(f"{server.url}/individuals/{i['id']}").json() for i in individuals[::3])
    assert hung["status"] == "failed"
    assert "overran its wall-time limit of 1 s (1 s plus 0 estimated voxel-steps" in hung["error"]
    assert "the evaluator process was restarted" in hung["error"]
    assert crashed["status"] == "failed" and "the evaluator process died (exit code 3)" in crashed["error"]
    for other in individuals[1:3]:
        assert httpx.get(f"{server.url}/individuals/{other['id']}").json()["status"] == "ok"
    progress = httpx.get(server.url + "/runs/1").json()["progress"]
    assert (progress["jobs_leased"], progress["evaluations_done"]) == (0, 4)  # no lease kept


def test_a_jobs_limit_grows_with_its_bodys_cost(tmp_path):
    settings = ServerSettings(db=tmp_path / "real.sqlite", evolution="evolution", max_claim_wait_s=0.0)
    config = {"population": 2, "generations": 0, "reevaluate_best": False, "grid": {"x": 4, "y": 4, "z": 4}}
    with TestClient(create_app(settings)) as c:
        assert c.post("/runs", json={"config": config}).status_code == 201
        jobs = c.post("/jobs/claim", json={"worker_id": "w", "limit": 2}).json()["data"]
    store = Store.open(settings.db)
    try:
        stored = [store.get_job(j["id"]).cost for j in jobs]  # the individuals' cost, from breeding
    finally:
        store.close()
    assert [j["payload"]["cost"] for j in jobs] == stored and min(stored) > 0  # the server sends it
    tasks = [Task.from_json(j) for j in jobs]
    unsent = [replace(t, cost=None) for t in tasks]  # an older server's payload: the worker estimates it
    assert [task_cost(t) for t in unsent] == pytest.approx(stored)
    limit = WallLimit(base_s=10.0, floor=1e6)
    assert limit.of(tasks) == pytest.approx((10.0 + sum(stored) / 1e6, sum(stored)))
    sent = Task(1, "t", {"population": 2}, {"w": [0.0]}, cost=3e6)
    assert limit.of([sent]) == pytest.approx((13.0, 3e6))  # the server's cost, when sent, is used
    half = Task(1, "t", {"population": 2}, {"w": [0.0]}, dt_scale=0.5, cost=3e6)
    assert limit.of([half])[1] == pytest.approx(6e6)  # a half step takes twice the steps
    assert limit.of([Task(1, "t", {"population": 2}, {"w": [0.0]})]) == (10.0, 0.0)  # unknown: the base
