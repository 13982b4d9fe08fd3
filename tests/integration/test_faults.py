"""Fault injection: workers killed -9 and servers killed and restarted, aimed and at (seeded) random,
and a MAP-Elites run paused, killed and resumed.

The aimed faults run on SQLite and on PostgreSQL (tests/postgres.py). Whatever the faults, the database
must end with every individual evaluated exactly once (none lost to "failed", none evaluated twice) and
the same lineage as a clean run of the same config (for MAP-Elites, the same archives too).
"""

from __future__ import annotations

import os
import random
import signal
import time

import httpx
import pytest
from service_helpers import (
    Server,
    archive_table,
    assert_each_evaluated_once,
    lineage_table,
    rows,
    start_worker,
    stop_process,
    wait_until,
)

CONFIG = {"population": 6, "generations": 3, "grid": {"x": 4, "y": 4, "z": 4}, "seed": 5}
# MAP-Elites on the same lattice: 5 mutants and 2 newcomers a generation, a 6 x 5 archive
ELITES = CONFIG | {"algorithm": "map_elites", "population": 5, "newcomers": 2, "generations": 6,
                   "map_elites": {"descriptors": ["fill", "muscle_fraction"], "bins": [6, 5]}}
LEASE_S = 1.0


def _clean_lineage(tmp_path, cleanup, config: dict) -> list[tuple]:
    server = Server(tmp_path / "clean.sqlite", lease_s=30).start()
    cleanup.append(server)
    worker = start_worker(server.url, tmp_path / "clean.log", batch=2, fake_eval_s=0.01)
    cleanup.append(worker)
    run_id = server.submit(config)
    assert server.wait_done(run_id, 120)["status"] == "done"
    stop_process(worker)
    server.stop()
    return lineage_table(server.db, run_id)


def _generation(server: Server, run_id: int) -> int:
    return server.run(run_id)["progress"]["generation"]


def _assert_nothing_lost(db, run_id: int, clean: list[tuple]) -> None:
    assert rows(db, "SELECT status FROM run WHERE id = ?", run_id) == [("done",)]
    failed = rows(db, "SELECT count(*) FROM individual WHERE run_id = ? AND status = 'failed'", run_id)
    assert failed == [(0,)]
    assert rows(db, "SELECT count(*) FROM job WHERE run_id = ? AND status != 'done'", run_id) == [(0,)]
    assert_each_evaluated_once(db, run_id)
    assert lineage_table(db, run_id) == clean


def _holder(db, job_id: int) -> str | None:
    found = rows(db, "SELECT worker_id FROM job WHERE id = ? AND status = 'leased'", job_id)
    return found[0][0] if found else None


def _held_by(db, pid: int) -> list[int]:
    """The ids of the jobs leased to the worker process `pid` (worker ids end in -PID)."""
    leased = rows(db, "SELECT id, worker_id FROM job WHERE status = 'leased' ORDER BY id")
    return [job_id for job_id, worker in leased if (worker or "").endswith(f"-{pid}")]


def test_the_same_job_killed_with_three_workers_is_still_evaluated(tmp_path, cleanup, new_db):
    clean = _clean_lineage(tmp_path, cleanup, CONFIG)
    server = Server(new_db("kill"), lease_s=LEASE_S).start()
    cleanup.append(server)
    run_id = server.submit(CONFIG)
    first = None  # the job first in line (the costliest); it stays first after each expiry
    for n in range(3):  # each worker takes that job and is killed while evaluating it
        doomed = start_worker(server.url, tmp_path / f"doomed{n}.log", batch=1, fake_eval_s=60)
        cleanup.append(doomed)
        held = wait_until(lambda d=doomed: _held_by(server.db, d.pid), 30, "the claim")
        assert first is None or held == [first]
        first = held[0]
        os.kill(doomed.pid, signal.SIGKILL)
        doomed.wait(10)
        wait_until(lambda j=first: _holder(server.db, j) is None, 10, "the lease to run out")
    rescuer = start_worker(server.url, tmp_path / "rescuer.log", batch=2, fake_eval_s=0.01)
    cleanup.append(rescuer)
    assert server.wait_done(run_id, 120)["status"] == "done"
    assert rows(server.db, "SELECT status, attempts, expiries, failures FROM job WHERE id = ?", first) == [
        ("done", 4, 3, 0)
    ]
    _assert_nothing_lost(server.db, run_id, clean)


def test_three_server_outages_longer_than_the_lease_cost_no_evaluation(tmp_path, cleanup, new_db):
    clean = _clean_lineage(tmp_path, cleanup, CONFIG)
    db = new_db("outage")
    server = Server(db, lease_s=LEASE_S).start()
    cleanup.append(server)
    run_id = server.submit(CONFIG)
    slow = start_worker(server.url, tmp_path / "slow.log", batch=6, fake_eval_s=3.0)  # <= 18 s batch
    cleanup.append(slow)
    count = "SELECT count(*) FROM job WHERE status = ?"
    wait_until(
        lambda: rows(db, count, "queued") == [(0,)] and rows(db, count, "leased") != [(0,)],
        30,
        "the claim of generation 0",
    )
    held = rows(db, "SELECT id FROM job WHERE status = 'leased'")
    for _ in range(3):
        server.kill()
        time.sleep(2 * LEASE_S)  # down longer than the lease: every lease runs out meanwhile
        server = Server(db, port=server.port, lease_s=LEASE_S).start()
        cleanup.append(server)
        time.sleep(0.5)
    assert stop_process(slow, timeout_s=60) == 0  # it finishes its batch and reports it
    generation0 = [rows(db, "SELECT attempts, expiries, status FROM job WHERE id = ?", i)[0] for (i,) in held]
    assert generation0 == [(1, 0, "done")] * len(held)  # computed once each, in spite of the outages
    fast = start_worker(server.url, tmp_path / "fast.log", batch=2, fake_eval_s=0.01)
    cleanup.append(fast)
    assert server.wait_done(run_id, 120)["status"] == "done"
    _assert_nothing_lost(db, run_id, clean)


