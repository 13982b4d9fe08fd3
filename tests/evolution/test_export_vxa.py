"""Tests that an exported individual's VXA file runs as its task ran it (issue 12): simulating the file
on its own (stop condition, settle time, clock, time step) gives the fitness evaluation stored."""

from __future__ import annotations

import json

import numpy as np
import pytest
from evo_helpers import small_config

pytest.importorskip("engine.batch", reason="the engine's batch simulator is not available")

from engine.simulation import Trace, simulate
from engine.vxa import parse_vxa
from evolution.evaluate import evaluate_batch
from evolution.loop import initial_population
from evolution.tasks import task_fitness
from voxevo.commands.replay import export_vxa

# settle_time 0.15 s is 0.6 of a 4 Hz period: the task's from-start clock and VoxCAD's absolute one
# differ by a phase the export has to fold in
TASK = {"sim_time": 0.5, "settle_time": 0.15, "frequency": 4.0, "record_every": 0.01}


def _evaluated(dt_rule: str):
    cfg = small_config(grid={"x": 4, "y": 4, "z": 3}, population=4, task=TASK, sim={"dt_rule": dt_rule})
    genomes = [ind.genome for ind in initial_population(cfg)]
    results = evaluate_batch(cfg, genomes)
    done = [(g, r) for g, r in zip(genomes, results, strict=True) if r.status == "ok"]
    assert len(done) >= 2, [r.reason for r in results]
    return cfg, done


@pytest.mark.parametrize("dt_rule", ["safe", "reference"])
def test_exported_vxa_reproduces_the_stored_fitness(dt_rule):
    cfg, done = _evaluated(dt_rule)
    moved = 0
    for k, (genome, stored) in enumerate(done):
        text = export_vxa(cfg, {"id": k, "genome": genome})  # what `voxevo export` writes
        assert "<InitCmTime>0.15</InitCmTime>" in text and "<StopConditionValue>0.5</StopConditionValue>" in text
        scene = parse_vxa(text)
        assert scene.actuation.clock == "absolute" and scene.stop_time == cfg.task.sim_time
        res = simulate(scene, record_every=cfg.task.record_every)  # the file's own stop condition
        assert res.ok and res.time == pytest.approx(cfg.task.sim_time, abs=res.dt)
        assert res.dt == stored.metrics["dt"] and res.steps == stored.metrics["steps"]
        fitness = task_fitness(cfg, res.trace)
        assert fitness == pytest.approx(stored.fitness, rel=0, abs=1e-9)
        moved += stored.fitness > 1e-3
    assert moved  # the check is about robots that actuate and travel, not ones at rest


def test_voxevo_simulate_of_an_export_runs_the_task_time(tmp_path, capsys):
    from voxevo.cli import main

    cfg, done = _evaluated("safe")
    genome, stored = done[0]
    path = tmp_path / "champion.vxa"
    path.write_text(export_vxa(cfg, {"id": 0, "genome": genome}))
    out = tmp_path / "out.json"
    assert main(["simulate", str(path), "--record-every", str(cfg.task.record_every), "--out", str(out)]) == 0
    assert "no stop condition" not in capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["time"] == pytest.approx(cfg.task.sim_time, abs=doc["dt"])
    trace = Trace(np.asarray(doc["trace"]["t"]), np.asarray(doc["trace"]["com"]))
    assert task_fitness(cfg, trace) == pytest.approx(stored.fitness, rel=0, abs=1e-9)
