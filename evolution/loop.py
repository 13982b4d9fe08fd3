"""Provides the breeding step shared by the server and the local runner, and the local in-process loop."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from evolution.config import RunConfig
from evolution.decode import decode, evaluation_cost, load_genome
from evolution.map_elites import Archive, build_archive
from evolution.operators import mutate, mutate_known, random_genome
from evolution.population import Evaluated, Individual
from evolution.selection import best_of, choose_parents, select_survivors
from evolution.status import EvalStatus

# RNG streams derived from (seed, generation, stream), so each use has its own independent sequence.
STREAM_INITIAL, STREAM_BREEDING = 0, 1


def generation_rng(cfg: RunConfig, generation: int, stream: int = STREAM_BREEDING) -> np.random.Generator:
    """Returns the generator for one generation's draws, derived from (run seed, generation, stream)."""
    return np.random.default_rng([cfg.seed, generation, stream])


@dataclass(frozen=True)
class Breeding:
    """What one breeding step produces.

    Attributes:
        population: the selected population of the generation, in id order.
        carried: the survivors aged by one (same ids), candidates for the next generation.
        children: new individuals (fresh ids), which need evaluation.
        archive: MAP-Elites only: the generation's archive (its elites are the population), else None.
    """

    population: list[Evaluated]
    carried: list[Individual]
    children: list[Individual]
    archive: Archive | None = None


def _random_individual(cfg: RunConfig, rng: np.random.Generator, ind_id: int, born: int) -> Individual:
    """A random valid individual of cfg.encoding (a CPPN or a direct genome), age 0."""
    genome, pheno = random_genome(cfg, rng)
    return Individual(ind_id, genome.to_dict(), (), "random", born, 0, phenotype_key=pheno.key(),
                      cost=evaluation_cost(cfg, pheno))


def initial_population(cfg: RunConfig) -> list[Individual]:
    """Returns generation 0: cfg.population random valid individuals, ids 0..N-1, age 0.

    Deterministic from cfg.seed.
    """
    rng = generation_rng(cfg, 0, STREAM_INITIAL)
    return [_random_individual(cfg, rng, k, 0) for k in range(cfg.population)]


def _child(cfg: RunConfig, parent: Individual, rng: np.random.Generator, ind_id: int,
           born: int) -> Individual:
    """Mutates a parent (neutral-mutation rejection; a CPPN's operators or a direct genome's cells, by
    the genome's own format); the child inherits the parent's aged age."""
    parent_genome = load_genome(parent.genome)
    if parent.phenotype_key is None:
        genome, variation, pheno = mutate(cfg, parent_genome, rng)
    else:  # bred here, or stored with its key: no need to decode the parent again
        genome, variation, pheno = mutate_known(cfg, parent_genome, rng, parent.phenotype_key)
        if pheno is None:  # the parent came back unchanged: its body, decoded only for an unknown cost
            if parent.cost is not None:
                return Individual(ind_id, genome.to_dict(), (parent.id,), variation, born, parent.age + 1,
                                  phenotype_key=parent.phenotype_key, cost=parent.cost)
            pheno = decode(cfg, parent_genome)
    return Individual(ind_id, genome.to_dict(), (parent.id,), variation, born, parent.age + 1,
                      phenotype_key=pheno.key(), cost=evaluation_cost(cfg, pheno))


def next_generation(cfg: RunConfig, generation: int, candidates: Sequence[Evaluated],
                    next_id: int) -> Breeding:
    """Selects the population of `generation` and breeds the candidates of generation + 1.

    Args:
        cfg: the run config.
        generation: the generation the candidates were evaluated for.
        candidates: everything evaluated for `generation` (gen 0: the initial individuals; later: the
            aged survivors carried over plus the children). Sorted by id here, so the caller's order
            does not matter.
        next_id: the first id the new children get.

    Returns:
        Breeding(population, carried, children). With AFPO, each survivor has one child and
        cfg.newcomers random individuals (age 0) follow; random search draws cfg.population new random
        individuals (its population, the fittest so far, has no children); MAP-Elites' population is
        its archive's elites (_map_elites_generation); the others breed cfg.population children.
        All draws come from generation_rng(cfg, generation).
    """
    rng = generation_rng(cfg, generation)
    ordered = sorted(candidates, key=lambda e: e.id)
    if cfg.algorithm == "map_elites":
        return _map_elites_generation(cfg, generation, ordered, next_id, rng)
    population = select_survivors(cfg, ordered, rng)
    carried = [e.individual.aged() for e in population]
    children = []
    if cfg.algorithm == "random":  # random search: the population is only the best so far, never a parent
        for _ in range(cfg.population):
            children.append(_random_individual(cfg, rng, next_id + len(children), generation + 1))
        return Breeding(population, carried, children)
    for parent in choose_parents(cfg, population, rng):
        children.append(_child(cfg, parent.individual, rng, next_id + len(children), generation + 1))
    if cfg.algorithm == "afpo":
        for _ in range(cfg.newcomers):
            children.append(_random_individual(cfg, rng, next_id + len(children), generation + 1))
    return Breeding(population, carried, children)


