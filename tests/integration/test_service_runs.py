"""End-to-end: a real uvicorn server and real worker processes on loopback carry runs to the end (the first
three on SQLite and on PostgreSQL, tests/postgres.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

from service_helpers import (
    ROOT,
    TINY,
    TINY_PHYSICS,
    Server,
    assert_each_evaluated_once,
    lineage_table,
    rows,
    start_worker,
    stop_process,
    wait_until,
)


def test_two_workers_carry_a_three_generation_run(tmp_path, cleanup, new_db):
    server = Server(new_db("a")).start()
    cleanup.append(server)
    workers = [start_worker(server.url, tmp_path / f"w{i}.log", batch=1, fake_eval_s=0.1) for i in range(2)]
    cleanup.extend(workers)
    run_id = server.submit(TINY)
    run = server.wait_done(run_id, 90)
    assert run["status"] == "done", run
    gens = rows(server.db, "SELECT DISTINCT generation FROM candidate WHERE run_id = ? ORDER BY 1", run_id)
    assert gens == [(0,), (1,), (2,)]
    assert_each_evaluated_once(server.db, run_id)
    who = rows(server.db, "SELECT DISTINCT worker_id FROM individual WHERE worker_id IS NOT NULL")
    assert len(who) == 2
    assert [stop_process(w) for w in workers] == [0, 0]  # SIGTERM: a clean exit


def test_killed_worker_leases_expire_and_jobs_rerun(tmp_path, cleanup, new_db):
    server = Server(new_db("k"), lease_s=1.5).start()
    cleanup.append(server)
    run_id = server.submit(TINY)
    doomed = start_worker(server.url, tmp_path / "doomed.log", batch=3, fake_eval_s=5.0)
    cleanup.append(doomed)
    wait_until(lambda: server.run(run_id)["progress"]["jobs_leased"] == 3, 30, "the doomed worker's claim")
    held = rows(server.db, "SELECT id FROM job WHERE status = 'leased'")
    os.kill(doomed.pid, signal.SIGKILL)
    doomed.wait(10)
    rescuer = start_worker(server.url, tmp_path / "rescuer.log", batch=3, fake_eval_s=0.02)
    cleanup.append(rescuer)
    run = server.wait_done(run_id, 90)
    assert run["status"] == "done", run
    assert_each_evaluated_once(server.db, run_id)
    for (job_id,) in held:
        assert rows(server.db, "SELECT status, attempts FROM job WHERE id = ?", job_id) == [("done", 2)]
    assert rows(
        server.db, "SELECT count(DISTINCT worker_id) FROM individual WHERE worker_id IS NOT NULL"
    ) == [(1,)]


def test_restarted_server_resumes_the_run(tmp_path, cleanup, new_db):
    db = new_db("r")
    first = Server(db, lease_s=2.0).start()
    cleanup.append(first)
    run_id = first.submit(TINY)
    worker = start_worker(first.url, tmp_path / "w.log", batch=1, fake_eval_s=0.1)
    cleanup.append(worker)
    wait_until(lambda: first.run(run_id)["progress"]["generation"] >= 1, 60, "generation 1")
    first.kill()
    second = Server(db, port=first.port, lease_s=2.0).start()
    cleanup.append(second)
    run = second.wait_done(run_id, 90)
    assert run["status"] == "done", run
    assert run["progress"]["generation"] == 2
    assert_each_evaluated_once(db, run_id)


def test_one_or_three_workers_give_identical_lineage_and_fitness(tmp_path, cleanup):
    """Real physics: one worker evaluating pairs vs three single-threaded workers evaluating singles."""
    tables = []
    for n, batch in ((1, 2), (3, 1)):
        server = Server(tmp_path / f"d{n}.sqlite", lease_s=30).start()
        cleanup.append(server)
        worker = start_worker(server.url, tmp_path / f"d{n}.log", processes=n, batch=batch, fake_eval_s=None)
        cleanup.append(worker)
        run_id = server.submit(TINY_PHYSICS)
        assert server.wait_done(run_id, 150)["status"] == "done"
        tables.append(lineage_table(server.db, run_id))
        stop_process(worker)
        server.stop()
    assert len(tables[0]) > 6
    assert any(row[5] == "ok" and row[6] != 0.0 for row in tables[0])  # real fitnesses, not placeholders
    assert tables[0] == tables[1]


def test_a_stored_result_replays_from_its_payload(tmp_path, cleanup):
    """The run's effective config and the genome reproduce the stored fitness outside the service."""
    server = Server(tmp_path / "p.sqlite", lease_s=30).start()
    cleanup.append(server)
    worker = start_worker(server.url, tmp_path / "p.log", batch=2, fake_eval_s=None)
    cleanup.append(worker)
    run_id = server.submit(TINY_PHYSICS | {"generations": 0})
    assert server.wait_done(run_id, 120)["status"] == "done"
    ((config_json,),) = rows(server.db, "SELECT config_json FROM run WHERE id = ?", run_id)
    genome_json, fitness = rows(
        server.db,
        "SELECT genome_json, fitness FROM individual WHERE status = 'ok' ORDER BY fitness DESC LIMIT 1",
    )[0]
    code = (
        "import json, sys; from evolution.config import load_run_config; "
        "from evolution.evaluate import evaluate_batch; cfg = load_run_config(json.loads(sys.argv[1])); "
        "print(repr(evaluate_batch(cfg, [json.loads(sys.argv[2])])[0].fitness))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, config_json, genome_json],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert float(out.stdout) == fitness


def test_voxevo_up_runs_a_config_to_the_end(tmp_path):
    config = tmp_path / "tiny.yaml"
    config.write_text("population: 4\ngenerations: 1\nseed: 2\ngrid: {x: 4, y: 4, z: 4}\n")
    db = tmp_path / "up.sqlite"
    cmd = [
        sys.executable,
        "-m",
        "voxevo",
        "up",
        str(config),
        "--db",
        str(db),
        "--workers",
        "2",
        "--fake-eval",
        "0.01",
    ]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "run 1: done" in out.stdout and "rank" in out.stdout and str(db.resolve()) in out.stdout
    assert rows(db, "SELECT status FROM run") == [("done",)]
