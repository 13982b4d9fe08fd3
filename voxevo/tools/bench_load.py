"""Drives N lightweight workers against one real server (`voxevo bench-queue --workers N --fake-eval S`).

Each client speaks the worker protocol as `voxevo worker` does (worker/main.py): it claims up to `batch`
jobs with `wait_s` 2 s (a long poll when the queue is empty), sleeps `S` seconds per job in place of an
evaluation, and reports the batch in one request, retrying a failed report. All N run as asyncio tasks
in this process, each on a connection of its own, against `voxevo serve` in a subprocess on SQLite or
PostgreSQL. One run of `jobs` no-op jobs (server.noop_evolution, one generation) is carried to the end.

Measured: jobs/s from the first claim to the last accepted report; claim latency (the claims that got
jobs) p50 and p99; failed requests (an exception or a status other than 200); jobs lost (never
accepted) or doubled (claimed twice: the lease is 600 s, so no lease may run out); the server process's
CPU time and peak resident memory and, on a throwaway PostgreSQL, its processes' CPU time and memory
(proportional set size, so shared buffers are counted once).
"""

from __future__ import annotations

import asyncio
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

CLAIM_WAIT_S = 2.0  # what `voxevo worker` asks for (worker/main.py: CLAIM_WAIT_S)
LEASE_S = 600.0  # no lease runs out during a bench: a job claimed twice is a doubled job
REPORT_TRIES = 5
TICK = os.sysconf("SC_CLK_TCK")


@dataclass
class LoadResult:
    """One load run's figures."""

    store: str
    workers: int
    fake_eval_s: float
    batch: int
    jobs: int
    wall_s: float
    jobs_per_s: float
    claim_p50_ms: float
    claim_p99_ms: float
    claims: int
    failed_requests: int
    lost: int
    doubled: int
    server_cpu_s: float
    server_rss_mb: float
    server_wait_s: float = 0.0  # time the server's threads were ready to run and waited for a CPU
    load_avg: float = 0.0  # the machine's 1-minute load average at the end (other work shares the CPUs)
    db_cpu_s: float | None = None  # PostgreSQL's processes (a throwaway cluster only)
    db_pss_mb: float | None = None

    def line(self) -> str:
        """The figures on one line."""
        cores = self.server_cpu_s / self.wall_s
        db = "" if self.db_cpu_s is None else (
            f"; postgres {self.db_cpu_s / self.wall_s:.2f} cores, {self.db_pss_mb:.0f} MB")
        return (
            f"{self.store:10s} N={self.workers:<4d} S={self.fake_eval_s:g} batch={self.batch}: "
            f"{self.jobs_per_s:7.1f} jobs/s, claim p50 {self.claim_p50_ms:6.1f} ms p99 {self.claim_p99_ms:7.1f} ms, "
            f"server {cores:.2f} cores {self.server_rss_mb:.0f} MB{db}; {self.failed_requests} failed requests, "
            f"{self.lost} lost, {self.doubled} doubled ({self.jobs} jobs in {self.wall_s:.1f} s; server waited "
            f"{self.server_wait_s / self.wall_s:.2f} cores for a CPU, load average {self.load_avg:.1f})"
        )


@dataclass
class _State:
    jobs: int
    claimed: Counter = field(default_factory=Counter)
    accepted: set = field(default_factory=set)
    latency: list = field(default_factory=list)
    claims: int = 0
    failed: int = 0
    start: float | None = None
    end: float | None = None
    done: asyncio.Event = field(default_factory=asyncio.Event)


async def _client(i: int, url: str, batch: int, fake_eval_s: float, state: _State) -> None:
    import httpx

    worker = f"load-{i}"
    async with httpx.AsyncClient(base_url=url, timeout=60.0) as client:
        while not state.done.is_set():
            started = time.perf_counter()
            try:
                answer = await client.post("/jobs/claim", json={"worker_id": worker, "limit": batch,
                                                                "wait_s": CLAIM_WAIT_S})
            except httpx.HTTPError:
                state.failed += 1
                await asyncio.sleep(0.5)
                continue
            state.claims += 1
            if answer.status_code != 200:
                state.failed += 1
                await asyncio.sleep(0.5)
                continue
            jobs = answer.json()["data"]
            if not jobs:
                continue
            state.latency.append(time.perf_counter() - started)
            state.start = state.start or started
            state.claimed.update(j["id"] for j in jobs)
            await asyncio.sleep(fake_eval_s * len(jobs))
            reports = [{"job_id": j["id"], "lease_token": j["lease_token"], "status": "ok", "fitness": 0.0}
                       for j in jobs]
            await _report(client, worker, reports, state)


