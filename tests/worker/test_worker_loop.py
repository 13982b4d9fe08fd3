"""The worker loop against an in-process server: heartbeats keep slow leases, SIGTERM-style stop releases."""

from __future__ import annotations

import threading
import time

import httpx
import pytest

from server.local import LocalServer
from worker.main import WorkerLoop, WorkerOptions
from worker.runner import fake_evaluator


@pytest.fixture
def server(tmp_path):
    s = LocalServer(tmp_path / "w.sqlite", evolution="server.noop_evolution", lease_s=0.6, sweep_s=0.1)
    s.start()
    yield s
    s.stop()


def _submit(url: str, population: int) -> None:
    body = {"config": {"population": population, "generations": 0, "reevaluate_best": False}}
    assert httpx.post(url + "/runs", json=body).status_code == 201


def test_heartbeats_keep_a_slow_batch_leased(server):
    _submit(server.url, 2)
    loop = WorkerLoop(WorkerOptions(server.url, batch=2, max_batches=1), evaluator=fake_evaluator(0.6))
    assert loop.run() == 1  # 1.2 s of work on a 0.6 s lease: only heartbeats keep it
    run = httpx.get(server.url + "/runs/1").json()
    assert run["status"] == "done" and run["progress"]["evaluations_done"] == 2
    jobs = httpx.get(server.url + "/runs/1").json()["progress"]
    assert jobs["jobs_failed"] == 0


def test_stop_finishes_the_batch_in_hand_then_releases_what_was_not_started(server):
    _submit(server.url, 4)
    stop = threading.Event()
    fake = fake_evaluator()

    def stopping(config, genomes, dt_scale):
        stop.set()  # SIGTERM arrives while evaluating
        return fake(config, genomes, dt_scale)

    loop = WorkerLoop(WorkerOptions(server.url, batch=2), evaluator=stopping, stop=stop)
    assert loop.run() == 1
    progress = httpx.get(server.url + "/runs/1").json()["progress"]
    assert (progress["evaluations_done"], progress["jobs_leased"], progress["jobs_queued"]) == (2, 0, 2)
    claimed, _ = WorkerLoop(WorkerOptions(server.url, batch=2))._claim()
    late = WorkerLoop(WorkerOptions(server.url, batch=2), stop=threading.Event())
    late.stop.set()
    late._work(claimed, 0.6)  # stopped between claim and evaluation: released, not left to expire
    progress = httpx.get(server.url + "/runs/1").json()["progress"]
    assert (progress["jobs_leased"], progress["jobs_queued"]) == (0, 2)


def test_client_backs_off_while_the_server_is_unreachable(tmp_path):
    from server.local import free_port
    from worker.client import ServiceClient, ServiceError

    client = ServiceClient(f"http://127.0.0.1:{free_port()}", timeout_s=0.5)
    start = time.monotonic()
    with pytest.raises(ServiceError, match="ConnectError"):
        client.request("GET", "/health", retry_for_s=1.0)
    assert 0.5 < time.monotonic() - start < 5.0


def test_a_worker_that_cannot_reach_the_server_says_so_once_not_per_try(tmp_path, caplog):
    import logging

    from server.local import free_port
    from worker.client import ServiceClient, ServiceError

    caplog.set_level(logging.INFO)
    client = ServiceClient(f"http://127.0.0.1:{free_port()}", timeout_s=0.2)
    with pytest.raises(ServiceError, match="ConnectError"):
        client.request("GET", "/health", retry_for_s=2.5)  # four or five tries, backing off from 0.1 s
    said = [r.getMessage() for r in caplog.records if "server unavailable" in r.getMessage()]
    assert len(said) == 1 and "ConnectError" in said[0] and "then with back-off" in said[0], said
    client.close()


def test_an_idle_worker_says_so_once_then_keeps_quiet_until_work_arrives(caplog):
    import logging

    loop = WorkerLoop(WorkerOptions("http://127.0.0.1:9", progress_every_s=1.0), evaluator=fake_evaluator(0.0))
    caplog.set_level(logging.INFO, logger="voxevo.worker")

    def tick(evaluated: int) -> list[str]:
        loop.evaluated = evaluated
        loop._progress_at -= 2.0  # as if two seconds had passed
        caplog.clear()
        loop._progress()
        return [r.getMessage() for r in caplog.records]

    assert tick(3)[0].startswith("3 evaluations done")
    idle = tick(3)
    assert len(idle) == 1 and idle[0].startswith("idle: no jobs for 2 s (3 evaluations done")
    assert tick(3) == [] and tick(3) == []  # quiet while nothing happens
    assert tick(5)[0].startswith("5 evaluations done")  # work again: the usual line
    assert tick(5)[0].startswith("idle:")  # and idle again says so once more
    loop.client.close()
