"""Tests evaluation and a 1-generation local run on the real engine (skipped until engine.batch exists)."""

from __future__ import annotations

import math

import pytest
from evo_helpers import small_config

pytest.importorskip("engine.batch", reason="the engine's batch simulator is not available")

from evolution.evaluate import evaluate_batch  # noqa: E402
from evolution.loop import initial_population, run_local  # noqa: E402

TINY = {"grid": {"x": 3, "y": 3, "z": 3}, "population": 3, "generations": 1,
        "task": {"sim_time": 0.2, "settle_time": 0.05, "record_every": 0.05}}


def test_real_engine_evaluation_is_deterministic_and_reports_metrics():
    cfg = small_config(**TINY)
    genomes = [i.genome for i in initial_population(cfg)]
    first = evaluate_batch(cfg, genomes)
    again = evaluate_batch(cfg, genomes)
    assert [r.fitness for r in first] == [r.fitness for r in again]
    for r in first:
        assert r.status in ("ok", "diverged")
        assert r.metrics["sim_time"] >= 0.2 - 1e-9 and r.metrics["dt"] > 0 and r.metrics["n_voxels"] > 0
        if r.status == "ok":
            assert math.isfinite(r.fitness) and r.fitness >= 0.0


def test_real_engine_local_run_checks_its_best_at_half_step():
    cfg = small_config(**TINY)
    run = run_local(cfg)
    assert len(run.generations) == 2
    assert run.best is not None and run.robustness
    rec = next(iter(run.robustness.values()))
    assert rec["fitness_half"] is None or math.isfinite(rec["fitness_half"])


def test_estimated_cost_is_the_engines_work_under_the_reference_rule():
    # evosoro's palette (stiff voxels: a ten times shorter step) with the reference step rule: the
    # estimate from the body's own materials is the engine's steps times voxels, for every body
    from evolution.decode import decode, evaluation_cost
    from evolution.loop import next_generation
    from evolution.population import Evaluated

    cfg = small_config(**{**TINY, "population": 6, "sim": {"dt_frac": 0.9, "dt_rule": "reference"}})
    population = initial_population(cfg)
    results = evaluate_batch(cfg, [i.genome for i in population])
    children = next_generation(cfg, 0, [Evaluated(i, r.status, r.fitness, r.objectives or {}, r.metrics or {})
                                        for i, r in zip(population, results, strict=True)], len(population)).children
    for ind in [*population, *children]:
        assert ind.cost == evaluation_cost(cfg, decode(cfg, ind.genome))
    assert len({r.metrics["steps"] for r in results}) > 1  # bodies with and without stiff voxels
    for ind, r in zip(population, results, strict=True):
        assert ind.cost == r.metrics["n_voxels"] * r.metrics["steps"]
