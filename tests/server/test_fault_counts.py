"""Infrastructure faults never cost an evaluation: expiries vs reported failures, restart grace,
repeated reports, and breeding that does not block the queue; on SQLite and PostgreSQL (tests/postgres.py)."""

from __future__ import annotations

import sqlite3
import threading
import time

import pytest
from fastapi.testclient import TestClient
from server_helpers import settings_for

from evolution.population import Individual
from server.app import create_app
from server.db import BUSY_TIMEOUT_S, MIGRATIONS, connect, migrate, migration_files
from server.orchestrator import Orchestrator
from server.store import SILENT_WORKERS_TO_FAIL, LeaseRef, NewIndividual, Outcome, Store


def _run_with_jobs(store: Store, n: int, max_attempts: int = 3) -> int:
    individuals = [NewIndividual(Individual(i, {"w": [i]}, (), "random", 0, 0)) for i in range(n)]
    return store.create_run("t", {"seed": 1}, 1, 0, individuals, max_attempts)


def _expire(store: Store, worker: str, limit: int = 1) -> list[int]:
    _, jobs = store.claim(worker, limit, lease_s=0.01)
    time.sleep(0.03)
    store.requeue_expired()
    return [j.job.id for j in jobs]


def test_dead_workers_fail_a_job_only_when_many_different_ones_died_of_it(store):
    _run_with_jobs(store, 1, max_attempts=2)
    for i in range(SILENT_WORKERS_TO_FAIL - 1):  # each worker dies holding it and is never heard of again
        (job_id,) = _expire(store, f"dead-{i}")
        assert store.get_job(job_id).status == "queued"
    (job_id,) = _expire(store, "dead-last")
    job = store.get_job(job_id)
    assert (job.status, job.expiries, job.failures) == ("failed", SILENT_WORKERS_TO_FAIL, 0)
    assert f"{SILENT_WORKERS_TO_FAIL} different workers" in job.error and "dead-last" in job.error
    ind = store.get_individual(job.individual_id)
    assert ind.status == "failed" and ind.fitness is None and "kill the process" in ind.error


def test_a_worker_that_claims_again_was_alive_and_its_expiries_stop_counting(store):
    _run_with_jobs(store, 2)
    for i in range(SILENT_WORKERS_TO_FAIL + 2):
        worker = f"slow-{i % 2}"  # two live workers that keep losing the lease (a bad network, say)
        _expire(store, worker)
    jobs = [store.get_job(i) for i in (1, 2)]
    assert all(j.status == "queued" for j in jobs)
    assert sum(j.expiries for j in jobs) == SILENT_WORKERS_TO_FAIL + 2


def test_a_suspect_job_is_claimed_alone_and_its_batch_mates_go_on_together(store):
    _run_with_jobs(store, 4)
    assert _expire(store, "crashed", limit=4) == [1, 2, 3, 4]  # a whole batch died with its worker
    batches = []
    while True:
        token, jobs = store.claim("rescuer", 4, lease_s=60)
        if not jobs:
            break
        batches.append([j.job.id for j in jobs])
        for j in jobs:
            store.complete(j.job.id, "rescuer", token, Outcome("ok", 1.0))
    assert batches == [[1], [2], [3], [4]]  # suspects, one at a time: a poison genome kills no mates
    _run_with_jobs(store, 3)
    token, jobs = store.claim("rescuer", 4, lease_s=60)
    assert len(jobs) == 3  # clean jobs are still batched


def test_reported_failures_count_to_max_attempts_and_expiries_do_not(store):
    _run_with_jobs(store, 1, max_attempts=2)
    _expire(store, "dead-a")
    token, jobs = store.claim("w", 1, lease_s=60)
    store.fail(jobs[0].job.id, "w", token, "engine exploded")
    _expire(store, "dead-b")
    job = store.get_job(jobs[0].job.id)
    assert (job.status, job.failures, job.expiries) == ("queued", 1, 2)
    token, jobs = store.claim("w", 1, lease_s=60)
    store.fail(jobs[0].job.id, "w", token, "engine exploded again")
    job = store.get_job(jobs[0].job.id)
    assert (job.status, job.failures, job.attempts) == ("failed", 2, 4)
    assert "failed after 2 failed attempts: engine exploded again" == job.error


