"""Provides the Store, the only code that runs SQL: runs, individuals, lineage and the job queue."""

from __future__ import annotations

import json
import re
import secrets
import sqlite3
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from functools import cache
from pathlib import Path
from typing import Any, Self

from evolution.result import EvalResult
from server.db import connect, migrate, transaction


class JobStatus(StrEnum):
    """Where a job is in its life."""

    QUEUED = "queued"
    LEASED = "leased"
    DONE = "done"
    FAILED = "failed"


class RunStatus(StrEnum):
    """Where a run is in its life."""

    RUNNING = "running"
    PAUSED = "paused"
    CANCELLED = "cancelled"
    DONE = "done"
    FAILED = "failed"


FINISHED_RUN = (RunStatus.DONE.value, RunStatus.CANCELLED.value, RunStatus.FAILED.value)
EVALUATED = ("ok", "diverged", "invalid")
RENDER_PRIORITY = 2  # above evaluations (0) and robustness checks (1): a user waits for a video
# A job fails on expiries alone only when its lease ran out on this many different workers, none of
# which was heard from again (a worker that claims again was alive, and its expiries stop counting):
# evidence that the genome kills the process that evaluates it. Three deaths are still taken for bad
# luck (an OOM killer, a node lost, an operator's kill), as are any number of server outages.
SILENT_WORKERS_TO_FAIL = 5


class LeaseLost(Exception):
    """The worker no longer holds the lease it reports on; nothing was written."""


class NotFound(Exception):
    """No row with that id."""


