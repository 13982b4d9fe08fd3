"""A full database (its disk, or its size limit) answers JSON 503s with Retry-After, logs once per change,
loses no worker's results and recovers when room returns (issue 25, item 1).

The disk is filled for real: a 3 MiB tmpfs mounted for the test, filled by a file until the kernel says
ENOSPC. Where mounting is not allowed (no CAP_SYS_ADMIN), the same test fills the database's own limit
(`max_db_mb`, SQLite's max_page_count), which SQLite refuses with the same SQLITE_FULL.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import sqlite3
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import httpx
import pytest

from server.local import LocalServer
from worker.client import MAX_RETRY_AFTER_S, ServiceClient, ServiceError
from worker.main import WorkerLoop, WorkerOptions
from worker.runner import fake_evaluator, fake_fitness

LEASE_S = 1.0
BIG_MB = 64.0  # the database's limit while it has room (limit mode)


class Room:
    """Where the database lives, and how to fill and free its room for real."""

    def __init__(self, folder: Path, mode: str) -> None:
        self.folder = folder
        self.mode = mode
        self.db = folder / "voxevo.sqlite"
        self.server: LocalServer | None = None

    @property
    def settings(self) -> dict:
        """The server settings this room needs."""
        return {"max_db_mb": BIG_MB} if self.mode == "limit" else {}

    def fill(self) -> None:
        """Leave the database no room: a file takes every free block, or the limit drops to its size."""
        if self.mode == "limit":
            conn = sqlite3.connect(self.db)
            pages, size = (conn.execute(f"PRAGMA {p}").fetchone()[0] for p in ("page_count", "page_size"))
            conn.close()
            self.server.app.state.pool.max_bytes = pages * size
            return
        fd = os.open(self.folder / "filler", os.O_WRONLY | os.O_CREAT)
        try:
            for chunk in (1 << 16, 1 << 12, 1 << 9, 1):
                with contextlib.suppress(OSError):
                    while True:
                        os.write(fd, b"\0" * chunk)
        finally:
            os.close(fd)

    def free(self) -> None:
        """Give the room back."""
        if self.mode == "limit":
            self.server.app.state.pool.max_bytes = int(BIG_MB * 2**20)
        else:
            (self.folder / "filler").unlink()


def _mount_tmpfs(folder: Path) -> bool:
    folder.mkdir()
    try:
        done = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(folder)], capture_output=True, timeout=10
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


@pytest.fixture(params=["filesystem", "limit"])
def room(request, tmp_path: Path) -> Iterator[Room]:
    """A 3 MiB filesystem filled for real (or, where mounting is refused, the database's limit), and
    the database's own limit."""
    folder = tmp_path / "fs"
    mounted = request.param == "filesystem" and _mount_tmpfs(folder)
    if request.param == "filesystem" and not mounted:
        logging.getLogger(__name__).warning(
            "mounting a tmpfs is not allowed here: filling the database's limit"
        )
    if not mounted:
        folder.mkdir(exist_ok=True)
    yield Room(folder, "filesystem" if mounted else "limit")
    if mounted:
        subprocess.run(["umount", str(folder)], check=False, capture_output=True)


def test_a_full_database_answers_503_keeps_the_workers_results_and_recovers(room, caplog):
    caplog.set_level(logging.INFO)
    server = LocalServer(
        room.db,
        evolution="server.noop_evolution",
        lease_s=LEASE_S,
        sweep_s=0.1,
        full_retry_after_s=1,
        max_claim_wait_s=0.2,
        **room.settings,
    )
    room.server = server
    server.start()
    try:
        body = {"config": {"population": 4, "generations": 0, "reevaluate_best": False}}
        assert httpx.post(server.url + "/runs", json=body).status_code == 201
        filled = threading.Event()
        fake = fake_evaluator()

        def evaluate_then_fill(config, genomes, dt_scale):
            # each result carries a trace of 2,000 numbers, so storing the batch needs new pages
            results = [replace(r, metrics={"trace": [0.5] * 2000}) for r in fake(config, genomes, dt_scale)]
            room.fill()  # the disk fills while the batch is evaluated: its report meets a full database
            filled.set()
            return results

        loop = WorkerLoop(WorkerOptions(server.url, batch=4, max_batches=1), evaluator=evaluate_then_fill)
        worker = threading.Thread(target=loop.run)
        worker.start()
        assert filled.wait(30)
        bigger = {"config": {"population": 64, "generations": 0}}
        for path, request in (("/runs", bigger), ("/jobs/claim", {"worker_id": "other", "limit": 1})):
            answer = httpx.post(server.url + path, json=request)
            assert answer.status_code == 503, (path, answer.text)
            assert answer.headers["content-type"] == "application/json"
            assert answer.headers["retry-after"] == "1"
            cause = "disk full" if room.mode == "filesystem" else "database full"
            assert answer.json()["detail"].startswith(f"database: {cause}: "), answer.json()
            assert str(room.db) in answer.json()["detail"]
        assert httpx.get(server.url + "/runs/1").status_code == 200  # reads go on
        time.sleep(1.5 * LEASE_S)  # the batch's leases would have run out: while full none expires
        assert worker.is_alive()  # still holding its results, retrying
        room.free()
        worker.join(timeout=30)
        assert not worker.is_alive()
        assert loop.batches == 1 and loop.evaluated == 4
        run = httpx.get(server.url + "/runs/1").json()
        assert run["status"] == "done" and run["progress"]["evaluations_done"] == 4
        assert httpx.post(server.url + "/runs", json=body).status_code == 201  # writes go on
    finally:
        server.stop()
    conn = sqlite3.connect(room.db)
    jobs = conn.execute("SELECT attempts, expiries, status FROM job WHERE run_id = 1").fetchall()
    rows = conn.execute(
        "SELECT genome_json, fitness, metrics_json FROM individual WHERE run_id = 1"
    ).fetchall()
    conn.close()
    assert jobs == [(1, 0, "done")] * 4  # the kept results themselves, not a re-evaluation
    assert all(
        fitness == fake_fitness(json.loads(genome)) and len(json.loads(metrics)["trace"]) == 2000
        for genome, fitness, metrics in rows
    )
    said = [r for r in caplog.records if r.name == "voxevo.server" and "grace" not in r.getMessage()]
    assert [r.levelno for r in said] == [logging.ERROR, logging.WARNING], [r.getMessage() for r in said]
    assert "answer 503 until room returns" in said[0].getMessage()
    assert "takes writes again" in said[1].getMessage()
    assert not [r for r in caplog.records if r.exc_info or r.name.startswith("uvicorn")]  # no traceback
    worker_said = [r.getMessage() for r in caplog.records if r.name == "voxevo.worker"]
    assert sum("server unavailable (HTTP 503: database:" in m for m in worker_said) == 1, worker_said
    assert sum("answers again" in m for m in worker_said) == 1, worker_said


class _Waits(threading.Event):
    """A stop event that records each wait and returns at once."""

    def __init__(self) -> None:
        super().__init__()
        self.waits: list[float] = []

    def wait(self, timeout: float | None = None) -> bool:
        self.waits.append(timeout or 0.0)
        return False


def test_the_client_waits_what_retry_after_says_and_keeps_a_report_through_server_faults():
    answers = iter(
        [
            httpx.Response(503, headers={"Retry-After": "3"}, json={"detail": "database: disk full: x"}),
            httpx.Response(503, headers={"Retry-After": "86400"}, json={"detail": "database: disk full: x"}),
            httpx.Response(500, text="Internal Server Error"),
            httpx.Response(200, json={"data": [], "count": 0}),
        ]
    )
    stop = _Waits()
    client = ServiceClient("http://voxevo.test", stop=stop)
    client._http = httpx.Client(
        base_url="http://voxevo.test", transport=httpx.MockTransport(lambda _: next(answers))
    )
    assert client.report("w", [], retry_for_s=float("inf")) == {"data": [], "count": 0}
    assert stop.waits[:2] == [3.0, MAX_RETRY_AFTER_S]  # Retry-After, capped; then the own back-off
    assert len(stop.waits) == 3 and stop.waits[2] < 1.0
    client._http = httpx.Client(
        base_url="http://voxevo.test",
        transport=httpx.MockTransport(lambda _: httpx.Response(500, text="boom")),
    )
    with pytest.raises(ServiceError, match="HTTP 500"):
        client.claim("w", 1, retry_for_s=float("inf"))  # a claim holds nothing: a 500 is not retried
