"""Runs `voxevo evolve`: one run in this process, stored in the service's SQLite store.

The run goes through the server's own `Orchestrator` and `Store` (breeding, phenotype reuse,
robustness checks, fragile flags) and the worker's own `run_batch` (evaluation, failure isolation),
with no HTTP in between. So a local run and a service run of the same config and seed give the same
individuals, ids, fitnesses, re-evaluations and flags, and `voxevo serve --db`, the dashboard,
`replay`, `export` and `report` read a local run as they read any other.

This module is glue between server/, worker/ and evolution/, so it lives in voxevo/ (the only package
that may import all of them).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DEFAULT_DB = Path("runs/voxevo.sqlite")  # the default of `voxevo up` and `voxevo serve` too
MAX_BATCH = 256  # jobs per claim: one engine batch (robots in parallel)


class LocalRunError(Exception):
    """The database cannot take the run; the message names the file and the problem."""


@dataclass(frozen=True)
class LocalOutcome:
    """What `evolve_stored` did: the run's id, its last state (the API's RunPublic) and the database."""

    run_id: int
    run: dict[str, Any]
    db: Path
    wall_s: float


class StoreReader:
    """The two reads `voxevo.commands.up.best_table` needs (best, individual), straight from a Store."""

    def __init__(self, store: Any) -> None:
        self.store = store

    def best(self, run_id: int, k: int) -> list[dict[str, Any]]:
        from server.api.views import individual_public

        return [individual_public(i, self.store.stored_parent_ids(i.id)).model_dump()
                for i in self.store.best(run_id, k)]

    def individual(self, individual_id: int) -> dict[str, Any]:
        from server.api.views import individual_public

        ind = self.store.get_individual(individual_id)
        return individual_public(ind, self.store.stored_parent_ids(ind.id)).model_dump()


def run_state(store: Any, run_id: int) -> dict[str, Any]:
    """The run as GET /runs/{id} gives it (progress included)."""
    from server.api.views import run_public

    return run_public(store, store.get_run(run_id)).model_dump()


def open_store(db: Path) -> Any:
    """The Store over `db` (created and migrated when new).

    Raises:
        LocalRunError: the path is a directory, not an SQLite file, or cannot be opened.
    """
    import sqlite3

    from server.db import DatabaseFileError, check_database_file
    from server.store import Store

    try:
        check_database_file(db)
        return Store.open(db)
    except DatabaseFileError as exc:
        raise LocalRunError(str(exc)) from None
    except (sqlite3.Error, OSError) as exc:
        raise LocalRunError(f"{db}: cannot open the database ({exc})") from None


def evolve_stored(
    config: dict[str, Any],
    db: Path = DEFAULT_DB,
    name: str | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    evaluator: Callable[..., list[Any]] | None = None,
    batch: int | None = None,
) -> LocalOutcome:
    """Runs an evolution from start to end in this process and stores it in `db`.

    Args:
        config: the effective run config (RunConfig.model_dump(mode="json")); its limits are the
            caller's business (`voxevo evolve` checks them unless --no-limits).
        db: the SQLite file; other runs in it are left alone (only this run's jobs are claimed).
        name: the run's name (default: the config's).
        progress: called with the run's state (as GET /runs/{id}) after each batch of results.
        evaluator: (config, genomes, dt_scale) -> results, as worker.runner's; default the physics.
        batch: jobs per engine batch (default: a whole generation, at most MAX_BATCH).

    Returns:
        The run's id and last state. On KeyboardInterrupt the jobs in hand are released (the run
        stays `running`, so `voxevo serve --db` and a worker carry it on) and the exception goes on.

    Raises:
        LocalRunError: the database cannot be opened.
    """
    from server.orchestrator import Orchestrator
    from server.settings import ServerSettings
    from server.store import LeaseRef
    from worker.runner import Task, physics_evaluator, run_batch

    t0 = time.perf_counter()
    store = open_store(db)
    try:
        orch = Orchestrator(ServerSettings(db=db))
        request = orch.request(orch.run_config(config), name)
        run_id = orch.create_run(store, request)
        evaluate = evaluator or physics_evaluator()
        limit = batch or min(MAX_BATCH, int(config.get("population", 1)) + int(config.get("newcomers", 0)))
        worker_id = f"evolve-{os.getpid()}-run{run_id}"
        lease_s = orch.settings.lease_s
        held: list[Any] = []
        if progress is not None:
            progress(run_state(store, run_id))
        try:
            while store.get_run(run_id).status == "running":
                token, jobs = store.claim(worker_id, max(limit, 1), lease_s, only_run=run_id)
                if not jobs:  # another worker on the same file holds the rest, or a breed is due
                    store.requeue_expired()
                    orch.advance(store, run_id)
                    if store.get_run(run_id).status == "running":
                        time.sleep(0.2)
                    continue
                held = [LeaseRef(j.job.id, token) for j in jobs]
                tasks = [Task(j.job.id, token, json.loads(j.config_json), j.genome, j.job.dt_scale, j.job.kind)
                         for j in jobs]
                reports = run_batch(tasks, evaluate)
                items = [(LeaseRef(r.job_id, r.lease_token),
                          (r.result.reason or "failed") if r.failed else orch.plausible(store, r.job_id, r.result)[0])
                         for r in reports]
                answers = store.report_many(worker_id, items)
                orch.after_reports(store, [job for _, _, job in answers if job is not None])
                held = []
                orch.advance(store, run_id)
                if progress is not None:
                    progress(run_state(store, run_id))
        except BaseException:
            if held:
                store.release(worker_id, held)
            raise
        return LocalOutcome(run_id, run_state(store, run_id), db, time.perf_counter() - t0)
    finally:
        store.close()


def run_evolve(config: dict[str, Any], db: Path | None, k: int = 5) -> int:
    """`voxevo evolve`: evolve in this process into the store, with a progress line and the best designs.

    Returns:
        The exit code: 0 when the run is done, 1 when it failed, 130 on Ctrl-C.
    """
    import sys

    from evolution.units import run_unit
    from voxevo.commands.common import DEFAULT_SERVER, CliError
    from voxevo.commands.up import best_table, closing_lines, progress_line

    path = DEFAULT_DB if db is None else db
    tty = sys.stdout.isatty()
    last = [""]

    def show(run: dict[str, Any]) -> None:
        line = progress_line(run)
        if line != last[0]:
            print(("\r" + line) if tty else line, end="" if tty else "\n", flush=True)
        last[0] = line

    started: list[int] = []

    def remember(run: dict[str, Any]) -> None:
        if not started:
            started.append(run["id"])
            print(f"run {run['id']} ({config.get('name') or 'unnamed'}) in this process; db {path}", flush=True)
        show(run)

    from voxevo.commands.up import WarmUp

    try:
        warm = WarmUp(config)  # compile (or load) the evaluation kernels first, saying so on a first run
        try:
            warm.wait_batch()
        finally:
            warm.stop()
        outcome = evolve_stored(config, path, progress=remember)
    except LocalRunError as exc:
        raise CliError(str(exc)) from None
    except KeyboardInterrupt:
        if started:
            print(f"\ninterrupted; the run is saved in {path} (run {started[0]}). To carry it on: "
                  f"`voxevo serve --db {path}` and, beside it, `voxevo worker --server {DEFAULT_SERVER}`")
        return 130
    if tty:
        print()
    run = outcome.run
    print(f"run {outcome.run_id}: {run['status']}" + (f" ({run['error']})" if run.get("error") else "")
          + f" in {outcome.wall_s:.1f} s")
    if run.get("warning"):
        print(f"warning: {run['warning']}")
    store = open_store(path)
    try:
        print(best_table(StoreReader(store), outcome.run_id, k, run_unit(run.get("config"))))
    finally:
        store.close()
    for line in closing_lines(outcome.run_id, path, run["progress"]["best_individual_id"]):
        print(line)
    return 0 if run["status"] == "done" else 1
