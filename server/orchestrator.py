"""Drives runs: creates generation 0, breeds each finished generation once, resumes after restarts."""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

from evolution.config import ConfigError, RunLimits, limit_errors
from evolution.evaluate import is_fragile, robustness_checks
from evolution.population import Evaluated, Individual
from evolution.result import EvalResult
from server.evo import Evolution, RunSettings, load_evolution
from server.plausible import FitnessBound, fitness_bound
from server.schemas import BadInput, check_plain, parse_yaml
from server.settings import ServerSettings
from server.storage import is_full_error
from server.store import (
    BreedInput,
    BreedPlan,
    Candidate,
    Job,
    NewIndividual,
    NotFound,
    RobustnessCheck,
    RunStatus,
    Store,
)

log = logging.getLogger("voxevo.server")

MAX_BREEDS_PER_CALL = 1000  # generations whose evaluations were all reused can chain
CONFIG_CACHE = 256  # validated run configs kept (each run's is validated once per server process)


class ConfigRefused(ValueError):
    """A run config that is invalid or over the server's limits; the message names the field."""


@dataclass(frozen=True)
class RunRequest:
    """A validated run: its typed config and the name it is stored under."""

    cfg: RunSettings
    name: str

    @cached_property
    def config(self) -> dict[str, Any]:
        """The effective config, JSON form (what the store keeps and the workers get)."""
        return self.cfg.model_dump(mode="json")

    @property
    def seed(self) -> int:
        """The run's seed."""
        return int(self.cfg.seed)

    @property
    def generations(self) -> int:
        """Breeding steps after generation 0."""
        return int(self.cfg.generations)


@dataclass
class _RunTurn:
    """One thread at a time advances a run; a call that finds it busy leaves a note (`again`)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    again: bool = False


class QueueSignal:
    """A counter that moves whenever this process may have queued evaluations (a run created, a
    generation bred, a lease requeued, a job released or failed): a waiting claim looks at the queue
    again when it moves.

    It is only a hint. A claim also looks again every half second by itself (CLAIM_RECHECK_S), which
    finds what another process writes into the same database file and the render jobs users ask for.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._version = 0

    @property
    def version(self) -> int:
        """The current count."""
        return self._version

    def bump(self) -> None:
        """Say that jobs may have been queued."""
        with self._lock:
            self._version += 1


@dataclass(frozen=True)
class WorkerSeen:
    """A worker as this server process last heard from it (GET /workers)."""

    worker_id: str
    seen_s: float  # since its last claim or heartbeat
    connected_s: float  # since this process first heard from it, without a silence over the window
    job_ids: tuple[int, ...]  # the jobs it held then: claimed, or heartbeated while it works


@dataclass
class _Heard:
    first: float  # time.monotonic() s
    last: float
    job_ids: tuple[int, ...] = ()