@cache
def _queries() -> dict[str, str]:
    """Parse queries.sql into {name: statement}."""
    text = (Path(__file__).parent / "queries.sql").read_text(encoding="utf-8")
    parts = re.split(r"^-- (\w+) --$", text, flags=re.MULTILINE)
    return {name: body.strip().rstrip(";") for name, body in zip(parts[1::2], parts[2::2], strict=True)}


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _dumps(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


def _breed_state(run: Run) -> tuple:
    """What must not change between reading a generation and writing its breeding plan."""
    return (run.status, run.generation, run.bred_final, run.next_local_id)


@dataclass(frozen=True)
class Run:
    """A run row."""

    id: int
    name: str
    config: dict
    seed: int
    status: str
    generation: int
    generations: int
    next_local_id: int
    bred_final: int
    best_individual_id: int | None
    best_fitness: float | None
    error: str | None
    created_at: float
    updated_at: float
    finished_at: float | None

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> Run:
        """Map a `run` row."""
        data = dict(row)
        data["config"] = json.loads(data.pop("config_json"))
        return cls(**data)


@dataclass(frozen=True)
class Individual:
    """An individual row; `parent_ids` are run-local ids, as evolution numbers them."""

    id: int
    run_id: int
    local_id: int
    born: int
    age: int
    genome: dict
    parent_ids: list[int]
    variation: str
    phenotype_key: str | None
    status: str
    fitness: float | None
    objectives: dict | None
    metrics: dict | None
    error: str | None
    reused_from: int | None
    fitness_half: float | None
    fragile: bool | None
    worker_id: str | None
    eval_wall_s: float | None
    evaluated_at: float | None
    created_at: float

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> Individual:
        """Map an `individual` row (extra joined columns are ignored)."""
        data = {k: row[k] for k in row.keys() if k in _INDIVIDUAL_COLUMNS}  # noqa: SIM118
        data["genome"] = json.loads(data.pop("genome_json"))
        data["parent_ids"] = json.loads(data.pop("parent_ids_json"))
        data["objectives"] = _loads(data.pop("objectives_json"))
        data["metrics"] = _loads(data.pop("metrics_json"))
        data["fragile"] = None if data["fragile"] is None else bool(data["fragile"])
        return cls(**data)


_INDIVIDUAL_COLUMNS = frozenset(
    (
        "id",
        "run_id",
        "local_id",
        "born",
        "age",
        "genome_json",
        "parent_ids_json",
        "variation",
        "phenotype_key",
        "status",
        "fitness",
        "objectives_json",
        "metrics_json",
        "error",
        "reused_from",
        "fitness_half",
        "fragile",
        "worker_id",
        "eval_wall_s",
        "evaluated_at",
        "created_at",
    )
)


@dataclass(frozen=True)
class Candidate:
    """An individual competing in one generation, with its age there."""

    individual: Individual
    generation: int
    age: int
    selected: bool

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> Candidate:
        """Map a `candidates` row."""
        return cls(Individual.from_row(row), row["generation"], row["candidate_age"], bool(row["selected"]))


@dataclass(frozen=True)
class Job:
    """A job row."""

    id: int
    run_id: int
    individual_id: int
    kind: str
    dt_scale: float
    priority: int
    status: str
    attempts: int
    max_attempts: int
    worker_id: str | None
    lease_token: str | None
    lease_until: float | None
    error: str | None
    created_at: float
    updated_at: float
    failures: int = 0  # attempts the evaluation reported as failed (these count to max_attempts)
    expiries: int = 0  # leases that ran out (infrastructure faults, unless many workers died of it)

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> Job:
        """Map a `job` row (extra joined columns are ignored)."""
        return cls(**{k: row[k] for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class RenderArtefact:
    """What every render artefact row holds: an individual's rendering, pending until a worker uploads
    it (a `video` or `trajectory` row; see RenderKind)."""

    id: int
    individual_id: int
    job_id: int | None
    status: str
    path: str | None
    bytes: int | None
    fitness: float | None  # the fitness the worker's replay gave
    error: str | None
    created_at: float
    updated_at: float

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> Self:
        """Map a row of the artefact's table."""
        return cls(**{k: row[k] for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class Video(RenderArtefact):
    """A video row: one rendering of an individual as MP4."""

    width: int
    height: int
    fps: float
    duration: float


@dataclass(frozen=True)
class Trajectory(RenderArtefact):
    """A trajectory row: one recorded replay of an individual for the 3D viewer."""

    fps: float
    duration: float
    frames: int | None


@dataclass(frozen=True)
class RenderKind:
    """What tells one render artefact kind from the other. Its named queries are `find_<kind>`,
    `insert_<kind>`, `requeue_<kind>`, `get_<kind>`, `<kind>_of_job`, `<kind>_ready` and `<kind>_failed`,
    over a table of the kind's name whose rows are told apart by the individual and `key`."""

    row: type[RenderArtefact]
    key: tuple[str, ...]  # the columns besides individual_id that tell one rendering from another
    id: str  # the name of an artefact's id in its queries
    not_this: str  # ends "job N is a <kind> job..." when a job renders no artefact of this kind

    def params(self, individual_id: int, key: dict[str, Any]) -> dict[str, Any]:
        """Find/insert parameters: the individual and the key columns (KeyError if one is missing)."""
        return {"individual_id": individual_id, **{name: key[name] for name in self.key}}


RENDER_KINDS = {
    "video": RenderKind(Video, ("width", "height", "fps", "duration"), "video_id", ", not a render job"),
    "trajectory": RenderKind(Trajectory, ("fps", "duration"), "trajectory_id", " that records no trajectory"),
}


@dataclass(frozen=True)
class ClaimedJob:
    """A leased job with what a worker needs to evaluate it (or, for a render job, to render it)."""

    job: Job
    local_id: int
    genome: dict
    config_json: str
    render: dict | None = None  # render jobs: video_id, width, height, fps, duration, stored_fitness

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> ClaimedJob:
        """Map a `claimed_payloads` row."""
        render = None
        if row["kind"] == "render" and row["video_id"] is not None:
            render = {
                "video_id": row["video_id"],
                "width": row["video_width"],
                "height": row["video_height"],
                "fps": row["video_fps"],
                "duration": row["video_duration"],
                "stored_fitness": row["stored_fitness"],
            }
        elif row["kind"] == "render" and row["trajectory_id"] is not None:
            render = {
                "format": "trajectory",
                "trajectory_id": row["trajectory_id"],
                "fps": row["trajectory_fps"],
                "duration": row["trajectory_duration"],
                "stored_fitness": row["stored_fitness"],
            }
        return cls(
            Job.from_row(row), row["local_id"], json.loads(row["genome_json"]), row["config_json"], render
        )


@dataclass(frozen=True)
class NewIndividual:
    """An individual about to be stored, as evolution produced it."""

    local_id: int
    genome: dict
    parent_ids: tuple[int, ...]
    variation: str
    born: int
    age: int
    phenotype_key: str | None = None


# What a worker reported for one job: evaluation's own result type (one shape from evaluator to store).
Outcome = EvalResult


@dataclass(frozen=True)
class BreedPlan:
    """What the orchestrator decided for a finished generation, in run-local ids.

    With `final` set, the run's last population is recorded and no child is stored.
    """

    population: list[int]
    carried: list[tuple[int, int]]
    children: list[NewIndividual]
    robustness: list[int]
    final: bool


@dataclass(frozen=True)
class BreedInput:
    """What the orchestrator needs to breed a finished generation."""

    run: Run
    candidates: list[Candidate]
    prior_best: float | None
    simulations: int


@dataclass(frozen=True)
class Progress:
    """Counts behind a run's progress report."""

    individuals: dict[str, int]
    jobs: dict[str, int]
    fragile: int
    last_born: int


@dataclass(frozen=True)
class LeaseRef:
    """A (job, lease token) pair a worker holds."""

    job_id: int
    lease_token: str


Breeder = Callable[[BreedInput], BreedPlan]
FragileFn = Callable[[dict, float | None, Outcome], bool | None]  # (run config, fitness, half)


class Store:
    """Runs the named queries on one connection; each public method is one transaction."""

    def __init__(self, conn: sqlite3.Connection) -> None:
        self.conn = conn
        self._q = _queries()

    @classmethod
    def open(cls, path: str | Path) -> Store:
        """Connect to (and migrate) the database at `path`."""
        conn = connect(path)
        migrate(conn)
        return cls(conn)

    def close(self) -> None:
        """Close the connection."""
        self.conn.close()

    def _one(self, query: str, /, **params: Any) -> sqlite3.Row | None:
        return self.conn.execute(self._q[query], params).fetchone()

    def _all(self, query: str, /, **params: Any) -> list[sqlite3.Row]:
        return self.conn.execute(self._q[query], params).fetchall()

    def _scalar(self, query: str, /, **params: Any) -> Any:
        row = self._one(query, **params)
        return None if row is None else row[0]

    # -- runs ---------------------------------------------------------------------------------------

    def create_run(
        self,
        name: str,
        config: dict,
        seed: int,
        generations: int,
        individuals: Sequence[NewIndividual],
        max_attempts: int,
    ) -> int:
        """Store a run with its generation 0 and queue their evaluations, in one transaction.

        Returns:
            The new run's id.
        """
        now = time.time()
        next_id = max((ind.local_id for ind in individuals), default=-1) + 1
        with transaction(self.conn):
            run_id = self._scalar(
                "insert_run",
                name=name,
                config_json=_dumps(config),
                seed=seed,
                generations=generations,
                next_local_id=next_id,
                now=now,
            )
            for ind in individuals:
                self._add_individual(run_id, ind, 0, max_attempts, now)
        return int(run_id)

    def get_run(self, run_id: int) -> Run:
        """Return one run; raise NotFound when there is none."""
        row = self._one("get_run", run_id=run_id)
        if row is None:
            raise NotFound(f"run {run_id} not found")
        return Run.from_row(row)

    def list_runs(self, limit: int = 100, offset: int = 0) -> tuple[list[Run], int]:
        """Return a page of runs, newest first, and the total count."""
        rows = self._all("list_runs", limit=limit, offset=offset)
        return [Run.from_row(r) for r in rows], int(self._scalar("count_runs"))

    def unfinished_runs(self) -> list[int]:
        """Return the ids of runs still running."""
        return [row["id"] for row in self._all("unfinished_runs")]

    def set_run_status(
        self, run_id: int, status: str, allowed: Sequence[str], error: str | None = None
    ) -> bool:
        """Move a run to `status` if it is in one of `allowed`; cancelling also closes queued jobs.

        Returns:
            Whether the run moved.
        """
        now = time.time()
        with transaction(self.conn):
            moved = self._one(
                "set_run_status",
                run_id=run_id,
                status=status,
                allowed=json.dumps(list(allowed)),
                error=error,
                now=now,
            )
            if moved is not None and status == RunStatus.CANCELLED.value:
                self.conn.execute(self._q["cancel_queued_jobs"], {"run_id": run_id, "now": now})
        return moved is not None

    def progress(self, run_id: int) -> Progress:
        """Return the counts for a run's progress report."""
        run = self.get_run(run_id)
        inds = {r["status"]: r["n"] for r in self._all("individual_counts", run_id=run_id)}
        jobs = {r["status"]: r["n"] for r in self._all("job_counts", run_id=run_id)}
        last = int(self._scalar("children_of_generation", run_id=run_id, generation=run.generation) or 0)
        return Progress(inds, jobs, int(self._scalar("fragile_count", run_id=run_id)), last)

    # -- individuals ----------------------------------------------------------------------------------

    def _add_individual(
        self, run_id: int, ind: NewIndividual, generation: int, max_attempts: int, now: float
    ) -> None:
        """Insert a new individual, its lineage and candidacy, and queue or reuse its evaluation."""
        row_id = self._scalar(
            "insert_individual",
            run_id=run_id,
            local_id=ind.local_id,
            born=ind.born,
            age=ind.age,
            genome_json=_dumps(ind.genome),
            parent_ids_json=json.dumps(list(ind.parent_ids)),
            variation=ind.variation,
            phenotype_key=ind.phenotype_key,
            now=now,
        )
        for position, parent in enumerate(ind.parent_ids):
            self.conn.execute(
                self._q["insert_parent"],
                {
                    "child_id": row_id,
                    "position": position,
                    "run_id": run_id,
                    "parent_local_id": parent,
                },
            )
        self._add_candidate(run_id, generation, ind.local_id, ind.age)
        if not self._reuse(run_id, row_id, ind.phenotype_key):
            self._queue(run_id, ind.local_id, "evaluate", 1.0, 0, max_attempts, now)

    def _reuse(self, run_id: int, row_id: int, key: str | None) -> bool:
        """Copy (or wait for) the evaluation of an identical phenotype; False when there is none."""
        if key is None:
            return False
        source = self._one("find_phenotype", run_id=run_id, phenotype_key=key, individual_id=row_id)
        if source is None:
            return False
        if source["status"] == "pending":
            self.conn.execute(self._q["wait_for"], {"source_id": source["id"], "individual_id": row_id})
        else:
            self.conn.execute(
                self._q["copy_evaluation"], {"source_id": source["id"], "individual_id": row_id}
            )
        return True

    def _add_candidate(self, run_id: int, generation: int, local_id: int, age: int) -> None:
        self.conn.execute(
            self._q["insert_candidate"],
            {
                "run_id": run_id,
                "generation": generation,
                "local_id": local_id,
                "age": age,
            },
        )

    def _queue(
        self,
        run_id: int,
        local_id: int,
        kind: str,
        dt_scale: float,
        priority: int,
        max_attempts: int,
        now: float,
    ) -> None:
        self.conn.execute(
            self._q["insert_job"],
            {
                "run_id": run_id,
                "local_id": local_id,
                "kind": kind,
                "dt_scale": dt_scale,
                "priority": priority,
                "max_attempts": max_attempts,
                "now": now,
            },
        )

    def get_individual(self, individual_id: int) -> Individual:
        """Return one individual; raise NotFound when there is none."""
        row = self._one("get_individual", individual_id=individual_id)
        if row is None:
            raise NotFound(f"individual {individual_id} not found")
        return Individual.from_row(row)

    def stored_parent_ids(self, individual_id: int) -> list[int]:
        """Return the stored (global) ids of an individual's parents, in order."""
        return [r["parent_id"] for r in self._all("parent_ids", child_id=individual_id)]

    def lineage(self, individual_id: int) -> list[tuple[Individual, int]]:
        """Return the individual and its ancestors with their distance from it, nearest first."""
        self.get_individual(individual_id)
        return [
            (Individual.from_row(r), r["depth"]) for r in self._all("lineage", individual_id=individual_id)
        ]

    def best(self, run_id: int, k: int) -> list[Individual]:
        """Return the k fittest evaluated individuals of a run."""
        self.get_run(run_id)
        return [Individual.from_row(r) for r in self._all("best_individuals", run_id=run_id, k=k)]

    def candidates(self, run_id: int, generation: int) -> list[Candidate]:
        """Return a generation's candidates in run-local id order."""
        return [Candidate.from_row(r) for r in self._all("candidates", run_id=run_id, generation=generation)]

    def generation_rows(self, run_id: int) -> list[sqlite3.Row]:
        """Return (status, fitness, generation, selected) for every candidate of a run."""
        self.get_run(run_id)
        return self._all("all_candidates", run_id=run_id)

    # -- orchestration --------------------------------------------------------------------------------

    def breed(self, run_id: int, breeder: Breeder, max_attempts: int) -> bool:
        """Breed a finished generation exactly once, without holding the write lock while breeding.

        It reads the run and the generation's candidates in one read snapshot (which blocks no
        writer), checks that the run is running, that its last generation is not bred yet and that
        none of the current generation's candidates is pending, and calls `breeder` with no lock
        held: claims and reports go on meanwhile. It then writes the plan in one short
        `BEGIN IMMEDIATE` transaction that first checks that the run has not moved on (generation,
        budget, status and next id as read; a racing breeder got there first otherwise, and this
        plan is dropped): the population of generation g, the carried survivors and new children as
        candidates of g + 1, their jobs, the robustness re-evaluations, and the advanced generation.
        The inputs cannot change in between: a candidate that is no longer pending keeps its result.
        A run whose last generation is bred ends when no job of it is open.

        Returns:
            Whether this call bred a generation.
        """
        inputs = self._breed_inputs(run_id)
        if inputs is None:
            return False
        plan = breeder(inputs)
        run = inputs.run
        with transaction(self.conn):
            now = time.time()
            again = Run.from_row(self._one("get_run", run_id=run_id))
            if _breed_state(again) != _breed_state(run):
                return False
            self._write_plan(again, plan, max_attempts, now)
        return True

    def _breed_inputs(self, run_id: int) -> BreedInput | None:
        """What breeding the run's current generation needs, read in one snapshot; None when not ready."""
        self.conn.execute("BEGIN")  # deferred and read-only: a consistent snapshot, no lock on writers
        try:
            run = Run.from_row(self._one("get_run", run_id=run_id))
            g = run.generation
            if run.status != RunStatus.RUNNING.value or run.bred_final:
                return None
            if self._scalar("pending_candidates", run_id=run_id, generation=g):
                return None
            prior = self._scalar("prior_best", run_id=run_id, generation=g)
            sims = int(self._scalar("simulations", run_id=run_id))
            return BreedInput(run, self.candidates(run_id, g), prior, sims)
        finally:
            self.conn.execute("COMMIT")

    def ready(self, run_id: int) -> bool:
        """Cheap read-only check: might `breed` or `finish_if_complete` do something for this run?"""
        run = self.get_run(run_id)
        if run.status != RunStatus.RUNNING.value:
            return False
        if run.bred_final:
            return not self._scalar("open_jobs", run_id=run_id)
        return not self._scalar("pending_candidates", run_id=run_id, generation=run.generation)

    def _write_plan(self, run: Run, plan: BreedPlan, max_attempts: int, now: float) -> None:
        """Store a breeding plan (inside the caller's write transaction)."""
        g = run.generation
        for local_id in plan.population:
            self.conn.execute(
                self._q["select_candidate"], {"run_id": run.id, "generation": g, "local_id": local_id}
            )
        for local_id in plan.robustness:
            self._queue(run.id, local_id, "robustness", 0.5, 1, max_attempts, now)
        next_id = run.next_local_id
        if not plan.final:
            for local_id, age in plan.carried:
                self._add_candidate(run.id, g + 1, local_id, age)
            for child in plan.children:
                self._add_individual(run.id, child, g + 1, max_attempts, now)
                next_id = max(next_id, child.local_id + 1)
        self.conn.execute(
            self._q["advance_run"],
            {
                "run_id": run.id,
                "generation": g if plan.final else g + 1,
                "next_local_id": next_id,
                "bred_final": int(plan.final),
                "now": now,
            },
        )

    def finish_if_complete(self, run_id: int) -> bool:
        """Mark a running run done once its budget is bred and no job of it is open."""
        now = time.time()
        with transaction(self.conn):
            run = Run.from_row(self._one("get_run", run_id=run_id))
            if run.status != RunStatus.RUNNING.value or not run.bred_final:
                return False
            if self._scalar("open_jobs", run_id=run_id):
                return False
            self._one(
                "set_run_status", run_id=run_id, status="done", allowed='["running"]', error=None, now=now
            )
        return True

    # -- jobs -----------------------------------------------------------------------------------------

    def claim(
        self, worker_id: str, limit: int, lease_s: float, only_run: int | None = None
    ) -> tuple[str, list[ClaimedJob]]:
        """Lease up to `limit` queued jobs of one run, kind and dt scale (the oldest first); of run
        `only_run` alone when given (an in-process `voxevo evolve` serves its own run only).

        Returns:
            The lease token and the claimed jobs with their payload data (empty when the queue is).
        """
        now = time.time()
        token = secrets.token_hex(8)
        with transaction(self.conn):
            self.conn.execute(self._q["worker_alive"], {"worker_id": worker_id})
            head = self._one("next_claimable", only_run=only_run)
            if head is None:
                return token, []
            self._all(
                "claim_jobs",
                worker_id=worker_id,
                lease_token=token,
                lease_until=now + lease_s,
                now=now,
                run_id=head["run_id"],
                kind=head["kind"],
                dt_scale=head["dt_scale"],
                suspect=head["suspect"],
                limit=1 if head["suspect"] else limit,
            )
            rows = self._all("claimed_payloads", lease_token=token)
        return token, [ClaimedJob.from_row(r) for r in rows]

    def heartbeat(self, worker_id: str, leases: Sequence[LeaseRef], lease_s: float) -> list[int]:
        """Extend the leases this worker still holds.

        Returns:
            The ids of the jobs whose lease was extended, or that this worker already finished under
            this lease (a heartbeat that crossed the report); the others are lost.
        """
        now = time.time()
        held = []
        with transaction(self.conn):
            for ref in leases:
                row = self._one(
                    "extend_lease",
                    job_id=ref.job_id,
                    worker_id=worker_id,
                    lease_token=ref.lease_token,
                    lease_until=now + lease_s,
                    now=now,
                )
                if row is not None or self._finished(ref.job_id, worker_id, ref.lease_token):
                    held.append(ref.job_id)
        return held

    def grant_grace(self, lease_s: float) -> int:
        """After a restart: let every lease run for at least one more lease period from now.

        While the server was down no heartbeat could arrive, so leases that ran out meanwhile say
        nothing about their workers; those still working heartbeat or report within the grace.

        Returns:
            How many leases were extended.
        """
        now = time.time()
        with transaction(self.conn):
            return len(self._all("grace_leases", until=now + lease_s, now=now))

    def release(self, worker_id: str, leases: Sequence[LeaseRef]) -> list[int]:
        """Give held jobs back to the queue without counting the attempt; returns the released ids."""
        now = time.time()
        released = []
        with transaction(self.conn):
            for ref in leases:
                row = self._one(
                    "release_job",
                    job_id=ref.job_id,
                    worker_id=worker_id,
                    lease_token=ref.lease_token,
                    now=now,
                )
                if row is not None:
                    released.append(ref.job_id)
        return released

    def get_job(self, job_id: int) -> Job:
        """Return one job; raise NotFound when there is none."""
        row = self._one("get_job", job_id=job_id)
        if row is None:
            raise NotFound(f"job {job_id} not found")
        return Job.from_row(row)

    def _finished(self, job_id: int, worker_id: str, token: str) -> Job | None:
        """The job, when this worker already finished it under this lease (its report is stored)."""
        row = self._one("finished_lease", job_id=job_id, worker_id=worker_id, lease_token=token)
        return None if row is None else Job.from_row(row)

    def _held(self, job_id: int, worker_id: str, token: str) -> Job:
        row = self._one("held_job", job_id=job_id, worker_id=worker_id, lease_token=token)
        if row is None:
            if self._one("get_job", job_id=job_id) is None:
                raise NotFound(f"job {job_id} not found")
            raise LeaseLost(f"job {job_id}: worker {worker_id!r} no longer holds this lease")
        return Job.from_row(row)

    def complete(self, job_id: int, worker_id: str, token: str, outcome: Outcome, fragile: FragileFn) -> Job:
        """Record a job's result, if the worker still holds its lease.

        Raises:
            LeaseLost: the lease moved on; nothing was written.
            NotFound: no such job.
        """
        with transaction(self.conn):
            return self._finished(job_id, worker_id, token) or self._complete(
                job_id, worker_id, token, outcome, fragile
            )

    def report_many(
        self, worker_id: str, items: Sequence[tuple[LeaseRef, Outcome | str]], fragile: FragileFn
    ) -> list[tuple[int, str | None, Job | None]]:
        """Record several results (an Outcome) or failed attempts (an error text) in one transaction.

        Each item whose lease is lost is refused on its own; the others are written. An item this
        worker already reported under the same lease (a report retried after a lost answer) is
        accepted again and written once.

        Returns:
            `(job_id, refusal or None, job or None)` per item, in order.
        """
        answers: list[tuple[int, str | None, Job | None]] = []
        now = time.time()
        with transaction(self.conn):
            for ref, report in items:
                try:
                    done = self._finished(ref.job_id, worker_id, ref.lease_token)
                    if done is not None:
                        answers.append((ref.job_id, None, done))
                        continue
                    if isinstance(report, Outcome):
                        job = self._complete(ref.job_id, worker_id, ref.lease_token, report, fragile)
                    else:
                        job = self._held(ref.job_id, worker_id, ref.lease_token)
                        self._fail_attempt(job, report, now)
                    answers.append((ref.job_id, None, job))
                except (LeaseLost, NotFound) as exc:
                    answers.append((ref.job_id, str(exc), None))
        return answers

    def _complete(self, job_id: int, worker_id: str, token: str, outcome: Outcome, fragile: FragileFn) -> Job:
        now = time.time()
        job = self._held(job_id, worker_id, token)
        if job.kind == "render":  # only an upload completes a render job
            self._fail_attempt(job, "a render job is completed by uploading its video", now)
            return job
        if job.kind == "robustness":
            ind = self.get_individual(job.individual_id)
            half = outcome.fitness if outcome.status == "ok" else None
            flag = fragile(self.get_run(job.run_id).config, ind.fitness, outcome)
            self.conn.execute(
                self._q["store_robustness"],
                {
                    "individual_id": job.individual_id,
                    "fitness_half": half,
                    "fragile": None if flag is None else int(flag),
                },
            )
        else:
            self._store_evaluation(job, worker_id, outcome, now)
        self.conn.execute(
            self._q["finish_job"], {"job_id": job_id, "status": "done", "error": None, "now": now}
        )
        return job

    def _store_evaluation(self, job: Job, worker_id: str, outcome: Outcome, now: float) -> None:
        fitness = outcome.fitness if outcome.status == "ok" else None
        self.conn.execute(
            self._q["store_evaluation"],
            {
                "individual_id": job.individual_id,
                "status": outcome.status,
                "fitness": fitness,
                "objectives_json": _dumps(outcome.objectives),
                "metrics_json": _dumps(outcome.metrics),
                "error": outcome.reason,
                "worker_id": worker_id,
                "wall_s": outcome.wall_s,
                "now": now,
            },
        )
        self.conn.execute(self._q["copy_to_waiters"], {"source_id": job.individual_id})
        if fitness is not None:
            self.conn.execute(
                self._q["update_best"],
                {
                    "run_id": job.run_id,
                    "fitness": fitness,
                    "individual_id": job.individual_id,
                    "now": now,
                },
            )

    def fail(self, job_id: int, worker_id: str, token: str, error: str) -> Job:
        """Record a failed attempt: requeue the job, or fail it (and its individual) at max_attempts
        failures that the evaluation reported (expired leases do not count).

        Returns:
            The job as it was before the failure was recorded.

        Raises:
            LeaseLost: the lease moved on; nothing was written.
            NotFound: no such job.
        """
        now = time.time()
        with transaction(self.conn):
            done = self._finished(job_id, worker_id, token)
            if done is not None:
                return done
            job = self._held(job_id, worker_id, token)
            self._fail_attempt(job, error, now)
        return job

    def _fail_attempt(self, job: Job, error: str, now: float) -> bool:
        """Count a failure the evaluation reported: requeue the job, or fail it at max_attempts
        failures; returns whether it ended."""
        failures = job.failures + 1
        if failures < job.max_attempts:
            self.conn.execute(self._q["requeue_job"], {"job_id": job.id, "error": error, "now": now})
            return False
        self.conn.execute(self._q["count_failure"], {"job_id": job.id})
        self._end_failed(job, f"failed after {failures} failed attempts: {error}", now)
        return True

    def _end_failed(self, job: Job, reason: str, now: float) -> None:
        """Close a job as failed for good; an evaluation's individual (and its waiters) fail with it."""
        self.conn.execute(
            self._q["finish_job"], {"job_id": job.id, "status": "failed", "error": reason, "now": now}
        )
        if job.kind == "evaluate":
            self.conn.execute(
                self._q["fail_individual"], {"individual_id": job.individual_id, "error": reason, "now": now}
            )
            self.conn.execute(
                self._q["fail_waiters"], {"source_id": job.individual_id, "error": reason, "now": now}
            )
        elif job.kind == "render":
            self.conn.execute(self._q["video_failed"], {"job_id": job.id, "error": reason, "now": now})
            self.conn.execute(self._q["trajectory_failed"], {"job_id": job.id, "error": reason, "now": now})

    def requeue_expired(self) -> list[int]:
        """Return expired leases to the queue.

        An expiry is an infrastructure fault (a worker died, the network or the server was away) and
        never counts as a failed attempt. Only when a job's lease ran out on SILENT_WORKERS_TO_FAIL
        different workers, none of which claimed again afterwards, is the genome taken to kill its
        evaluator, and the job fails for good with that reason.

        Returns:
            The ids of runs in which a job ended, so the orchestrator can look at them.
        """
        now = time.time()
        ended = set()
        with transaction(self.conn):
            for row in self._all("expired_jobs", now=now):
                job = Job.from_row(row)
                error = f"lease expired (worker {job.worker_id})"
                self.conn.execute(self._q["requeue_expired_job"], {"job_id": job.id, "error": error, "now": now})
                if job.worker_id is None:
                    continue
                self.conn.execute(
                    self._q["record_expiry"], {"job_id": job.id, "worker_id": job.worker_id, "now": now}
                )
                silent = [r["worker_id"] for r in self._all("silent_workers", job_id=job.id)]
                if len(silent) >= SILENT_WORKERS_TO_FAIL:
                    reason = (
                        f"failed: its lease ran out on {len(silent)} different workers that were never "
                        f"heard from again ({', '.join(silent)}), so the genome is taken to kill the "
                        "process that evaluates it"
                    )
                    self._end_failed(job, reason, now)
                    ended.add(job.run_id)
        return sorted(ended)

    # -- render artefacts (videos, and trajectories for the dashboard's 3D replay) -------------------

    def request_render(
        self, kind: str, individual_id: int, key: dict[str, Any], max_attempts: int, retry: bool = False
    ) -> RenderArtefact:
        """Return an individual's artefact of this kind and key, queueing its render job if new.

        The job is a render job (priority, claimable in finished runs, never holding a run open); what
        it renders is the artefact row that points at it.

        Args:
            kind: "video" or "trajectory" (RENDER_KINDS).
            individual_id: the individual.
            key: the kind's key columns (a video's width, height, fps, duration; a trajectory's fps,
                duration).
            max_attempts: attempts of the render job before it fails for good.
            retry: queue a new render job unless one is pending (after a failure, or a lost file).

        Raises:
            NotFound: no such individual.
        """
        spec = RENDER_KINDS[kind]
        self.get_individual(individual_id)
        now = time.time()
        params = spec.params(individual_id, key)
        with transaction(self.conn):
            row = self._one(f"find_{kind}", **params)
            if row is None:
                artefact_id = self._scalar(f"insert_{kind}", **params, now=now)
            elif retry and row["status"] != "pending":
                artefact_id = row["id"]
            else:
                return spec.row.from_row(row)
            job_id = self._scalar(
                "insert_render_job",
                individual_id=individual_id,
                priority=RENDER_PRIORITY,
                max_attempts=max_attempts,
                now=now,
            )
            requeue = {spec.id: artefact_id, "job_id": job_id, "now": now}
            self.conn.execute(self._q[f"requeue_{kind}"], requeue)
            return spec.row.from_row(self._one(f"get_{kind}", **{spec.id: artefact_id}))

    def find_render(self, kind: str, individual_id: int, key: dict[str, Any]) -> RenderArtefact | None:
        """Return an individual's artefact of this kind and key if it was requested; writes nothing."""
        spec = RENDER_KINDS[kind]
        row = self._one(f"find_{kind}", **spec.params(individual_id, key))
        return None if row is None else spec.row.from_row(row)

    def get_render(self, kind: str, artefact_id: int) -> RenderArtefact:
        """Return one artefact of this kind; raise NotFound when there is none."""
        spec = RENDER_KINDS[kind]
        row = self._one(f"get_{kind}", **{spec.id: artefact_id})
        if row is None:
            raise NotFound(f"{kind} {artefact_id} not found")
        return spec.row.from_row(row)

    def finish_render(
        self,
        kind: str,
        job_id: int,
        worker_id: str,
        token: str,
        place: Callable[[RenderArtefact], tuple[Path, dict[str, Any]]],
        fitness: float | None,
    ) -> RenderArtefact:
        """Record an uploaded artefact, if the worker still holds the render job's lease.

        Args:
            kind: "video" or "trajectory" (RENDER_KINDS).
            job_id: the render job.
            worker_id: the uploading worker.
            token: its lease token.
            place: checks the upload, writes it into the cache for this artefact and returns its path
                and the kind's extra columns (a trajectory's frames); called inside the transaction,
                after the lease check, so whatever it raises (a bad upload) writes nothing.
            fitness: the fitness the worker's replay gave, or None.

        Raises:
            LeaseLost: the lease moved on (or the job renders no artefact of this kind); nothing was
                written.
            NotFound: no such job.
        """
        spec = RENDER_KINDS[kind]
        now = time.time()
        with transaction(self.conn):
            job = self._held(job_id, worker_id, token)
            row = self._one(f"{kind}_of_job", job_id=job_id)
            if job.kind != "render" or row is None:
                raise LeaseLost(f"job {job_id} is a {job.kind} job{spec.not_this}")
            path, extra = place(spec.row.from_row(row))
            self.conn.execute(
                self._q[f"{kind}_ready"],
                {
                    spec.id: row["id"],
                    "path": str(path),
                    "bytes": path.stat().st_size,
                    **extra,
                    "fitness": fitness,
                    "now": now,
                },
            )
            self.conn.execute(
                self._q["finish_job"], {"job_id": job_id, "status": "done", "error": None, "now": now}
            )
        return self.get_render(kind, row["id"])

    def children(self, individual_id: int, limit: int = 1000) -> list[Individual]:
        """Return the individuals bred from this one (it is one of their parents), oldest first.

        Raises:
            NotFound: no such individual.
        """
        self.get_individual(individual_id)
        return [Individual.from_row(r) for r in self._all("children", parent_id=individual_id, limit=limit)]
