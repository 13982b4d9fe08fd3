"""Provides the runs part of the store: runs, individuals, lineage, candidates and breeding (runs.sql)."""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from evolution.population import Individual
from evolution.result import EvalResult
from evolution.status import EvalStatus
from server.db import transaction
from server.store.base import NotFound, dumps, loads
from server.store.queue import Job, QueueStore
from server.store.status import PENDING, JobKind, RunStatus

EVALUATION_PRIORITY = 0
ROBUSTNESS_PRIORITY = 1  # re-evaluations of new bests go before the next generation's evaluations
ROBUSTNESS_DT_SCALE = 0.5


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

    def breed_state(self) -> tuple:
        """What must not change between reading a generation and writing its breeding plan."""
        return (self.status, self.generation, self.bred_final, self.next_local_id)


@dataclass(frozen=True)
class StoredIndividual:
    """An individual row: evolution's Individual (its run-local id, genome, parents' run-local ids,
    variation, generation born and age then) with its stored id, run and phenotype key, its evaluation
    (status, fitness, objectives, metrics, error; copied from `reused_from` for an identical phenotype),
    its half-time-step re-evaluation (fitness_half, fragile) and who evaluated it when."""

    id: int
    run_id: int
    individual: Individual
    phenotype_key: str | None
    status: str  # PENDING until its evaluation ends, then an EvalStatus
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

    @property
    def local_id(self) -> int:
        """Its run-local id (evolution's Individual.id)."""
        return self.individual.id

    @property
    def genome(self) -> dict[str, Any]:
        """The genome's JSON form."""
        return self.individual.genome

    @property
    def parent_ids(self) -> tuple[int, ...]:
        """The parents' run-local ids."""
        return self.individual.parent_ids

    @property
    def variation(self) -> str:
        """What made it."""
        return self.individual.variation

    @property
    def born(self) -> int:
        """The generation it was created for."""
        return self.individual.born

    @property
    def age(self) -> int:
        """Its age when it was created (a candidate's age in later generations is Candidate.age)."""
        return self.individual.age

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> StoredIndividual:
        """Map an `individual` row (extra joined columns are ignored)."""
        individual = Individual(
            row["local_id"],
            json.loads(row["genome_json"]),
            tuple(json.loads(row["parent_ids_json"])),
            row["variation"],
            row["born"],
            row["age"],
        )
        return cls(
            id=row["id"],
            run_id=row["run_id"],
            individual=individual,
            phenotype_key=row["phenotype_key"],
            status=row["status"],
            fitness=row["fitness"],
            objectives=loads(row["objectives_json"]),
            metrics=loads(row["metrics_json"]),
            error=row["error"],
            reused_from=row["reused_from"],
            fitness_half=row["fitness_half"],
            fragile=None if row["fragile"] is None else bool(row["fragile"]),
            worker_id=row["worker_id"],
            eval_wall_s=row["eval_wall_s"],
            evaluated_at=row["evaluated_at"],
            created_at=row["created_at"],
        )


@dataclass(frozen=True)
class Candidate:
    """An individual competing in one generation, with its age there."""

    individual: StoredIndividual
    generation: int
    age: int
    selected: bool

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> Candidate:
        """Map a `candidates` row."""
        return cls(
            StoredIndividual.from_row(row), row["generation"], row["candidate_age"], bool(row["selected"])
        )


@dataclass(frozen=True)
class NewIndividual:
    """An individual about to be stored: evolution's Individual (its `cost`, the estimated evaluation
    work in voxel-steps, orders the queue) and its phenotype key (None: never reused)."""

    individual: Individual
    phenotype_key: str | None = None