def _map_elites_generation(cfg: RunConfig, generation: int, ordered: Sequence[Evaluated], next_id: int,
                           rng: np.random.Generator) -> Breeding:
    """MAP-Elites: the population is the archive built from every candidate (evolution.map_elites),
    its elites in id order (the size varies); cfg.population children are mutants of elites drawn
    uniformly, then cfg.newcomers random individuals follow. An empty archive (no candidate has a
    fitness) has no parents: its cfg.population children are random individuals too."""
    archive = build_archive(cfg, ordered)
    by_id = {e.id: e for e in ordered}
    population = [by_id[i] for i in archive.ids]
    carried = [e.individual.aged() for e in population]
    children = []
    if population:
        for k in rng.integers(len(population), size=cfg.population).tolist():
            children.append(_child(cfg, population[k].individual, rng, next_id + len(children), generation + 1))
    for _ in range(cfg.newcomers + (0 if population else cfg.population)):
        children.append(_random_individual(cfg, rng, next_id + len(children), generation + 1))
    return Breeding(population, carried, children, archive)


EvaluateFn = Callable[..., list[Any]]  # (cfg, genomes, dt_scale=1.0) -> list[EvalResult]


@dataclass
class GenerationStats:
    """One generation of a local run, as the progress callback sees it."""

    generation: int
    evaluations: int  # individuals evaluated so far (cache hits included)
    simulations: int  # evaluations that reached the simulator
    best_fitness: float | None  # best of the selected population
    best_id: int | None
    best_so_far: float | None
    mean_fitness: float | None
    n_invalid: int
    n_fragile: int  # fragile new bests so far
    wall_s: float


@dataclass
class LocalRun:
    """Everything a local run produced."""

    config: RunConfig
    generations: list[GenerationStats] = field(default_factory=list)
    individuals: dict[int, Evaluated] = field(default_factory=dict)  # every individual, as evaluated
    population: list[Evaluated] = field(default_factory=list)  # the final selected population
    robustness: dict[int, dict[str, Any]] = field(default_factory=dict)  # new bests: full/half fitness
    evaluations: int = 0
    simulations: int = 0
    distinct: int = 0  # evaluations not copied from an identical phenotype: what max_evaluations counts

    @property
    def best(self) -> Evaluated | None:
        """The fittest individual evaluated in the run, or None."""
        return best_of(list(self.individuals.values()))

    @property
    def n_fragile(self) -> int:
        """How many re-evaluated new bests were numerically fragile."""
        return sum(1 for r in self.robustness.values() if r["fragile"])


class _Evaluator:
    """Evaluates individuals, reusing results for identical phenotypes (every task is deterministic)."""

    def __init__(self, cfg: RunConfig, evaluate: EvaluateFn):
        self.cfg, self.evaluate = cfg, evaluate
        self.cache: dict[str, Any] = {}
        self.evaluations = self.simulations = 0
        self.fresh = 0  # evaluations not copied from an identical phenotype (the service's budget count)

    def __call__(self, individuals: Sequence[Individual]) -> list[Evaluated]:
        from evolution.decode import phenotype_key

        keys = [ind.phenotype_key or phenotype_key(self.cfg, ind.genome) for ind in individuals]
        todo: dict[str, dict[str, Any]] = {}
        for k, ind in zip(keys, individuals, strict=True):
            if k not in self.cache and k not in todo:
                todo[k] = ind.genome
        results = self.evaluate(self.cfg, list(todo.values())) if todo else []
        self.fresh += len(todo)
        for k, r in zip(todo, results, strict=True):
            self.cache[k] = r
            self.simulations += r.status != EvalStatus.INVALID
        self.evaluations += len(individuals)
        return [_as_evaluated(ind, self.cache[k]) for ind, k in zip(individuals, keys, strict=True)]


def _as_evaluated(ind: Individual, r: Any) -> Evaluated:
    metrics = dict(r.metrics)
    if r.reason is not None:
        metrics["reason"] = r.reason
    return Evaluated(ind, r.status, r.fitness, dict(r.objectives), metrics)


def _check_robustness(run: LocalRun, generation: int, candidates: Sequence[Evaluated],
                      evaluate: EvaluateFn) -> None:
    """Re-evaluates at half the time step the individuals evolution.evaluate.robustness_checks picks
    (as the server does: each one born in `generation` that raised the best-so-far, in id order) and
    records both fitnesses; a half-step run that is not ok has no fitness and is fragile."""
    from evolution.evaluate import is_fragile, robustness_checks

    earlier = [e.fitness for e in run.individuals.values()
               if e.individual.born < generation and e.status == EvalStatus.OK and e.fitness is not None]
    ids = robustness_checks(generation, candidates, max(earlier) if earlier else None)
    if not ids:
        return
    by_id = {e.id: e for e in candidates}
    halves = evaluate(run.config, [by_id[i].individual.genome for i in ids], dt_scale=0.5)
    for i, r in zip(ids, halves, strict=True):
        full = by_id[i].fitness
        half = r.fitness if r.status == EvalStatus.OK else None
        fragile = is_fragile(full, half, run.config.fragility_threshold)
        run.robustness[i] = {"fitness": full, "fitness_half": half, "fragile": fragile}


