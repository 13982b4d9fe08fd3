"""Measures job-queue throughput over HTTP with no-op evaluations (`voxevo bench-queue`)."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from server.local import free_port

if TYPE_CHECKING:
    import httpx  # imported where used: `voxevo --help` loads this module


JOBS_DEFAULT = 4000


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add `bench-queue` to the `voxevo` parser."""
    p = sub.add_parser("bench-queue", help="measure job-queue throughput with no-op evaluations")
    p.add_argument("--jobs", type=int, default=JOBS_DEFAULT,
                   help="jobs per phase (default %(default)s; with --workers, 20 per worker, at least 2000)")
    p.add_argument("--clients", type=int, default=8, help="concurrent clients (default %(default)s)")
    p.add_argument(
        "--batch", type=int, default=None, help="jobs per claim and per report (default 16; 4 with --workers)"
    )
    p.add_argument(
        "--workers", type=_counts, metavar="N[,N...]",
        help="instead: drive N lightweight workers speaking the worker protocol (claim with a long poll, "
        "fake evaluation, report) against one server, for each N given (voxevo/tools/bench_load.py)",
    )
    p.add_argument("--fake-eval", type=float, default=0.5, metavar="S",
                   help="with --workers: seconds each job's evaluation takes (default %(default)s)")
    p.add_argument(
        "--store", action="append", metavar="sqlite|postgres|URL",
        help="with --workers: the store, repeatable (default sqlite): 'postgres' makes a throwaway "
        "cluster with Debian's binaries, a postgresql:// URL uses that database",
    )
    p.add_argument("--json", type=Path, metavar="PATH", help="with --workers: also write the figures here")
    p.set_defaults(func=_bench)


def _counts(text: str) -> list[int]:
    counts = [int(part) for part in text.split(",") if part.strip()]
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: one or more worker counts of 1 or more")
    return counts


def _bench(args: argparse.Namespace) -> int:
    if args.workers:
        from voxevo.tools import bench_load

        jobs = None if args.jobs == JOBS_DEFAULT else args.jobs
        return bench_load.main(args.store or ["sqlite"], args.workers, args.fake_eval, args.batch or 4, jobs,
                               args.json)
    batch = args.batch or 16
    return main(["--jobs", str(args.jobs), "--clients", str(args.clients), "--batch", str(batch)])


def _start_server(db: Path, jobs: int) -> tuple[subprocess.Popen, str]:
    from voxevo.tools import bench_load

    port = free_port()
    env = dict(
        os.environ,
        VOXEVO_EVOLUTION="server.noop_evolution",
        VOXEVO_MAX_POPULATION=str(max(jobs, 1)),
        VOXEVO_LEASE_S="600",
    )
    cmd = [sys.executable, "-m", "voxevo", "serve", "--db", str(db), "--port", str(port)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    bench_load.wait_for_server(proc, url, 30.0)
    return proc, url


def _new_run(url: str, jobs: int) -> int:
    import httpx

    body = {"config": {"population": jobs, "generations": 0, "reevaluate_best": False}}
    answer = httpx.post(url + "/runs", json=body, timeout=120.0)
    answer.raise_for_status()
    return answer.json()["id"]


def _parallel(clients: int, work: Callable[[int, httpx.Client], None], url: str) -> float:
    import httpx

    """Run `work(i, client)` on `clients` threads at once; returns the wall time."""
    sessions = [httpx.Client(base_url=url, timeout=60.0) for _ in range(clients)]
    threads = [threading.Thread(target=work, args=(i, s)) for i, s in enumerate(sessions)]
    start = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - start
    for s in sessions:
        s.close()
    return elapsed


def _claim_all(held: list[list[dict]], batch: int) -> Callable[[int, httpx.Client], None]:
    def work(i: int, client: httpx.Client) -> None:
        while True:
            data = client.post("/jobs/claim", json={"worker_id": f"bench-{i}", "limit": batch}).json()["data"]
            if not data:
                return
            held[i].extend(data)

    return work


def _report_all(
    held: list[list[dict]], batch: int, accepted: list[int]
) -> Callable[[int, httpx.Client], None]:
    def work(i: int, client: httpx.Client) -> None:
        jobs = held[i]
        for start in range(0, len(jobs), batch):
            reports = [
                {"job_id": j["id"], "lease_token": j["lease_token"], "status": "ok", "fitness": 0.0}
                for j in jobs[start : start + batch]
            ]
            answer = client.post("/jobs/report", json={"worker_id": f"bench-{i}", "reports": reports}).json()
            accepted[i] += sum(a["accepted"] for a in answer["data"])

    return work


def _claim_and_report(batch: int, done: list[int]) -> Callable[[int, httpx.Client], None]:
    def work(i: int, client: httpx.Client) -> None:
        while True:
            data = client.post("/jobs/claim", json={"worker_id": f"bench-{i}", "limit": batch}).json()["data"]
            if not data:
                return
            reports = [
                {"job_id": j["id"], "lease_token": j["lease_token"], "status": "ok", "fitness": 0.0}
                for j in data
            ]
            answer = client.post("/jobs/report", json={"worker_id": f"bench-{i}", "reports": reports}).json()
            done[i] += sum(a["accepted"] for a in answer["data"])

    return work


def run_bench(jobs: int, clients: int, batch: int) -> dict[str, float]:
    """Benchmark a fresh server in a subprocess.

    Returns:
        claims_per_s, results_per_s (each phase alone) and pipeline_per_s (claim then report, mixed).

    Raises:
        RuntimeError: a job was claimed twice or a result was lost.
    """
    with tempfile.TemporaryDirectory() as tmp:
        proc, url = _start_server(Path(tmp) / "bench.sqlite", jobs)
        try:
            _new_run(url, jobs)
            held: list[list[dict]] = [[] for _ in range(clients)]
            t_claim = _parallel(clients, _claim_all(held, batch), url)
            ids = [j["id"] for h in held for j in h]
            if len(ids) != jobs or len(set(ids)) != jobs:
                raise RuntimeError(f"claimed {len(ids)} jobs ({len(set(ids))} distinct) of {jobs}")
            accepted = [0] * clients
            t_report = _parallel(clients, _report_all(held, batch, accepted), url)
            _new_run(url, jobs)
            done = [0] * clients
            t_mixed = _parallel(clients, _claim_and_report(batch, done), url)
        finally:
            proc.terminate()
            proc.wait(timeout=10)
    if sum(accepted) != jobs or sum(done) != jobs:
        raise RuntimeError(f"results accepted: {sum(accepted)} and {sum(done)} of {jobs}")
    return {
        "claims_per_s": jobs / t_claim,
        "results_per_s": jobs / t_report,
        "pipeline_per_s": jobs / t_mixed,
    }


def main(argv: list[str] | None = None) -> int:
    """Command line: `python -m voxevo.tools.bench_queue [--jobs N] [--clients C] [--batch B]`."""
    parser = argparse.ArgumentParser(prog="python -m voxevo.tools.bench_queue", description=__doc__)
    parser.add_argument("--jobs", type=int, default=4000)
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--batch", type=int, default=16)
    args = parser.parse_args(argv)
    rates = run_bench(args.jobs, args.clients, args.batch)
    print(f"{args.jobs} no-op jobs, {args.clients} concurrent clients, {args.batch} jobs per claim/report")
    print(f"claims:   {rates['claims_per_s']:8.0f} jobs/s")
    print(f"results:  {rates['results_per_s']:8.0f} jobs/s")
    print(f"pipeline: {rates['pipeline_per_s']:8.0f} jobs/s (claim + evaluate(no-op) + report)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