async def _report(client: Any, worker: str, reports: list[dict], state: _State) -> None:
    import httpx

    for attempt in range(REPORT_TRIES):
        try:
            answer = await client.post("/jobs/report", json={"worker_id": worker, "reports": reports})
            if answer.status_code == 200:
                state.accepted.update(a["job_id"] for a in answer.json()["data"] if a["accepted"])
                if len(state.accepted) >= state.jobs:
                    state.end = time.perf_counter()
                    state.done.set()
                return
        except httpx.HTTPError:
            pass
        state.failed += 1
        await asyncio.sleep(0.2 * 2**attempt)


async def _drive(url: str, workers: int, batch: int, fake_eval_s: float, jobs: int) -> _State:
    state = _State(jobs)
    tasks = [asyncio.create_task(_client(i, url, batch, fake_eval_s, state)) for i in range(workers)]
    waiter = asyncio.create_task(state.done.wait())
    await asyncio.wait([waiter, *tasks], return_when=asyncio.FIRST_COMPLETED)
    for task in tasks:
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return state


def _cpu_s(pid: int, children: bool = False) -> float:
    """CPU time of a process (with its reaped children's when `children`)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = int(fields[11]) + int(fields[12]) + (int(fields[13]) + int(fields[14]) if children else 0)
    return ticks / TICK


def _run_delay_s(pid: int) -> float:
    """Time a process's threads spent ready to run but waiting for a CPU (/proc/PID/task/*/schedstat)."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            total += int((task / "schedstat").read_text().split()[1])
        except (OSError, IndexError, ValueError):
            continue
    return total / 1e9


def _status_kb(pid: int, key: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


def _children(parent: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == parent:
                    found.append(int(entry.name))
            except (OSError, ValueError):
                continue
    return found


def _pss_kb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1])
    except OSError:
        return 0
    return 0


class _ClusterMeter:
    """CPU and memory of a PostgreSQL cluster's processes: its postmaster and its backends."""

    def __init__(self, postmaster: int) -> None:
        self.postmaster = postmaster
        self.peak_pss_kb = 0

    def cpu_s(self) -> float:
        total = _cpu_s(self.postmaster, children=True)  # reaped backends' time is in cutime
        for pid in _children(self.postmaster):
            try:
                total += _cpu_s(pid)
            except OSError:
                continue  # a backend that ended meanwhile: in cutime once reaped
        return total

    def sample(self) -> None:
        pids = [self.postmaster, *_children(self.postmaster)]
        self.peak_pss_kb = max(self.peak_pss_kb, sum(_pss_kb(p) for p in pids))


def _start_server(db: str, jobs: int) -> tuple[subprocess.Popen, str]:
    from server.local import free_port

    port = free_port()
    env = dict(os.environ, VOXEVO_EVOLUTION="server.noop_evolution", VOXEVO_MAX_POPULATION=str(max(jobs, 1)),
               VOXEVO_LEASE_S=str(LEASE_S))
    env.pop("VOXEVO_TOKEN", None)
    cmd = [sys.executable, "-m", "voxevo", "serve", "--db", db, "--port", str(port)]
    # a session of its own: where the kernel groups CPU time by session (autogroup), the server then
    # gets its own share, as on a head node, instead of one shared with the N clients
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    wait_for_server(proc, url, 60.0)
    return proc, url


def wait_for_server(proc: subprocess.Popen, url: str, timeout_s: float) -> None:
    """Block until the server process at `url` answers /health; RuntimeError when it exits first or
    does not answer within `timeout_s` (then it is killed)."""
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the bench server exited: {proc.stderr.read().strip() if proc.stderr else ''}")
        try:
            httpx.get(url + "/health", timeout=1.0).raise_for_status()
            return
        except httpx.HTTPError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("the bench server did not start")