def test_a_map_elites_run_paused_killed_and_resumed_loses_nothing(tmp_path, cleanup):
    """A worker killed -9 holding leases, the run paused, the server killed while it is paused: after a
    restart the stored archive is served as it was, and once resumed the run ends with the lineage and
    every generation's archive of an uninterrupted run."""
    clean = _clean_lineage(tmp_path, cleanup, ELITES)
    clean_archives = archive_table(tmp_path / "clean.sqlite", 1)
    assert {g for g, *_ in clean_archives} == set(range(ELITES["generations"] + 1))
    db = tmp_path / "elites.sqlite"
    server = Server(db, lease_s=LEASE_S).start()
    cleanup.append(server)
    run_id = server.submit(ELITES)
    steady = start_worker(server.url, tmp_path / "steady.log", batch=2, fake_eval_s=0.1)
    cleanup.append(steady)
    wait_until(lambda: _generation(server, run_id) >= 2, 60, "generation 2")
    assert stop_process(steady) == 0  # it reports its batch and leaves
    doomed = start_worker(server.url, tmp_path / "doomed.log", batch=3, fake_eval_s=60)
    cleanup.append(doomed)
    held = wait_until(lambda: _held_by(db, doomed.pid), 30, "the doomed worker's claim")
    paused = httpx.post(f"{server.url}/runs/{run_id}/pause", timeout=10.0).json()
    assert paused["status"] == "paused"
    os.kill(doomed.pid, signal.SIGKILL)  # dies holding its leases
    doomed.wait(10)
    stored = archive_table(db, run_id)
    server.kill()  # and the server, while the run is paused
    server = Server(db, port=server.port, lease_s=LEASE_S).start()
    cleanup.append(server)
    assert server.run(run_id)["status"] == "paused"
    last = max(g for g, *_ in stored)
    served = httpx.get(f"{server.url}/runs/{run_id}/archive", timeout=10.0).json()
    assert served["generation"] == last
    assert [(c["cell"], c["local_id"], c["fitness"]) for c in served["data"]] == [
        (cell, local, fitness) for g, cell, local, fitness, _ in clean_archives if g == last]
    assert stored == [row for row in clean_archives if row[0] <= last]  # nothing stored differs so far
    wait_until(lambda: all(_holder(db, j) is None for j in held), 10, "the dead worker's leases to run out")
    assert httpx.post(f"{server.url}/runs/{run_id}/resume", timeout=10.0).json()["status"] == "running"
    rescuer = start_worker(server.url, tmp_path / "rescuer.log", batch=2, fake_eval_s=0.01)
    cleanup.append(rescuer)
    assert server.wait_done(run_id, 120)["status"] == "done"
    _assert_nothing_lost(db, run_id, clean)
    assert archive_table(db, run_id) == clean_archives


@pytest.mark.slow
def test_random_worker_kills_and_server_outages_lose_nothing(tmp_path, cleanup):
    config = CONFIG | {"generations": 8, "seed": 11}
    clean = _clean_lineage(tmp_path, cleanup, config)
    rng = random.Random(2024)
    db = tmp_path / "random.sqlite"
    server = Server(db, lease_s=LEASE_S).start()
    cleanup.append(server)
    run_id = server.submit(config)
    workers = []

    def hire() -> None:
        log = tmp_path / f"w{len(workers)}.log"
        w = start_worker(server.url, log, batch=rng.choice((1, 2, 3)), fake_eval_s=0.3)
        workers.append(w)
        cleanup.append(w)

    hire()
    hire()
    faults = {"worker": 0, "server": 0}
    deadline = time.monotonic() + 240
    while server.run(run_id)["status"] == "running" and time.monotonic() < deadline:
        time.sleep(rng.uniform(0.5, 3.0))
        if rng.random() < 0.6:
            victim = rng.choice([w for w in workers if w.poll() is None])
            os.kill(victim.pid, signal.SIGKILL)
            victim.wait(10)
            faults["worker"] += 1
            hire()
        else:
            server.kill()
            time.sleep(rng.uniform(0.2, 2.5) * LEASE_S)
            server = Server(db, port=server.port, lease_s=LEASE_S).start()
            cleanup.append(server)
            faults["server"] += 1
    assert server.wait_done(run_id, 120)["status"] == "done"
    assert faults["worker"] >= 3 and faults["server"] >= 2, faults
    _assert_nothing_lost(db, run_id, clean)
