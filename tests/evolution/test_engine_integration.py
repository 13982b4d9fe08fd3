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