def test_restart_grace_keeps_the_leases_of_a_worker_that_kept_working(tmp_path, new_db):
    # a 2 s lease: a server starting on a loaded machine (PostgreSQL beside it) may take a second
    settings = settings_for(tmp_path, db=new_db(), lease_s=2.0, sweep_s=0.05)
    with TestClient(create_app(settings)) as c:
        c.post("/runs", json={"config": {"population": 2, "generations": 0, "reevaluate_best": False}})
        jobs = c.post("/jobs/claim", json={"worker_id": "w", "limit": 2}).json()["data"]
    time.sleep(2.5)  # the server is down longer than the lease; the worker keeps evaluating
    refs = [{"job_id": j["id"], "lease_token": j["lease_token"]} for j in jobs]
    db = Store.open(settings.database)
    assert all(db.get_job(r["job_id"]).lease_until < time.time() for r in refs)  # both ran out
    started = time.monotonic()
    with TestClient(create_app(settings)) as c:
        while db.get_job(refs[1]["job_id"]).status == "leased":  # the holder heartbeats only job 1
            beat = c.post("/jobs/heartbeat", json={"worker_id": "w", "leases": refs[:1]}).json()
            assert beat["lost"] == []
            assert time.monotonic() - started < 10
            time.sleep(0.1)
        grace = time.monotonic() - started
        report = {**refs[0], "status": "ok", "fitness": 1.0}
        answer = c.post("/jobs/report", json={"worker_id": "w", "reports": [report]}).json()
        assert answer["data"][0]["accepted"]
    assert grace >= 1.9  # job 2 waited out a whole lease period after the restart
    kept, expired = db.get_job(refs[0]["job_id"]), db.get_job(refs[1]["job_id"])
    assert (kept.status, kept.expiries, kept.attempts) == ("done", 0, 1)
    assert (expired.status, expired.expiries, expired.failures) == ("queued", 1, 0)


def test_a_repeated_report_is_accepted_once_and_a_crossing_heartbeat_is_no_loss(store):
    _run_with_jobs(store, 2)
    token, jobs = store.claim("w", 2, lease_s=60)
    items = [(LeaseRef(j.job.id, token), Outcome("ok", 1.5)) for j in jobs]
    first = store.report_many("w", items)
    again = store.report_many("w", items)  # the answer was lost and the worker retried
    assert [refusal for _, refusal, _ in first + again] == [None] * 4
    assert store.progress(1).individuals == {"ok": 2}
    assert store.heartbeat("w", [LeaseRef(j.job.id, token) for j in jobs], 60) == [1, 2]
    assert store.heartbeat("w", [LeaseRef(1, "other-token")], 60) == []
    assert store.complete(1, "w", token, Outcome("ok", 9.0)).status == "done"
    assert store.get_individual(1).fitness == 1.5  # the retry wrote nothing


