"""Helpers for the service integration tests: real server and worker processes on loopback, database reads
(an SQLite file, or a PostgreSQL URL from tests/postgres.py)."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx

from server.local import free_port

ROOT = Path(__file__).resolve().parents[2]
TINY = {"population": 6, "generations": 2, "grid": {"x": 4, "y": 4, "z": 4}, "seed": 3}
# The same with real physics kept short: 0.3 s of simulated time per robot.
TINY_PHYSICS = TINY | {"task": {"sim_time": 0.3, "settle_time": 0.1}}


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), **extra)
    env.pop("VOXEVO_TOKEN", None)
    return env


class Server:
    """`voxevo serve` in a subprocess on a free loopback port."""

    def __init__(
        self, db: Path | str, port: int | None = None, lease_s: float = 5.0, log: Path | None = None
    ) -> None:
        self.db = db
        self.port = port or free_port()
        self.lease_s = lease_s
        if log is None and isinstance(db, str):  # a PostgreSQL URL: the log goes to a folder of its own
            log = Path(tempfile.mkdtemp(prefix="voxevo-server-")) / f"server{self.port}.log"
        self.log = log or Path(db).with_suffix(f".server{self.port}.log")
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> Server:
        cmd = [
            sys.executable,
            "-m",
            "voxevo",
            "serve",
            "--db",
            str(self.db),
            "--port",
            str(self.port),
            "--lease-s",
            str(self.lease_s),
        ]
        with self.log.open("a") as out:
            self.proc = subprocess.Popen(
                cmd, cwd=ROOT, env=_env(VOXEVO_SWEEP_S="0.2"), stdout=out, stderr=out
            )
        wait_until(self._healthy, 30, "server start")
        return self

    def _healthy(self) -> bool:
        try:
            return httpx.get(self.url + "/health", timeout=1.0).status_code == 200
        except httpx.HTTPError:
            return False

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()

    def submit(self, config: dict[str, Any]) -> int:
        answer = httpx.post(self.url + "/runs", json={"config": config}, timeout=60.0)
        assert answer.status_code == 201, answer.text
        return answer.json()["id"]

    def run(self, run_id: int) -> dict[str, Any]:
        return httpx.get(f"{self.url}/runs/{run_id}", timeout=10.0).json()

    def wait_done(self, run_id: int, timeout_s: float) -> dict[str, Any]:
        wait_until(lambda: self.run(run_id)["status"] != "running", timeout_s, f"run {run_id} to end")
        return self.run(run_id)


def start_worker(
    url: str, log: Path, processes: int = 1, batch: int = 2, fake_eval_s: float | None = 0.05
) -> subprocess.Popen:
    """`voxevo worker` in a subprocess, physics-free unless `fake_eval_s` is None."""
    cmd = [
        sys.executable,
        "-m",
        "voxevo",
        "worker",
        "--server",
        url,
        "--processes",
        str(processes),
        "--batch",
        str(batch),
    ]
    if fake_eval_s is not None:
        cmd += ["--fake-eval", str(fake_eval_s)]
    with log.open("a") as out:
        return subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=out, stderr=out)


def stop_process(proc: subprocess.Popen, timeout_s: float = 20.0) -> int:
    """SIGTERM a process and wait (kill it when it hangs); returns its exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def wait_until(predicate: Callable[[], Any], timeout_s: float, what: str, every_s: float = 0.1) -> Any:
    """Poll until `predicate()` is truthy; fail the test after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(every_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def rows(db: Path | str, sql: str, *params: Any) -> list[tuple]:
    """Read rows straight from the database (`?` parameters, on either store)."""
    if isinstance(db, str):
        import psycopg

        with psycopg.connect(db, autocommit=True) as pg_conn:
            return [tuple(r) for r in pg_conn.execute(sql.replace("?", "%s"), params).fetchall()]
    conn = sqlite3.connect(db)
    try:
        return conn.execute(sql, params).fetchall()
    finally:
        conn.close()


def done_jobs(db: Path | str) -> int:
    """Jobs done so far; 0 while the database or its tables are not there yet (a server starting up
    creates the file before its migration has made the tables)."""
    if isinstance(db, Path) and not db.exists():
        return 0
    try:
        return rows(db, "SELECT count(*) FROM job WHERE status = 'done'")[0][0]
    except Exception as exc:  # sqlite3's "no such table", psycopg's UndefinedTable
        if "no such table" in str(exc) or "does not exist" in str(exc):
            return 0
        raise


def lineage_table(db: Path | str, run_id: int) -> list[tuple]:
    """What must not depend on the workers: ids, births, parents, variations, genomes, results."""
    return rows(
        db,
        "SELECT local_id, born, parent_ids_json, variation, genome_json, status, fitness, "
        "fitness_half, fragile FROM individual WHERE run_id = ? ORDER BY local_id",
        run_id,
    )


def archive_table(db: Path | str, run_id: int) -> list[tuple]:
    """Every stored MAP-Elites archive of a run: (generation, cell, elite's local id, its fitness and
    measured body), by generation and cell."""
    return rows(
        db,
        "SELECT c.generation, c.cell, i.local_id, i.fitness, i.body_json FROM candidate c "
        "JOIN individual i ON i.id = c.individual_id WHERE c.run_id = ? AND c.cell IS NOT NULL "
        "ORDER BY c.generation, c.cell",
        run_id,
    )


def assert_each_evaluated_once(db: Path | str, run_id: int) -> None:
    """Every individual has a result; each simulated one by exactly one finished job, none twice."""
    pending = rows(db, "SELECT count(*) FROM individual WHERE run_id = ? AND status = 'pending'", run_id)
    assert pending == [(0,)]
    per_individual = rows(
        db,
        "SELECT individual_id, count(*), sum(CASE WHEN status = 'done' THEN 1 ELSE 0 END) FROM job "
        "WHERE run_id = ? AND kind = 'evaluate' GROUP BY individual_id",
        run_id,
    )
    assert per_individual and all(n == 1 and done == 1 for _, n, done in per_individual)
    simulated = rows(db, "SELECT count(*) FROM individual WHERE run_id = ? AND reused_from IS NULL", run_id)
    assert simulated == [(len(per_individual),)]
