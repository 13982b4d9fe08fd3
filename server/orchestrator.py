"""Drives runs: creates generation 0, breeds each finished generation once, resumes after restarts."""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

from server.evo import EvolutionApi, load_evolution
from server.schemas import BadInput, check_plain, parse_yaml
from server.settings import ServerSettings
from server.store import BreedInput, BreedPlan, Candidate, NewIndividual, Outcome, RunStatus, Store

log = logging.getLogger("voxevo.server")

DEFAULT_FRAGILITY = 0.2  # relative fitness change at half dt that flags a fragile design
MAX_BREEDS_PER_CALL = 1000  # generations whose evaluations were all reused can chain


class ConfigRefused(ValueError):
    """A run config that is invalid or over the server's limits; the message names the field."""


@dataclass(frozen=True)
class RunRequest:
    """A validated run: its effective config (JSON form) and what the store needs of it."""

    config: dict
    seed: int
    generations: int
    name: str


@dataclass
class _RunTurn:
    """One thread at a time advances a run; a call that finds it busy leaves a note (`again`)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    again: bool = False


class Orchestrator:
    """Turns evolution's pure functions into stored generations and queued jobs."""

    def __init__(self, settings: ServerSettings, evolution: EvolutionApi | None = None) -> None:
        self.settings = settings
        self._evolution = evolution
        self._turns: dict[int, _RunTurn] = {}
        self._turns_lock = threading.Lock()

    @cached_property
    def evo(self) -> EvolutionApi:
        """The evolution functions, imported on first use."""
        return self._evolution or load_evolution(self.settings.evolution)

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
        except self.evo.ConfigError as exc:
            raise ConfigRefused(f"config: {exc}") from None
        config = cfg.model_dump(mode="json")
        self._check_limits(config)
        return RunRequest(
            config, int(config["seed"]), int(config["generations"]), name or config.get("name", "")
        )

    def _check_limits(self, config: dict) -> None:
        """Refuse a config over the server's limits: each field, and the cost of the run (RunLimits).

        Raises:
            ConfigRefused: naming every field over its limit.
        """
        from evolution.config import RunLimits, limit_errors  # pure: pydantic and PyYAML only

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
        cfg = self.evo.load_run_config(request.config)
        individuals = [self._new(cfg, ind) for ind in self.evo.initial_population(cfg)]
        run_id = store.create_run(
            request.name,
            request.config,
            request.seed,
            request.generations,
            individuals,
            self.settings.max_attempts,
        )
        self.advance(store, run_id)
        return run_id

    def _new(self, cfg: Any, ind: Any) -> NewIndividual:
        key = self.evo.phenotype_key(cfg, ind.genome) if self.evo.phenotype_key else None
        return NewIndividual(ind.id, ind.genome, tuple(ind.parent_ids), ind.variation, ind.born, ind.age, key)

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
                log.exception("run %s: breeding failed", run_id)
                store.set_run_status(
                    run_id, RunStatus.FAILED.value, ["running"], error=f"breeding failed: {exc}"
                )
                return
            if not bred:
                break
        store.finish_if_complete(run_id)

    def _breed(self, inp: BreedInput) -> BreedPlan:
        """Call evolution's next_generation on a finished generation and translate its answer."""
        cfg = self.evo.load_run_config(inp.run.config)
        g = inp.run.generation
        final = g >= inp.run.generations or self._budget_spent(cfg, inp.simulations)
        candidates = [self._evaluated(c) for c in inp.candidates]
        breeding = self.evo.next_generation(cfg, g, candidates, inp.run.next_local_id)
        robust = self._new_bests(inp) if getattr(cfg, "reevaluate_best", True) else []
        return BreedPlan(
            population=[e.individual.id for e in breeding.population],
            carried=[(ind.id, ind.age) for ind in breeding.carried],
            children=[] if final else [self._new(cfg, ind) for ind in breeding.children],
            robustness=robust,
            final=final,
        )

    @staticmethod
    def _budget_spent(cfg: Any, simulations: int) -> bool:
        limit = getattr(cfg, "max_evaluations", None)
        return limit is not None and simulations >= limit

    def _evaluated(self, cand: Candidate) -> Any:
        ind = cand.individual
        individual = self.evo.Individual(
            id=ind.local_id,
            genome=ind.genome,
            parent_ids=tuple(ind.parent_ids),
            variation=ind.variation,
            born=ind.born,
            age=cand.age,
        )
        return self.evo.Evaluated(
            individual=individual,
            status=ind.status,
            fitness=ind.fitness,
            objectives=dict(ind.objectives or {}),
            metrics=dict(ind.metrics or {}),
        )

    def _new_bests(self, inp: BreedInput) -> list[int]:
        """The individuals of this generation that raised the best-so-far, scanned in id order.

        Deciding at the generation boundary (not as results arrive) keeps the choice independent of
        the order in which workers finish. The rule is evolution's `robustness_checks`, which the
        local loop (`evolution.loop.run_local`) calls too.
        """
        from evolution.evaluate import robustness_checks  # pure: no engine at import

        candidates = [self._evaluated(c) for c in inp.candidates]
        return robustness_checks(inp.run.generation, candidates, inp.prior_best)

    # -- robustness -----------------------------------------------------------------------------------

    def judge_fragile(self, run_config: dict, full: float | None, half: Outcome) -> bool | None:
        """Judge a half-time-step re-evaluation against the original fitness.

        Args:
            run_config: the run's effective config (its `fragility_threshold` applies).
            full: the fitness at the normal time step; None when the individual has none.
            half: what the re-evaluation at half the time step reported.

        Returns:
            True when the design is fragile, None when there is nothing to compare.
        """
        threshold = float(run_config.get("fragility_threshold", DEFAULT_FRAGILITY))
        if full is None:
            return None
        if half.status != "ok" or half.fitness is None:
            return True
        if self.evo.is_fragile is not None:
            return bool(self._call_is_fragile(run_config, full, half.fitness, threshold))
        return abs(full - half.fitness) > threshold * max(abs(full), 1e-12)

    def _call_is_fragile(self, run_config: dict, full: float, half: float, threshold: float) -> bool:
        try:
            return self.evo.is_fragile(full, half, threshold)
        except TypeError:
            return self.evo.is_fragile(self.evo.load_run_config(run_config), full, half)

    # -- housekeeping ---------------------------------------------------------------------------------

    def resume(self, store: Store) -> None:
        """After a restart: give every lease a grace period and re-run any pending breed of every
        unfinished run.

        Leases that ran out while the server was down are not requeued here: their workers may have
        kept working, so each gets one more lease period (`grant_grace`) to heartbeat or report
        before the sweeper may expire it.
        """
        self.grant_grace(store)
        for run_id in store.unfinished_runs():
            self.advance(store, run_id)

    def grant_grace(self, store: Store) -> None:
        """Extend every lease to at least one lease period from now (the server was not listening)."""
        extended = store.grant_grace(self.settings.lease_s)
        if extended:
            log.info("%d leases get %.3g s of grace after the restart", extended, self.settings.lease_s)

    def sweep(self, store: Store) -> None:
        """Requeue expired leases; look after runs in which a job thereby ended."""
        for run_id in store.requeue_expired():
            self.advance(store, run_id)