def run_load(db: str, store: str, workers: int, fake_eval_s: float, batch: int, jobs: int,
             cluster_pid: int | None = None) -> LoadResult:
    """One load run against a fresh server on `db` (an SQLite file or a PostgreSQL URL).

    Raises:
        RuntimeError: the server did not start, or the run did not end with every job done once.
    """
    import httpx

    proc, url = _start_server(db, jobs)
    meter = _ClusterMeter(cluster_pid) if cluster_pid else None
    try:
        config = {"population": jobs, "generations": 0, "reevaluate_best": False,
                  "grid": {"x": 2, "y": 2, "z": 2}}  # a small lattice: 10,000 jobs within the breeding limit
        answer = httpx.post(url + "/runs", json={"config": config}, timeout=300.0)
        if answer.status_code != 201:
            raise RuntimeError(f"POST /runs: {answer.status_code} {answer.text}")
        run_id = answer.json()["id"]
        peak_rss = [_status_kb(proc.pid, "VmRSS")]
        stop = threading.Event()

        def sample() -> None:
            while not stop.wait(0.5):
                peak_rss.append(_status_kb(proc.pid, "VmRSS"))
                if meter:
                    meter.sample()

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        cpu0, db0, wait0 = _cpu_s(proc.pid), meter.cpu_s() if meter else 0.0, _run_delay_s(proc.pid)
        state = asyncio.run(_drive(url, workers, batch, fake_eval_s, jobs))
        cpu1, db1, wait1 = _cpu_s(proc.pid), meter.cpu_s() if meter else 0.0, _run_delay_s(proc.pid)
        stop.set()
        sampler.join()
        run = httpx.get(f"{url}/runs/{run_id}", timeout=60.0).json()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    progress = run["progress"]
    if run["status"] != "done" or progress["evaluations_done"] != jobs or progress["jobs_failed"]:
        raise RuntimeError(f"the run ended {run['status']} with {progress['evaluations_done']} of {jobs} "
                           f"evaluations done and {progress['jobs_failed']} jobs failed")
    wall = (state.end or time.perf_counter()) - (state.start or 0.0)
    latency = sorted(state.latency)
    return LoadResult(
        store=store, workers=workers, fake_eval_s=fake_eval_s, batch=batch, jobs=jobs, wall_s=wall,
        jobs_per_s=len(state.accepted) / wall,
        claim_p50_ms=1000 * statistics.median(latency),
        claim_p99_ms=1000 * latency[min(len(latency) - 1, int(0.99 * len(latency)))],
        claims=state.claims, failed_requests=state.failed,
        lost=jobs - len(state.accepted), doubled=sum(1 for n in state.claimed.values() if n > 1),
        server_cpu_s=cpu1 - cpu0, server_rss_mb=max(peak_rss) / 1024, server_wait_s=wait1 - wait0,
        load_avg=os.getloadavg()[0],
        db_cpu_s=None if meter is None else db1 - db0,
        db_pss_mb=None if meter is None else meter.peak_pss_kb / 1024,
    )


def main(stores: list[str], workers: list[int], fake_eval_s: float, batch: int, jobs: int | None,
         json_path: Path | None = None) -> int:
    """Run each store with each worker count; print one line each (and write them to `json_path`).

    Args:
        stores: "sqlite" (a temporary file), "postgres" (a throwaway cluster, voxevo/tools/pgcluster.py),
            or a postgresql:// URL (a database that this run fills and does not clean).
        workers: the worker counts.
        fake_eval_s: seconds per job in place of an evaluation.
        batch: jobs per claim.
        jobs: jobs per run (default 20 per worker, at least 2,000).
    """
    import json

    from voxevo.tools.pgcluster import ThrowawayCluster

    results = []
    for store in stores:
        cluster = ThrowawayCluster(max_connections=300).start() if store == "postgres" else None
        try:
            with tempfile.TemporaryDirectory() as tmp:
                for i, n in enumerate(workers):
                    if cluster is not None:
                        db, name, pid = cluster.new_database("bench"), "postgresql", cluster.postmaster_pid()
                    elif store == "sqlite":
                        db, name, pid = str(Path(tmp) / f"load{i}.sqlite"), "sqlite", None
                    else:
                        db, name, pid = store, "postgresql", None
                    result = run_load(db, name, n, fake_eval_s, batch, jobs or max(2000, 20 * n), pid)
                    print(result.line(), flush=True)
                    results.append(result)
        finally:
            if cluster is not None:
                cluster.stop()
    if json_path is not None:
        json_path.write_text(json.dumps([asdict(r) for r in results], indent=1) + "\n")
    return 0 if all(r.failed_requests == 0 and r.lost == 0 and r.doubled == 0 for r in results) else 1