def _stats(run: LocalRun, generation: int, population: Sequence[Evaluated], evaluator: _Evaluator,
           t0: float) -> GenerationStats:
    best = best_of(population)
    so_far = max((g.best_so_far for g in run.generations if g.best_so_far is not None), default=None)
    if best is not None and (so_far is None or best.fitness > so_far):  # type: ignore[operator]
        so_far = best.fitness
    fits = [e.fitness for e in population if e.fitness is not None]
    return GenerationStats(
        generation=generation, evaluations=evaluator.evaluations, simulations=evaluator.simulations,
        best_fitness=None if best is None else best.fitness, best_id=None if best is None else best.id,
        best_so_far=so_far, mean_fitness=float(np.mean(fits)) if fits else None,
        n_invalid=sum(e.status == EvalStatus.INVALID for e in population), n_fragile=run.n_fragile,
        wall_s=time.perf_counter() - t0,
    )


def run_local(cfg: RunConfig, progress: Callable[[GenerationStats], None] | None = None,
              evaluate: EvaluateFn | None = None) -> LocalRun:
    """Runs a whole evolution in-process with the same breeding and evaluation code as the service.

    Generations 0..cfg.generations are selected (fewer once cfg.max_evaluations evaluations, not
    counting those copied from an identical phenotype, are spent). When cfg.reevaluate_best is set,
    the individuals evolution.evaluate.robustness_checks picks are re-evaluated at half the time step,
    exactly as the service does.

    Args:
        cfg: the run config.
        progress: called once per generation with its GenerationStats.
        evaluate: the evaluation function, (cfg, genomes, dt_scale=1.0) -> list[EvalResult]; default
            evolution.evaluate.evaluate_batch on the real engine. Tests inject a fast fake.

    Returns:
        The LocalRun with every individual, per-generation stats and the robustness records.
    """
    if evaluate is None:
        from evolution.evaluate import evaluate_batch as evaluate
    t0 = time.perf_counter()
    run = LocalRun(cfg)
    evaluator = _Evaluator(cfg, evaluate)
    candidates = evaluator(initial_population(cfg))
    next_id = cfg.population
    for generation in range(cfg.generations + 1):
        run.individuals.update((e.id, e) for e in candidates if e.id not in run.individuals)
        breeding = next_generation(cfg, generation, candidates, next_id)
        run.population = breeding.population
        if cfg.reevaluate_best:
            _check_robustness(run, generation, candidates, evaluate)  # type: ignore[arg-type]
        run.generations.append(_stats(run, generation, breeding.population, evaluator, t0))
        if progress is not None:
            progress(run.generations[-1])
        budget_left = cfg.max_evaluations is None or evaluator.fresh < cfg.max_evaluations
        if generation == cfg.generations or not budget_left:
            break
        by_id = {e.id: e for e in breeding.population}
        carried = [by_id[ind.id].with_individual(ind) for ind in breeding.carried]
        candidates = carried + evaluator(breeding.children)
        next_id += len(breeding.children)
    run.evaluations, run.simulations = evaluator.evaluations, evaluator.simulations
    run.distinct = evaluator.fresh
    return run


def write_run(run: LocalRun, out_dir: Any) -> None:
    """Writes a local run to a folder: config.json, individuals.jsonl (lineage and results),
    generations.jsonl, robustness.json, best.json (the best individual with its genome) and summary.json."""
    import dataclasses
    import json
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(run.config.model_dump(mode="json"), indent=2))
    with (out / "individuals.jsonl").open("w") as f:
        for e in sorted(run.individuals.values(), key=lambda e: e.id):
            f.write(json.dumps(e.to_dict()) + "\n")
    with (out / "generations.jsonl").open("w") as f:
        for g in run.generations:
            f.write(json.dumps(dataclasses.asdict(g)) + "\n")
    (out / "robustness.json").write_text(json.dumps({str(k): v for k, v in run.robustness.items()}, indent=2))
    best = run.best
    if best is not None:
        (out / "best.json").write_text(json.dumps(best.to_dict(), indent=2))
    summary = {"name": run.config.name, "seed": run.config.seed, "generations": len(run.generations),
               "evaluations": run.evaluations, "simulations": run.simulations,
               "best_id": None if best is None else best.id,
               "best_fitness": None if best is None else best.fitness,
               "new_bests_checked": len(run.robustness), "n_fragile": run.n_fragile}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
