"""Provides `voxevo bench service`: the service path's evaluation rate against the batch path's.

It evolves a short run of a config the way `voxevo up` does (a loopback server on a fresh SQLite
file, worker processes, the engine compiled first and not timed), then runs every evaluation that
run made (its evaluate and half-time-step re-evaluation jobs, the same genomes and time-step scales)
again in this process through the workers' batch path on the same number of threads, and compares
the two wall times for the same work:

- service: from the start of the first evaluation to the run's end, breeding, queue, HTTP and the
  generation barrier included (worker start-up, a one-off of each `voxevo up`, is printed apart);
- batch: all the evaluations in one call per time-step scale, as `voxevo bench evals` runs them.

The work (voxel-steps) is counted once, from the batch run's metrics, and the ratio of the two rates
is the ratio of the two walls. The batch run also checks that every fitness is the one the service
stored (same genome, same result, whatever worker evaluated it).
"""

from __future__ import annotations

import json
import os
import sqlite3
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from voxevo.commands.common import CliError
from voxevo.tools.bench_common import set_threads
from voxevo.tools.bench_evals import STANDARD_CONFIG, standard_config

DEFAULT_GENERATIONS = 6


def run_service(config: dict[str, Any], db: Path, workers: int, batch: int) -> dict[str, Any]:
    """Evolve `config` as `voxevo up` does (engine compiled first); returns when the run has ended.

    Returns:
        run_id, status and workers_started_at (epoch s, when the workers were started).
    """
    from server.local import LocalServer
    from voxevo.commands.up import FINISHED, WarmUp, start_workers, stop_workers
    from worker.client import ServiceClient

    server = LocalServer(db)
    server.start()
    client = ServiceClient(server.url)
    children: list = []
    warm = None
    try:
        run = client.submit(json.dumps(config))
        warm = WarmUp(run.get("config") or client.request("GET", f"/runs/{run['id']}", 10.0).json()["config"])
        warm.wait_batch()
        if warm.error is not None:
            raise RuntimeError(f"compiling the engine failed: {warm.error}")
        started = time.time()
        children = start_workers(server.url, workers, batch, None)
        while run["status"] not in FINISHED:
            time.sleep(0.2)
            run = client.run(run["id"])
        return {"run_id": run["id"], "status": run["status"], "workers_started_at": started}
    finally:
        if warm is not None:
            warm.stop()
        stop_workers(children)
        client.close()
        server.stop()


def service_timeline(db: Path, run_id: int) -> dict[str, Any]:
    """What the stored run says of its evaluations: the jobs (genome, time-step scale, stored fitness)
    and the times (first evaluation's start, run's end, per generation: bred, first start, last end)."""
    conn = sqlite3.connect(db)
    conn.row_factory = sqlite3.Row
    try:
        run = conn.execute("SELECT * FROM run WHERE id = ?", (run_id,)).fetchone()
        rows = conn.execute(
            "SELECT j.kind, j.dt_scale, j.status AS job_status, j.updated_at AS done_at, i.genome_json, "
            "i.fitness, i.fitness_half, i.born, i.created_at, i.evaluated_at, i.eval_wall_s, i.worker_id "
            "FROM job j JOIN individual i ON i.id = j.individual_id "
            "WHERE j.run_id = ? AND j.kind IN ('evaluate', 'robustness') ORDER BY j.id",
            (run_id,),
        ).fetchall()
    finally:
        conn.close()
    jobs = [dict(r) for r in rows]
    evaluations = [j for j in jobs if j["kind"] == "evaluate" and j["evaluated_at"] is not None]
    if not evaluations:
        raise RuntimeError(f"run {run_id} has no evaluated individual")
    # a worker reports a claim's jobs together, each with the claim's wall shared out: a claim's
    # evaluations began its summed wall before the report
    claims: dict[tuple, float] = {}
    for j in evaluations:
        key = (j["worker_id"], j["evaluated_at"])
        claims[key] = claims.get(key, 0.0) + (j["eval_wall_s"] or 0.0)
    for j in evaluations:
        j["started_at"] = j["evaluated_at"] - claims[(j["worker_id"], j["evaluated_at"])]
    generations = []
    for g in sorted({j["born"] for j in evaluations}):
        own = [j for j in evaluations if j["born"] == g]
        generations.append({
            "generation": g,
            "evaluations": len(own),
            "created_at": min(j["created_at"] for j in own),
            "first_start": min(j["started_at"] for j in own),
            "last_end": max(j["evaluated_at"] for j in own),
            "busy_s": sum(j["eval_wall_s"] or 0.0 for j in own),
        })
    return {
        "jobs": jobs,
        "first_start": min(j["started_at"] for j in evaluations),
        "finished_at": run["finished_at"] or max(j["done_at"] for j in jobs),
        "generations": generations,
    }