@dataclass(frozen=True)
class BreedPlan:
    """What the orchestrator decided for a finished generation, in run-local ids.

    With `final` set, the run's last population is recorded and no child is stored. A MAP-Elites
    generation's population is its archive: `cells` gives each elite's cell and `bodies` what breeding
    measured of its body (evolution.map_elites.BodyMeasure.to_dict()); both are empty otherwise.
    """

    population: list[int]
    carried: list[tuple[int, int]]
    children: list[NewIndividual]
    robustness: list[int]
    final: bool
    cells: dict[int, int] = field(default_factory=dict)
    bodies: dict[int, dict[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class ArchiveElite:
    """One filled cell of a stored MAP-Elites archive: the elite and what breeding measured of its body."""

    cell: int
    individual: StoredIndividual
    body: dict[str, Any] | None  # {"descriptors": {name: value}, "counts": {n_voxels, n_soft, ...}}

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> ArchiveElite:
        """Map an `archive_elites` row."""
        return cls(row["cell"], StoredIndividual.from_row(row), loads(row["body_json"]))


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
class RobustnessCheck:
    """A stored half-time-step re-evaluation the orchestrator has not judged yet (Store.set_fragile)."""

    individual_id: int
    run_config: dict
    full: float  # the individual's fitness at the run's time step
    half: float | None  # its fitness at half the time step; None when that evaluation had none

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> RobustnessCheck:
        """Map an `unjudged_*` row."""
        return cls(row["individual_id"], json.loads(row["config_json"]), row["fitness"], row["fitness_half"])


Breeder = Callable[[BreedInput], BreedPlan]


class RunStore(QueueStore):
    """The runs part, on the queue part (it queues its individuals' evaluations): each public method is
    one transaction (or one read)."""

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
        next_id = max((new.individual.id for new in individuals), default=-1) + 1
        with transaction(self.conn):
            run_id = self._scalar(
                "insert_run",
                name=name,
                config_json=dumps(config),
                seed=seed,
                generations=generations,
                next_local_id=next_id,
                now=now,
            )
            for new in individuals:
                self._add_individual(run_id, new, 0, max_attempts, now)
        self._refresh_statistics()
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
            if moved is not None and status == RunStatus.CANCELLED:
                self._cancel_queued(run_id, now)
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
        self, run_id: int, new: NewIndividual, generation: int, max_attempts: int, now: float
    ) -> None:
        """Insert a new individual, its lineage and candidacy, and queue or reuse its evaluation."""
        ind = new.individual
        row_id = self._scalar(
            "insert_individual",
            run_id=run_id,
            local_id=ind.id,
            born=ind.born,
            age=ind.age,
            genome_json=dumps(ind.genome),
            parent_ids_json=json.dumps(list(ind.parent_ids)),
            variation=ind.variation,
            phenotype_key=new.phenotype_key,
            now=now,
        )
        for position, parent in enumerate(ind.parent_ids):
            self._exec(
                "insert_parent", child_id=row_id, position=position, run_id=run_id, parent_local_id=parent
            )
        self._add_candidate(run_id, generation, ind.id, ind.age)
        if not self._reuse(run_id, row_id, new.phenotype_key):
            self._queue(run_id, ind.id, JobKind.EVALUATE, 1.0, EVALUATION_PRIORITY, max_attempts, now,
                        cost=ind.cost)

    def _reuse(self, run_id: int, row_id: int, key: str | None) -> bool:
        """Copy (or wait for) the evaluation of an identical phenotype; False when there is none."""
        if key is None:
            return False
        source = self._one("find_phenotype", run_id=run_id, phenotype_key=key, individual_id=row_id)
        if source is None:
            return False
        if source["status"] == PENDING:
            self._exec("wait_for", source_id=source["id"], individual_id=row_id)
        else:
            self._exec("copy_evaluation", source_id=source["id"], individual_id=row_id)
        return True

    def _add_candidate(self, run_id: int, generation: int, local_id: int, age: int) -> None:
        self._exec("insert_candidate", run_id=run_id, generation=generation, local_id=local_id, age=age)

    def get_individual(self, individual_id: int) -> StoredIndividual:
        """Return one individual; raise NotFound when there is none."""
        row = self._one("get_individual", individual_id=individual_id)
        if row is None:
            raise NotFound(f"individual {individual_id} not found")
        return StoredIndividual.from_row(row)

    def stored_parent_ids(self, individual_id: int) -> list[int]:
        """Return the stored (global) ids of an individual's parents, in order."""
        return [r["parent_id"] for r in self._all("parent_ids", child_id=individual_id)]

    def lineage(self, individual_id: int) -> list[tuple[StoredIndividual, int]]:
        """Return the individual and its ancestors with their distance from it, nearest first."""
        self.get_individual(individual_id)
        rows = self._all("lineage", individual_id=individual_id)
        return [(StoredIndividual.from_row(r), r["depth"]) for r in rows]

    def children(self, individual_id: int, limit: int = 1000) -> list[StoredIndividual]:
        """Return the individuals bred from this one (it is one of their parents), oldest first.

        Raises:
            NotFound: no such individual.
        """
        self.get_individual(individual_id)
        rows = self._all("children", parent_id=individual_id, limit=limit)
        return [StoredIndividual.from_row(r) for r in rows]

    def best(self, run_id: int, k: int) -> list[StoredIndividual]:
        """Return the k fittest evaluated individuals of a run."""
        self.get_run(run_id)
        return [StoredIndividual.from_row(r) for r in self._all("best_individuals", run_id=run_id, k=k)]

    def candidates(self, run_id: int, generation: int) -> list[Candidate]:
        """Return a generation's candidates in run-local id order."""
        return [Candidate.from_row(r) for r in self._all("candidates", run_id=run_id, generation=generation)]

    def archive(self, run_id: int) -> tuple[int | None, list[ArchiveElite]]:
        """Return a run's latest stored MAP-Elites archive: its generation and elites by cell, read in
        one snapshot; (None, []) before the first one is bred (or for another algorithm's run).

        Raises:
            NotFound: no such run.
        """
        self.get_run(run_id)
        self.conn.execute("BEGIN")  # deferred and read-only: the generation and its elites agree
        try:
            generation = self._scalar("archive_generation", run_id=run_id)
            if generation is None:
                return None, []
            rows = self._all("archive_elites", run_id=run_id, generation=generation)
            return int(generation), [ArchiveElite.from_row(r) for r in rows]
        finally:
            self.conn.execute("COMMIT")

    def generation_rows(self, run_id: int) -> list[sqlite3.Row]:
        """Return (status, fitness, generation, selected) for every candidate of a run."""
        self.get_run(run_id)
        return self._all("all_candidates", run_id=run_id)

    # -- results (the queue part's hooks, inside its report transactions) --------------------------

    def _record_result(self, job: Job, worker_id: str, outcome: EvalResult, now: float) -> None:
        if job.kind == JobKind.ROBUSTNESS:
            self._store_robustness(job.individual_id, outcome)
        else:
            self._store_evaluation(job.individual_id, job.run_id, worker_id, outcome, now)

    def _record_failure(self, job: Job, reason: str, now: float) -> None:
        if job.kind == JobKind.EVALUATE:
            self._fail_individual(job.individual_id, reason, now)
        super()._record_failure(job, reason, now)

    def _store_evaluation(
        self, individual_id: int, run_id: int, worker_id: str, outcome: EvalResult, now: float
    ) -> None:
        """Record an individual's evaluation, hand it to the individuals waiting on it, update the run's best."""
        fitness = outcome.fitness if outcome.status == EvalStatus.OK else None
        self._exec(
            "store_evaluation",
            individual_id=individual_id,
            status=outcome.status,
            fitness=fitness,
            objectives_json=dumps(outcome.objectives),
            metrics_json=dumps(outcome.metrics),
            error=outcome.reason,
            worker_id=worker_id,
            wall_s=outcome.wall_s,
            now=now,
        )
        self._exec("copy_to_waiters", source_id=individual_id)
        if fitness is not None:
            self._exec("update_best", run_id=run_id, fitness=fitness, individual_id=individual_id, now=now)

    def _store_robustness(self, individual_id: int, outcome: EvalResult) -> None:
        """Record a half-time-step re-evaluation, unjudged (the orchestrator judges it after the commit)."""
        half = outcome.fitness if outcome.status == EvalStatus.OK else None
        self._exec("store_robustness", individual_id=individual_id, fitness_half=half)

    def _fail_individual(self, individual_id: int, reason: str, now: float) -> None:
        """An individual whose evaluation failed for good fails with its waiters."""
        self._exec("fail_individual", individual_id=individual_id, error=reason, now=now)
        self._exec("fail_waiters", source_id=individual_id, error=reason, now=now)

    def unjudged(self, job_ids: Sequence[int]) -> list[RobustnessCheck]:
        """Return the stored re-evaluations among these jobs whose fragility is not judged yet; writes nothing."""
        return [
            RobustnessCheck.from_row(r)
            for r in self._all("unjudged_of_jobs", job_ids=json.dumps(list(job_ids)))
        ]

    def unjudged_in_run(self, run_id: int) -> list[RobustnessCheck]:
        """Return every stored re-evaluation of a run whose fragility is not judged yet (after a restart)."""
        return [RobustnessCheck.from_row(r) for r in self._all("unjudged_of_run", run_id=run_id)]

    def set_fragile(self, individual_id: int, fragile: bool | None) -> None:
        """Record the orchestrator's judgement of a re-evaluation (the first judgement stays)."""
        with transaction(self.conn):
            self._exec(
                "set_fragile", individual_id=individual_id, fragile=None if fragile is None else int(fragile)
            )

    # -- breeding -------------------------------------------------------------------------------------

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
        with transaction(self.conn):
            now = time.time()
            again = Run.from_row(self._row("get_run", run_id=run_id))
            if again.breed_state() != inputs.run.breed_state():
                return False
            self._write_plan(again, plan, max_attempts, now)
        self._refresh_statistics()
        return True

    def _breed_inputs(self, run_id: int) -> BreedInput | None:
        """What breeding the run's current generation needs, read in one snapshot; None when not ready."""
        self.conn.execute("BEGIN")  # deferred and read-only: a consistent snapshot, no lock on writers
        try:
            run = Run.from_row(self._row("get_run", run_id=run_id))
            g = run.generation
            if run.status != RunStatus.RUNNING or run.bred_final:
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
        if run.status != RunStatus.RUNNING:
            return False
        if run.bred_final:
            return not self._scalar("open_jobs", run_id=run_id)
        return not self._scalar("pending_candidates", run_id=run_id, generation=run.generation)

    def _write_plan(self, run: Run, plan: BreedPlan, max_attempts: int, now: float) -> None:
        """Store a breeding plan (inside the caller's write transaction)."""
        g = run.generation
        for local_id in plan.population:
            self._exec("select_candidate", run_id=run.id, generation=g, local_id=local_id,
                       cell=plan.cells.get(local_id))
        for local_id, body in plan.bodies.items():
            self._exec("set_body", run_id=run.id, local_id=local_id, body_json=dumps(body))
        for local_id in plan.robustness:
            self._queue(
                run.id,
                local_id,
                JobKind.ROBUSTNESS,
                ROBUSTNESS_DT_SCALE,
                ROBUSTNESS_PRIORITY,
                max_attempts,
                now,
            )
        next_id = run.next_local_id
        if not plan.final:
            for local_id, age in plan.carried:
                self._add_candidate(run.id, g + 1, local_id, age)
            for child in plan.children:
                self._add_individual(run.id, child, g + 1, max_attempts, now)
                next_id = max(next_id, child.individual.id + 1)
        self._exec(
            "advance_run",
            run_id=run.id,
            generation=g if plan.final else g + 1,
            next_local_id=next_id,
            bred_final=int(plan.final),
            now=now,
        )

    def finish_if_complete(self, run_id: int) -> bool:
        """Mark a running run done once its budget is bred and no job of it is open."""
        now = time.time()
        with transaction(self.conn):
            run = Run.from_row(self._row("get_run", run_id=run_id))
            if run.status != RunStatus.RUNNING or not run.bred_final:
                return False
            if self._scalar("open_jobs", run_id=run_id):
                return False
            self._one(
                "set_run_status",
                run_id=run_id,
                status=RunStatus.DONE,
                allowed=json.dumps([RunStatus.RUNNING]),
                error=None,
                now=now,
            )
        return True