def test_breeding_does_not_block_claims_and_reports(tmp_path, new_db):
    settings = settings_for(tmp_path, db=new_db())
    orch = Orchestrator(settings)
    store = Store.open(settings.database)
    config = {"population": 4, "generations": 1, "reevaluate_best": False}
    slow_run = orch.create_run(store, orch.validate(config))
    other_run = orch.create_run(store, orch.validate(config))
    token, jobs = store.claim("w", 4, lease_s=60)
    assert {j.job.run_id for j in jobs} == {slow_run}
    for j in jobs:
        store.complete(j.job.id, "w", token, Outcome("ok", 0.5))
    breeding = threading.Event()
    real = orch._breed

    def slow_breed(inp):
        breeding.set()
        time.sleep(2.0)  # a long breed (newcomers: 1500 took 36 s)
        return real(inp)

    orch._breed = slow_breed
    breeder = threading.Thread(target=orch.advance, args=(Store(connect(settings.database)), slow_run))
    breeder.start()
    assert breeding.wait(10)
    other = Store(connect(settings.database))
    start = time.monotonic()
    token, claimed = other.claim("w2", 4, lease_s=60)
    for j in claimed:
        other.complete(j.job.id, "w2", token, Outcome("ok", 0.25))
    orch.advance(other, slow_run)  # a racing result: returns at once, the breeding thread has the run
    waited = time.monotonic() - start
    assert [j.job.run_id for j in claimed] == [other_run] * 4 and waited < 1.0, waited
    assert breeder.is_alive()
    breeder.join(30)
    run = store.get_run(slow_run)
    assert run.generation == 1 and len(store.candidates(slow_run, 1)) == 8  # bred once: 4 kept + 4 new
    assert store.progress(other_run).individuals == {"ok": 4}


def test_a_breed_that_lost_the_race_writes_nothing(tmp_path, new_db):
    settings = settings_for(tmp_path, db=new_db())
    orch = Orchestrator(settings)
    store = Store.open(settings.database)
    run_id = orch.create_run(store, orch.validate({"population": 3, "generations": 2}))
    token, jobs = store.claim("w", 3, lease_s=60)
    for j in jobs:
        store.complete(j.job.id, "w", token, Outcome("ok", 0.5))
    winner = Store(connect(settings.database))

    def breed_late(inp):
        assert winner.breed(run_id, orch._breed, 3)  # another breeder writes the generation first
        return orch._breed(inp)

    assert store.breed(run_id, breed_late, 3) is False
    assert store.get_run(run_id).generation == 1
    assert len(store.candidates(run_id, 1)) == 6


def test_connections_wait_for_the_write_lock_instead_of_failing(tmp_path):
    path = tmp_path / "b.sqlite"
    conn = connect(path)
    assert conn.execute("PRAGMA busy_timeout").fetchone()[0] == int(BUSY_TIMEOUT_S * 1000)
    migrate(conn)
    holder = connect(path)
    holder.execute("BEGIN IMMEDIATE")
    threading.Timer(0.5, lambda: holder.execute("COMMIT")).start()
    start = time.monotonic()
    Store(conn).grant_grace(1.0)  # waits for the lock, then writes
    assert 0.4 < time.monotonic() - start < BUSY_TIMEOUT_S


def test_migration_0003_keeps_a_0002_database_and_starts_its_counts_at_zero(tmp_path):
    path = tmp_path / "old.sqlite"
    conn = connect(path)
    for number, sql in migration_files():
        if number <= 2:
            conn.executescript(sql)
    conn.execute("PRAGMA user_version = 2")
    conn.execute(
        "INSERT INTO run (config_json, seed, generations, created_at, updated_at) VALUES ('{}', 1, 1, 0, 0)"
    )
    conn.execute(
        "INSERT INTO individual (run_id, local_id, born, genome_json, created_at) VALUES (1, 0, 0, '{}', 0)"
    )
    conn.execute(
        "INSERT INTO job (run_id, individual_id, kind, status, attempts, created_at, updated_at) "
        "VALUES (1, 1, 'evaluate', 'queued', 2, 0, 0)"
    )
    assert (MIGRATIONS / "0003_fault_counts.sql").is_file()
    assert migrate(conn) == migration_files()[-1][0]
    row = conn.execute("SELECT status, attempts, failures, expiries FROM job").fetchone()
    assert tuple(row) == ("queued", 2, 0, 0)
    conn.close()
    store = Store.open(path)
    _, jobs = store.claim("w", 1, lease_s=60)
    assert jobs[0].job.attempts == 3 and jobs[0].job.failures == 0
    with pytest.raises(sqlite3.IntegrityError):  # an expiry row needs its job
        store.conn.execute("INSERT INTO lease_expiry (job_id, worker_id, expired_at) VALUES (99, 'x', 0)")