class WorkerRegistry:
    """When this process last heard a claim or heartbeat from each worker, and the jobs it held then:
    how many workers share the queue, and which are connected (the dashboard's header, GET /workers)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._heard: dict[str, _Heard] = {}

    def active(self, worker_id: str, within_s: float) -> int:
        """Note a claim or heartbeat from `worker_id` now; returns how many workers were heard from
        within `within_s` (the others are forgotten)."""
        now = time.monotonic()
        with self._lock:
            heard = self._heard.get(worker_id)
            if heard is None or now - heard.last > within_s:
                self._heard[worker_id] = _Heard(first=now, last=now)
            else:
                heard.last = now
            for gone in [w for w, h in self._heard.items() if now - h.last > within_s]:
                del self._heard[gone]
            return len(self._heard)

    def holds(self, worker_id: str, job_ids: Sequence[int]) -> None:
        """Note the jobs `worker_id` holds now (its claim's answer, or the leases its heartbeat kept);
        a worker not heard from (`active`) is not added."""
        with self._lock:
            heard = self._heard.get(worker_id)
            if heard is not None:
                heard.job_ids = tuple(job_ids)

    def snapshot(self, within_s: float, limit: int) -> tuple[list[WorkerSeen], int]:
        """The workers heard from within `within_s`, most recently heard first; changes nothing.

        Args:
            within_s: how recently a connected worker was heard from (the lease time).
            limit: the most workers listed.

        Returns:
            (up to `limit` workers, how many there are in all).
        """
        now = time.monotonic()
        with self._lock:
            recent = [(w, h.first, h.last, h.job_ids) for w, h in self._heard.items() if now - h.last <= within_s]
        recent.sort(key=lambda item: (-item[2], item[0]))
        listed = [
            WorkerSeen(worker_id=w, seen_s=now - last, connected_s=now - first, job_ids=jobs)
            for w, first, last, jobs in recent[:limit]
        ]
        return listed, len(recent)


class Orchestrator:
    """Turns evolution's pure functions into stored generations and queued jobs."""

    def __init__(self, settings: ServerSettings, evolution: Evolution | None = None) -> None:
        self.settings = settings
        self.queued = QueueSignal()  # waiting claims (server.api.routes.jobs) watch it
        self.workers = WorkerRegistry()  # claims share the queue among the workers heard from
        self._evolution = evolution
        self._turns: dict[int, _RunTurn] = {}
        self._turns_lock = threading.Lock()
        self._configs: dict[str, RunSettings] = {}  # canonical JSON -> validated config
        self._bounds: dict[int, FitnessBound | None] = {}  # run id -> its plausible fitness bound

    @cached_property
    def evo(self) -> Evolution:
        """The evolution the settings name (server.evo.load_evolution), resolved on first use."""
        return self._evolution or load_evolution(self.settings.evolution)

    def run_config(self, config: dict[str, Any]) -> RunSettings:
        """The typed config of a stored run (its JSON form), validated once per server process.

        Raises:
            ConfigError: the stored config no longer validates (a changed evolution).
        """
        key = json.dumps(config, sort_keys=True)
        cfg = self._configs.get(key)
        if cfg is None:
            cfg = self.evo.load_run_config(config)
            self._remember(key, cfg)
        return cfg

    def config_of(self, store: Store, run_id: int) -> RunSettings:
        """The typed config of a stored run (run_config of its stored JSON form)."""
        return self.run_config(store.get_run(run_id).config)

    def _remember(self, key: str, cfg: RunSettings) -> None:
        if len(self._configs) >= CONFIG_CACHE:
            self._configs.pop(next(iter(self._configs)), None)
        self._configs[key] = cfg

    # -- runs -----------------------------------------------------------------------------------------

    def validate(self, source: dict | str | None, name: str | None = None) -> RunRequest:
        """Validate a config (dict or YAML text) against evolution's model and the server's limits.

        A string is always the YAML document itself, never a file name: nothing is read from disk.

        Raises:
            ConfigRefused: the config is empty, invalid or too large; the message names the field.
        """
        try:
            data = parse_yaml(source) if isinstance(source, str) else check_plain(source, "config")
        except BadInput as exc:
            raise ConfigRefused(str(exc)) from None
        if not isinstance(data, dict):
            got = "nothing" if data is None else f"a {type(data).__name__}"
            raise ConfigRefused(f"config: a run config must be a mapping of fields, got {got}")
        if not data:
            raise ConfigRefused(
                "config: empty; give at least one field (all defaults would be a 1000-generation run)"
            )
        try:
            cfg = self.evo.load_run_config(data)
        except ConfigError as exc:
            raise ConfigRefused(f"config: {exc}") from None
        request = RunRequest(cfg, name or cfg.name)
        self._check_limits(request.config)
        return request

    def request(self, cfg: RunSettings, name: str | None = None) -> RunRequest:
        """A run of an already validated config, without the server's limits (`voxevo evolve`)."""
        return RunRequest(cfg, name or cfg.name)

    def _check_limits(self, config: dict) -> None:
        """Refuse a config over the server's limits: each field, and the cost of the run (RunLimits).

        Raises:
            ConfigRefused: naming every field over its limit.
        """
        try:
            check_plain(config, "config")
        except BadInput as exc:  # e.g. a stand-in evolution's unbounded seed
            raise ConfigRefused(str(exc)) from None
        s = self.settings
        fields = {  # the server's settings override the defaults they name
            "population": s.max_population,
            "newcomers": getattr(s, "max_newcomers", s.max_population),
            "generations": s.max_generations,
            "grid_axis": s.max_grid_axis,
            "grid_cells": s.max_grid_cells,
        }
        for name in ("samples", "breed_cost", "run_cost"):
            if getattr(s, f"max_{name}", None) is not None:
                fields[name] = getattr(s, f"max_{name}")
        errors = limit_errors(config, RunLimits(**fields), prefix="config.")
        if errors:
            raise ConfigRefused("; ".join(errors))

    def create_run(self, store: Store, request: RunRequest) -> int:
        """Store a validated run with its generation 0 and queue the evaluations.

        Returns:
            The run id.
        """
        cfg = request.cfg
        self._remember(json.dumps(request.config, sort_keys=True), cfg)
        individuals = [self._new(ind) for ind in self.evo.initial_population(cfg)]
        run_id = store.create_run(
            request.name,
            request.config,
            request.seed,
            request.generations,
            individuals,
            self.settings.max_attempts,
        )
        self.queued.bump()  # generation 0's jobs are queued
        self.advance(store, run_id)
        return run_id

    @staticmethod
    def _new(ind: Individual) -> NewIndividual:
        """Breeding's individual as the store takes it, with the phenotype key breeding computed."""
        return NewIndividual(ind, ind.phenotype_key)

    # -- breeding -------------------------------------------------------------------------------------

    def advance(self, store: Store, run_id: int) -> None:
        """Breed every finished generation of a run (exactly once each) and end it at its budget.

        Breeding can take long, and it holds no database lock (Store.breed), so requests go on. In
        this process one thread at a time advances a run: a call that finds another thread at it
        returns at once, and that thread looks again before it lets go, so no finished generation
        is left waiting. (Another server process on the same file would only duplicate the work:
        Store.breed writes each generation once.)
        """
        if not store.ready(run_id):
            return
        with self._turns_lock:
            turn = self._turns.setdefault(run_id, _RunTurn())
        turn.again = True
        while turn.again:
            if not turn.lock.acquire(blocking=False):
                return  # the thread that holds it sees `again` after it lets go
            try:
                turn.again = False
                self._advance(store, run_id)
            finally:
                turn.lock.release()

    def _advance(self, store: Store, run_id: int) -> None:
        if not store.ready(run_id):
            return
        for _ in range(MAX_BREEDS_PER_CALL):
            try:
                bred = store.breed(run_id, self._breed, self.settings.max_attempts)
            except Exception as exc:  # a breeding bug must stop this run, not the server
                if is_full_error(exc, self.settings.db.parent):
                    raise  # no room to write the generation: it is bred again once there is (resume)
                log.exception("run %s: breeding failed", run_id)
                store.set_run_status(
                    run_id, RunStatus.FAILED, [RunStatus.RUNNING], error=f"breeding failed: {exc}"
                )
                return
            if not bred:
                break
            self.queued.bump()  # the new generation's jobs are queued
        store.finish_if_complete(run_id)

    def _breed(self, inp: BreedInput) -> BreedPlan:
        """Call evolution's next_generation on a finished generation and translate its answer."""
        cfg = self.run_config(inp.run.config)
        g = inp.run.generation
        spent = cfg.max_evaluations is not None and inp.simulations >= cfg.max_evaluations
        final = g >= inp.run.generations or spent
        candidates = [self._evaluated(c) for c in inp.candidates]
        breeding = self.evo.next_generation(cfg, g, candidates, inp.run.next_local_id)
        # the new bests of this generation, decided at its boundary (not as results arrive) so the
        # choice does not depend on the order workers finish: the local loop's rule too
        robust = robustness_checks(g, candidates, inp.prior_best) if cfg.reevaluate_best else []
        elites = breeding.archive.elites if breeding.archive is not None else ()  # MAP-Elites' archive
        return BreedPlan(
            population=[e.individual.id for e in breeding.population],
            carried=[(ind.id, ind.age) for ind in breeding.carried],
            children=[] if final else [self._new(ind) for ind in breeding.children],
            robustness=robust,
            final=final,
            cells={e.id: e.cell for e in elites},
            bodies={e.id: e.body.to_dict() for e in elites},
        )

    @staticmethod
    def _evaluated(cand: Candidate) -> Evaluated:
        """A stored candidate as evolution's Evaluated, with its age in this generation."""
        ind = cand.individual
        individual = replace(ind.individual, age=cand.age, phenotype_key=ind.phenotype_key)
        return Evaluated(individual, ind.status, ind.fitness, dict(ind.objectives or {}),
                         dict(ind.metrics or {}))

    # -- plausibility ---------------------------------------------------------------------------------

    def plausible(self, store: Store, job_id: int, result: EvalResult) -> tuple[EvalResult, str | None]:
        """A reported result as it is to be stored: beyond its run's plausible fitness (server.plausible)
        it becomes a diverged result that keeps the value in its metrics.

        Returns:
            (the result to store, None) or (the diverged result, why); an unknown job's result is
            returned as it is (the store then refuses it).
        """
        if result.fitness is None:
            return result, None
        try:
            run_id = store.get_job(job_id).run_id
        except NotFound:
            return result, None
        if run_id not in self._bounds:
            if len(self._bounds) >= CONFIG_CACHE:
                self._bounds.pop(next(iter(self._bounds)))
            self._bounds[run_id] = fitness_bound(store.get_run(run_id).config)
        bound = self._bounds[run_id]
        if bound is None:
            return result, None
        stored, why = bound.check(result)
        if why is not None:
            log.warning("run %s, job %s: %s; stored as diverged", run_id, job_id, why)
        return stored, why

    # -- robustness -----------------------------------------------------------------------------------

    def judge_fragile(self, run_config: dict, full: float | None, half: float | None) -> bool | None:
        """Judge a half-time-step re-evaluation against the original fitness.

        Args:
            run_config: the run's effective config (its `fragility_threshold` applies).
            full: the fitness at the normal time step; None when the individual has none.
            half: the fitness the re-evaluation at half the time step gave; None when it gave none.

        Returns:
            True when the design is fragile, None when there is nothing to compare.
        """
        if full is None:
            return None
        return is_fragile(full, half, self.run_config(run_config).fragility_threshold)

    def after_reports(self, store: Store, jobs: Sequence[Job]) -> None:
        """After reports are committed: judge the re-evaluations among them, then advance their runs.

        The store writes a re-evaluation unjudged and never calls back into the orchestrator inside
        its transaction; the judgement follows here, before the run can end (advance).
        """
        self.judge(store, store.unjudged([job.id for job in jobs]))
        for run_id in sorted({job.run_id for job in jobs}):
            self.advance(store, run_id)

    def judge(self, store: Store, checks: Sequence[RobustnessCheck]) -> None:
        """Judge stored re-evaluations (judge_fragile) and write each judgement."""
        for check in checks:
            store.set_fragile(check.individual_id, self.judge_fragile(check.run_config, check.full, check.half))

    # -- housekeeping ---------------------------------------------------------------------------------

    def resume(self, store: Store, after: str = "the restart") -> None:
        """After a restart: give every lease a grace period and re-run any pending breed of every
        unfinished run.

        Leases that ran out while the server was down are not requeued here: their workers may have
        kept working, so each gets one more lease period (`grant_grace`) to heartbeat or report
        before the sweeper may expire it.
        """
        self.grant_grace(store, after)
        for run_id in store.unfinished_runs():
            self.judge(store, store.unjudged_in_run(run_id))  # reported, then stopped before judging
            self.advance(store, run_id)

    def grant_grace(self, store: Store, after: str = "the restart") -> None:
        """Extend every lease to at least one lease period from now (the server was not listening, or
        could not write heartbeats)."""
        extended = store.grant_grace(self.settings.lease_s)
        if extended:
            log.info("%d leases get %.3g s of grace after %s", extended, self.settings.lease_s, after)

    def sweep(self, store: Store) -> None:
        """Requeue expired leases; look after runs in which a job thereby ended."""
        for run_id in store.requeue_expired():
            self.queued.bump()
            self.advance(store, run_id)
