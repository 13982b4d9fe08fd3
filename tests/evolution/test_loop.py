"""Tests the breeding contract and short local runs with a fast fake evaluator."""

from __future__ import annotations

import dataclasses
import functools
import json

import pytest
from evo_helpers import fake_evaluate, small_config

from evolution.loop import initial_population, next_generation, run_local, write_run
from evolution.population import Evaluated


def _evaluated(cfg, individuals):
    return [Evaluated(ind, r.status, r.fitness, r.objectives, r.metrics)
            for ind, r in zip(individuals, fake_evaluate(cfg, [i.genome for i in individuals]), strict=True)]


def test_initial_population_is_deterministic_and_numbered():
    cfg = small_config()
    a, b = initial_population(cfg), initial_population(cfg)
    assert a == b
    assert [i.id for i in a] == list(range(cfg.population))
    assert all(i.parent_ids == () and i.variation == "random" and i.born == 0 and i.age == 0 for i in a)


@pytest.mark.parametrize("algorithm", ["afpo", "nsga2", "mu_plus_lambda"])
def test_next_generation_follows_the_contract(algorithm):
    objectives = ["fitness"] if algorithm == "mu_plus_lambda" else ["fitness", "age"]
    cfg = small_config(algorithm=algorithm, objectives=objectives)
    cands = _evaluated(cfg, initial_population(cfg))
    b = next_generation(cfg, 0, list(reversed(cands)), next_id=cfg.population)
    assert [e.id for e in b.population] == sorted(e.id for e in b.population)
    assert len(b.population) == cfg.population
    assert [c.id for c in b.carried] == [e.id for e in b.population]
    assert all(c.age == e.individual.age + 1 for c, e in zip(b.carried, b.population, strict=True))
    n_children = cfg.population + (cfg.newcomers if algorithm == "afpo" else 0)
    assert [c.id for c in b.children] == list(range(cfg.population, cfg.population + n_children))
    by_id = {e.id: e.individual for e in cands}
    for child in b.children:
        assert child.born == 1 and child.variation
        if child.parent_ids:
            assert child.age == by_id[child.parent_ids[0]].age + 1
        else:
            assert child.variation == "random" and child.age == 0
    again = next_generation(cfg, 0, cands, next_id=cfg.population)
    assert again == b  # candidate order does not matter; RNG comes from (seed, generation)


def _strip_wall(run):
    gens = [{k: v for k, v in dataclasses.asdict(g).items() if k != "wall_s"} for g in run.generations]
    inds = [e.to_dict() for e in sorted(run.individuals.values(), key=lambda e: e.id)]
    return gens, inds, run.robustness


@pytest.mark.parametrize("algorithm", ["afpo", "nsga2", "mu_plus_lambda"])
def test_local_run_best_never_decreases_and_lineage_is_complete(algorithm):
    objectives = ["fitness"] if algorithm == "mu_plus_lambda" else ["fitness", "age"]
    cfg = small_config(algorithm=algorithm, objectives=objectives)
    seen = []
    run = run_local(cfg, progress=seen.append, evaluate=fake_evaluate)
    assert [g.generation for g in seen] == list(range(cfg.generations + 1))
    so_far = [g.best_so_far for g in run.generations]
    assert so_far == sorted(so_far)
    if algorithm != "nsga2":  # AFPO and (mu + lambda) never lose their fittest member
        best = [g.best_fitness for g in run.generations]
        assert best == sorted(best)
    ids = sorted(run.individuals)
    assert ids == list(range(len(ids)))
    for e in run.individuals.values():
        ind = e.individual
        assert all(p in run.individuals and p < ind.id for p in ind.parent_ids)
        assert ind.variation and 0 <= ind.born <= cfg.generations
        assert (ind.parent_ids == ()) == (ind.variation == "random")
    assert run.evaluations == len(run.individuals)