def run_batch_path(config: dict[str, Any], jobs: list[dict[str, Any]], threads: int) -> dict[str, Any]:
    """Runs the jobs' genomes through the workers' batch path, one call per time-step scale, on
    `threads` Numba threads; returns the wall, the voxel-steps and the fitness mismatches."""
    from worker.runner import Task, physics_evaluator, run_batch

    set_threads(threads)
    evaluator = physics_evaluator()
    done = [j for j in jobs if j["job_status"] == "done"]
    tasks = [Task(k, f"bench-{k}", config, json.loads(j["genome_json"]), float(j["dt_scale"]))
             for k, j in enumerate(done)]
    for scale in sorted({t.dt_scale for t in tasks}):  # compile or load every kernel first: not timed
        run_batch([next(t for t in tasks if t.dt_scale == scale)], evaluator)
    t0 = time.perf_counter()
    reports = run_batch(tasks, evaluator)
    wall = time.perf_counter() - t0
    voxel_steps = 0
    mismatches = []
    for job, report in zip(done, reports, strict=True):
        metrics = report.result.metrics or {}
        voxel_steps += int(metrics.get("steps", 0)) * int(metrics.get("n_voxels", 0))
        stored = job["fitness"] if job["kind"] == "evaluate" else job["fitness_half"]
        if stored != report.result.fitness:
            mismatches.append({"kind": job["kind"], "born": job["born"], "stored": stored,
                               "batch": report.result.fitness})
    return {"wall_s": wall, "voxel_steps": voxel_steps, "evaluations": len(tasks), "mismatches": mismatches}


def measure(config: dict[str, Any], workers: int, batch: int, threads: int, db: Path) -> dict[str, Any]:
    """The service run, its timeline and the batch run of the same work, with the derived rates."""
    svc = run_service(config, db, workers, batch)
    if svc["status"] != "done":
        raise RuntimeError(f"the run ended {svc['status']}, not done")
    timeline = service_timeline(db, svc["run_id"])
    bat = run_batch_path(config, timeline["jobs"], threads)
    span = timeline["finished_at"] - timeline["first_start"]
    gens = timeline["generations"]
    breed_gaps = [b["created_at"] - a["last_end"] for a, b in zip(gens, gens[1:], strict=False)]
    claim_gaps = [g["first_start"] - g["created_at"] for g in gens[1:]]
    return {
        "workers": workers, "batch": batch, "threads": threads,
        "generations": len(gens), "evaluations": bat["evaluations"],
        "service_s": span, "batch_s": bat["wall_s"], "voxel_steps": bat["voxel_steps"],
        "service_rate": bat["voxel_steps"] / span, "batch_rate": bat["voxel_steps"] / bat["wall_s"],
        "ratio": bat["wall_s"] / span,
        "start_up_s": timeline["first_start"] - svc["workers_started_at"],
        "breed_s": sum(breed_gaps), "claim_latency_s": sum(claim_gaps),
        "busy_s": sum(g["busy_s"] for g in gens),
        "mismatches": bat["mismatches"], "per_generation": gens,
    }