def test_same_seed_gives_identical_runs_and_another_seed_does_not():
    cfg = small_config()
    a = run_local(cfg, evaluate=fake_evaluate)
    b = run_local(cfg, evaluate=fake_evaluate)
    assert _strip_wall(a) == _strip_wall(b)
    c = run_local(small_config(seed=4), evaluate=fake_evaluate)
    assert _strip_wall(a)[1] != _strip_wall(c)[1]


def test_new_bests_are_re_evaluated_at_half_step_and_fragile_ones_counted():
    cfg = small_config(generations=3)
    calls = []

    def spy(cfg, genomes, dt_scale=1.0):
        calls.append(dt_scale)
        return fake_evaluate(cfg, genomes, dt_scale, half_factor=0.5)

    run = run_local(cfg, evaluate=spy)
    assert run.robustness and 0.5 in calls
    for rec in run.robustness.values():
        assert rec["fitness_half"] == pytest.approx(0.5 * rec["fitness"])
        assert rec["fragile"]
    assert run.n_fragile == len(run.robustness) == run.generations[-1].n_fragile
    stable = run_local(cfg, evaluate=functools.partial(fake_evaluate, half_factor=1.1))
    assert stable.n_fragile == 0  # a 10 % change is under the 20 % threshold


def test_evaluation_budget_stops_the_run_early():
    cfg = small_config(generations=50, max_evaluations=20)
    run = run_local(cfg, evaluate=fake_evaluate)
    # the budget counts evaluations not copied from an identical phenotype, as the server does
    assert run.distinct >= 20 and len(run.generations) < 51
    assert run.distinct - (cfg.population + 1) < 20
    assert run.evaluations >= run.distinct


def test_write_run_stores_lineage_and_summary(tmp_path):
    run = run_local(small_config(generations=2), evaluate=fake_evaluate)
    write_run(run, tmp_path)
    lines = (tmp_path / "individuals.jsonl").read_text().splitlines()
    assert len(lines) == len(run.individuals)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["best_id"] == run.best.id and summary["generations"] == 3
    assert "genome" in json.loads((tmp_path / "best.json").read_text())["individual"]


def test_random_search_draws_new_bodies_and_keeps_only_a_record_of_the_best():
    cfg = small_config(algorithm="random", objectives=["fitness"], generations=6, newcomers=3)
    run = run_local(cfg, evaluate=fake_evaluate)
    inds = sorted(run.individuals.values(), key=lambda e: e.id)
    # every individual is a fresh random body (no parents), population per generation, no newcomers
    assert all(e.individual.parent_ids == () and e.individual.variation == "random" for e in inds)
    assert len(inds) == cfg.population * (cfg.generations + 1)
    # the population is the fittest `population` seen so far
    fits = sorted((e.fitness for e in inds), reverse=True)[: cfg.population]
    assert sorted((e.fitness for e in run.population), reverse=True) == fits
    # its draws are those of the generator alone: they do not depend on the fitness
    flipped = run_local(cfg, evaluate=functools.partial(_negated, fake_evaluate))
    assert [e.individual.genome for e in sorted(flipped.individuals.values(), key=lambda e: e.id)] == \
        [e.individual.genome for e in inds]


def _negated(evaluate, cfg, genomes, dt_scale=1.0):
    return [dataclasses.replace(r, fitness=None if r.fitness is None else -r.fitness,
                                objectives={**r.objectives, "fitness": -(r.fitness or 0.0)})
            for r in evaluate(cfg, genomes, dt_scale)]


def test_output_functions_off_keeps_every_output_activation():
    from evolution.genome import CppnGenome

    fixed = small_config(mutation={"output_functions": False}, generations=4)
    run = run_local(fixed, evaluate=fake_evaluate)
    outputs = {n.activation for e in run.individuals.values()
               for n in CppnGenome.from_dict(e.individual.genome).outputs}
    assert outputs == {fixed.cppn.output_activation}
    # evosoro's rule lets function mutations reach the outputs: its random genomes' outputs change
    free = small_config(generations=0, population=12)
    changed = {n.activation for ind in initial_population(free)
               for n in CppnGenome.from_dict(ind.genome).outputs}
    assert changed - {free.cppn.output_activation}