def format_service(res: dict[str, Any]) -> str:
    """The figures as printed."""
    span = res["service_s"]
    lines = [
        f"service path: {res['workers']} worker process(es), {res['batch']} job(s) per claim; "
        f"{res['generations']} generations, {res['evaluations']} evaluations (re-evaluations included)",
        f"service: {span:.2f} s from the first evaluation's start to the run's end "
        f"(worker start-up before it: {res['start_up_s']:.2f} s, not counted)",
        f"  of which between a generation's last result and the next one's jobs (reports, breeding): "
        f"{res['breed_s']:.2f} s; from the jobs to their first evaluation's start: {res['claim_latency_s']:.2f} s",
        f"  evaluations' own time, summed over workers: {res['busy_s']:.2f} s "
        f"({res['busy_s'] / (span * res['workers']):.0%} of {res['workers']} x the span; re-evaluations not counted)",
        f"batch path, the same evaluations on {res['threads']} thread(s): {res['batch_s']:.2f} s",
        f"voxel-steps {res['voxel_steps']:,}: service {res['service_rate'] / 1e6:.2f} M/s, "
        f"batch {res['batch_rate'] / 1e6:.2f} M/s",
        f"service path at {res['ratio']:.1%} of the batch path",
    ]
    if res["mismatches"]:
        lines.append(f"WARNING: {len(res['mismatches'])} fitness values differ from the stored ones: "
                     f"{res['mismatches'][:3]}")
    else:
        lines.append("every batch fitness equals the one the service stored")
    return "\n".join(lines)


def cmd_service(args) -> int:
    """`voxevo bench service`: evolve, replay through the batch path, print (and write) the figures."""
    from evolution.config import ConfigError, load_run_config
    from voxevo.commands.worker import backend_sizes

    workers, batch = backend_sizes("cpu", args.workers, args.batch)
    try:
        config = standard_config(args.config, args.sim_time)
        if args.generations < 1 or workers < 1 or batch < 1:
            raise ValueError("--generations, --workers and --batch must be at least 1")
        config["generations"] = args.generations
        if args.seed is not None:
            config["seed"] = args.seed
        load_run_config(config)
        with tempfile.TemporaryDirectory(prefix="voxevo-bench-service-") as tmp:
            res = measure(config, workers, batch, args.threads or workers, Path(tmp) / "bench.sqlite")
    except (ValueError, ConfigError, OSError, RuntimeError) as exc:
        raise CliError(str(exc)) from None
    res.update(config=str(args.config), load_avg=list(os.getloadavg()))
    print(format_service(res))
    if args.json:
        from voxevo.tools.bench_common import machine_info

        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"machine": machine_info(), "command": ["voxevo", *sys.argv[1:]],
                                         "service": res}, indent=1))
    return 1 if res["mismatches"] else 0


def add_bench_command(modes) -> None:
    """Registers `voxevo bench service`."""
    q = modes.add_parser("service", help="the service path's evaluation rate against the batch path's",
                         description="Evolves a short run of a config as `voxevo up` does, runs the same "
                                     "evaluations again through the workers' batch path, and prints both "
                                     "rates (voxel-steps/s) and their ratio, with where the service's time went.")
    q.add_argument("--config", type=Path, default=STANDARD_CONFIG, help="run config (default the standard's)")
    q.add_argument("--generations", type=int, default=DEFAULT_GENERATIONS,
                   help=f"generations after generation 0 (default {DEFAULT_GENERATIONS})")
    q.add_argument("--seed", type=int, default=None, help="the run's seed (default the config's)")
    q.add_argument("--workers", type=int, default=None, help="worker processes (default: cores, as up)")
    q.add_argument("--batch", type=int, default=None, help="jobs per claim (default: up's)")
    q.add_argument("--threads", type=int, default=None,
                   help="Numba threads of the batch run (default: the workers' count)")
    q.add_argument("--sim-time", type=float, default=None, metavar="S",
                   help="simulated seconds per robot instead of the config's (settling at a fifth of it)")
    q.add_argument("--json", type=Path, default=None, help="write the figures here")
    q.set_defaults(func=cmd_service)
